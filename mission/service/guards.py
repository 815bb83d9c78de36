"""One hardened path for the service's two kinds of work: campaign jobs and trade studies.

A job lives in ``<data>/jobs/<id>/`` and a study in ``<data>/studies/<id>/``; each has a record
(:class:`.jobs.JobStore`, :class:`.study_records.StudyRecords`, both :class:`.leases.Leased`).
Every guard a route or a queue applies to them is written once, here or in
:mod:`.recovery`, and called by both the job routes (:mod:`.app`, :mod:`.queue`) and the study
routes (:mod:`.studies`) with the ``kind`` (``"jobs"``/``"studies"``) and the records:

* :func:`record_or_404`, :func:`refuse_finished`: the id check before any lookup, 404, 409;
* :func:`check_writable`: 503 (with ``Retry-After``, :func:`retry_after`) for new work while the
  records are unwritable, deleted or unreachable;
* :func:`record_new`: the folder (``spec.json``, the ``Idempotency-Key``) first, then the record,
  nothing left behind on a refusal (507 full, 503 records), a retried key answered with the
  first record (:func:`same_key`);
* durable cancel, record rebuild and honoured cancels at start: :mod:`.recovery`;
* :func:`offered_file`: a product file is offered and served only as a regular file reached
  through no symlink (:func:`.security.regular_file_under`).
"""
from __future__ import annotations

import errno
import functools
import shutil
from typing import Annotated

from fastapi import Header, HTTPException

from . import remote_root
from .db import JobStoreError
from .leases import KeyInUse
from .recovery import persist_key, work_folder
from .security import Rejected, check_job_id, new_job_id, regular_file_under

#: the header of a retry-safe POST (/campaigns, /studies)
IdempotencyKey = Annotated[str | None, Header(alias="Idempotency-Key", min_length=1, max_length=200,
                                              description="a retry with the same key returns the first record (200) "
                                                          "instead of queueing a duplicate")]
#: seconds a client is asked to wait while the records are unreachable (the 503's Retry-After)
RETRY_AFTER = "5"
#: the states a cancel is refused in (409); cancelling a cancelled record returns it unchanged
FINISHED = ("done", "failed")


def retry_after(status: int) -> dict[str, str]:
    """The headers of a refusal: ``Retry-After`` on a 503 (the records are expected back)."""
    return {"Retry-After": RETRY_AFTER} if status == 503 else {}


def record_or_404(records, row_id: str, what: str):
    """The record of a well-formed id, else 404 (``no such job`` / ``no such study``)."""
    rec = records.get(check_job_id(row_id))
    if rec is None:
        raise HTTPException(404, f"no such {what}")
    return rec


def refuse_finished(rec, what: str) -> None:
    """409 for a cancel of a record that already finished (done or failed)."""
    if rec.state in FINISHED:
        raise HTTPException(409, f"{what} already {rec.state}")


def check_writable(records, what: str) -> None:
    """503 while the records cannot take new work (deleted, unwritable, unreachable)."""
    health = records.health()
    if health["status"] != "ok":
        raise Rejected(503, [f"{what}: {health['status']}: {health['error']}; new work is refused until "
                             "it is writable again"])


def same_key(key: str, seen: KeyInUse, spec_hash: str, records, what: str):
    """The record first submitted with ``key`` (``existing=True``), or 422 if that was another spec."""
    if seen.spec_hash != spec_hash:
        raise Rejected(422, [f"Idempotency-Key: {key!r} was used for another {what} ({seen.job_id}); "
                             f"use a new key for a new {what}"])
    rec = records.get(seen.job_id)
    if rec is None:
        raise Rejected(422, [f"Idempotency-Key: {key!r} names {what} {seen.job_id}, which no longer exists; "
                             "use a new key"])
    return rec.model_copy(update={"existing": True})


