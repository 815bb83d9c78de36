"""Issue 27 item 4: ``study report`` on an interrupted study store reports what exists.

The store is made by a real run on a real cluster, stopped after a few points through
``run_study``'s cancel hook; the run's summary is skipped, as when the process is killed
(the measured case: every n was 0 and both plots failed on an empty log axis).
"""
import json
import threading

import numpy as np
import pytest
import zarr
from click.testing import CliRunner

from mission.cli import main
from mission.study import StudyCancelled, StudySpec, example_study, plan_study, run_study


def small_study() -> StudySpec:
    """2 telescopes × 1 and 2 nights × 2 EIRPs × 2 replicates of the distant Earth twin (16 campaigns)."""
    base = example_study().base.model_dump(mode="json")
    base["target"]["distance"] = 10.0
    base["observation"].update(channels=60, time_step="717.1 s")  # cheap: 120 phase bins, lmax 4
    base["inversion"]["lmax"] = 4
    base["transmitters"]["min_population"] = 1000000
    return StudySpec.model_validate({"name": "partial", "base": base, "replicates": 2, "outputs": {},
                                     "axes": {"telescope": ["SKA1-Mid", "GBT"], "nights": [1, 2],
                                              "eirp_per_person": [300.0, 3000.0]}})


@pytest.fixture(scope="module")
def interrupted(cluster, tmp_path_factory):
    import mission.study.run as run

    s = small_study()
    store = str(tmp_path_factory.mktemp("partial") / "partial.zarr")
    cancel = threading.Event()
    client = cluster.client()
    mp = pytest.MonkeyPatch()
    # killed before its summary: no replicate statistics, no consolidated metadata
    mp.setattr(run, "summarize_store", lambda store: {})
    mp.setattr(run, "consolidate", lambda store: None)
    mp.setattr(run, "record_study_digests", lambda *a, **k: None)  # the summary's digests are part of that step
    try:
        with pytest.raises(StudyCancelled):
            run_study(s, store, client, batch=2, flush_every=1, cancel=cancel,
                      on_progress=lambda done, total: done >= 2 and cancel.set())
    finally:
        mp.undo()
        client.close()
    done = np.asarray(zarr.open_group(store, mode="r")["done"][...], bool)
    assert 2 <= done.sum() < done.size
    return s, store, done


@pytest.mark.cluster
def test_report_of_an_interrupted_store_counts_finished_points_and_says_what_is_missing(interrupted, figures):
    s, store, done = interrupted
    r = CliRunner().invoke(main, ["study", "report", store, "--format", "json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    per_point = done.sum(axis=-1)
    # n per point is what the store's done flags say, point by point (was 0 everywhere)
    assert [row["n_done"] for row in doc["rows"]] == per_point.ravel().tolist()
    assert doc["done"] == int(done.sum()) and doc["total"] == s.n_points
    m = doc["missing"]
    assert m["campaigns_missing"] == s.n_points - int(done.sum())
    assert m["points_incomplete"] == int((per_point < 2).sum())
    # a finished point's statistics are its replicates' (recomputed from the per-replicate metrics)
    g = zarr.open_group(store, mode="r")
    q = np.where(done, g["map_correlation"][...], np.nan)
    for row, idx in zip(doc["rows"], np.ndindex(*per_point.shape)):
        if per_point[idx]:
            assert row["map_correlation_mean"] == pytest.approx(np.nanmean(q[idx]))
        else:
            assert row["map_correlation_mean"] is None or np.isnan(row["map_correlation_mean"])
    assert len(doc["written"]) == 2  # both plots, from the finished points

    # the plots draw the finished points only, and the titles say the store is partial
    quality, req = figures
    finite = sum(int(np.isfinite(c.lines[0].get_ydata()).sum()) for ax in quality.axes for c in ax.containers)
    assert finite == int((per_point > 0).sum())
    assert "partial: " in quality.texts[0].get_text() and "partial: " in req.texts[0].get_text()
    for fig in (quality, req):
        for ax in fig.axes:
            if ax.get_visible():
                labels = [t.get_text() for t in ax.get_xticklabels() + ax.get_yticklabels()]
                assert all("10^" not in t and "$" not in t for t in labels), labels
    # the text report: one line on what is missing, the table's n column as in the store
    r = CliRunner().invoke(main, ["study", "report", store, "--no-plots"])
    assert r.exit_code == 0, r.output
    line = next(x for x in r.output.splitlines() if x.startswith("missing: "))
    assert line.startswith(f"missing: {m['campaigns_missing']} of {s.n_points} campaigns")
    assert "Traceback" not in r.output and "cannot be log-scaled" not in r.output


def test_missing_summary_names_unrun_axis_values_and_partial_points():
    """On the store template with chosen done flags (no run needed)."""
    from mission.study import study_dataset
    from mission.study.report import missing_summary

    ds = study_dataset(plan_study(small_study()))
    done = np.zeros(ds["done"].shape, np.int8)  # (telescope, nights, eirp, replicate)
    done[0, 1, :, :] = 1  # SKA1-Mid, 2 nights: both EIRPs done
    done[1, 1, 0, 0] = 1  # GBT, 2 nights, 300 W: 1 of 2 replicates
    ds["done"].values[...] = done
    m = missing_summary(ds)
    assert m["campaigns_missing"] == 16 - 5 and m["points_incomplete"] == 8 - 2
    assert m["not_run"] == {"nights": ["nights=1 blocks"]}
    assert [p["point"] for p in m["incomplete_points"]] == [
        "telescope=GBT, nights=2 blocks, eirp_per_person=300 W", "telescope=GBT, nights=2 blocks, eirp_per_person=3000 W"]
    assert [p["replicates_done"] for p in m["incomplete_points"]] == [1, 0]
    assert "\n" not in m["text"] and m["text"].startswith("missing: 11 of 16 campaigns")
    ds["done"].values[...] = 1
    assert missing_summary(ds) is None


@pytest.mark.slow
@pytest.mark.cluster
def test_report_after_the_run_process_is_killed(cluster, tmp_path):
    """The measured case itself: `study run` killed (SIGKILL) once a few points are stored."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from mission.campaign.spec import dump_spec

    spec, store = tmp_path / "s.yaml", tmp_path / "killed.zarr"
    spec.write_text(dump_spec(small_study()))
    proc = subprocess.Popen([sys.executable, "-c", "from mission.cli import main; main()", "study", "run", str(spec), "--out", str(store),
                             "--scheduler", cluster.address, "--batch", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ})
    try:
        while proc.poll() is None:
            try:
                n = int(np.asarray(zarr.open_group(str(store), mode="r")["done"][...]).sum())
            except Exception:  # noqa: BLE001 - the template is not written yet
                n = 0
            if n >= 2:
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.2)
    finally:
        proc.wait(timeout=60)
    done = np.asarray(zarr.open_group(str(store), mode="r")["done"][...], bool)
    if done.all():
        pytest.skip("the run finished before it could be killed")
    r = CliRunner().invoke(main, ["study", "report", str(store), "--format", "json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert [row["n_done"] for row in doc["rows"]] == done.sum(axis=-1).ravel().tolist()
    assert doc["missing"]["campaigns_missing"] == done.size - int(done.sum()) and len(doc["written"]) == 2
