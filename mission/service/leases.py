"""Records that several API replicas share: claims with owners and leases, cancels through any replica.

:class:`Leased` is mixed into :class:`.jobs.JobStore` (table ``jobs``) and
:class:`.study_records.StudyRecords` (table ``studies``); both tables carry ``owner``,
``lease_until`` and ``cancel_requested`` (:data:`COLUMNS`). :class:`LeaseKeeper` is the thread
a queue runs when its database is shared (Postgres, see :mod:`.jobs` for the protocol):

* a claim is one ``UPDATE ... WHERE id = (SELECT ... LIMIT 1 FOR UPDATE SKIP LOCKED)
  RETURNING *``: no two replicas claim one row, none waits for another's locked row;
* the owner renews its leases every third of the lease; rows whose lease ran out (their
  replica died) go back to ``queued`` and resume wherever they are claimed next;
* a cancel recorded by any replica (``cancel_requested``) reaches the owner within a second.
"""
from __future__ import annotations

import logging
import threading
import time

from pydantic import BaseModel, Field

from .db import JobStoreError

log = logging.getLogger("technomap.service")

#: columns added for several replicas (added to an older database at open)
COLUMNS = {"owner": "TEXT", "lease_until": "DOUBLE PRECISION", "cancel_requested": "INTEGER NOT NULL DEFAULT 0"}
#: seconds a claim lasts unless its replica renews it
LEASE_SECONDS = 30.0


class Record(BaseModel):
    """What every record (a job, a study) shows besides its own progress (times: Unix seconds, UTC)."""

    attempts: int = Field(0, description="runs started (more than one after a restart)")
    owner: str | None = Field(None, description="the service replica that claimed it last (TECHNOMAP_REPLICA)")
    submitted_at: float
    started_at: float | None = None
    finished_at: float | None = None
    error: str | None = None
    existing: bool = Field(False, description="true when a retried POST with the same Idempotency-Key got this "
                                              "record back instead of a new one")


class LeaseLost(JobStoreError):
    """Fencing: a write of a run whose claim is no longer the row's (its lease ran out and the row
    was requeued or claimed again, by another replica or this one). The run must stop and write
    nothing more; the row's current owner runs and records the job."""


class KeyInUse(Exception):
    """:meth:`Leased._take_key`: the ``Idempotency-Key`` names an earlier record (``job_id``, ``spec_hash``)."""

    def __init__(self, job_id: str, spec_hash: str):
        super().__init__(job_id)
        self.job_id, self.spec_hash = job_id, spec_hash


