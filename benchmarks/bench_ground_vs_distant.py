"""A ground study point against a distant one, side by side in one run (issue 28, "Ground study speed").

Run:  python benchmarks/bench_ground_vs_distant.py [--repeat 3] [--nights 1] [--no-old]

For each of the two example studies (``technomap study example`` and ``--observer ground``)
it keeps one telescope (SKA1-Mid), one night count (``--nights``), the three EIRPs and one
replicate, so each has one noise-free forward product, and times in this process (no Dask, so
the scheduler's overheads do not blur the comparison):

* the **forward product** (``mission.study.run.compute_forward``: the blocks' synthesis and
  the noise-free solve), once per forward key;
* each **grid point** (``mission.study.point_task``: noise, solve, metrics) through the
  current path, where the point's solve reads the eigen-decompositions of H that the forward
  product's solve made (``ForwardProduct.eigen``), best of ``--repeat``;
* as the in-run **baseline**, the same points through the old path: the forward product
  without its shared decompositions (``eigen=None``), so every solve decomposes its own H.
  (The covariance is formed for the reported modes only on both paths: issue 28 changed
  that too; the profile before both changes is in the issue note.)

It prints both observers' figures, the ratios ground / distant per point and per campaign
(forward products amortised over the example studies' points per product: 36 distant, 6
ground), and old / new. The machine may be shared: the load average is printed beside every
timing.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: points per forward product in the example studies (``technomap study plan``): distant
#: 108 campaigns / 3 products, ground 54 / 9
POINTS_PER_PRODUCT = {"distant": 36, "ground": 6}


def load() -> str:
    return "load {:.2f}".format(os.getloadavg()[0])


def one_product_study(observer: str, nights: int):
    from mission.study import StudySpec, example_study

    d = example_study(observer).model_dump(mode="json")
    axes = d["axes"]
    axes["telescope"] = ["SKA1-Mid"]
    axes["nights"] = [nights]
    for name in ("distance", "target", "tilt", "lmax", "emission", "seed"):
        if axes.get(name):
            axes[name] = axes[name][:1]
    d["replicates"] = 1
    return StudySpec.model_validate(d)


def time_observer(observer: str, nights: int, repeat: int, old: bool) -> dict:
    from mission.study import plan_study, point_task
    from mission.study.run import _point_payload, compute_forward

    plan = plan_study(one_product_study(observer, nights))
    assert len(plan.forward_keys) == 1, plan.describe()
    t0 = time.perf_counter()
    fp = compute_forward(plan, plan.forward_keys[0])
    fwd_s = time.perf_counter() - t0
    print(f"{observer:8s} forward product: {fwd_s:7.2f} s ({plan.geometries[fp.key].n_blocks} blocks, "
          f"fit_lmax {fp.fit_lmax}, {load()})", flush=True)
    new_s, old_s, q = [], [], []
    for p in plan.points:
        payload = _point_payload(plan, p)
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            _, m = point_task("unused", payload, fp)
            best = min(best, time.perf_counter() - t0)
        new_s.append(best)
        line = f"{observer:8s} point sigma {p.sigma:.3g}: {best:7.3f} s"
        if old:
            t0 = time.perf_counter()
            _, m_old = point_task("unused", payload, dataclasses.replace(fp, eigen=None))
            old_s.append(time.perf_counter() - t0)
            line += f", old path {old_s[-1]:7.3f} s (map_correlation {m['map_correlation']:.6f} vs " \
                    f"{m_old['map_correlation']:.6f})"
        q.append(m["map_correlation"])
        print(line + f" ({load()})", flush=True)
    return {"forward": fwd_s, "point": statistics.median(new_s),
            "old": statistics.median(old_s) if old_s else float("nan")}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="timings per point (the best is kept)")
    ap.add_argument("--nights", type=int, default=1)
    ap.add_argument("--no-old", dest="old", action="store_false", help="skip the old-path baseline")
    a = ap.parse_args(argv)
    print(f"start ({load()}, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']})")
    r = {obs: time_observer(obs, a.nights, a.repeat, a.old) for obs in ("distant", "ground")}
    print()
    print(f"{'':8s} {'forward [s]':>12s} {'point [s]':>10s} {'old point [s]':>14s} {'per campaign [s]':>17s}")
    per = {}
    for obs, v in r.items():
        per[obs] = v["point"] + v["forward"] / POINTS_PER_PRODUCT[obs]
        print(f"{obs:8s} {v['forward']:12.2f} {v['point']:10.3f} {v['old']:14.3f} {per[obs]:17.3f}")
    d, g = r["distant"], r["ground"]
    print(f"\nground / distant per point: {g['point'] / d['point']:.2f}x "
          f"(old path: {g['old'] / d['old']:.2f}x)")
    print(f"ground / distant per campaign (forward amortised over {POINTS_PER_PRODUCT['ground']} / "
          f"{POINTS_PER_PRODUCT['distant']} points): {per['ground'] / per['distant']:.2f}x")
    if a.old:
        print(f"old / new per ground point: {g['old'] / g['point']:.1f}x; per distant point: "
              f"{d['old'] / d['point']:.1f}x ({load()})")


if __name__ == "__main__":
    main()
