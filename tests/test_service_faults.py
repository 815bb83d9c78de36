"""Fault injection against a real ``technomap serve`` and real ``dask scheduler``/``dask worker``s.

Each case breaks something underneath the service the way an operator, a full disk or a
crash would (deleting ``jobs.sqlite``, making it immutable, SIGKILL right after a cancel,
a full tmpfs data root, a damaged block on resume) and checks what the API says about it.
"""
from __future__ import annotations

import contextlib
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from test_service_support import (
    DaskProcesses,
    Service,
    db_env,
    read_group,
    small_spec,
    submit_concurrently,
    wait_job,
)

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(1200)]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = DaskProcesses(tmp_path_factory.mktemp("dask")).start()
    yield c
    c.stop()


def _db_files(data: Path):
    return [p for p in (data / "jobs.sqlite", data / "jobs.sqlite-wal", data / "jobs.sqlite-shm") if p.exists()]


def _chattr(flag: str, paths) -> None:
    subprocess.run(["chattr", flag, *map(str, paths)], check=True, capture_output=True)


def _can_chattr(tmp_path: Path) -> bool:
    probe = tmp_path / "chattr-probe"
    probe.write_text("x")
    try:
        _chattr("+i", [probe])
    except (OSError, subprocess.CalledProcessError):
        return False
    _chattr("-i", [probe])
    return True


@contextlib.contextmanager
def frozen(cluster):
    """Workers stopped (SIGSTOP): a running job stays running until the block ends."""
    cluster.signal_workers(signal.SIGSTOP)
    try:
        yield
    finally:
        cluster.signal_workers(signal.SIGCONT)


@pytest.mark.slow
def test_unwritable_job_store_is_reported_and_the_final_state_lands_when_it_recovers(cluster, tmp_path):
    """Before: the job stayed ``running`` forever and /health said ``ok``."""
    if not _can_chattr(tmp_path):
        pytest.skip("needs chattr +i (root on a filesystem with immutable flags) to make jobs.sqlite unwritable")
    svc = Service(tmp_path / "data", cluster.address).start()
    locked = []
    try:
        with svc.http() as h:
            with frozen(cluster):
                job = h.post("/campaigns", json=small_spec(nights=3, seed=31)).json()
                wait_job(h, job["id"], states=("running",), timeout=60)
                locked = _db_files(svc.data)
                _chattr("+i", locked)
            deadline = time.monotonic() + 120
            while True:  # the store on disk finishes; its record cannot be written
                health = h.get("/health").json()
                if health.get("unrecorded"):
                    break
                assert time.monotonic() < deadline, health
                time.sleep(0.3)
            assert health["status"] == "degraded" and health["job_store"]["status"] == "unwritable", health
            assert health["unrecorded"] == {job["id"]: "done"}
            r = h.post("/campaigns", json=small_spec(nights=1))
            assert r.status_code == 503 and r.json()["detail"][0].startswith("job store: unwritable"), r.text
            assert not [p for p in (svc.data / "jobs").iterdir() if p.name != job["id"]]  # nothing left behind
            _chattr("-i", locked)
            locked = []
            done = wait_job(h, job["id"], timeout=60)
            assert done["state"] == "done" and done["done_blocks"] == 3, done
            health = h.get("/health").json()
            assert health["status"] == "ok" and health["job_store"]["status"] == "ok" and not health["unrecorded"]
    finally:
        if locked:
            _chattr("-i", locked)
        svc.stop()


@pytest.mark.slow
def test_deleted_job_database_is_detected_and_rebuilt_from_the_job_folders(cluster, tmp_path):
    """Before: new work was accepted, and after a restart 0 of 4 records remained (products 404)."""
    svc = Service(tmp_path / "data", cluster.address).start()
    try:
        with svc.http() as h:
            finished = [wait_job(h, h.post("/campaigns", json=small_spec(nights=1, seed=40 + i)).json()["id"])
                        for i in range(2)]
            assert all(j["state"] == "done" for j in finished)
            with frozen(cluster):
                running = h.post("/campaigns", json=small_spec(nights=3, seed=43)).json()
                wait_job(h, running["id"], states=("running",), timeout=60)
                queued = h.post("/campaigns", json=small_spec(nights=1, seed=44)).json()
                for p in _db_files(svc.data):
                    p.unlink()
                r = h.post("/campaigns", json=small_spec(nights=1, seed=45))
                assert r.status_code == 503 and "deleted" in r.json()["detail"][0], r.text
                health = h.get("/health").json()
                assert health["status"] == "degraded" and health["job_store"]["status"] == "missing", health
        svc.stop()
        svc.start()
        with svc.http() as h:
            ids = {j["id"] for j in h.get("/jobs").json()}
            assert ids == {finished[0]["id"], finished[1]["id"], running["id"], queued["id"]}
            for j in finished:
                assert h.get(f"/jobs/{j['id']}").json()["state"] == "done"
                assert h.get(f"/jobs/{j['id']}/products/stack.nc").status_code == 200
            for j in (running, queued):
                assert wait_job(h, j["id"])["state"] == "done"
            assert h.get("/health").json()["job_store"]["status"] == "ok"
    finally:
        svc.stop()


