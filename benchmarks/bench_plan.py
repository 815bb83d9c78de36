"""Campaign planning speed with an in-run baseline: ``python benchmarks/bench_plan.py [--nights N]``.

Plans the ground example (Proxima Cen b from SKA1-Mid, 144-s bins) for N nights (default
30; the goal is stated for 365) twice in the same process:

* interpolated: v_bc and the light-time from astropy on 20-min nodes, splined
  (``mission.campaign.planner.smooth_terms``, tested to ≤ 1 mm/s and ≤ 1 ms);
* baseline: astropy at every sample (``plan_campaign(spec, node_step_s=None)``).

Prints both times, their ratio, the largest differences of v_bc and light-time between
the two plans, and the goal (365 nights ≤ 5 s) scaled to N.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from mission.campaign.planner import plan_campaign
from mission.campaign.spec import example_spec


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nights", type=int, default=30)
    nights = ap.parse_args().nights
    base = example_spec("ground")
    spec = base.model_copy(update={"observation": base.observation.model_copy(update={"nights": nights})})
    plan_campaign(example_spec("ground"))  # warm-up: imports, IERS tables, catalogue
    t = time.perf_counter()
    fast = plan_campaign(spec)
    t_fast = time.perf_counter() - t
    t = time.perf_counter()
    slow = plan_campaign(spec, node_step_s=None)
    t_slow = time.perf_counter() - t
    cat = lambda p, k: np.concatenate([getattr(b, k) for b in p.blocks])  # noqa: E731
    dv = np.max(np.abs(cat(fast, "v_bary") - cat(slow, "v_bary")))
    dtau = np.max(np.abs(cat(fast, "light_time_s") - cat(slow, "light_time_s")))
    n = sum(b.n_time for b in fast.blocks)
    print(f"ground plan, {nights} nights, {n} samples of 144 s")
    print(f"  interpolated (20-min nodes): {t_fast:.2f} s   per-sample astropy baseline: {t_slow:.2f} s   "
          f"ratio {t_slow / t_fast:.1f}x")
    print(f"  largest difference: v_bc {dv * 1e3:.3f} mm/s (bound 1), light-time {dtau * 1e3:.2e} ms (bound 1)")
    print(f"  goal: 365 nights <= 5 s, i.e. <= {5 * nights / 365:.2f} s for {nights} nights: "
          f"{'met' if t_fast <= 5 * nights / 365 else 'NOT met'}")


if __name__ == "__main__":
    main()
