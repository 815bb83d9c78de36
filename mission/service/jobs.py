"""Job records: SQLite in WAL mode at ``<data>/jobs.sqlite``; only the service process writes it.

Why SQLite: it is embedded (no server to run), and WAL mode lets the API read job states
while the queue's worker threads write progress. A committed row survives a SIGKILL of the
service, which is what restart reconciliation relies on (the Dask scheduler keeps no durable
state, so the job records must live here, not there).

Where Postgres would replace it: :class:`JobStore` is the whole interface. With several API
replicas (e.g. the Kubernetes Deployment scaled beyond one) the records move to Postgres:
the same table, ``seq`` becomes a ``BIGSERIAL``, and :meth:`JobStore.claim` becomes
``UPDATE jobs SET state='running' WHERE id = (SELECT id FROM jobs WHERE state='queued'
ORDER BY priority DESC, seq LIMIT 1 FOR UPDATE SKIP LOCKED) RETURNING *`` so that replicas
never claim the same job. Nothing else changes.

Failure of the store itself is noticed, never swallowed: every write that SQLite refuses
(disk full, read-only or immutable file, I/O error) raises :class:`JobStoreError` and leaves
the reason in :meth:`JobStore.health`; a database file deleted or replaced under the running
service is detected by its inode (:meth:`JobStore.health` says ``missing``), because SQLite
would go on writing to the unlinked file and every record would be gone at the next start.
The file is created 0600 in a 0700 directory (it holds every spec).
"""
from __future__ import annotations

import json
import os
import sqlite3
import threading
import time
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field