@pytest.mark.parametrize("run", [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)])
def test_cancel_acknowledged_then_sigkill_is_honoured_after_restart(cluster, tmp_path, run, job_db):
    """Before: after the restart the job finished ``done`` in 4 of 5 runs. On both job stores."""
    svc = Service(tmp_path / "data", cluster.address, env=db_env(job_db)).start()
    try:
        with svc.http() as h, frozen(cluster):
            job = h.post("/campaigns", json=small_spec(nights=4, seed=50 + run)).json()
            wait_job(h, job["id"], states=("running",), timeout=60)
            assert h.post(f"/jobs/{job['id']}/cancel").status_code == 200
            svc.kill()
        svc.start()
        with svc.http() as h:
            assert wait_job(h, job["id"])["state"] == "cancelled"
    finally:
        svc.stop()


def test_cancel_never_lost_to_a_concurrent_claim(tmp_path, job_db):
    """The dispatcher claims the job while a cancel is between its "is it running?" check and
    its "cancel if queued" update (widened here to 0.5 s). Before: the cancel was lost (the
    job ran, its cancel event unset). In-process queue, no Dask: the race is in the queue.
    On both job stores (with Postgres the update is the cross-replica ``request_cancel``)."""
    import threading

    from mission.service.jobs import JobStore
    from mission.service.queue import JobQueue, job_store_path
    from mission.service.settings import Settings

    store = JobStore(job_db)
    q = JobQueue(store, tmp_path, client=None, settings=Settings(data=tmp_path))
    started = []
    q._pool.submit = lambda fn, job, event, tracker: started.append((job.id, event))
    jid = "ab" * 16
    job_store_path(tmp_path, jid).parent.mkdir(parents=True)
    store.add(jid, "race", {}, "h", 1, 1)
    update = "request_cancel" if store.shared else "cancel_queued"
    orig = getattr(store, update)
    setattr(store, update, lambda job_id: (time.sleep(0.5), orig(job_id))[1])
    canceller = threading.Thread(target=q.cancel, args=(jid,))
    canceller.start()
    time.sleep(0.1)
    q._dispatcher.start()
    canceller.join()
    time.sleep(0.3)
    with q._cond:
        q._stopping = True
        q._cond.notify_all()
    q._dispatcher.join(5)
    state = store.get(jid).state
    assert state == "cancelled" or all(event.is_set() for _, event in started), (state, started)


def _mount_tmpfs(path: Path, size: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},mode=0700", "tmpfs", str(path)],
                       capture_output=True, check=False)
    return r.returncode == 0


@pytest.mark.slow
def test_full_data_root_refuses_with_507_and_leaves_nothing(cluster, tmp_path):
    """Before: 500 and a job folder left behind."""
    data = tmp_path / "data"
    if not _mount_tmpfs(data, "16m"):
        pytest.skip("cannot mount a small tmpfs here (needs root / CAP_SYS_ADMIN) to fill the data root")
    svc = Service(data, cluster.address)
    try:
        svc.start()
        with svc.http() as h:
            assert wait_job(h, h.post("/campaigns", json=small_spec(nights=1, seed=60)).json()["id"])["state"] == "done"
            filler = data / "filler"
            with open(filler, "wb") as f, contextlib.suppress(OSError):
                while True:
                    f.write(b"\0" * (1 << 20))
                    f.flush()
            with contextlib.suppress(OSError), open(data / "filler2", "wb") as f:  # the last partial block
                while True:
                    f.write(b"\0" * 4096)
                    f.flush()
            before = set((data / "jobs").iterdir())
            r = h.post("/campaigns", json=small_spec(nights=1, seed=61))
            assert r.status_code in (503, 507), r.text
            assert r.status_code == 507 and "full" in r.json()["detail"][0], r.text
            assert set((data / "jobs").iterdir()) == before
            filler.unlink()
            (data / "filler2").unlink()
            r = h.post("/campaigns", json=small_spec(nights=1, seed=62))
            assert r.status_code == 201, r.text
            assert wait_job(h, r.json()["id"])["state"] == "done"
    finally:
        svc.stop()
        subprocess.run(["umount", "-l", str(data)], capture_output=True, check=False)


