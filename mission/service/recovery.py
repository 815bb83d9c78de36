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

from .jobs import JobStore

log = logging.getLogger("technomap.service")

STORE_NAME = "campaign.zarr"
CANCEL_FILE = "cancel_requested"


def job_store_path(root: Path, job_id: str) -> Path:
    """Where a job's campaign store lives: ``<data>/jobs/<id>/campaign.zarr``."""
    return Path(root) / "jobs" / job_id / STORE_NAME


def cancel_requested(root: Path, job_id: str) -> bool:
    return (job_store_path(root, job_id).parent / CANCEL_FILE).is_file()


def persist_cancel(root: Path, job_id: str) -> None:
    """Write the cancel request durably (file and directory fsynced) before it is acknowledged."""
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
    from workers.campaign_store import read_done

    if not (Path(store) / "zarr.json").is_file():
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


def _state_from_store(root: Path, folder: Path, spec):
    from mission.campaign.planner import plan_campaign
    from mission.campaign.store import store_report

    store = folder / STORE_NAME
    if store.is_dir():
        import zarr

        g = zarr.open_group(str(store), mode="r", zarr_format=3)
        shape = g["power"].shape
        done, total, damaged = store_report(str(store))
        finished = done == total and not damaged and "map" in g
    else:
        plan = plan_campaign(spec)
        shape, done, total, finished = (plan.n_blocks, plan.n_time, plan.n_chan), 0, plan.n_blocks, False
    pixels = int(shape[0] * shape[1] * shape[2])
    state = "cancelled" if cancel_requested(root, folder.name) else ("done" if finished else "queued")
    return state, done, total, pixels
