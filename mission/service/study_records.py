"""Study records: one row per trade study, in the service's record database (:mod:`.db`).

SQLite at ``<data>/studies.sqlite`` (WAL, one replica; its own file beside ``jobs.sqlite``), or
the ``studies`` table of the ``TECHNOMAP_DATABASE_URL`` Postgres database, where replicas
share the studies the way they share jobs: atomic claims, owners with leases, cancels
through any replica (:mod:`.leases`). A row holds the state, the progress over grid points
(done/total, computed by this service, found done at the last start) and the attempts.
"""
from __future__ import annotations

import json
import time
from typing import Literal

from pydantic import Field

from .db import open_database
from .leases import LEASE_SECONDS, Leased, Record

StudyState = Literal["queued", "running", "done", "failed", "cancelled"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS studies (
    seq {seq}, id TEXT NOT NULL UNIQUE, name TEXT NOT NULL, state TEXT NOT NULL,
    spec TEXT NOT NULL, spec_hash TEXT NOT NULL, done_points INTEGER NOT NULL DEFAULT 0,
    total_points INTEGER NOT NULL, computed_points INTEGER NOT NULL DEFAULT 0,
    resumed_points INTEGER NOT NULL DEFAULT 0, forward_products INTEGER NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0, submitted_at DOUBLE PRECISION NOT NULL, started_at DOUBLE PRECISION,
    finished_at DOUBLE PRECISION, error TEXT
);
CREATE TABLE IF NOT EXISTS study_keys (key TEXT PRIMARY KEY, job_id TEXT NOT NULL, spec_hash TEXT NOT NULL);
"""
_HIDDEN = ("seq", "spec", "lease_until", "cancel_requested")


class StudyJob(Record):
    """One study as the API shows it (times are Unix seconds, UTC)."""

    id: str = Field(description="opaque study id (32 hex digits)")
    name: str
    state: StudyState
    spec_hash: str
    done_points: int = Field(description="grid points whose metrics are in the store")
    total_points: int
    computed_points: int = Field(0, description="points computed by this service (all runs)")
    resumed_points: int = Field(0, description="points found done when the last run started")
    forward_products: int = Field(description="noise-free forward products the points share")
    progress: float = Field(0.0, description="done_points / total_points")

    @classmethod
    def from_row(cls, row) -> "StudyJob":
        d = {k: row[k] for k in row.keys() if k not in _HIDDEN}
        d["progress"] = d["done_points"] / d["total_points"] if d["total_points"] else 0.0
        return cls(**d)


class StudyRecords(Leased):
    """Study rows (thread-safe; durable across a kill). ``target``: an SQLite file or a ``postgresql://`` URL."""

    table, order, key_table = "studies", "seq", "study_keys"  # its own key table: a study key never names a job

    def __init__(self, target, replica: str = "local", lease: float = LEASE_SECONDS):
        schema = _SCHEMA.replace(" studies (", f" {self.table} (").replace(" study_keys (", f" {self.key_table} (")
        self._leased_init(open_database(target, schema), replica, lease)

    def _exec(self, sql, args=()):
        return self.db.execute(sql, args).rows

    def close(self):
        self.db.close()

    def add(self, study_id, spec, total, n_forward, key: str | None = None) -> StudyJob:
        """Record a queued study; with ``key`` (an ``Idempotency-Key``) in the same transaction
        (:class:`.leases.KeyInUse` when it names an earlier study)."""
        with self.db.transaction():
            if key is not None:
                self._take_key(key, study_id, spec.spec_hash())
            self._exec(f"INSERT INTO {self.table} (id, name, state, spec, spec_hash, total_points, forward_products, "
                       "submitted_at) VALUES (?, ?, 'queued', ?, ?, ?, ?, ?)",
                       (study_id, spec.name, json.dumps(spec.model_dump(mode="json")), spec.spec_hash(), total,
                        n_forward, time.time()))
        return self.get(study_id)

    def restore(self, study_id, spec, state: StudyState, done: int, total: int, n_forward: int, submitted_at: float,
                error: str | None = None) -> None:
        """Re-create a lost record (rebuilt from a study folder at startup, :func:`.recovery.rebuild`)."""
        self._exec(f"INSERT INTO {self.table} (id, name, state, spec, spec_hash, done_points, total_points, "
                   "forward_products, submitted_at, finished_at, error) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) "
                   "ON CONFLICT (id) DO NOTHING",
                   (study_id, spec.name, state, json.dumps(spec.model_dump(mode="json")), spec.spec_hash(), done,
                    total, n_forward, submitted_at, time.time() if state != "queued" else None, error))

    def get(self, study_id) -> StudyJob | None:
        rows = self._exec(f"SELECT * FROM {self.table} WHERE id=?", (study_id,))
        return StudyJob.from_row(rows[0]) if rows else None

    def spec(self, study_id) -> dict:
        return json.loads(self._exec(f"SELECT spec FROM {self.table} WHERE id=?", (study_id,))[0]["spec"])

    def list(self, limit=100, offset=0) -> list[StudyJob]:
        return [StudyJob.from_row(r) for r in
                self._exec(f"SELECT * FROM {self.table} ORDER BY seq DESC LIMIT ? OFFSET ?", (limit, offset))]

    def claim(self) -> StudyJob | None:
        row = self._claim_row()
        return StudyJob.from_row(row) if row is not None else None

    def progress(self, study_id, done, computed=None, resumed=None, token: int | None = None):
        """Points done; ``token``: the run's claim (fencing, :meth:`.leases.Leased._fenced`)."""
        sets, args = ["done_points=?"], [done]
        for col, val in (("computed_points", computed), ("resumed_points", resumed)):
            if val is not None:
                sets.append(f"{col}=?")
                args.append(val)
        self._fenced(f"UPDATE {self.table} SET {', '.join(sets)} WHERE id=?", (*args, study_id), token)

    def finish(self, study_id, state, error=None, token: int | None = None):
        self._fenced(f"UPDATE {self.table} SET state=?, error=?, finished_at=? WHERE id=?",
                     (state, error, time.time(), study_id), token)

    def cancel_queued(self, study_id) -> None:
        self._exec(f"UPDATE {self.table} SET state='cancelled', finished_at=? WHERE id=? AND state='queued'",
                   (time.time(), study_id))

    def requeue(self, study_id) -> None:
        """A study interrupted by a graceful shutdown goes back to the queue (it resumes at the next start)."""
        self._exec(f"UPDATE {self.table} SET state='queued' WHERE id=? AND state='running'", (study_id,))
