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

from . import remote_root
from .jobs import JobStore

log = logging.getLogger("technomap.service")

STORE_NAME = "campaign.zarr"
CANCEL_FILE = "cancel_requested"


def job_store_path(root, job_id: str):
    """Where a job's campaign store lives: ``<data>/jobs/<id>/campaign.zarr`` (a URL string on
    object storage, :mod:`.remote_root`)."""
    if isinstance(root, str):
        return f"{remote_root.job_folder(root, job_id)}/{STORE_NAME}"
    return Path(root) / "jobs" / job_id / STORE_NAME


def cancel_requested(root, job_id: str) -> bool:
    if isinstance(root, str):
        return remote_root.is_object(f"{remote_root.job_folder(root, job_id)}/{CANCEL_FILE}")
    return (job_store_path(root, job_id).parent / CANCEL_FILE).is_file()


def persist_cancel(root, job_id: str) -> None:
    """Write the cancel request durably (file and directory fsynced; on object storage one PUT)
    before it is acknowledged."""
    if isinstance(root, str):
        remote_root.write_text(f"{remote_root.job_folder(root, job_id)}/{CANCEL_FILE}", f"{time.time()}\n")
        return
    folder = job_store_path(root, job_id).parent
    fd = os.open(folder / CANCEL_FILE, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
    try:
        os.write(fd, f"{time.time()}\n".encode())
        os.fsync(fd)
    finally:
        os.close(fd)
    dfd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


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


def rebuild_records(store: JobStore, root: Path, min_age: float = 0.0) -> list[str]:
    """Re-create the records of job folders the database does not know; return their ids.

    A folder's ``spec.json`` gives the spec; its store gives the state: every block done and
    verified with a ``map`` group → ``done``; a cancel request → ``cancelled``; otherwise
    ``queued`` (it resumes from its verified blocks). Oldest folder first, so queue order holds.
    Folders whose ``spec.json`` is younger than ``min_age`` seconds are left alone (another
    replica may be between writing the folder and recording the job).
    """
    from mission.campaign.spec import parse_spec

    if isinstance(root, str):
        return _rebuild_remote(store, root, min_age)
    known, out = store.ids(), []
    jobs = Path(root) / "jobs"
    folders = sorted((p for p in jobs.iterdir() if p.name not in known and not p.is_symlink() and p.is_dir()),
                     key=lambda p: p.stat().st_mtime) if jobs.is_dir() else []
    for folder in folders:
        spec_file = folder / "spec.json"
        if len(folder.name) != 32 or not spec_file.is_file() or spec_file.is_symlink():
            continue
        if min_age and time.time() - spec_file.stat().st_mtime < min_age:
            continue
        try:
            spec = parse_spec(json.loads(spec_file.read_text()), f"job {folder.name}")
            state, done, total, pixels = _state_from_store(root, folder, spec)
        except Exception as exc:  # noqa: BLE001 - one bad folder must not stop the service
            log.warning("job store: cannot rebuild job %s: %s: %s", folder.name, type(exc).__name__, exc)
            continue
        note = "cancel requested before the record was lost" if state == "cancelled" else None
        store.restore(folder.name, spec.name, spec.model_dump(mode="json"), spec.spec_hash(), pixels, total, state,
                      done, spec_file.stat().st_mtime, note)
        out.append(folder.name)
    return out


def _rebuild_remote(store: JobStore, root: str, min_age: float) -> list[str]:
    """:func:`rebuild_records` for a data root on object storage (the same rules, keys for files)."""
    from mission.campaign.spec import parse_spec

    known, out = store.ids(), []
    for job_id, mtime in remote_root.job_folders(root):
        if job_id in known or len(job_id) != 32 or (min_age and time.time() - mtime < min_age):
            continue
        folder = remote_root.job_folder(root, job_id)
        try:
            spec = parse_spec(json.loads(remote_root.read_text(f"{folder}/spec.json")), f"job {job_id}")
            state, done, total, pixels = _state_from_store(root, folder, spec, job_id)
        except Exception as exc:  # noqa: BLE001 - one bad folder must not stop the service
            log.warning("job store: cannot rebuild job %s: %s: %s", job_id, type(exc).__name__, exc)
            continue
        note = "cancel requested before the record was lost" if state == "cancelled" else None
        store.restore(job_id, spec.name, spec.model_dump(mode="json"), spec.spec_hash(), pixels, total, state,
                      done, mtime, note)
        out.append(job_id)
    return out


def _state_from_store(root, folder, spec, job_id: str | None = None):
    from mission.campaign.planner import plan_campaign
    from mission.campaign.store import store_report

    from workers import storage

    store = f"{folder}/{STORE_NAME}" if isinstance(folder, str) else folder / STORE_NAME
    job_id = job_id or folder.name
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
