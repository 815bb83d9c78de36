"""The two example trade studies through the CLI, timed in one run (issue 27).

Run:  python benchmarks/bench_example_studies.py [--observers distant,ground] [--workers 2] [--keep DIR]
      python benchmarks/bench_example_studies.py --ceilings [--observers none]

For each observer it runs exactly what a user runs,

    technomap study example [--observer ground] > SPEC.yaml
    technomap study run SPEC.yaml --out STUDY.zarr
    technomap study answer STUDY.zarr --threshold 0.9

as separate processes, and prints the wall time of ``study run`` (embedded 2-worker
LocalCluster, start-up included), its campaigns, seconds per campaign and campaigns per
minute, with the load average before and after, then the ratio ground / distant per
campaign, then each study's ``study answer`` output verbatim (and the ground study's
``study report --no-plots`` table). ``--ceilings`` adds the
noise-free ceiling of the distant example at tilt 20° and 45° × lmax 6, 8, 12, 16 (one study
of 8 one-night campaigns sweeping ``axes.tilt`` and ``axes.lmax``), as README quotes them.

The ground example (54 campaigns at three real sites) is too long for CI, so README.md
quotes its answer from this benchmark's output; ``tests/test_readme_numbers.py`` re-runs
the distant example's answer itself. The machine may be shared: the load average is
printed beside every timing.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")


def load() -> str:
    return "load {:.2f}".format(os.getloadavg()[0])


def technomap(*args: str, out=None) -> str:
    cmd = [shutil.which("technomap") or "technomap", *args]
    res = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if res.returncode != 0:
        sys.exit(f"technomap {' '.join(args)} failed ({res.returncode}):\n{res.stderr[-3000:]}")
    if out is not None:
        with open(out, "w") as fh:
            fh.write(res.stdout)
    return res.stdout


def n_campaigns(spec_path: str) -> int:
    import yaml

    from mission.study import StudySpec

    with open(spec_path) as fh:
        return StudySpec.model_validate(yaml.safe_load(fh)).n_points


def ceilings(tmp: str, workers: int) -> None:
    import json

    import yaml

    spec = yaml.safe_load(technomap("study", "example"))
    spec.update(name="ceiling-sweep", replicates=1)
    spec["axes"] = {"tilt": ["20 deg", "45 deg"], "lmax": [6, 8, 12, 16], "eirp_per_person": ["10000 W"]}
    path, store = os.path.join(tmp, "ceilings.yaml"), os.path.join(tmp, "ceilings.zarr")
    with open(path, "w") as fh:
        yaml.safe_dump(spec, fh, sort_keys=False)
    shutil.rmtree(store, ignore_errors=True)
    t0 = time.perf_counter()
    technomap("study", "run", path, "--out", store, "--workers", str(workers))
    doc = json.loads(technomap("study", "answer", store, "--format", "json"))
    print(f"\nnoise-free ceiling of the distant example (map_correlation, 1 block; {time.perf_counter() - t0:.0f} s, "
          f"{load()}):")
    for g in doc["groups"]:
        print(f"  {', '.join(f'{k}={v}' for k, v in g['labels'].items())}: {g['ceiling']:.3f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--observers", default="distant,ground")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--threshold", default="0.9")
    ap.add_argument("--keep", help="keep the study stores in this directory")
    ap.add_argument("--ceilings", action="store_true", help="also the ceiling over tilt x lmax")
    a = ap.parse_args(argv)
    tmp = a.keep or tempfile.mkdtemp(prefix="bench-examples-")
    os.makedirs(tmp, exist_ok=True)
    print(f"example trade studies through the CLI: {a.workers}-worker LocalCluster, {os.cpu_count()} cores")
    per, answers = {}, {}
    try:
        for obs in [o for o in a.observers.split(",") if o != "none"]:
            spec = os.path.join(tmp, f"{obs}.yaml")
            store = os.path.join(tmp, f"{obs}.zarr")
            shutil.rmtree(store, ignore_errors=True)
            technomap("study", "example", *(["--observer", obs] if obs != "distant" else []), out=spec)
            n = n_campaigns(spec)
            before = load()
            t0 = time.perf_counter()
            technomap("study", "run", spec, "--out", store, "--workers", str(a.workers))
            wall = time.perf_counter() - t0
            per[obs] = wall / n
            print(f"  {obs:8s}: {n} campaigns in {wall:7.1f} s = {wall / n:6.2f} s per campaign = "
                  f"{60 * n / wall:6.1f} campaigns/min  [{before} before, {load()} after]", flush=True)
            answers[obs] = technomap("study", "answer", store, "--threshold", a.threshold)
            if obs != "distant":  # the table of every point (the distant one is the test's)
                answers[obs] += "\n$ technomap study report " + f"{obs}.zarr --no-plots\n" + technomap(
                    "study", "report", store, "--no-plots", "--threshold", a.threshold)
        if "ground" in per and "distant" in per:
            print(f"  ground / distant time per campaign: {per['ground'] / per['distant']:.1f}x")
        for obs, text in answers.items():
            print(f"\n$ technomap study answer {obs}.zarr --threshold {a.threshold}")
            print(text, end="")
        if a.ceilings:
            ceilings(tmp, a.workers)
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