State = Literal["queued", "running", "done", "failed", "cancelled"]
TERMINAL = ("done", "failed", "cancelled")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    name TEXT NOT NULL,
    state TEXT NOT NULL,
    phase TEXT NOT NULL DEFAULT '',
    priority INTEGER NOT NULL DEFAULT 0,
    spec TEXT NOT NULL,
    spec_hash TEXT NOT NULL,
    pixels INTEGER NOT NULL,
    done_blocks INTEGER NOT NULL DEFAULT 0,
    total_blocks INTEGER NOT NULL,
    computed_blocks INTEGER NOT NULL DEFAULT 0,
    resumed_blocks INTEGER NOT NULL DEFAULT 0,
    attempts INTEGER NOT NULL DEFAULT 0,
    submitted_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    error TEXT
);
CREATE INDEX IF NOT EXISTS jobs_queue ON jobs (state, priority DESC, seq);
CREATE TABLE IF NOT EXISTS idempotency (
    key TEXT PRIMARY KEY,
    job_id TEXT NOT NULL,
    spec_hash TEXT NOT NULL
);
"""


class Job(BaseModel):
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
    attempts: int = Field(0, description="runs started (more than one after a restart)")
    submitted_at: float
    started_at: float | None = None
    finished_at: float | None = None
    error: str | None = None
    progress: float = Field(0.0, description="done_blocks / total_blocks")
    seconds: float | None = Field(None, description="finished_at - started_at of the last run")
    existing: bool = Field(False, description="true when a retried POST with the same Idempotency-Key got this job back")

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> "Job":
        d = {k: row[k] for k in row.keys() if k not in ("seq", "spec")}
        d["progress"] = d["done_blocks"] / d["total_blocks"] if d["total_blocks"] else 0.0
        if d["started_at"] is not None and d["finished_at"] is not None:
            d["seconds"] = d["finished_at"] - d["started_at"]
        return cls(**d)


class JobStoreError(RuntimeError):
    """The job database refused a write or has gone; the message says why (one line)."""


class JobStore:
    """Thread-safe job records in one SQLite file (WAL mode).

    Parameters
    ----------
    path : path-like
        The database file; its directory is created.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._write_error: str | None = None
        old = os.umask(0o077)  # the db and its -wal/-shm files: owner only
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=30)
            self._db.execute("PRAGMA user_version").fetchone()  # create the file now, under this umask
        finally:
            os.umask(old)
        os.chmod(self.path, 0o600)
        self._inode = self._file_id()
        self._db.row_factory = sqlite3.Row
        mode = self._db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if mode.lower() != "wal":
            raise RuntimeError(f"jobs: {self.path} cannot use WAL mode (got {mode}); put the data root on a local disk")
        self._db.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: durable across a process kill
        self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _file_id(self):
        try:
            st = os.stat(self.path)
        except OSError:
            return None
        return (st.st_dev, st.st_ino)

    def _exec(self, sql: str, args=()) -> sqlite3.Cursor:
        """One write; a refused write raises :class:`JobStoreError` and is remembered for health."""
        with self._lock:
            if self._file_id() != self._inode:
                self._write_error = f"{self.path} was deleted or replaced while the service ran"
                raise JobStoreError(f"job store: {self._write_error}")
            try:
                cur = self._db.execute(sql, args)
            except sqlite3.Error as exc:
                self._write_error = f"{type(exc).__name__}: {exc}"
                raise JobStoreError(f"job store: cannot write {self.path}: {self._write_error}") from None
            self._write_error = None
            return cur

    def health(self) -> dict:
        """``{"status": "ok" | "unwritable" | "missing", "error": ...}`` of the database.

        ``missing``: the file was deleted or replaced under the running service (its records
        are rebuilt from the job folders at the next start). ``unwritable``: the last write
        failed (a probe write is tried again here, so the state clears once the disk is back).
        """
        if self._file_id() != self._inode:
            return {"status": "missing", "error": f"{self.path} was deleted or replaced while the service ran; "
                                                  "restart the service to rebuild the job records from the job folders"}
        if self._write_error is not None:
            try:  # a no-op write: succeeds again once the file/disk is writable
                self._exec("UPDATE jobs SET seq=seq WHERE 0")
                self._exec("CREATE TABLE IF NOT EXISTS probe (x INTEGER)")
                self._exec("DROP TABLE probe")
            except JobStoreError:
                return {"status": "unwritable", "error": self._write_error}
        return {"status": "ok", "error": None}
    def _one(self, sql: str, args=()) -> Job | None:
        with self._lock:
            row = self._db.execute(sql, args).fetchone()
        return Job.from_row(row) if row is not None else None

    # -- writes -----------------------------------------------------------------------------
    def add(self, job_id: str, name: str, spec: dict, spec_hash: str, pixels: int, total_blocks: int,
            priority: int = 0) -> Job:
        self._exec("INSERT INTO jobs (id, name, state, priority, spec, spec_hash, pixels, total_blocks, submitted_at) "
                   "VALUES (?, ?, 'queued', ?, ?, ?, ?, ?, ?)",
                   (job_id, name, priority, json.dumps(spec), spec_hash, pixels, total_blocks, time.time()))
        return self.get(job_id)

    def remember_key(self, key: str, job_id: str, spec_hash: str) -> None:
        """Record the ``Idempotency-Key`` a job was submitted with."""
        self._exec("INSERT OR IGNORE INTO idempotency (key, job_id, spec_hash) VALUES (?, ?, ?)", (key, job_id, spec_hash))

    def job_for_key(self, key: str) -> tuple[str, str] | None:
        """``(job_id, spec_hash)`` of the job first submitted with ``key``, or None."""
        with self._lock:
            row = self._db.execute("SELECT job_id, spec_hash FROM idempotency WHERE key=?", (key,)).fetchone()
        return (row["job_id"], row["spec_hash"]) if row is not None else None

    def claim(self) -> Job | None:
        """Mark the next queued job (highest priority, then oldest) running and return it."""
        with self._lock:
            row = self._db.execute("SELECT id FROM jobs WHERE state='queued' ORDER BY priority DESC, seq LIMIT 1"
                                   ).fetchone()
        if row is None:
            return None
        cur = self._exec("UPDATE jobs SET state='running', phase='starting', attempts=attempts+1, started_at=?, "
                         "finished_at=NULL, error=NULL WHERE id=? AND state='queued'", (time.time(), row["id"]))
        return self.get(row["id"]) if cur.rowcount == 1 else None

    def progress(self, job_id: str, done: int, total: int, computed: int | None = None,
                 resumed: int | None = None) -> None:
        """Blocks done/total; ``computed`` (all runs) and ``resumed`` (this run) when given."""
        sets, args = ["done_blocks=?", "total_blocks=?"], [done, total]
        for col, val in (("computed_blocks", computed), ("resumed_blocks", resumed)):
            if val is not None:
                sets.append(f"{col}=?")
                args.append(val)
        self._exec(f"UPDATE jobs SET {', '.join(sets)} WHERE id=?", (*args, job_id))

    def set_phase(self, job_id: str, phase: str) -> None:
        self._exec("UPDATE jobs SET phase=? WHERE id=?", (phase, job_id))

    def finish(self, job_id: str, state: State, error: str | None = None, progress: dict | None = None) -> None:
        """Record a final state; ``progress`` (``done_blocks``, ``computed_blocks``, ...) in the same write."""
        cols = {k: v for k, v in (progress or {}).items()
                if k in ("done_blocks", "total_blocks", "computed_blocks", "resumed_blocks")}
        sets = "".join(f", {k}=?" for k in cols)
        self._exec(f"UPDATE jobs SET state=?, phase='', error=?, finished_at=?{sets} WHERE id=?",
                   (state, error, time.time(), *cols.values(), job_id))

    def cancel_queued(self, job_id: str) -> bool:
        """Cancel a job that has not started; False if it is no longer queued."""
        cur = self._exec("UPDATE jobs SET state='cancelled', finished_at=? WHERE id=? AND state='queued'",
                         (time.time(), job_id))
        return cur.rowcount == 1

    def requeue(self, job_id: str) -> None:
        """Put a running job back in the queue (service shutdown); it resumes at the next start."""
        self._exec("UPDATE jobs SET state='queued', phase='' WHERE id=? AND state='running'", (job_id,))

    def reconcile(self) -> list[str]:
        """At startup: jobs left ``running`` by a killed service go back to ``queued``.

        They keep their place (priority, submission order); the runner then skips every
        block whose ``done`` flag is set in the store, so only missing blocks are resubmitted.
        """
        with self._lock:
            rows = self._db.execute("SELECT id FROM jobs WHERE state='running'").fetchall()
        self._exec("UPDATE jobs SET state='queued', phase='' WHERE state='running'")
        return [r["id"] for r in rows]

    def ids(self) -> set[str]:
        with self._lock:
            return {r["id"] for r in self._db.execute("SELECT id FROM jobs").fetchall()}

    def restore(self, job_id: str, name: str, spec: dict, spec_hash: str, pixels: int, total_blocks: int,
                state: State, done_blocks: int, submitted_at: float, error: str | None = None) -> None:
        """Re-create a lost record (rebuilt from a job folder at startup)."""
        self._exec("INSERT OR IGNORE INTO jobs (id, name, state, spec, spec_hash, pixels, done_blocks, total_blocks, "
                   "submitted_at, finished_at, error) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                   (job_id, name, state, json.dumps(spec), spec_hash, pixels, done_blocks, total_blocks, submitted_at,
                    time.time() if state in TERMINAL else None, error))

    # -- reads ------------------------------------------------------------------------------
    def get(self, job_id: str) -> Job | None:
        return self._one("SELECT * FROM jobs WHERE id=?", (job_id,))

    def spec(self, job_id: str) -> dict | None:
        with self._lock:
            row = self._db.execute("SELECT spec FROM jobs WHERE id=?", (job_id,)).fetchone()
        return json.loads(row["spec"]) if row is not None else None

    def list(self, state: str | None = None, limit: int = 100, offset: int = 0) -> list[Job]:
        """Newest first."""
        where, args = ("WHERE state=?", [state]) if state else ("", [])
        with self._lock:
            rows = self._db.execute(f"SELECT * FROM jobs {where} ORDER BY seq DESC LIMIT ? OFFSET ?",
                                    (*args, limit, offset)).fetchall()
        return [Job.from_row(r) for r in rows]

    def counts(self) -> dict[str, int]:
        with self._lock:
            rows = self._db.execute("SELECT state, COUNT(*) AS n FROM jobs GROUP BY state").fetchall()
        out = {s: 0 for s in ("queued", "running", "done", "failed", "cancelled")}
        out.update({r["state"]: r["n"] for r in rows})
        return out
