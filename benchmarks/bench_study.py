"""Trade-study benchmark (issue 9, "Benchmarks").

Run:  python benchmarks/bench_study.py [--quick] [--points 1000] [--batch 32]

Prints

* **throughput** in campaigns per minute of one study run with and without the
  forward-product cache (``run_study(..., cache=True/False)``) on the same 2-worker cluster,
  and the speed-up. The study: the distant Earth twin (cities, horizon beam, tilt 20°, 600
  time bins per rotation, 300 channels, l ≤ 12), 3 telescopes × 2 night counts (3, 6) × 2
  EIRPs × 2 seeds = 24 campaigns sharing 2 forward products. Without the cache every point
  synthesises its blocks, kernel and normal equations as an independent campaign would;
  both runs produce identical metrics (checked). Plan time is included, cluster start-up
  is not;
* **scheduler memory** for a ``--points`` (1,000) point study of tiny campaigns (96 time
  bins, 64 channels, l ≤ 4, 2 blocks each): the plan time, then the scheduler process's RSS
  and task count sampled with ``client.run_on_scheduler`` every 10% of the run — with the
  cache and the bounded window (``--batch``, the default mode), twice (the first run on a
  fresh scheduler includes its warm-up; the second shows the steady state); without the cache (every
  point also carries its own block tasks) and the bounded window; and, as the in-run
  baseline, without the cache and an unbounded window (everything submitted at once).

The scheduler and the workers are separate ``dask scheduler`` / ``dask worker`` processes
(``tests/cluster.py``), so the RSS is the scheduler's alone. The machine may be shared:
the load average is printed beside every timing. Stores go to a temporary directory.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from cluster import LocalProcessCluster  # noqa: E402

from mission.campaign.spec import SIDEREAL_DAY_H  # noqa: E402
from mission.study import StudySpec, example_study, open_study, plan_study, run_study  # noqa: E402


def throughput_study(quick: bool) -> StudySpec:
    base = example_study().base.model_dump(mode="json")
    bins, chans, lmax = (240, 96, 8) if quick else (600, 300, 12)
    base["observation"].update(time_step=SIDEREAL_DAY_H * 3600 / bins, channels=chans)
    base["inversion"]["lmax"] = lmax
    base["target"]["distance"] = 10.0
    return StudySpec.model_validate({
        "name": "bench-throughput", "base": base, "replicates": 2,
        "axes": {"telescope": ["SKA1-Mid", "MeerKAT", "GBT"], "nights": [3, 6], "eirp_per_person": [1e3, 1e4]}})


def memory_study(points: int) -> StudySpec:
    base = example_study().base.model_dump(mode="json")
    base["observation"].update(time_step=SIDEREAL_DAY_H * 3600 / 96, channels=64)
    base["inversion"]["lmax"] = 4
    base["observation"]["nights"] = 2
    n_eirp = 10
    n_seed = max(1, points // (5 * n_eirp))
    return StudySpec.model_validate({
        "name": "bench-memory", "base": base, "axes": {
            "telescope": ["SKA1-Mid", "MeerKAT", "GBT", "FAST", "Parkes"],
            "eirp_per_person": [float(x) for x in np.geomspace(1e2, 1e5, n_eirp)],
            "seed": list(range(n_seed))}})


def _scheduler_state(dask_scheduler=None):
    import psutil

    return psutil.Process().memory_info().rss, len(dask_scheduler.tasks)


def load() -> str:
    return "load {:.2f}".format(os.getloadavg()[0])


def warm_up(client, tmp):
    """One tiny study so that both timed runs find workers with kernels imported and catalogue loaded."""
    s = memory_study(10)
    s = s.model_copy(update={"axes": s.axes.model_copy(update={"seed": [0], "eirp_per_person": [1e3]})})
    run_study(s, os.path.join(tmp, "warm.zarr"), client)


def throughput(client, tmp, quick):
    s = throughput_study(quick)
    out = {}
    for cache in (True, False):
        store = os.path.join(tmp, f"tp-{cache}.zarr")
        t0 = time.perf_counter()
        plan = plan_study(s)
        res = run_study(plan, store, client, cache=cache, batch=8)
        wall = time.perf_counter() - t0
        out[cache] = (res, wall, open_study(store))
        print(f"  cache {'on ' if cache else 'off'}: {s.n_points} campaigns in {wall:6.1f} s = "
              f"{60 * s.n_points / wall:6.1f} campaigns/min; forward products computed {res.forward_computed} "
              f"({res.forward_blocks} block tasks)  [{load()}]")
    same = all(np.array_equal(out[True][2][m].values, out[False][2][m].values)
               for m in ("map_correlation", "peaks_recovered", "median_sigma"))
    print(f"  speed-up from the forward-product cache: {out[False][1] / out[True][1]:.2f}x "
          f"(metrics identical: {same})")


def memory(client, tmp, points, batch):
    s = memory_study(points)
    t0 = time.perf_counter()
    plan = plan_study(s)
    print(f"  plan: {plan.n_points} campaigns, {len(plan.geometries)} forward product(s), "
          f"planned in {time.perf_counter() - t0:.1f} s")
    for cache, window in ((True, batch), (True, batch), (False, batch), (False, plan.n_points)):
        store = os.path.join(tmp, f"mem-{cache}-{window}.zarr")
        rss0, _ = client.run_on_scheduler(_scheduler_state)
        samples = []
        step = max(1, plan.n_points // 10)

        def progress(done, total):
            if done and done % step == 0:
                samples.append((done, *client.run_on_scheduler(_scheduler_state)))

        t0 = time.perf_counter()
        res = run_study(plan, store, client, batch=window, cache=cache, on_progress=progress)
        wall = time.perf_counter() - t0
        peak = max(r for _, r, _ in samples)
        tasks = max(n for _, _, n in samples)
        print(f"  cache {'on ' if cache else 'off'}, window {window:5d} points: {len(res.computed)} campaigns in "
              f"{wall:.1f} s ({res.forward_blocks} block tasks); scheduler RSS {rss0 / 2**20:.0f} MiB before, peak "
              f"{peak / 2**20:.0f} MiB (+{(peak - rss0) / 2**20:.1f} MiB); most tasks held {tasks}  [{load()}]")
        print("    RSS [MiB] after n points: " + ", ".join(f"{d}: {r / 2**20:.0f}" for d, r, _ in samples))
        shutil.rmtree(store, ignore_errors=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller throughput campaigns and a 200-point memory study")
    ap.add_argument("--points", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=32)
    a = ap.parse_args(argv)
    points = 200 if a.quick and a.points == 1000 else a.points
    tmp = tempfile.mkdtemp(prefix="bench-study-")
    cluster = LocalProcessCluster(n_workers=2, nanny=False)
    try:
        client = cluster.client()
        print(f"trade-study benchmark: 2 single-thread workers + a separate scheduler process; {os.cpu_count()} cores")
        warm_up(client, tmp)
        print("throughput (with vs without the forward-product cache):")
        throughput(client, tmp, a.quick)
        print(f"scheduler memory for a {points}-point study:")
        memory(client, tmp, points, a.batch)
        client.close()
    finally:
        cluster.close()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
