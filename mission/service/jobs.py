"""Job records: one row per campaign job, in SQLite (default) or PostgreSQL (several replicas).

:class:`JobStore` is the whole interface the queue and the API use; the database behind it
comes from :mod:`.db`: ``<data>/jobs.sqlite`` in WAL mode (embedded, one service process:
a second one on the same file is refused), or the ``TECHNOMAP_DATABASE_URL=postgresql://...``
database shared by every API replica. A committed row survives a SIGKILL of the service,
which is what restart reconciliation relies on (the Dask scheduler keeps no durable state,
so the job records must live here, not there).

Several replicas (Postgres):

* **Claims** are one statement, ``UPDATE jobs SET state='running', owner=... WHERE id =
  (SELECT id ... WHERE state='queued' ORDER BY priority DESC, seq LIMIT 1 FOR UPDATE SKIP
  LOCKED) RETURNING *``: two replicas never claim the same job, and neither waits for the
  other's locked row.
* **Owners and leases**: a claimed job records the replica that runs it (``owner``,
  ``TECHNOMAP_REPLICA``, default ``host:port``) and a lease (``lease_until``), renewed by that
  replica's dispatcher (:meth:`JobStore.heartbeat`). At start a replica requeues only its
  own ``running`` jobs (a restarted replica keeps its name) and, periodically, every job whose
  lease expired (a replica that died for good): only the missing blocks are then computed,
  by whichever replica claims it. Replicas' clocks must agree to well within the lease.
* **Cancel** from any replica: ``cancel_requested`` is set on the row; the owner's
  dispatcher sees it within a second and stops the run (:meth:`JobStore.cancels_for`).
* **Idempotency keys** are a primary key in the same database; :meth:`JobStore.add`
  records the job and its key in one transaction, so of two replicas that get the same
  key at once, exactly one creates a job and the other returns it.

With SQLite there is one replica: every ``running`` job at start was left by a dead
process and is requeued at once. Failure of the database itself is noticed, never
swallowed: every refused statement raises :class:`JobStoreError` and leaves the reason in
:meth:`JobStore.health` (``unwritable``/``missing`` for SQLite, ``unreachable`` for Postgres).
"""
from __future__ import annotations

import json
import time
from typing import Literal

from pydantic import Field

from .db import JobStoreError, check_single_replica, open_database
from .leases import LEASE_SECONDS, KeyInUse, Leased, Record

__all__ = ["Job", "JobStore", "JobStoreError", "KeyInUse", "State", "TERMINAL", "check_job_database"]

