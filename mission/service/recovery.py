"""Job records that survive the job database: cancel requests on disk, records rebuilt from job folders.

Every job has a folder ``<data>/jobs/<id>/`` holding its ``spec.json`` and its campaign store,
so the folders, not ``jobs.sqlite``, are the ground truth of which jobs exist. A cancel
request is a ``cancel_requested`` file there, fsynced before the API acknowledges it, so a
crash right after the 200 cannot lose it. :func:`rebuild_records` re-creates the record of
every folder the database does not know (after ``jobs.sqlite`` was deleted).
"""
from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

from workers import storage

from . import remote_root
from .jobs import JobStore

log = logging.getLogger("technomap.service")

STORE_NAME = "campaign.zarr"
CANCEL_FILE = "cancel_requested"
#: the ``Idempotency-Key`` a record was submitted with, beside its spec (rebuilt with the record)
KEY_FILE = "idempotency_key.json"


def work_folder(root, kind: str, row_id: str):
    """``<data>/<kind>/<id>`` (kind ``jobs`` or ``studies``): a path, or a URL on object storage."""
    if isinstance(root, str):
        return storage.join(root, f"{kind}/{row_id}")
    return Path(root) / kind / row_id


def job_store_path(root, job_id: str):
    """Where a job's campaign store lives: ``<data>/jobs/<id>/campaign.zarr`` (a URL string on
    object storage, :mod:`.remote_root`)."""
    if isinstance(root, str):
        return f"{remote_root.job_folder(root, job_id)}/{STORE_NAME}"
    return Path(root) / "jobs" / job_id / STORE_NAME


def cancel_requested(root, row_id: str, kind: str = "jobs") -> bool:
    """Whether a cancel of job (or study) ``row_id`` was acknowledged (:func:`persist_cancel`)."""
    if isinstance(root, str):
        return remote_root.is_object(f"{work_folder(root, kind, row_id)}/{CANCEL_FILE}")
    return (work_folder(root, kind, row_id) / CANCEL_FILE).is_file()


