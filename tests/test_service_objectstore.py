"""The service with its data root on object storage: a real moto S3 server on loopback
(tests/objectstore.py), a real ``technomap serve`` (uvicorn) with ``--data s3://...``, real
``dask scheduler``/``dask worker`` processes each in its own empty directory with only the S3
settings. Job folders, stores and plots live only on the S3 server; the service is SIGKILLed
mid-job and restarted (0 done blocks recomputed); downloads are the store's bytes.
A bad storage configuration refuses to start in one line, before anything is written."""
from __future__ import annotations

import io
import signal
import subprocess

import numpy as np
import pytest

from test_service_support import Service, free_port, settle_done, small_spec, submit_until_blocks, wait_job

BUCKET = "technomap"
pytestmark = [pytest.mark.cluster, pytest.mark.timeout(900)]


def _read(store_url: str, group: str | None, name: str):
    import zarr

    from workers import storage

    g = zarr.open_group(storage.zarr_store(store_url, read_only=True), mode="r", zarr_format=3)
    return np.asarray((g[name] if group is None else g[group][name])[...])


def _stamps(s3, prefix: str, blocks) -> dict:
    """``{block: (ETag, LastModified)}`` of each block's power chunk object (any rewrite changes LastModified)."""
    out = {}
    for b in blocks:
        h = s3.head_object(Bucket=BUCKET, Key=f"{prefix}/power/c/{b}/0/0")
        out[int(b)] = (h["ETag"], h["LastModified"])
    return out


def _signal(cluster, sig):
    for p in cluster.workers:
        p.send_signal(sig)


@pytest.mark.slow
def test_service_on_s3_restart_mid_job_recomputes_no_done_block_and_serves_the_stored_bytes(
        s3_server, isolated_cluster, tmp_path):
    isolated = isolated_cluster
    local = tmp_path / "api"  # the API's disk: only its logs and the SQLite job records
    env = {**s3_server.env, "TECHNOMAP_RECORDS": str(local / "records")}
    svc = Service(local / "data", isolated.address, env=env, data_url=f"s3://{BUCKET}/svc")
    spec = small_spec(nights=24, channels=300, time_step=60.0, seed=71)
    s3 = s3_server.client()
    svc.start()
    try:
        with svc.http() as h:
            job = submit_until_blocks(h, spec, 3)
            _signal(isolated, signal.SIGSTOP)
        svc.kill()
    finally:
        _signal(isolated, signal.SIGCONT)
    prefix = f"svc/jobs/{job['id']}/campaign.zarr"
    store = f"s3://{BUCKET}/{prefix}"
    done_before = settle_done(lambda: _read(store, None, "done"))
    assert 3 <= done_before.size < 24, done_before
    stamps = _stamps(s3, prefix, done_before)
    svc.start()
    try:
        with svc.http() as h:
            resumed = wait_job(h, job["id"], timeout=600)
            assert resumed["state"] == "done" and resumed["attempts"] == 2, resumed
            assert resumed["resumed_blocks"] == done_before.size and resumed["computed_blocks"] == 24, resumed
            assert _stamps(s3, prefix, done_before) == stamps  # not one done block written again
            print(f"S3 restart: {done_before.size} of 24 blocks done at the SIGKILL, resumed "
                  f"{resumed['resumed_blocks']}, computed over both runs {resumed['computed_blocks']} (0 recomputed)")
            products = {p["name"]: p for p in h.get(f"/jobs/{job['id']}/products").json()}
            assert {"stack.nc", "campaign_stack.png"} <= set(products), products
            r = h.get(products["campaign_stack.png"]["url"])
            key = f"svc/jobs/{job['id']}/campaign_stack.png"
            assert r.status_code == 200 and r.content == s3.get_object(Bucket=BUCKET, Key=key)["Body"].read()
            import xarray as xr

            nc = xr.open_dataset(io.BytesIO(h.get(products["stack.nc"]["url"]).content), engine="h5netcdf")
            np.testing.assert_array_equal(nc["folded_power"].values, _read(store, "stack", "folded_power"))
            details = h.get(f"/jobs/{job['id']}/details").json()
            assert details["store"] == store
            # a small trade study on the same data root: its store and plots are objects too
            from test_service_studies import study_spec, wait_study

            study = h.post("/studies", json=study_spec(seed=72, replicates=1)).json()
            assert wait_study(h, study["id"], timeout=600)["state"] == "done"
            assert h.get(f"/studies/{study['id']}/report").status_code == 200
            plots = h.get(f"/studies/{study['id']}/products").json()
            assert plots, "no study plots"
            key = f"svc/studies/{study['id']}/{plots[0]['name']}"
            assert h.get(plots[0]["url"]).content == s3.get_object(Bucket=BUCKET, Key=key)["Body"].read()
    finally:
        svc.stop()
    assert _read(store, None, "done").all()
    assert s3.head_object(Bucket=BUCKET, Key=f"svc/jobs/{job['id']}/spec.json")["ContentLength"] > 0
    assert s3.head_object(Bucket=BUCKET, Key=f"svc/studies/{study['id']}/spec.json")["ContentLength"] > 0
    assert isolated.stray_files() == []  # the workers wrote nothing on their disks
    on_api_disk = sorted(p.relative_to(local).as_posix() for p in local.rglob("*") if p.is_file())
    assert all(p.startswith("records/") or p.endswith(".log") for p in on_api_disk), on_api_disk


@pytest.mark.parametrize("case", ["bucket", "endpoint", "credentials"])
def test_bad_storage_refuses_to_start_in_one_line_and_writes_nothing(s3_server, tmp_path, case):
    """Before: ``--data s3://...`` was taken as a local directory named ``s3:`` and the service started."""
    from objectstore import MotoServer

    env = {**s3_server.env, "TECHNOMAP_RECORDS": str(tmp_path / "records")}
    url, server = f"s3://{BUCKET}/svc-bad", s3_server
    if case == "bucket":
        url = "s3://no-such-bucket/svc"
    elif case == "endpoint":
        env["TECHNOMAP_S3_ENDPOINT_URL"] = f"http://127.0.0.1:{free_port()}"  # nothing listens
    else:  # a server that checks credentials and knows none of ours
        server = MotoServer(auth=True)
        env.update(TECHNOMAP_S3_ENDPOINT_URL=server.endpoint, AWS_ENDPOINT_URL=server.endpoint)
    try:
        _refused(server, url, env, tmp_path, {"bucket": "does not exist", "endpoint": "cannot reach the S3 endpoint",
                                              "credentials": "access denied"}[case])
    finally:
        if server is not s3_server:
            server.close()


def _refused(server, url, env, tmp_path, expected):
    keys = server.stored_keys()
    r = subprocess.run(["technomap", "serve", "--port", str(free_port()), "--data", url], capture_output=True,
                       text=True, timeout=120, env={**__import__("os").environ, **env})
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith("technomap serve: data: storage: ") and expected in lines[0], lines[0]
    assert server.stored_keys() == keys  # nothing written
    assert not (tmp_path / "records").exists()