class Leased:
    """Claim/lease/cancel/key statements on ``self.table`` (needs ``db``, ``replica``, ``lease``)."""

    table = ""
    key_table = ""  # ``Idempotency-Key`` → (record id, spec hash)
    order = "seq"  # claim order
    claim_sets = ""  # extra ``col=value, `` assignments of a claim

    def _leased_init(self, db, replica: str, lease: float) -> None:
        self.db, self.replica, self.lease = db, replica, float(lease)
        db.add_columns(self.table, COLUMNS)

    @property
    def shared(self) -> bool:
        """True when other replicas may use the same records (Postgres)."""
        return self.db.shared

    def health(self) -> dict:
        """``{"status": "ok" | "unwritable" | "missing" | "unreachable", "error": ...}`` of the database.

        ``missing``: the SQLite file was deleted or replaced under the running service (its
        records are rebuilt from the folders at the next start). ``unwritable`` /
        ``unreachable``: the last statement failed (a probe is tried again here, so the state
        clears once the disk or the server is back).
        """
        return self.db.health()

    def ids(self) -> set[str]:
        return {r["id"] for r in self.db.execute(f"SELECT id FROM {self.table}").rows}

    def unfinished_mine(self) -> list[str]:
        """Queued rows, and the running rows a restart of this replica must look at (all of them
        with one replica; this replica's own when shared)."""
        if self.shared:
            return self._ids(f"SELECT id FROM {self.table} WHERE state='queued' OR (state='running' AND owner=?)",
                             (self.replica,))
        return self._ids(f"SELECT id FROM {self.table} WHERE state IN ('queued', 'running')")

    def _take_key(self, key: str, row_id: str, spec_hash: str) -> None:
        """Inside the transaction that records ``row_id``: claim ``key`` for it, or raise
        :class:`KeyInUse` naming the record first submitted with it."""
        claimed = self.db.execute(f"INSERT INTO {self.key_table} (key, job_id, spec_hash) VALUES (?, ?, ?) "
                                  "ON CONFLICT (key) DO NOTHING", (key, row_id, spec_hash)).rowcount
        if claimed != 1:
            first = self.db.execute(f"SELECT job_id, spec_hash FROM {self.key_table} WHERE key=?", (key,)).rows[0]
            raise KeyInUse(first["job_id"], first["spec_hash"])

    def remember_key(self, key: str, row_id: str, spec_hash: str) -> None:
        """Record the ``Idempotency-Key`` a record was submitted with (a rebuilt record)."""
        self.db.execute(f"INSERT INTO {self.key_table} (key, job_id, spec_hash) VALUES (?, ?, ?) "
                        "ON CONFLICT (key) DO NOTHING", (key, row_id, spec_hash))

    def job_for_key(self, key: str) -> tuple[str, str] | None:
        """``(record id, spec_hash)`` of the record first submitted with ``key``, or None."""
        rows = self.db.execute(f"SELECT job_id, spec_hash FROM {self.key_table} WHERE key=?", (key,)).rows
        return (rows[0]["job_id"], rows[0]["spec_hash"]) if rows else None

    def _fenced(self, sql: str, args: tuple, token: int | None):
        """Run ``UPDATE ... WHERE id=?`` (the id last in ``args``); with ``token`` (the run's
        ``attempts`` at its claim) only while the row is still that claim, running and owned by
        this replica, else :class:`LeaseLost`. Without a token: unconditional (no run behind it)."""
        if token is None:
            return self.db.execute(sql, args)
        r = self.db.execute(f"{sql} AND state='running' AND owner=? AND attempts=?", (*args, self.replica, token))
        if r.rowcount == 0:
            raise LeaseLost(f"{self.table} {args[-1]}: this replica's claim (attempt {token}) was taken over after "
                            "its lease ran out; this run stops and records nothing")
        return r

    def still_mine(self, row_id: str, token: int) -> bool:
        """Whether the claim ``token`` of ``row_id`` is still this replica's running claim."""
        return bool(self.db.execute(f"SELECT id FROM {self.table} WHERE id=? AND state='running' AND owner=? "
                                    "AND attempts=?", (row_id, self.replica, token)).rows)

    def _claim_row(self):
        now = time.time()
        rows = self.db.execute(
            f"UPDATE {self.table} SET state='running', {self.claim_sets}attempts=attempts+1, started_at=?, "
            f"finished_at=NULL, error=NULL, owner=?, lease_until=? WHERE id = (SELECT id FROM {self.table} "
            f"WHERE state='queued' ORDER BY {self.order} LIMIT 1 {{skip_locked}}) AND state='queued' RETURNING *",
            (now, self.replica, now + self.lease)).rows
        return rows[0] if rows else None

    def heartbeat(self) -> int:
        """Renew the lease of this replica's running rows; return how many."""
        return self.db.execute(f"UPDATE {self.table} SET lease_until=? WHERE owner=? AND state='running'",
                               (time.time() + self.lease, self.replica)).rowcount

    def expired(self) -> list[str]:
        """Rows whose owner let the lease run out (a replica that died) go back to ``queued``; their ids."""
        return self._ids(f"UPDATE {self.table} SET state='queued'{self._requeue_sets} WHERE state='running' "
                         "AND lease_until < ? RETURNING id", (time.time(),))

    _requeue_sets = ""

    def reconcile(self) -> list[str]:
        """At startup: rows left ``running`` by a killed service go back to ``queued``; their ids.

        One replica (SQLite): every running row. Shared (Postgres): this replica's own (a
        restarted replica keeps its name) and those whose lease expired; other replicas'
        live rows stay. They keep their place in the queue and resume from the store.
        """
        if self.shared:
            return self._ids(f"UPDATE {self.table} SET state='queued'{self._requeue_sets} WHERE state='running' AND "
                             "(owner=? OR owner IS NULL OR lease_until < ?) RETURNING id", (self.replica, time.time()))
        return self._ids(f"UPDATE {self.table} SET state='queued'{self._requeue_sets} WHERE state='running' "
                         "RETURNING id")

    def request_cancel(self, row_id: str):
        """Flag a row for cancelling (any replica): queued → cancelled now; running → its owner stops it
        (:meth:`cancels_for`); return the record."""
        with self.db.transaction():
            self.db.execute(f"UPDATE {self.table} SET cancel_requested=1 WHERE id=?", (row_id,))
            self.db.execute(f"UPDATE {self.table} SET state='cancelled', finished_at=? WHERE id=? AND state='queued'",
                            (time.time(), row_id))
        return self.get(row_id)

    def cancels_for(self, owner: str | None = None) -> list[str]:
        """Running rows of ``owner`` (default: this replica) whose cancel was requested."""
        return self._ids(f"SELECT id FROM {self.table} WHERE owner=? AND state='running' AND cancel_requested=1",
                         (owner or self.replica,))

    def _ids(self, sql: str, args=()) -> list[str]:
        return [r["id"] for r in self.db.execute(sql, args).rows]


class LeaseKeeper(threading.Thread):
    """Every ``every`` s: stop this replica's rows cancelled elsewhere (``interrupt(id)``); every
    third of the lease: renew this replica's leases and requeue rows whose lease ran out."""

    def __init__(self, records: Leased, interrupt, what: str, every: float = 1.0):
        super().__init__(name=f"technomap-leases-{what}", daemon=True)
        self.records, self.interrupt, self.what, self.every = records, interrupt, what, every
        self.stopped = threading.Event()

    def run(self) -> None:
        from .db import JobStoreError

        last_renew = 0.0
        while not self.stopped.wait(self.every):
            try:
                for row_id in self.records.cancels_for():
                    self.interrupt(row_id)
                if time.monotonic() - last_renew >= self.records.lease / 3:
                    last_renew = time.monotonic()
                    self.records.heartbeat()
                    expired = self.records.expired()
                    if expired:  # the dispatchers' next poll (≤ 2 s) claims them
                        log.warning("requeued %d %s whose replica stopped renewing them: %s", len(expired), self.what,
                                    ", ".join(expired))
            except JobStoreError as exc:
                log.error("leases of %s: %s", self.what, exc)

    def stop(self, timeout: float = 10.0) -> None:
        self.stopped.set()
        if self.is_alive():
            self.join(timeout)
