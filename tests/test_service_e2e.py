"""The service end to end: a real ``technomap serve`` (uvicorn) on loopback and a real Dask
cluster (``dask scheduler`` + two ``dask worker`` processes). Submit, poll, download; cancel;
failures; priorities; SIGKILL and restart; limits; path traversal; auth."""
from __future__ import annotations

import io
import signal
import time

import numpy as np
import pytest

from test_service_support import (DaskProcesses, Service, db_env, read_group, settle_done, small_spec,
                                  submit_concurrently, submit_until_blocks, wait_job)

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(600)]
TOKEN = "t0ken-for-tests-only-0123456789"


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = DaskProcesses(tmp_path_factory.mktemp("dask")).start()
    yield c
    c.stop()


@pytest.fixture(scope="module")
def service(cluster, tmp_path_factory):
    s = Service(tmp_path_factory.mktemp("svc") / "data", cluster.address).start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def http(service):
    with service.http() as h:
        yield h


def test_submit_poll_download(service, http):
    r = http.post("/campaigns", json=small_spec(nights=3))
    assert r.status_code == 201, r.text
    job = r.json()
    assert len(job["id"]) == 32 and job["state"] in ("queued", "running") and job["total_blocks"] == 3
    job = wait_job(http, job["id"])
    assert job["state"] == "done", job
    assert job["done_blocks"] == job["total_blocks"] == job["computed_blocks"] == 3 and job["seconds"] > 0
    assert any(j["id"] == job["id"] for j in http.get("/jobs").json())
    products = {p["name"]: p for p in http.get(f"/jobs/{job['id']}/products").json()}
    assert {"stack.nc", "stack_uncorrected.nc", "campaign_stack.png", "campaign_stack_uncorrected.png"} <= set(products)
    store = service.data / "jobs" / job["id"] / "campaign.zarr"
    import xarray as xr

    for name in ("stack.nc", "stack_uncorrected.nc"):
        r = http.get(products[name]["url"])
        assert r.status_code == 200 and r.headers["content-type"] == "application/x-netcdf"
        nc = xr.open_dataset(io.BytesIO(r.content), engine="h5netcdf")  # netCDF4
        np.testing.assert_array_equal(nc["folded_power"].values, read_group(store, products[name]["group"], "folded_power"))
        # UDUNITS units (people are a dimensionless count); technomap's unit kept beside them
        assert (nc["folded_power"].attrs["units"], nc["folded_power"].attrs["technomap_units"]) == ("1", "population")
    if "map.nc" in products:  # the inversion is built in this checkout
        nc = xr.open_dataset(io.BytesIO(http.get(products["map.nc"]["url"]).content), engine="h5netcdf")
        assert "intensity" in nc and not any(np.iscomplexobj(v.values) for v in nc.variables.values())
    r = http.get(products["campaign_stack.png"]["url"])
    assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_catalogs_health_docs(http):
    assert any(t["name"] == "SKA1-Mid" for t in http.get("/telescopes").json())
    assert any(t["name"] == "Proxima Cen b" for t in http.get("/targets").json())
    h = http.get("/health").json()
    assert h["status"] == "ok" and h["dask"]["workers"] == 2
    assert http.get("/docs").status_code == 200
    doc = http.get("/openapi.json").json()
    assert doc["paths"]["/campaigns"]["post"]["requestBody"]["content"]["application/json"]["schema"] == {
        "$ref": "#/components/schemas/CampaignSpec"}
    assert "ObservationSpec" in doc["components"]["schemas"]
    assert "<textarea" in http.get("/").text


@pytest.mark.parametrize("body, expected", [
    ({"observation": {"nights": 0}}, "observation.nights: Input should be greater than or equal to 1"),
    ({"observation": {"nightz": 2}}, "observation.nightz: unknown field; did you mean 'nights'?"),
    ({"observer": {"kind": "ground"}}, "observer: a ground observer needs 'telescope'"),
    ({"transmitters": {"catalog": "csv", "csv_path": "/etc/passwd"}}, "transmitters.catalog: 'csv' reads a file on the server"),
    ({"transmitters": {"csv_path": "/etc/passwd"}}, "transmitters.csv_path: server-side paths are not accepted"),
    ([1, 2], "<root>: Input should be a valid dictionary"),
])
def test_bad_spec_gets_422_with_field_paths(http, body, expected):
    r = http.post("/campaigns", json=body)
    assert r.status_code == 422, r.text
    assert any(line.startswith(expected) for line in r.json()["detail"]), r.json()