State = Literal["queued", "running", "done", "failed", "cancelled"]
TERMINAL = ("done", "failed", "cancelled")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    seq {seq},
    id TEXT NOT NULL UNIQUE,
    name TEXT NOT NULL,
    state TEXT NOT NULL,
    phase TEXT NOT NULL DEFAULT '',
    priority INTEGER NOT NULL DEFAULT 0,
    spec TEXT NOT NULL,
    spec_hash TEXT NOT NULL,
    pixels BIGINT NOT NULL,
    done_blocks INTEGER NOT NULL DEFAULT 0,
    total_blocks INTEGER NOT NULL,
    computed_blocks INTEGER NOT NULL DEFAULT 0,
    resumed_blocks INTEGER NOT NULL DEFAULT 0,
    attempts INTEGER NOT NULL DEFAULT 0,
    submitted_at DOUBLE PRECISION NOT NULL,
    started_at DOUBLE PRECISION,
    finished_at DOUBLE PRECISION,
    error TEXT
);
CREATE INDEX IF NOT EXISTS jobs_queue ON jobs (state, priority DESC, seq);
CREATE TABLE IF NOT EXISTS idempotency (
    key TEXT PRIMARY KEY,
    job_id TEXT NOT NULL,
    spec_hash TEXT NOT NULL
);
"""
_HIDDEN = ("seq", "spec", "lease_until", "cancel_requested")


class Job(Record):
    """One campaign job as the API shows it (times are Unix seconds, UTC)."""

    id: str = Field(description="opaque job id (32 hex digits)")
    name: str = Field(description="campaign name from the spec")
    state: State
    phase: str = Field("", description="what a running job is doing: blocks, stack, products")
    priority: int = Field(0, description="higher runs first; FIFO within a priority")
    spec_hash: str
    pixels: int = Field(description="blocks x samples x channels")
    done_blocks: int = Field(description="blocks written to the store")
    total_blocks: int
    computed_blocks: int = Field(0, description="blocks computed by this service (all runs)")
    resumed_blocks: int = Field(0, description="blocks found done in the store when the last run started")
    progress: float = Field(0.0, description="done_blocks / total_blocks")
    seconds: float | None = Field(None, description="finished_at - started_at of the last run")

    @classmethod
    def from_row(cls, row) -> "Job":
        d = {k: row[k] for k in row.keys() if k not in _HIDDEN}
        d["progress"] = d["done_blocks"] / d["total_blocks"] if d["total_blocks"] else 0.0
        if d["started_at"] is not None and d["finished_at"] is not None:
            d["seconds"] = d["finished_at"] - d["started_at"]
        return cls(**d)


class JobStore(Leased):
    """Thread-safe job records (module notes; claims, leases and cancels: :class:`.leases.Leased`).

    Parameters
    ----------
    target : path-like or str
        An SQLite file (its directory is created), or a ``postgresql://`` URL.
    replica : str
        This service process's name: the ``owner`` of the jobs it claims.
    lease : float
        Seconds a claim lasts without :meth:`heartbeat` (several replicas only).
    """

    def __init__(self, target, replica: str = "local", lease: float = LEASE_SECONDS):
        self._leased_init(open_database(target, _SCHEMA), replica, lease)
        self.path = getattr(self.db, "path", None)

    table, order, claim_sets, _requeue_sets = "jobs", "priority DESC, seq", "phase='starting', ", ", phase=''"
    key_table = "idempotency"

    def close(self) -> None:
        self.db.close()

    def _exec(self, sql: str, args=()):
        return self.db.execute(sql, args)

    def _one(self, sql: str, args=()) -> Job | None:
        rows = self._exec(sql, args).rows
        return Job.from_row(rows[0]) if rows else None

    # -- writes -----------------------------------------------------------------------------
    def add(self, job_id: str, name: str, spec: dict, spec_hash: str, pixels: int, total_blocks: int,
            priority: int = 0, key: str | None = None) -> Job:
        """Record a queued job; with ``key`` (an ``Idempotency-Key``) in the same transaction.

        Returns the new job. When ``key`` was already taken (by this or another replica)
        nothing is recorded and :class:`KeyInUse` names the job first submitted with it (the
        caller compares its ``spec_hash``).
        """
        with self.db.transaction():
            if key is not None:
                self._take_key(key, job_id, spec_hash)
            self._exec("INSERT INTO jobs (id, name, state, priority, spec, spec_hash, pixels, total_blocks, "
                       "submitted_at) VALUES (?, ?, 'queued', ?, ?, ?, ?, ?, ?)",
                       (job_id, name, priority, json.dumps(spec), spec_hash, pixels, total_blocks, time.time()))
        return self.get(job_id)

    def claim(self) -> Job | None:
        """Mark the next queued job (highest priority, then oldest) running, owned by this replica; return it."""
        row = self._claim_row()
        return Job.from_row(row) if row is not None else None

    def progress(self, job_id: str, done: int, total: int, computed: int | None = None,
                 resumed: int | None = None, token: int | None = None) -> None:
        """Blocks done/total; ``computed`` (all runs) and ``resumed`` (this run) when given.
        ``token``: the run's claim (fencing, :meth:`.leases.Leased._fenced`)."""
        sets, args = ["done_blocks=?", "total_blocks=?"], [done, total]
        for col, val in (("computed_blocks", computed), ("resumed_blocks", resumed)):
            if val is not None:
                sets.append(f"{col}=?")
                args.append(val)
        self._fenced(f"UPDATE jobs SET {', '.join(sets)} WHERE id=?", (*args, job_id), token)

    def set_phase(self, job_id: str, phase: str, token: int | None = None) -> None:
        self._fenced("UPDATE jobs SET phase=? WHERE id=?", (phase, job_id), token)

    def finish(self, job_id: str, state: State, error: str | None = None, progress: dict | None = None,
               token: int | None = None) -> None:
        """Record a final state; ``progress`` (``done_blocks``, ``computed_blocks``, ...) in the same write.
        ``token``: the run's claim (fencing: refused with :class:`.leases.LeaseLost` once taken over)."""
        cols = {k: v for k, v in (progress or {}).items()
                if k in ("done_blocks", "total_blocks", "computed_blocks", "resumed_blocks")}
        sets = "".join(f", {k}=?" for k in cols)
        self._fenced(f"UPDATE jobs SET state=?, phase='', error=?, finished_at=?{sets} WHERE id=?",
                     (state, error, time.time(), *cols.values(), job_id), token)

    def cancel_queued(self, job_id: str) -> bool:
        """Cancel a job that has not started; False if it is no longer queued."""
        return self._exec("UPDATE jobs SET state='cancelled', finished_at=? WHERE id=? AND state='queued'",
                          (time.time(), job_id)).rowcount == 1

    def requeue(self, job_id: str) -> None:
        """Put a running job back in the queue (service shutdown); it resumes at the next start."""
        self._exec("UPDATE jobs SET state='queued', phase='' WHERE id=? AND state='running'", (job_id,))

    def restore(self, job_id: str, name: str, spec: dict, spec_hash: str, pixels: int, total_blocks: int,
                state: State, done_blocks: int, submitted_at: float, error: str | None = None) -> None:
        """Re-create a lost record (rebuilt from a job folder at startup)."""
        self._exec("INSERT INTO jobs (id, name, state, spec, spec_hash, pixels, done_blocks, total_blocks, "
                   "submitted_at, finished_at, error) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) "
                   "ON CONFLICT (id) DO NOTHING",
                   (job_id, name, state, json.dumps(spec), spec_hash, pixels, done_blocks, total_blocks, submitted_at,
                    time.time() if state in TERMINAL else None, error))

    # -- reads ------------------------------------------------------------------------------
    def get(self, job_id: str) -> Job | None:
        return self._one("SELECT * FROM jobs WHERE id=?", (job_id,))

    def spec(self, job_id: str) -> dict | None:
        rows = self._exec("SELECT spec FROM jobs WHERE id=?", (job_id,)).rows
        return json.loads(rows[0]["spec"]) if rows else None

    def list(self, state: str | None = None, limit: int = 100, offset: int = 0) -> list[Job]:
        """Newest first."""
        where, args = ("WHERE state=?", [state]) if state else ("", [])
        rows = self._exec(f"SELECT * FROM jobs {where} ORDER BY seq DESC LIMIT ? OFFSET ?", (*args, limit, offset)).rows
        return [Job.from_row(r) for r in rows]

    def counts(self) -> dict[str, int]:
        rows = self._exec("SELECT state, COUNT(*) AS n FROM jobs GROUP BY state").rows
        out = {s: 0 for s in ("queued", "running", "done", "failed", "cancelled")}
        out.update({r["state"]: r["n"] for r in rows})
        return out


def check_job_database(settings) -> None:
    """Before serving: raise ``RuntimeError`` (one line) when the job records cannot be used.

    SQLite: another service holds the file (its lock stays with this process from here on).
    Postgres: the server is unreachable or refuses the schema. A data root on object storage:
    the probe object cannot be written, read and deleted (:func:`workers.storage.check_storage`).
    """
    if settings.data_remote:
        from workers.storage import StorageError, check_storage

        try:
            check_storage(f"{settings.data_root}/jobs/probe")
        except StorageError as exc:
            raise RuntimeError(f"data: {exc}") from None
    target = settings.job_database
    if isinstance(target, str):
        JobStore(target).close()
    else:
        target.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        check_single_replica(target)
