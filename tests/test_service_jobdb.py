"""Job records for more than one API replica: a real PostgreSQL server (tests/postgres.py) and
real processes. Claims never overlap across processes, an Idempotency-Key gives one job across
replicas, a dead replica's lease runs out and its job runs elsewhere, a cancel reaches the
owner; a second service on one SQLite file is refused in one line."""
from __future__ import annotations

import multiprocessing
import subprocess
import threading
import time

import pytest

from mission.service.jobs import JobStore, KeyInUse


def _add(store, job_id, priority=0, key=None):
    return store.add(job_id, "c", {"a": 1}, "h" * 64, 100, 4, priority, key=key)


def _claim_all(url, replica, start, out):
    store = JobStore(url, replica=replica)
    start.wait()
    mine = []
    while (job := store.claim()) is not None:
        assert job.owner == replica
        mine.append(job.id)
    out.put((replica, mine))
    store.close()


def test_claims_from_four_processes_never_overlap(postgres_db):
    """Four processes, each its own connection, claim 300 jobs at once: every job exactly once."""
    store = JobStore(postgres_db)
    ids = [f"{i:032x}" for i in range(300)]
    for i in ids:
        _add(store, i)
    ctx = multiprocessing.get_context("spawn")
    start, out = ctx.Event(), ctx.Queue()
    procs = [ctx.Process(target=_claim_all, args=(postgres_db, f"r{i}", start, out)) for i in range(4)]
    for p in procs:
        p.start()
    time.sleep(2.0)  # all connected
    start.set()
    got = dict(out.get(timeout=120) for _ in procs)
    for p in procs:
        p.join(30)
    claimed = [j for mine in got.values() for j in mine]
    assert sorted(claimed) == ids, (len(claimed), len(set(claimed)))
    assert sum(1 for mine in got.values() if mine) >= 2  # the claims really were concurrent
    assert {store.get(i).owner for i in ids} == {r for r, mine in got.items() if mine}
    assert all(store.get(i).attempts == 1 for i in ids)


@pytest.mark.parametrize("n_keys", [25])
def test_idempotency_key_gives_one_job_across_replicas(postgres_db, n_keys):
    """Two replicas (two connections) get the same keys at the same moment: one job per key."""
    a, b = JobStore(postgres_db, replica="a"), JobStore(postgres_db, replica="b")
    barrier = threading.Barrier(2)
    results = {"a": {}, "b": {}}

    def submit(store, name):
        for k in range(n_keys):
            barrier.wait()
            job_id = f"{name}{k:031x}"[-32:] if name == "a" else f"{k:031x}{name}"
            try:
                results[name][k] = _add(store, job_id, key=f"key-{k}").id
            except KeyInUse as seen:
                results[name][k] = seen.job_id

    threads = [threading.Thread(target=submit, args=(s, n)) for s, n in ((a, "a"), (b, "b"))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert results["a"] == results["b"]  # both replicas answer with the same job per key
    assert len(a.ids()) == n_keys  # and no duplicate was recorded


def test_dead_replica_lease_expires_and_its_job_runs_elsewhere(postgres_db):
    a = JobStore(postgres_db, replica="a", lease=1.0)
    b = JobStore(postgres_db, replica="b", lease=1.0)
    _add(a, "1" * 32)
    _add(a, "2" * 32)
    assert a.claim().id == "1" * 32
    assert b.claim().id == "2" * 32
    assert JobStore(postgres_db, replica="c").reconcile() == []  # a starting replica leaves live jobs alone
    time.sleep(1.2)
    assert b.heartbeat() == 1  # b is alive, a is not
    assert b.expired() == ["1" * 32]  # a's job is queued again ...
    job = b.claim()
    assert job.id == "1" * 32 and job.owner == "b" and job.attempts == 2  # ... and b runs it
    assert b.get("2" * 32).state == "running"
    # a restarted replica (same name) takes back its own running jobs at once
    c = JobStore(postgres_db, replica="b")
    assert sorted(c.reconcile()) == ["1" * 32, "2" * 32]


def test_cancel_through_another_replica_reaches_the_owner(postgres_db):
    a, b = JobStore(postgres_db, replica="a"), JobStore(postgres_db, replica="b")
    _add(a, "1" * 32)
    _add(a, "2" * 32)
    assert a.claim().id == "1" * 32
    assert b.request_cancel("1" * 32).state == "running"  # running on a: a stops it
    assert a.cancels_for() == ["1" * 32] and b.cancels_for() == []
    assert b.request_cancel("2" * 32).state == "cancelled"  # queued: cancelled at once
    assert a.claim() is None


def test_second_service_on_one_sqlite_file_is_refused_in_one_line(tmp_path):
    data = tmp_path / "data"
    holder = JobStore(data / "jobs.sqlite")  # the first replica
    try:
        r = subprocess.run(["technomap", "serve", "--port", "1", "--data", str(data)], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "in use by another technomap service" in lines[0], r.stderr
        assert "TECHNOMAP_DATABASE_URL" in lines[0]
    finally:
        holder.close()
    second = JobStore(data / "jobs.sqlite")  # released: the next one may open it
    second.close()


def test_unreachable_database_refuses_to_start_in_one_line(tmp_path):
    from postgres import _free_port

    env = {**__import__("os").environ, "TECHNOMAP_DATABASE_URL": f"postgresql://postgres@127.0.0.1:{_free_port()}/x"}
    r = subprocess.run(["technomap", "serve", "--port", "1", "--data", str(tmp_path / "d")], capture_output=True,
                       text=True, timeout=120, env=env)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("technomap serve: database_url: cannot use postgresql://"), r.stderr


def test_a_replica_that_lost_its_lease_cannot_write_the_job(postgres_db):
    """Fencing (issue 26): replica a claims a job, then is out of touch for longer than the lease
    (its lease keeper does not renew); b requeues and claims it. Every later write of a's run
    (progress, phase, final state) carries a's claim (its attempt number) and is refused with
    :class:`LeaseLost`, so the job is run and recorded by b alone. Before: a's progress and its
    final ``done`` landed on b's running job (one job ran on two replicas)."""
    from mission.service.leases import LeaseLost

    a = JobStore(postgres_db, replica="a", lease=0.5)
    b = JobStore(postgres_db, replica="b", lease=0.5)
    jid = "fe" * 16
    _add(a, jid)
    mine = a.claim()
    assert mine.id == jid and mine.owner == "a"
    a.progress(jid, 1, 4, token=mine.attempts)  # a's own claim: accepted
    time.sleep(1.0)  # a renews nothing for longer than the lease
    assert b.expired() == [jid]
    theirs = b.claim()
    assert theirs.id == jid and theirs.owner == "b" and theirs.attempts == mine.attempts + 1
    b.progress(jid, 2, 4, token=theirs.attempts)
    for write in (lambda: a.progress(jid, 3, 4, token=mine.attempts),
                  lambda: a.set_phase(jid, "stack", token=mine.attempts),
                  lambda: a.finish(jid, "done", token=mine.attempts)):
        with pytest.raises(LeaseLost):
            write()
    now = b.get(jid)
    assert (now.state, now.owner, now.done_blocks) == ("running", "b", 2), now
    assert not a.still_mine(jid, mine.attempts) and b.still_mine(jid, theirs.attempts)
    b.finish(jid, "done", token=theirs.attempts)
    assert b.get(jid).state == "done"