def test_non_json_and_pickle_rejected(http):
    import pickle

    r = http.post("/campaigns", content=pickle.dumps({"a": 1}), headers={"content-type": "application/octet-stream"})
    assert r.status_code == 422
    r = http.post("/campaigns", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422


def test_yaml_bodies_are_specs_on_every_spec_route(http):
    """POST /campaigns takes the YAML /campaigns/validate takes (one body parser, mission/service/body.py):
    before, a YAML body got "<root>: Input should be a valid dictionary" there. Any content type but
    JSON is read as YAML (curl's default form type too); YAML labelled JSON is read as well."""
    import yaml

    text = yaml.safe_dump(small_spec(nights=1, channels=40, seed=21)).encode()
    checked = http.post("/campaigns/validate", content=text, headers={"content-type": "application/yaml"})
    assert checked.status_code == 200, checked.text
    for ctype in ("application/yaml", "application/x-www-form-urlencoded", "application/json"):
        r = http.post("/campaigns", content=text, headers={"content-type": ctype, "Idempotency-Key": "yaml-spec"})
        assert r.status_code in (200, 201), (ctype, r.text)
        assert r.json()["spec_hash"] == checked.json()["spec_hash"]  # the same campaign as the JSON form
    assert wait_job(http, r.json()["id"])["state"] == "done"
    for bad, line in ((b"- 1\n- 2\n", "<root>: Input should be a valid dictionary"),
                      (b"observation: &o {nights: 1}\nnoise: *o\n", "<root>: not valid YAML or JSON (line 2"),
                      (b"observation:\n  nightz: 2\n", "observation.nightz: unknown field; did you mean 'nights'?"),
                      (b"observation: [\n", "<root>: not valid YAML or JSON")):
        for route in ("/campaigns", "/campaigns/validate"):
            r = http.post(route, content=bad, headers={"content-type": "application/yaml"})
            assert r.status_code == 422 and r.json()["detail"][0].startswith(line), (route, bad, r.text)
    doc = http.get("/openapi.json").json()
    for route in ("/campaigns", "/campaigns/validate", "/studies", "/studies/validate"):
        assert set(doc["paths"][route]["post"]["requestBody"]["content"]) == {"application/json", "application/yaml"}


def test_oversize_campaigns_and_bodies(http):
    r = http.post("/campaigns", json=small_spec(nights=3000))
    assert r.status_code == 413 and "observation.nights" in r.json()["detail"][0]
    r = http.post("/campaigns", json=small_spec(nights=1000, channels=65536, time_step=10.0))
    assert r.status_code == 413 and "pixels" in r.json()["detail"][0], r.text
    r = http.post("/campaigns", content=b"{" + b" " * 2_000_000 + b"}", headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_path_traversal_and_unknown_ids_get_404(service, http):
    job = wait_job(http, http.post("/campaigns", json=small_spec(nights=1)).json()["id"])
    base = f"/jobs/{job['id']}/products/"
    (service.data / "secret.txt").write_text("secret")
    for name in ("..%2F..%2Fjobs.sqlite", "..%2Fspec.json", "spec.json", "%2e%2e%2f%2e%2e%2fsecret.txt", "%2e%2e",
                 "campaign.zarr", "%2Fetc%2Fpasswd", "products", "stack.nc%00.png"):
        r = http.get(base + name)
        assert r.status_code == 404, (name, r.status_code)
        assert b"secret" not in r.content
    for bad in ("..%2F..", "0" * 32, "not-an-id", "../../etc/passwd"):
        assert http.get(f"/jobs/{bad}").status_code == 404
        assert http.get(f"/jobs/{bad}/products").status_code == 404
        assert http.post(f"/jobs/{bad}/cancel").status_code in (404, 405)


def test_queue_priority_cancel_and_failure(service, http):
    """Both slots busy: a higher priority job overtakes an older one; cancelling drops the
    long jobs' pending tasks; a job whose store is broken fails with its error, and the service
    goes on serving."""
    long = [http.post("/campaigns", json=small_spec(nights=400, channels=50, seed=10 + i)).json() for i in range(2)]
    for j in long:
        wait_job(http, j["id"], states=("running",), timeout=60)
    doomed = http.post("/campaigns", json=small_spec(nights=1, seed=3)).json()
    low = http.post("/campaigns", json=small_spec(nights=1, seed=4)).json()
    high = http.post("/campaigns?priority=5", json=small_spec(nights=1, seed=5)).json()
    assert {doomed["state"], low["state"], high["state"]} == {"queued"}
    folder = service.data / "jobs" / doomed["id"] / "campaign.zarr"
    folder.mkdir()
    (folder / "zarr.json").write_text("not a campaign store")
    # cancel a queued job: it never runs
    low2 = http.post("/campaigns", json=small_spec(nights=1, seed=6)).json()
    assert http.post(f"/jobs/{low2['id']}/cancel").json()["state"] == "cancelled"
    # cancel the running long jobs: pending tasks dropped, state cancelled well before they could finish
    for j in long:
        assert http.post(f"/jobs/{j['id']}/cancel").status_code == 200
    for j in long:
        done = wait_job(http, j["id"], timeout=60)
        assert done["state"] == "cancelled" and done["done_blocks"] < done["total_blocks"], done
    jobs = {k: wait_job(http, v["id"]) for k, v in (("doomed", doomed), ("low", low), ("high", high))}
    assert jobs["doomed"]["state"] == "failed" and "not a campaign store" in jobs["doomed"]["error"]
    assert jobs["low"]["state"] == jobs["high"]["state"] == "done"
    assert jobs["high"]["started_at"] <= jobs["low"]["started_at"]
    assert http.post(f"/jobs/{jobs['high']['id']}/cancel").status_code == 409
    assert http.get(f"/jobs/{low2['id']}").json()["attempts"] == 0
    assert http.get("/health").json()["status"] == "ok"
    assert cluster_idle_soon(service)


def cluster_idle_soon(service, timeout=30) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not service.http().get("/health").json()["running"]:
            return True
        time.sleep(0.2)
    return False


def test_token_required_when_configured(cluster, tmp_path):
    svc = Service(tmp_path / "data", cluster.address, token=TOKEN).start()
    try:
        with svc.http(token=None) as anon, svc.http(token="wrong-token-wrong-token") as wrong, svc.http() as ok:
            for method, path in (("get", "/jobs"), ("post", "/campaigns"), ("get", "/telescopes"),
                                 ("get", "/jobs/" + "0" * 32 + "/products")):
                kw = {"json": small_spec(nights=1)} if method == "post" else {}
                for h in (anon, wrong):
                    r = getattr(h, method)(path, **kw)
                    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer", (path, r.text)
            r = anon.get("/jobs", headers={"Authorization": "Basic " + TOKEN})
            assert r.status_code == 401
            assert anon.get("/health").status_code == 200 and anon.get("/").status_code == 200
            assert ok.get("/jobs").status_code == 200
            job = ok.post("/campaigns", json=small_spec(nights=1)).json()
            assert wait_job(ok, job["id"])["state"] == "done"
            assert anon.get(f"/jobs/{job['id']}/products/campaign_stack.png").status_code == 401
            assert ok.get(f"/jobs/{job['id']}/products/campaign_stack.png").status_code == 200
    finally:
        svc.stop()


def _chunk_mtimes(store, blocks):
    return {b: (store / "power" / "c" / str(b) / "0" / "0").stat().st_mtime_ns for b in blocks}


@pytest.mark.parametrize("job_db", ["sqlite", pytest.param("postgres", marks=pytest.mark.slow)], indirect=True)
def test_sigkill_mid_job_then_restart_resumes_without_recomputing(cluster, tmp_path, job_db):
    """SIGKILL the service mid-job (workers frozen so the kill lands mid-job), restart it: the job
    finishes, no block done before the restart is recomputed (chunk files untouched, the runner
    reports them as resumed), every block counts as computed once, and the products equal an
    uninterrupted run's bit for bit. On both job stores (SQLite, PostgreSQL)."""
    spec = small_spec(nights=24, channels=300, time_step=60.0, seed=7)
    svc = Service(tmp_path / "data", cluster.address, env=db_env(job_db)).start()
    try:
        with svc.http() as h:
            job = submit_until_blocks(h, spec, 3, timeout=120)
            cluster.signal_workers(signal.SIGSTOP)
        svc.kill()
    finally:
        cluster.signal_workers(signal.SIGCONT)
    store = svc.data / "jobs" / job["id"] / "campaign.zarr"
    # tasks that were running when the service died finish on their own; wait for quiet
    deadline = time.monotonic() + 60
    while not cluster.idle():
        assert time.monotonic() < deadline
        time.sleep(0.2)
    done_before = settle_done(lambda: read_group(store, None, "done"))
    assert 3 <= done_before.size < 24, done_before
    mtimes = _chunk_mtimes(store, done_before)
    svc.start()
    try:
        with svc.http() as h:
            resumed = wait_job(h, job["id"])
            assert resumed["state"] == "done" and resumed["attempts"] == 2, resumed
            assert resumed["resumed_blocks"] == done_before.size
            # every block's done flag was set by one of this service's two runs, including the
            # blocks that finished on the workers after the kill (before: 22 of 24 counted)
            assert resumed["computed_blocks"] == 24, resumed
            assert _chunk_mtimes(store, done_before) == mtimes  # not one done block rewritten
            ref = wait_job(h, h.post("/campaigns", json=spec).json()["id"])
            assert ref["state"] == "done" and ref["resumed_blocks"] == 0 and ref["attempts"] == 1
            assert ref["computed_blocks"] == 24
        ref_store = svc.data / "jobs" / ref["id"] / "campaign.zarr"
        a, b = read_group(store, None, "power"), read_group(ref_store, None, "power")
        assert a.tobytes() == b.tobytes()
        assert read_group(store, None, "done").all()
        # the runner's stack_store adds the partial sums in completion order, so two runs of
        # the same campaign agree only to rounding: compare to 1e-12 of the peak
        for group in ("stack", "stack_uncorrected"):
            for var in ("folded_power", "weight", "coverage"):
                x, y = read_group(store, group, var), read_group(ref_store, group, var)
                np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * np.nanmax(np.abs(y)))
    finally:
        svc.stop()


def test_concurrent_submissions_all_finish(service):
    """Eight POSTs at once from eight connections: distinct ids, every job done (the slow suite's
    test_many_concurrent_jobs_all_finish_once runs 30 and checks each ran once)."""
    ids = submit_concurrently(service, 8, 8, 100, nights=2, channels=60)
    assert len(set(ids)) == 8
    with service.http() as h:
        jobs = [wait_job(h, i, timeout=600) for i in ids]
    assert [j["state"] for j in jobs] == ["done"] * 8