def _durable_write(folder, name: str, text: str) -> None:
    """``folder/name`` written and fsynced with its directory (on object storage: one PUT)."""
    if isinstance(folder, str):
        remote_root.write_text(f"{folder}/{name}", text)
        return
    fd = os.open(Path(folder) / name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
    try:
        os.write(fd, text.encode())
        os.fsync(fd)
    finally:
        os.close(fd)
    dfd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def persist_cancel(root, row_id: str, kind: str = "jobs") -> None:
    """Write the cancel request durably (file and directory fsynced; on object storage one PUT)
    before it is acknowledged."""
    _durable_write(work_folder(root, kind, row_id), CANCEL_FILE, f"{time.time()}\n")


def persist_key(folder, key: str, spec_hash: str) -> None:
    """Keep a record's ``Idempotency-Key`` in its folder, so a rebuilt record keeps it."""
    _durable_write(folder, KEY_FILE, json.dumps({"key": key, "spec_hash": spec_hash}))


def _folder_key(folder) -> dict | None:
    try:
        text = (remote_root.read_text(f"{folder}/{KEY_FILE}") if isinstance(folder, str)
                else (folder / KEY_FILE).read_text())
        return json.loads(text)
    except (OSError, ValueError):
        return None


def done_flags(store) -> int:
    """How many ``done`` flags a campaign store has set (0 when it does not exist yet)."""
    from workers import storage
    from workers.campaign_store import read_done

    if not storage.exists(storage.join(str(store), "zarr.json")):
        return 0
    try:
        return int(read_done(str(store)).sum())
    except Exception:  # noqa: BLE001 - an unreadable store: the runner reports it
        return 0


def orphan_folders(root, kind: str, known: set, min_age: float = 0.0):
    """``(id, folder, spec dict, spec.json mtime)`` of every ``<data>/<kind>/<id>`` folder whose
    id the records do not know, oldest first (so queue order holds). A folder is skipped when
    its name is not an id, it or its ``spec.json`` is a symlink, or the spec is younger than
    ``min_age`` s (another replica may be between writing the folder and recording it)."""
    if isinstance(root, str):
        found = [(i, work_folder(root, kind, i), t) for i, t in remote_root.job_folders(root, kind)]
    else:
        base = Path(root) / kind
        found = []
        for p in (base.iterdir() if base.is_dir() and not base.is_symlink() else ()):
            spec_file = p / "spec.json"
            if p.is_symlink() or not p.is_dir() or spec_file.is_symlink() or not spec_file.is_file():
                continue
            found.append((p.name, p, spec_file.stat().st_mtime))
    for row_id, folder, mtime in sorted(found, key=lambda t: t[2]):
        if row_id in known or len(row_id) != 32 or (min_age and time.time() - mtime < min_age):
            continue
        try:
            text = (remote_root.read_text(f"{folder}/spec.json") if isinstance(folder, str)
                    else (folder / "spec.json").read_text())
            yield row_id, folder, json.loads(text), mtime
        except (OSError, ValueError) as exc:
            log.warning("%s: cannot read the spec of %s: %s: %s", kind, row_id, type(exc).__name__, exc)


def rebuild(records, root, kind: str, restore_one, min_age: float = 0.0) -> list[str]:
    """Re-create the records of ``<kind>`` folders the database does not know; return their ids.

    ``restore_one(id, folder, spec_dict, mtime)`` re-creates one record from its folder (state
    from its store and a cancel request) and returns its spec hash; the folder's
    ``Idempotency-Key`` is recorded again with it, so a retry after the rebuild still gets the
    first record. One bad folder is logged and skipped; it does not stop the service.
    """
    out = []
    for row_id, folder, data, mtime in orphan_folders(root, kind, records.ids(), min_age):
        try:
            spec_hash = restore_one(row_id, folder, data, mtime)
        except Exception as exc:  # noqa: BLE001 - one bad folder must not stop the service
            log.warning("%s: cannot rebuild %s: %s: %s", kind, row_id, type(exc).__name__, exc)
            continue
        key = _folder_key(folder)
        if key and key.get("spec_hash") == spec_hash:
            records.remember_key(str(key["key"]), row_id, spec_hash)
        out.append(row_id)
    return out


def honour_cancels(records, root, kind: str) -> list[str]:
    """At start: a queued record, or one this replica left running, whose folder holds an
    acknowledged cancel ends ``cancelled`` (the cancel survived the crash that lost the run)."""
    out = []
    for row_id in records.unfinished_mine():
        if cancel_requested(root, row_id, kind):
            records.finish(row_id, "cancelled", "cancelled on request (honoured at restart)")
            out.append(row_id)
    return out


def recover_at_start(records, root, kind: str, rebuild_lost) -> list[str]:
    """The start of a job or study queue: rebuild the records the database lost
    (``rebuild_lost()``), honour cancels acknowledged before a crash, then queue again what a
    killed service left running (they resume from their stores); return the ids that resume."""
    rebuilt = rebuild_lost()
    if rebuilt:
        log.warning("%s: rebuilt %d lost record(s) from the folders: %s", kind, len(rebuilt), ", ".join(rebuilt))
    honour_cancels(records, root, kind)
    resumed = records.reconcile()
    if resumed:
        log.info("%s: resuming %d left running: %s", kind, len(resumed), ", ".join(resumed))
    return resumed


def cancel_note(state: str) -> str | None:
    return "cancel requested before the record was lost" if state == "cancelled" else None


def rebuild_records(store: JobStore, root, min_age: float = 0.0) -> list[str]:
    """Re-create the records of job folders the database does not know; return their ids.

    A folder's ``spec.json`` gives the spec; its store gives the state: every block done and
    verified with a ``map`` group → ``done``; a cancel request → ``cancelled``; otherwise
    ``queued`` (it resumes from its verified blocks). See :func:`rebuild`.
    """
    from mission.campaign.spec import parse_spec

    def restore_one(job_id, folder, data, mtime):
        spec = parse_spec(data, f"job {job_id}")
        state, done, total, pixels = _state_from_store(root, folder, spec, job_id)
        store.restore(job_id, spec.name, spec.model_dump(mode="json"), spec.spec_hash(), pixels, total, state,
                      done, mtime, cancel_note(state))
        return spec.spec_hash()

    return rebuild(store, root, "jobs", restore_one, min_age)


def _state_from_store(root, folder, spec, job_id: str):
    from mission.campaign.planner import plan_campaign
    from mission.campaign.store import store_report

    from workers import storage

    store = f"{folder}/{STORE_NAME}" if isinstance(folder, str) else folder / STORE_NAME
    if storage.exists(storage.join(str(store), "zarr.json")):
        import zarr

        g = zarr.open_group(storage.zarr_store(str(store), read_only=True), mode="r", zarr_format=3)
        shape = g["power"].shape
        done, total, damaged = store_report(str(store))
        finished = done == total and not damaged and "map" in g
    else:
        plan = plan_campaign(spec)
        shape, done, total, finished = (plan.n_blocks, plan.n_time, plan.n_chan), 0, plan.n_blocks, False
    pixels = int(shape[0] * shape[1] * shape[2])
    state = "cancelled" if cancel_requested(root, job_id) else ("done" if finished else "queued")
    return state, done, total, pixels
