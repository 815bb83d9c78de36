"""Campaign planning speed with an in-run baseline: ``python benchmarks/bench_plan.py [--nights N] [--baseline-nights M]``.

Plans the ground example (Proxima Cen b from SKA1-Mid, 144-s bins) for N nights (default
365, the goal) in the same process:

* fast: window search in closed form with edges refined on astropy's AltAz
  (``observing_windows``), v_bc and the light-time from astropy on 3-h nodes around Earth's
  rotation in closed form (``barycentric_terms_splined``, tested to ≤ 1 mm/s and ≤ 1 ms),
  TDB − TT splined (``tdb_minus_tt``);
* baseline: astropy at every sample and AltAz every 5 min for the windows
  (``plan_campaign(spec, node_step_s=None)``), measured on M nights (default 30) and scaled
  linearly to N (every per-sample cost is linear in nights; the output says so);
* the issue's admission case: 2 nights at ``time_step`` 0.1 s (fast path only; the issue
  measured > 150 s before).

Prints wall and CPU (``time.process_time``) seconds, the load (``os.getloadavg``), the
ratio against the baseline, the largest differences of v_bc and light-time between the two
plans on the M nights, and whether the goal (365 nights ≤ 5 s) is met.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from mission.campaign.planner import plan_campaign
from mission.campaign.spec import example_spec


def _spec(nights, time_step=None):
    base = example_spec("ground")
    upd = {"nights": nights} | ({"time_step": time_step} if time_step else {})
    return base.model_copy(update={"observation": base.observation.model_copy(update=upd)})


def _timed(spec, **kw):
    w, c = time.perf_counter(), time.process_time()
    plan = plan_campaign(spec, **kw)
    return plan, time.perf_counter() - w, time.process_time() - c


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nights", type=int, default=365)
    ap.add_argument("--baseline-nights", type=int, default=30)
    a = ap.parse_args()
    load = lambda: "load %.2f %.2f %.2f" % os.getloadavg()  # noqa: E731
    print(f"2 CPU cores shared with other jobs; {load()} at the start")
    plan_campaign(example_spec("ground"))  # warm-up: imports, IERS tables, catalogue
    plan_campaign(example_spec("ground"), node_step_s=None)
    fast, w_fast, c_fast = _timed(_spec(a.nights))
    n = sum(b.n_time for b in fast.blocks)
    print(f"ground plan, {a.nights} nights, {n} samples of 144 s")
    print(f"  fast:     wall {w_fast:.2f} s   CPU {c_fast:.2f} s")
    m = a.baseline_nights
    f_m, w_fm, c_fm = _timed(_spec(m))
    slow, w_slow, c_slow = _timed(_spec(m), node_step_s=None)
    k = a.nights / m
    print(f"  baseline (per-sample astropy) on {m} nights: wall {w_slow:.2f} s   CPU {c_slow:.2f} s; "
          f"scaled linearly x{k:.2f} to {a.nights} nights: wall {w_slow * k:.1f} s   CPU {c_slow * k:.1f} s")
    print(f"  ratio (baseline scaled / fast): wall {w_slow * k / w_fast:.1f}x   CPU {c_slow * k / c_fast:.1f}x   "
          f"(same {m} nights both ways: wall {w_slow / w_fm:.1f}x, CPU {c_slow / c_fm:.1f}x)")
    cat = lambda p, key: np.concatenate([getattr(b, key) for b in p.blocks])  # noqa: E731
    dv = np.max(np.abs(cat(f_m, "v_bary") - cat(slow, "v_bary")))
    dtau = np.max(np.abs(cat(f_m, "light_time_s") - cat(slow, "light_time_s")))
    dbjd = np.max(np.abs(cat(f_m, "bjd_tdb") - cat(slow, "bjd_tdb"))) * 86400.0
    print(f"  largest difference on {m} nights: v_bc {dv * 1e3:.3f} mm/s (bound 1), light-time "
          f"{dtau * 1e3:.2e} ms (bound 1), BJD_TDB {dbjd * 1e6:.2f} us")
    print(f"  goal: 365 nights <= 5 s wall: {'met' if w_fast * 365 / a.nights <= 5 else 'NOT met'} "
          f"(wall {w_fast * 365 / a.nights:.2f} s, CPU {c_fast * 365 / a.nights:.2f} s for 365 nights)")
    from mission.campaign.planner import PlanError

    for channels in (None, 64):  # the example's 400 channels exceed MAX_PIXELS at 0.1 s: refused, and fast
        spec = _spec(2, time_step=0.1)
        if channels:
            spec = spec.model_copy(update={"observation": spec.observation.model_copy(update={"channels": channels})})
        w, c = time.perf_counter(), time.process_time()
        try:
            fine = plan_campaign(spec)
            what = f"planned, {sum(b.n_time for b in fine.blocks)} samples"
        except PlanError as exc:
            what = f"refused: {str(exc)[:60]}..."
        print(f"admission case: 2 nights at time_step 0.1 s, {spec.observation.channels} channels: {what}: "
              f"wall {time.perf_counter() - w:.2f} s   CPU {time.process_time() - c:.2f} s "
              "(issue: not finished after 150 s)")
    print(f"{load()} at the end")


if __name__ == "__main__":
    main()
