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

log = logging.getLogger("technomap.service")

#: columns added for several replicas (added to an older database at open)
COLUMNS = {"owner": "TEXT", "lease_until": "DOUBLE PRECISION", "cancel_requested": "INTEGER NOT NULL DEFAULT 0"}
#: seconds a claim lasts unless its replica renews it
LEASE_SECONDS = 30.0


class Leased:
    """Claim/lease/cancel statements on ``self.table`` (needs ``db``, ``replica``, ``lease``)."""

    table = ""
    order = "seq"  # claim order
    claim_sets = ""  # extra ``col=value, `` assignments of a claim

    def _leased_init(self, db, replica: str, lease: float) -> None:
        self.db, self.replica, self.lease = db, replica, float(lease)
        db.add_columns(self.table, COLUMNS)

    @property
    def shared(self) -> bool:
        """True when other replicas may use the same records (Postgres)."""
        return self.db.shared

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