def record_new(root, kind: str, spec_text: str, add, records, spec_hash: str, key: str | None, what: str):
    """Write ``<kind>/<id>/spec.json`` (and the key), then the record (``add(id)``); return it.

    A refused submission leaves nothing: the folder is removed when the record cannot be
    written (disk full: 507; records unwritable: 503). A key already taken (by this or another
    replica: the key and the record are one transaction) returns the first record instead.
    """
    row_id = new_job_id()
    folder = work_folder(root, kind, row_id)
    remote = isinstance(root, str)
    remove = remote_root.remove_folder if remote else functools.partial(shutil.rmtree, ignore_errors=True)
    try:
        if remote:
            remote_root.write_text(f"{folder}/spec.json", spec_text)
        else:
            folder.mkdir(mode=0o700, parents=True)
            (folder / "spec.json").write_text(spec_text)
        if key is not None:
            persist_key(folder, key, spec_hash)  # so a rebuilt record keeps its key (recovery.rebuild)
        return add(row_id)
    except KeyInUse as seen:
        remove(folder)
        return same_key(key, seen, spec_hash, records, what)
    except (OSError, JobStoreError) as exc:
        remove(folder)
        full = isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)
        if full or "full" in str(exc).lower():
            raise Rejected(507, [f"storage: the data root is full ({exc}); free space and retry"]) from None
        raise Rejected(503, [f"{what} records: cannot record the {what} ({exc}); retry later"]) from None


def offered_file(root, kind: str, row_id: str, name: str) -> bool:
    """Whether ``<kind>/<id>/<name>`` is a regular file reached through no symlink (local root),
    or an object (object storage, which has no links)."""
    if isinstance(root, str):
        return remote_root.is_object(f"{work_folder(root, kind, row_id)}/{name}")
    try:
        regular_file_under(root, kind, row_id, name)
    except HTTPException:
        return False
    return True


# -- storage health ----------------------------------------------------------------------------
#: seconds a data-root probe result is reused (the public /health must not be a write amplifier)
PROBE_SECONDS = 5.0


class DataRootProbe:
    """``/health``'s probe of the data root: a probe file (local; created, fsynced, read back and
    removed under ``<data>/jobs``) or object (object storage, :func:`workers.storage.check_storage`
    with short timeouts and one try), at most once per :data:`PROBE_SECONDS`. Returns
    ``{"status": "ok" | "unreachable", "error": ..., "vanished": [...]}``: when the root answers,
    ``sweep()`` lists the finished records whose stores vanished (:func:`check_products` records
    them ``failed``)."""

    def __init__(self, root, sweep=lambda: []):
        import threading

        self.root, self.sweep = root, sweep
        self._lock = threading.Lock()
        self._last: tuple[float, dict] | None = None

    def __call__(self) -> dict:
        import time

        with self._lock:
            if self._last is not None and time.monotonic() - self._last[0] < PROBE_SECONDS:
                return self._last[1]
            result = self._probe()
            self._last = (time.monotonic(), result)
            return result

    def _probe(self) -> dict:
        import os
        import uuid
        from pathlib import Path

        from workers.storage import StorageError, check_storage

        try:
            if isinstance(self.root, str):
                check_storage(f"{self.root}/jobs/probe")
            else:
                probe = Path(self.root) / "jobs" / f".technomap-probe-{uuid.uuid4().hex}"
                payload = b"technomap data-root probe\n"
                fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
                try:
                    os.write(fd, payload)
                    os.fsync(fd)
                finally:
                    os.close(fd)
                try:
                    if probe.read_bytes() != payload:
                        raise OSError(f"{probe} read back different bytes")
                finally:
                    probe.unlink()
        except (StorageError, OSError) as exc:
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            return {"status": "unreachable", "error": f"data root {self.root}: {text}", "vanished": []}
        try:
            vanished = self.sweep()
        except (Rejected, JobStoreError):  # the root or the records went away between the probe and the sweep
            vanished = []
        return {"status": "ok", "error": None, "vanished": vanished}


def check_data_root(probe) -> None:
    """503 for new work while the data root does not answer :class:`DataRootProbe` (a job folder
    could not be written: before, ``POST`` answered 500 or hung on a dead object store)."""
    data = probe()
    if data["status"] != "ok":
        raise Rejected(503, [f"{data['error']}; new work is refused until the data root answers again"])


def vanished_note(store) -> str:
    return (f"products vanished: {store} no longer holds the finished store (deleted from the data root after "
            "the run); resubmit to compute it again")


def check_products(records, rec, store):
    """A ``done`` record whose store has vanished from the data root is recorded ``failed`` with
    :func:`vanished_note` (it does not stay ``done`` with no products); return the record as it is
    now. 503 (:class:`.security.Rejected`) while the data root cannot be reached, so an outage of
    the object store is never mistaken for a deletion."""
    from workers.storage import StorageError, check_readable

    if rec is None or rec.state != "done":
        return rec
    try:
        present = check_readable(str(store))
    except StorageError as exc:
        raise Rejected(503, [f"data root: {exc}; retry later"]) from None
    if present:
        return rec
    records.finish(rec.id, "failed", vanished_note(store))
    return records.get(rec.id)
