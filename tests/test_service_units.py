"""Service parts on their own (real SQLite, real settings, real CLI process): job records,
queue order and reconciliation, the token rule, path containment, size estimates, netCDF."""
from __future__ import annotations

import sqlite3
import subprocess
import threading

import numpy as np
import pytest
from fastapi import HTTPException

from mission.service.jobs import JobStore
from mission.service.security import Rejected, check_size, estimate_size, under_root
from mission.service.settings import Settings
from mission.campaign.spec import example_spec, parse_spec


def _add(store, job_id, priority=0):
    return store.add(job_id, "c", {"a": 1}, "h" * 64, 100, 4, priority)


def test_jobstore_wal_fifo_priority_and_reconcile(job_db):
    """On both stores (SQLite file, real PostgreSQL database)."""
    store = JobStore(job_db)
    if store.path is not None:
        assert sqlite3.connect(job_db).execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    for i, prio in enumerate([0, 0, 5, 0]):
        _add(store, f"{i:032x}", prio)
    order = [store.claim().id for _ in range(4)]
    assert order == [f"{i:032x}" for i in (2, 0, 1, 3)]  # priority first, then FIFO
    assert store.claim() is None
    store.progress(order[0], 2, 4, computed=2, resumed=0)
    store.finish(order[1], "done")
    store.close()
    # a "killed" service: reopen, running jobs go back to the queue in their old order
    store = JobStore(job_db)
    assert sorted(store.reconcile()) == sorted([order[0], order[2], order[3]])
    assert store.get(order[0]).done_blocks == 2 and store.get(order[0]).state == "queued"
    assert store.claim().id == order[0] and store.get(order[0]).attempts == 2
    assert store.counts()["done"] == 1
    assert not store.cancel_queued(order[0]) and store.cancel_queued(order[2])


def test_jobstore_is_thread_safe(job_db):
    store = JobStore(job_db)
    ids = [f"{i:032x}" for i in range(200)]
    for i in ids:
        _add(store, i)
    claimed, lock = [], threading.Lock()

    def worker():
        while (job := store.claim()) is not None:
            store.progress(job.id, 1, 4)
            with lock:
                claimed.append(job.id)

    threads = [threading.Thread(target=worker) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(claimed) == ids  # every job claimed exactly once


def test_settings_token_rules(tmp_path, monkeypatch):
    for var in ("TECHNOMAP_TOKEN", "TECHNOMAP_TOKEN_FILE", "TECHNOMAP_HOST"):
        monkeypatch.delenv(var, raising=False)
    assert Settings().token is None and Settings(host="localhost").token is None and Settings(host="::1").token is None
    for host in ("0.0.0.0", "192.168.1.5", "example.org", "::"):
        with pytest.raises(ValueError, match="TECHNOMAP_TOKEN"):
            Settings(host=host)
    f = tmp_path / "token"
    f.write_text("s3cret-s3cret-s3cret\n")
    monkeypatch.setenv("TECHNOMAP_TOKEN_FILE", str(f))
    assert Settings(host="0.0.0.0").token_value == "s3cret-s3cret-s3cret"
    with pytest.raises(ValueError, match="shorter than 16"):
        Settings(token="short")
    f.write_text("")
    with pytest.raises(ValueError, match="is empty"):
        Settings()


def test_serve_refuses_public_bind_without_token(tmp_path):
    env = {"PATH": __import__("os").environ["PATH"], "HOME": str(tmp_path)}
    r = subprocess.run(["technomap", "serve", "--host", "0.0.0.0", "--port", "1", "--data", str(tmp_path)],
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2
    assert "host: binding 0.0.0.0" in r.stderr and "TECHNOMAP_TOKEN" in r.stderr
    assert not (tmp_path / "jobs.sqlite").exists()


def test_under_root_contains_paths(tmp_path):
    (tmp_path / "jobs").mkdir()
    (tmp_path / "jobs" / "link").symlink_to("/etc")
    assert under_root(tmp_path, "jobs", "a.png") == tmp_path.resolve() / "jobs" / "a.png"
    for parts in (("..", "x"), ("/etc/passwd",), ("jobs", "..", ".."), ("jobs", "link", "passwd"), ()):
        with pytest.raises(HTTPException) as err:
            under_root(tmp_path, *parts)
        assert err.value.status_code == 404


class _Limits:
    max_blocks, max_pixels = 10, 2_000_000


def test_size_estimates_and_limits():
    distant = example_spec("distant")
    blocks, pixels = estimate_size(distant)
    assert blocks == 6 and pixels == 6 * 600 * 300
    check_size(blocks, pixels, _Limits, estimated=True)
    ground = example_spec("ground")  # every night a full 24 h: 2 x 600 samples of 144 s x 400 channels
    assert estimate_size(ground) == (2, 2 * 600 * 400)  # before: one night only (240,000)
    tiny_step = parse_spec({**distant.model_dump(mode="json"), "observation": {
        **distant.observation.model_dump(mode="json"), "time_step": 1e-300}})
    with pytest.raises(Rejected) as err:
        check_size(*estimate_size(tiny_step), _Limits, estimated=True)
    assert err.value.status == 413 and err.value.lines[0].startswith("observation:")
    with pytest.raises(Rejected, match="observation.nights"):
        check_size(11, 1, _Limits, estimated=False)


def test_netcdf_safe_splits_complex_and_flattens_attrs(tmp_path):
    import xarray as xr

    from mission.service.app import _netcdf_safe, netcdf_engine

    ds = xr.Dataset({"alm": (("l",), np.array([1 + 2j, 3 - 1j]), {"units": "1", "flag": True, "none": None}),
                     "x": (("l",), np.arange(2), {"meta": {"a": 1}})}, attrs={"ok": False})
    safe = _netcdf_safe(ds)
    path = tmp_path / "t.nc"
    safe.to_netcdf(path, engine=netcdf_engine())
    back = xr.open_dataset(path)
    np.testing.assert_array_equal(back.alm_real + 1j * back.alm_imag, ds.alm)
    assert back.alm_real.attrs["flag"] == 1 and "none" not in back.alm_real.attrs
    assert back.x.attrs["meta"] == '{"a": 1}' and back.attrs["ok"] == 0
