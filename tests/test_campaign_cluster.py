"""Campaigns on a real multi-process cluster: completion, worker death, bitwise identity, resume."""
import os
import threading

import numpy as np
import pytest
import zarr

from mission.campaign.planner import plan_campaign
from mission.campaign.blocks import CampaignCancelled, run_blocks
from mission.campaign.stacking import stack_store
from mission.campaign.store import StoreMismatch, store_status
from mission.campaign.spec import CampaignSpec


pytestmark = pytest.mark.cluster

SPEC = CampaignSpec.model_validate({
    "name": "cluster-test", "seed": 11,
    "target": {"orbit": "none", "planet": {"tilt": 15}},
    "observer": {"kind": "distant", "sefd": 1.7},
    "observation": {"nights": 6, "time_step": 23.9344696 * 3600 / 240, "channels": 100},
    "noise": {"kind": "snr", "snr": 5},
})


@pytest.fixture(scope="module")
def plan():
    return plan_campaign(SPEC)


def power(store):
    return zarr.open_group(store, mode="r")["power"][:]


def test_worker_killed_mid_run_still_completes_bitwise_identical(cluster, plan, tmp_path):
    client = cluster.client()
    try:
        ref = str(tmp_path / "ref.zarr")
        run_blocks(plan, ref, client)
        assert store_status(ref) == (6, 6)
        killed = {"done": False}

        def progress(done, total):
            if done >= 1 and not killed["done"]:
                cluster.kill_worker(0)
                killed["done"] = True

        out = str(tmp_path / "killed.zarr")
        res = run_blocks(plan, out, client, on_progress=progress)
        assert killed["done"] and store_status(out) == (6, 6)
        assert sorted(res.computed) == list(range(6))
        np.testing.assert_array_equal(power(out), power(ref))  # bitwise, NaN padding included
        assert np.isfinite(power(out)).all()
        stack = stack_store(plan, out, client)["stack"]
        assert np.all(stack.coverage.values == 6)
    finally:
        client.close()


def test_resume_skips_done_blocks(plan, tmp_path):
    from distributed import Client, LocalCluster

    out = str(tmp_path / "resume.zarr")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc, Client(lc) as client:
        cancel = threading.Event()

        def progress(done, total):
            if done >= 2:
                cancel.set()

        with pytest.raises(CampaignCancelled):
            run_blocks(plan, out, client, on_progress=progress, cancel=cancel)
        # cancelling drops queued tasks; one already running in a worker thread cannot be
        # interrupted and may still finish and set its flag: wait until the flags settle
        import time

        flags = lambda: set(np.flatnonzero(zarr.open_group(out, mode="r")["done"][:]))
        last, stable_since = flags(), time.time()
        while time.time() - stable_since < 1.0:
            time.sleep(0.1)
            now = flags()
            if now != last:
                last, stable_since = now, time.time()
        done_before = set(np.flatnonzero(zarr.open_group(out, mode="r")["done"][:]))
        assert 2 <= len(done_before) < 6
        chunk = lambda b: os.path.join(out, "power", "c", str(b), "0", "0")
        stamp = {b: os.stat(chunk(b)).st_mtime_ns for b in done_before}  # evidence from the store itself
        res = run_blocks(plan, out, client)
        assert {b: os.stat(chunk(b)).st_mtime_ns for b in done_before} == stamp  # never rewritten
        assert set(res.skipped) == done_before
        assert set(res.computed).isdisjoint(done_before)  # no done block recomputed
        assert set(res.computed) | done_before == set(range(6))
        again = run_blocks(plan, out, client)
        assert again.computed == [] and len(again.skipped) == 6


def test_store_of_another_campaign_is_refused(plan, tmp_path):
    from distributed import Client, LocalCluster

    out = str(tmp_path / "a.zarr")
    other = plan_campaign(SPEC.model_copy(update={"seed": 12}))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc, Client(lc) as client:
        run_blocks(other, out, client)
        with pytest.raises(StoreMismatch, match="refusing to overwrite"):
            run_blocks(plan, out, client)


def test_cli_uses_dask_scheduler_address_and_fsspec_urls(cluster, tmp_path, monkeypatch):
    from click.testing import CliRunner

    from mission.cli import main

    spec = tmp_path / "spec.json"
    spec.write_text(SPEC.model_dump_json())
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.address)
    url = f"file://{tmp_path}/url.zarr"
    r = CliRunner().invoke(main, ["campaign", "run", str(spec), "--out", url, "--no-plots"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    assert store_status(str(tmp_path / "url.zarr")) == (6, 6)
    assert "map" in zarr.open_group(str(tmp_path / "url.zarr"), mode="r")
