"""Storage loss under a real ``technomap serve`` (issue 26 item 4): ``/health`` probes the data root
(a local directory, or a real moto S3 server, tests/objectstore.py) and reports finished jobs whose
stores vanished; such a job is recorded ``failed`` saying so, not left ``done`` with products ``[]``;
while the object store is down the routes answer 503 with the reason, never 500 or a hang.

Each test's docstring names what the attack gave before the fix.
"""
from __future__ import annotations

import shutil
import time

import pytest
from test_service_support import DaskProcesses, Service, small_spec, wait_job

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(900)]
BUCKET = "technomap"


def _health(h, until, timeout=60.0):
    """/health until ``until(body)`` holds (the probe result is reused for a few seconds)."""
    deadline = time.monotonic() + timeout
    while True:
        body = h.get("/health").json()
        if until(body) or time.monotonic() > deadline:
            return body
        time.sleep(0.5)


@pytest.mark.slow
def test_local_store_deleted_after_done_is_reported_not_done(tmp_path):
    """Before: with the job's ``campaign.zarr`` deleted the job stayed ``done`` with products
    ``[]`` (also after a restart) and /health said ``ok``."""
    cluster = DaskProcesses(tmp_path / "dask").start()
    svc = Service(tmp_path / "data", cluster.address).start()
    try:
        with svc.http() as h:
            a, b = (wait_job(h, h.post("/campaigns", json=small_spec(nights=1, seed=90 + i)).json()["id"])
                    for i in range(2))
            assert a["state"] == b["state"] == "done"
            health = h.get("/health").json()
            assert health["data_root"] == {"status": "ok", "error": None, "vanished": []}, health
            shutil.rmtree(svc.data / "jobs" / b["id"] / "campaign.zarr")
            health = _health(h, lambda x: x["data_root"]["vanished"])
            assert health["status"] == "degraded" and health["data_root"]["vanished"] == [b["id"]], health
            job = h.get(f"/jobs/{b['id']}").json()
            assert job["state"] == "failed" and job["error"].startswith("products vanished: "), job
            shutil.rmtree(svc.data / "jobs" / a["id"] / "campaign.zarr")  # seen first by a GET of the job
            job = h.get(f"/jobs/{a['id']}").json()
            assert job["state"] == "failed" and "campaign.zarr" in job["error"], job
            listed = {p["name"] for p in h.get(f"/jobs/{a['id']}/products").json()}
            assert not {n for n in listed if n.endswith(".nc")}, listed  # no group of the vanished store offered
            assert h.get(f"/jobs/{a['id']}/products/map.nc").status_code == 404
        svc.stop()
        svc.start()
        with svc.http() as h:
            assert {h.get(f"/jobs/{j['id']}").json()["state"] for j in (a, b)} == {"failed"}
            assert _health(h, lambda x: x["status"] == "ok")["status"] == "ok"  # reported once, not forever
    finally:
        svc.stop()
        cluster.stop()


@pytest.mark.slow
def test_s3_objects_deleted_then_server_down(tmp_path):
    """Before: with a finished job's objects deleted the job stayed ``done`` with products ``[]``;
    with the S3 server killed /health said ``ok`` and the routes answered 500 (or hung)."""
    from objectstore import IsolatedCluster, MotoServer

    s3 = MotoServer()
    cluster = IsolatedCluster(s3.env, n_workers=1)
    cluster.wait()
    local = tmp_path / "api"
    env = {**s3.env, "TECHNOMAP_RECORDS": str(local / "records")}
    svc = Service(local / "data", cluster.address, env=env, data_url=f"s3://{BUCKET}/svc").start()
    try:
        with svc.http() as h:
            a, b = (wait_job(h, h.post("/campaigns", json=small_spec(nights=1, seed=95 + i)).json()["id"], timeout=400)
                    for i in range(2))
            assert a["state"] == b["state"] == "done"
            assert h.get("/health").json()["data_root"]["status"] == "ok"
            c = s3.client()
            for key in s3.objects(BUCKET, f"svc/jobs/{b['id']}/campaign.zarr/"):
                c.delete_object(Bucket=BUCKET, Key=key)
            health = _health(h, lambda x: x["data_root"]["vanished"])
            assert health["data_root"]["vanished"] == [b["id"]], health
            job = h.get(f"/jobs/{b['id']}").json()
            assert job["state"] == "failed" and job["error"].startswith("products vanished: s3://"), job
            s3.close()  # the object store goes away
            health = _health(h, lambda x: x["data_root"]["status"] != "ok")
            assert health["status"] == "degraded" and health["data_root"]["status"] == "unreachable", health
            for method, url in (("GET", f"/jobs/{a['id']}"), ("GET", f"/jobs/{a['id']}/products"),
                                ("POST", "/campaigns")):
                r = h.request(method, url, json=small_spec(nights=1, seed=99) if method == "POST" else None)
                assert r.status_code == 503 and r.headers.get("retry-after"), (url, r.status_code, r.text[:300])
                assert r.json()["detail"][0].startswith("data root"), r.text
    finally:
        svc.stop()
        cluster.close()
        s3.close()
