"""Two API replicas on one PostgreSQL database: two real ``technomap serve`` processes, one real
Dask cluster (``dask scheduler`` + workers), a real private Postgres server (tests/postgres.py).
A job submitted to one replica runs exactly once and is visible and cancellable from the other;
an Idempotency-Key sent to both gives one job; a replica SIGKILLed mid-job loses it to the
other after its lease, which finishes it without recomputing a done block."""
from __future__ import annotations

import concurrent.futures
import signal
import time

import numpy as np
import pytest

from test_service_support import DaskProcesses, Service, read_group, small_spec, submit_until_blocks, wait_job

pytestmark = [pytest.mark.cluster, pytest.mark.timeout(900)]
LEASE = 3.0  # seconds: a SIGKILLed replica's jobs move within a few seconds


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = DaskProcesses(tmp_path_factory.mktemp("dask")).start()
    yield c
    c.stop()


@pytest.fixture
def replicas(cluster, postgres_db, tmp_path):
    env = {"TECHNOMAP_DATABASE_URL": postgres_db, "TECHNOMAP_LEASE_SECONDS": str(LEASE)}
    pair = [Service(tmp_path / "data", cluster.address, env=env, name=n) for n in ("a", "b")]
    for s in pair:
        s.start()
    yield pair
    for s in pair:
        s.stop()


def _chunk_mtimes(store, blocks):
    return {b: (store / "power" / "c" / str(b) / "0" / "0").stat().st_mtime_ns for b in blocks}


def _replica(svc: Service) -> str:
    return f"{__import__('socket').gethostname()}:{svc.port}"


def test_two_replicas_share_jobs_run_once_cancel_across_and_one_job_per_key(replicas):
    a, b = replicas
    with a.http() as ha, b.http() as hb:
        # one job submitted to A: B sees it, it runs exactly once (one claim, each block computed once)
        job = ha.post("/campaigns", json=small_spec(nights=3, seed=61)).json()
        assert hb.get(f"/jobs/{job['id']}").status_code == 200
        done = wait_job(hb, job["id"])
        assert done["state"] == "done" and done["attempts"] == 1, done
        assert done["computed_blocks"] == done["total_blocks"] == 3 and done["resumed_blocks"] == 0, done
        assert done["owner"] in (_replica(a), _replica(b))
        # the same Idempotency-Key sent to both replicas at the same moment: one job
        spec = small_spec(nights=1, seed=62)
        with concurrent.futures.ThreadPoolExecutor(2) as pool:
            rs = list(pool.map(lambda h: h.post("/campaigns", json=spec, headers={"Idempotency-Key": "k-62"}),
                               (ha, hb)))
        assert {r.status_code for r in rs} <= {200, 201} and len({r.json()["id"] for r in rs}) == 1, [r.text for r in rs]
        assert sum(j["name"] == spec["name"] and j["spec_hash"] == rs[0].json()["spec_hash"]
                   for j in hb.get("/jobs").json()) == 1
        # a long job, cancelled through the replica that does not run it
        long = ha.post("/campaigns", json=small_spec(nights=400, channels=50, seed=63)).json()
        running = wait_job(ha, long["id"], states=("running",), timeout=60)
        owner, other = (ha, hb) if running["owner"] == _replica(a) else (hb, ha)
        assert other.post(f"/jobs/{long['id']}/cancel").status_code == 200
        cancelled = wait_job(owner, long["id"], timeout=60)
        assert cancelled["state"] == "cancelled" and cancelled["done_blocks"] < cancelled["total_blocks"], cancelled
        assert wait_job(ha, job["id"])["attempts"] == 1  # nothing ran twice meanwhile
        for h in (ha, hb):
            assert h.get("/health").json()["status"] == "ok"


@pytest.mark.slow
def test_replica_sigkilled_mid_job_its_job_finishes_on_the_other_without_recomputing(replicas, cluster):
    a, b = replicas
    spec = small_spec(nights=24, channels=300, time_step=60.0, seed=64)
    with a.http() as ha, b.http() as hb:
        job = j = submit_until_blocks(ha, spec, 3, timeout=120)
        victim, survivor, hs = (a, b, hb) if j["owner"] == _replica(a) else (b, a, ha)
        cluster.signal_workers(signal.SIGSTOP)
        try:
            victim.kill()
        finally:
            cluster.signal_workers(signal.SIGCONT)
        t_kill = time.monotonic()
        store = victim.data / "jobs" / job["id"] / "campaign.zarr"
        # blocks whose done flag is set now (a flag is set after its chunk is written): their
        # chunk files must never be written again
        done_at_kill = np.flatnonzero(read_group(store, None, "done"))
        mtimes = _chunk_mtimes(store, done_at_kill)
        # the survivor requeues it once the lease runs out and resumes it
        resumed = wait_job(hs, job["id"], timeout=300)
        took = time.monotonic() - t_kill
        assert resumed["state"] == "done" and resumed["attempts"] == 2, resumed
        assert resumed["owner"] == _replica(survivor)
        # every block's done flag set once: none recomputed (the kill lands before the blocks
        # in flight finish; they count as computed by the first attempt)
        assert resumed["computed_blocks"] == 24 and read_group(store, None, "done").all(), resumed
        assert resumed["resumed_blocks"] >= done_at_kill.size >= 3
        assert _chunk_mtimes(store, done_at_kill) == mtimes  # not one done block rewritten
        assert took > LEASE / 2, took  # not before the lease ran out
        print(f"failover: job resumed on the other replica and finished {took:.1f} s after the SIGKILL, "
              f"{resumed['resumed_blocks']} blocks resumed ({done_at_kill.size} done at the kill, none rewritten)")
        ref = wait_job(hs, hs.post("/campaigns", json=small_spec(nights=24, channels=300, time_step=60.0,
                                                                   seed=64)).json()["id"])
        ref_store = survivor.data / "jobs" / ref["id"] / "campaign.zarr"
        assert read_group(store, None, "power").tobytes() == read_group(ref_store, None, "power").tobytes()
        np.testing.assert_array_equal(read_group(store, None, "done"), read_group(ref_store, None, "done"))