@pytest.mark.slow
def test_resumed_job_recomputes_a_damaged_block_before_serving_its_map(cluster, tmp_path):
    """Kill the service mid-job, damage a finished block's chunk, restart: the map served equals a clean run's."""
    spec = small_spec(nights=6, channels=80, seed=70)
    svc = Service(tmp_path / "data", cluster.address).start()
    try:
        with svc.http() as h:
            ref = wait_job(h, h.post("/campaigns", json=spec).json()["id"])
            with frozen(cluster):
                job = h.post("/campaigns", json=spec).json()
                wait_job(h, job["id"], states=("running",), timeout=60)
            deadline = time.monotonic() + 60
            while h.get(f"/jobs/{job['id']}").json()["done_blocks"] < 2:
                assert time.monotonic() < deadline
                time.sleep(0.02)
            svc.kill()
        store = svc.data / "jobs" / job["id"] / "campaign.zarr"
        time.sleep(3)  # tasks in flight finish on their own
        block = int(np.flatnonzero(read_group(store, None, "done"))[0])
        src = store / "power" / "c" / str((block + 1) % 6) / "0" / "0"
        ref_store = svc.data / "jobs" / ref["id"] / "campaign.zarr"
        shutil.copyfile(ref_store / "power" / "c" / str((block + 1) % 6) / "0" / "0",
                        store / "power" / "c" / str(block) / "0" / "0")  # another block's (valid) chunk
        assert src.exists() or True
        svc.start()
        with svc.http() as h:
            assert wait_job(h, job["id"])["state"] == "done"
        np.testing.assert_array_equal(read_group(store, None, "power"), read_group(ref_store, None, "power"))
        for var in ("folded_power",):
            a, b = read_group(store, "stack", var), read_group(ref_store, "stack", var)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.nanmax(np.abs(b)))
    finally:
        svc.stop()


def test_symlinks_inside_the_data_root_are_never_followed(cluster, tmp_path):
    """Before: a PNG link to jobs.sqlite and one to another job's spec.json were served (200),
    and a ``map`` group linked to a zarr group outside the root was exported as map.nc and its
    attributes shown by ``/details``."""
    import xarray as xr

    svc = Service(tmp_path / "data", cluster.address).start()
    try:
        with svc.http() as h:
            a, b = (wait_job(h, h.post("/campaigns", json=small_spec(nights=1, seed=80 + i)).json()["id"])
                    for i in range(2))
            folder = svc.data / "jobs" / a["id"]
            (folder / "campaign_db.png").symlink_to(svc.data / "jobs.sqlite")
            (folder / "campaign_spec.png").symlink_to(svc.data / "jobs" / b["id"] / "spec.json")
            outside = tmp_path / "outside.zarr"
            xr.Dataset({"intensity": ("x", np.arange(3.0))}, attrs={"method": "outside-the-root", "lmax": 3}).to_zarr(
                outside, group="map", zarr_format=3, consolidated=False)
            store = folder / "campaign.zarr"
            shutil.rmtree(store / "map", ignore_errors=True)
            (store / "map").symlink_to(outside / "map")
            (store / "stack" / "folded_power").rename(store / "stack" / "fp")
            (store / "stack" / "folded_power").symlink_to(store / "stack" / "fp")
            listed = {p["name"] for p in h.get(f"/jobs/{a['id']}/products").json()}
            assert not {"campaign_db.png", "campaign_spec.png"} & listed
            for name in ("campaign_db.png", "campaign_spec.png", "map.nc", "stack.nc"):
                r = h.get(f"/jobs/{a['id']}/products/{name}")
                assert r.status_code == 404, (name, r.status_code, r.content[:80])
            assert h.get(f"/jobs/{b['id']}/products/stack.nc").status_code == 200  # untouched job still served
            # /details reads the map group through the same confinement (before, issue 26: it
            # followed the link and showed the outside group's attributes)
            details = h.get(f"/jobs/{a['id']}/details")
            assert details.status_code == 200 and details.json()["map"] is None, details.text
            assert "outside-the-root" not in details.text
            assert h.get(f"/jobs/{b['id']}/details").json()["map"]["lmax"] is not None
    finally:
        svc.stop()


@pytest.mark.slow
def test_many_concurrent_jobs_all_finish_once(cluster, tmp_path):
    """16 submissions from 8 threads, at most 4 running (a queue 3 times the slots): 16 distinct jobs, all
    done, none lost or duplicated (30 took 100 s of CI and 50 127 s for the same property)."""
    svc = Service(tmp_path / "data", cluster.address, env={"TECHNOMAP_MAX_JOBS": "4"}).start()
    try:
        ids = submit_concurrently(svc, 16, 8, 200, nights=1, channels=40)
        assert len(set(ids)) == 16
        with svc.http() as h:
            states = [wait_job(h, j, timeout=900)["state"] for j in ids]
            assert states == ["done"] * 16
            assert len(h.get("/jobs", params={"limit": 1000}).json()) == 16
        assert sorted(p.name for p in (svc.data / "jobs").iterdir()) == sorted(ids)
    finally:
        svc.stop()
