"""Object-storage overhead benchmark (issue 18, "Benchmarks").

Run:  PYTHONPATH=$PWD python benchmarks/bench_storage.py [--nights 30] [--repeats 1] [--quick]

The same campaign (bench_campaign.py's: distant Earth twin, cities, horizon beam, target-SNR
noise, 1200 time bins x 600 rest channels per night) runs end to end (:func:`run_campaign`:
template, blocks, stack, map, plots, commit marker) on one 2-worker ``LocalCluster``, into

* a store on local disk (the baseline), and
* a store on a loopback S3 server (moto's standalone server, tests/objectstore.py, reached
  through s3fs over HTTP on 127.0.0.1; every worker gets the endpoint from the environment),

alternating local and S3 runs after one warm-up campaign (workers import the kernels and load
the catalogue), and prints the wall time of each phase and the overhead ratio S3/local.
Loopback means no network latency or bandwidth limit: the ratio is the cost of the S3 protocol
path (HTTP requests, no renames, conditional PUTs, listings) and of moto, not of a real WAN.
Other processes' CPU use during each run is printed (bench_campaign.Section).
"""
from __future__ import annotations

import argparse
import logging
import os
import shutil
import sys
import tempfile
import time
import uuid

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [HERE, os.path.join(HERE, "..", "tests")]

from bench_campaign import N_CORES, Section, campaign_spec  # noqa: E402
from objectstore import MotoServer  # noqa: E402


def timed_run(plan, store: str, client) -> tuple[Section, dict]:
    """Wall time of ``run_campaign`` into ``store`` and of each of its phases."""
    from mission.campaign.pipeline import run_campaign

    marks = []
    with Section() as sec:
        run_campaign(plan, store, client, on_phase=lambda name: marks.append((name, time.perf_counter())))
        sec.stop()
    end = sec.t0 + sec.wall
    phases = {name: (marks[i + 1][1] if i + 1 < len(marks) else end) - t for i, (name, t) in enumerate(marks)}
    return sec, phases


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nights", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=1, help="local/S3 pairs (the best of each is reported)")
    ap.add_argument("--quick", action="store_true", help="6 nights of 240 x 120 (a smoke run)")
    args = ap.parse_args()
    nights, res = (6, (240, 120)) if args.quick else (args.nights, (1200, 600))
    from distributed import Client, LocalCluster

    from mission.campaign.planner import plan_campaign

    server = MotoServer()
    os.environ.update(server.env)  # the client and every worker process read the endpoint from here
    tmp = tempfile.mkdtemp(prefix="bench-storage-")
    plan = plan_campaign(campaign_spec(nights, *res))
    warm = plan_campaign(campaign_spec(2, 120, 60))
    print(f"campaign: {plan.n_blocks} blocks x {plan.n_time} x {plan.n_chan} (float32 "
          f"{plan.n_blocks * plan.n_time * plan.n_chan * 4 / 2**20:.0f} MiB of power); {N_CORES} cores; "
          f"S3 endpoint {server.endpoint} (moto)")
    results = {"local": [], "s3": []}
    try:
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                          silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
            client.wait_for_workers(2)
            timed_run(warm, os.path.join(tmp, "warm.zarr"), client)
            for _ in range(args.repeats):
                for where in ("local", "s3"):
                    name = f"c-{uuid.uuid4().hex[:8]}.zarr"
                    store = os.path.join(tmp, name) if where == "local" else f"s3://technomap/bench/{name}"
                    sec, phases = timed_run(plan, store, client)
                    results[where].append((sec, phases))
                    print(f"  {where:5s} {sec.wall:7.1f} s  " + "  ".join(f"{k} {v:.1f}" for k, v in phases.items())
                          + f"  {sec.note()}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        server.close()
    best = {k: min(v, key=lambda r: r[0].wall) for k, v in results.items()}
    loc, s3 = best["local"][0].wall, best["s3"][0].wall
    print(f"\n{nights}-night campaign end to end (best of {args.repeats}):")
    print(f"  local disk      {loc:7.1f} s")
    print(f"  loopback S3     {s3:7.1f} s")
    print(f"  overhead ratio  {s3 / loc:7.2f} x (S3 / local)")
    for phase in best["local"][1]:
        a, b = best["local"][1][phase], best["s3"][1].get(phase, float("nan"))
        print(f"    {phase:7s} local {a:6.1f} s   S3 {b:6.1f} s   ratio {b / a if a > 0 else float('nan'):5.2f}")


if __name__ == "__main__":
    main()
