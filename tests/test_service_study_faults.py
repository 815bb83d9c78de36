"""Fault injection on the study routes, against a real ``technomap serve`` (uvicorn) and real
``dask scheduler``/``dask worker`` processes: the attacks the job routes already hold (issue 26
item 2), now on ``/studies`` through the same guards (``mission/service/guards.py``).

Each test's docstring names what the attack gave before the study routes shared the job routes'
implementation.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from test_service_faults import cluster, frozen  # noqa: F401 - the module's Dask processes, SIGSTOPped workers
from test_service_studies import study_spec, wait_study
from test_service_support import Service

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(900)]


def _study_db_files(data: Path):
    return [p for p in (data / "studies.sqlite", data / "studies.sqlite-wal", data / "studies.sqlite-shm")
            if p.exists()]


def small_study(seed: int) -> dict:
    return study_spec(seed=seed, nights=(1, 2), eirp=("300 W", "3000 W"), replicates=1)


def test_study_cancel_acknowledged_then_sigkill_ends_cancelled(cluster, tmp_path):
    """Before: the cancel (200) lived only in the running thread; after SIGKILL and a restart the
    study resumed and ended ``done``."""
    svc = Service(tmp_path / "data", cluster.address).start()
    try:
        with svc.http() as h, frozen(cluster):
            job = h.post("/studies", json=small_study(61)).json()
            wait_study(h, job["id"], states=("running",), timeout=60)
            r = h.post(f"/studies/{job['id']}/cancel")
            assert r.status_code == 200, r.text
            svc.kill()
        svc.start()
        with svc.http() as h:
            end = wait_study(h, job["id"])
            assert end["state"] == "cancelled", end
            again = h.post(f"/studies/{job['id']}/cancel")  # as for jobs: a cancelled record is returned unchanged
            assert again.status_code == 200 and again.json()["state"] == "cancelled", again.text
            assert (svc.data / "studies" / job["id"] / "cancel_requested").is_file()
    finally:
        svc.stop()


@pytest.mark.slow
def test_study_idempotency_key_and_product_symlinks(cluster, tmp_path):
    """Before: the ``Idempotency-Key`` was ignored (a retry queued a second study), and a
    ``requirements.png`` replaced by a symlink to ``studies.sqlite`` was served (200)."""
    svc = Service(tmp_path / "data", cluster.address).start()
    try:
        with svc.http() as h:
            spec = small_study(62)
            first = h.post("/studies", json=spec, headers={"Idempotency-Key": "study-retry-1"})
            assert first.status_code == 201, first.text
            again = h.post("/studies", json=spec, headers={"Idempotency-Key": "study-retry-1"})
            assert again.status_code == 200 and again.json()["id"] == first.json()["id"], again.text
            other = h.post("/studies", json=small_study(63), headers={"Idempotency-Key": "study-retry-1"})
            assert other.status_code == 422 and "Idempotency-Key" in other.json()["detail"][0], other.text
            assert len(h.get("/studies").json()) == 1
            done = wait_study(h, first.json()["id"])
            assert done["state"] == "done", done
            folder = svc.data / "studies" / done["id"]
            assert h.get(f"/studies/{done['id']}/products/requirements.png").status_code == 200
            (folder / "requirements.png").unlink()
            (folder / "requirements.png").symlink_to(svc.data / "studies.sqlite")
            (folder / "quality_vs_nights.png").rename(folder / "q.png")
            (folder / "quality_vs_nights.png").symlink_to(folder / "q.png")  # even a link inside the folder
            listed = {p["name"] for p in h.get(f"/studies/{done['id']}/products").json()}
            assert listed == set(), listed
            for name in ("requirements.png", "quality_vs_nights.png"):
                r = h.get(f"/studies/{done['id']}/products/{name}")
                assert r.status_code == 404, (name, r.status_code, r.content[:40])
    finally:
        svc.stop()


@pytest.mark.slow
def test_deleted_study_database_gives_503_and_is_rebuilt_from_the_study_folders(cluster, tmp_path):
    """Before: with ``studies.sqlite`` deleted every /studies route answered 500 while /health said
    ``ok``; after a restart the records were gone and the study folders orphaned."""
    svc = Service(tmp_path / "data", cluster.address).start()
    try:
        with svc.http() as h:
            finished = wait_study(h, h.post("/studies", json=small_study(64)).json()["id"])
            assert finished["state"] == "done", finished
            with frozen(cluster):
                running = h.post("/studies", json=small_study(65)).json()
                wait_study(h, running["id"], states=("running",), timeout=60)
                queued = h.post("/studies", json=small_study(66)).json()
                for p in _study_db_files(svc.data):
                    p.unlink()
                for method, url in (("GET", "/studies"), ("GET", f"/studies/{finished['id']}"),
                                    ("GET", f"/studies/{finished['id']}/products"),
                                    ("POST", f"/studies/{queued['id']}/cancel"), ("POST", "/studies")):
                    r = h.request(method, url, json=small_study(67) if url == "/studies" else None)
                    assert r.status_code == 503 and r.headers.get("retry-after"), (method, url, r.status_code, r.text)
                    assert "studies.sqlite" in r.json()["detail"][0], r.text
                health = h.get("/health").json()
                assert health["status"] == "degraded" and health["study_store"]["status"] == "missing", health
        svc.stop()
        svc.start()
        with svc.http() as h:
            ids = {s["id"] for s in h.get("/studies").json()}
            assert ids == {finished["id"], running["id"], queued["id"]}, ids
            assert h.get(f"/studies/{finished['id']}").json()["state"] == "done"
            assert h.get(f"/studies/{finished['id']}/products/requirements.png").status_code == 200
            for s in (running, queued):
                assert wait_study(h, s["id"])["state"] == "done"
            assert h.get("/health").json()["study_store"]["status"] == "ok"
    finally:
        svc.stop()
