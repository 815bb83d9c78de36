"""Host-planet inference benchmark (issue 8): ``python benchmarks/bench_infer.py [--rotations 30]``.

Builds a distant-observer campaign of N one-rotation blocks (cities, tilt 20°, SNR 10 per
block, 300 bins × 200 channels per block) in-process, then times ``technomap infer``'s path
on it. Figures printed:

* store → rest-frame rows (Doppler correction of every block);
* the harmonic periodogram;
* one log-evidence evaluation at a new (edge, tilt): the sufficient-statistics assembly with
  the scaled kernel family, against the in-run baseline of building ``response_kernel`` and
  ``NormalEquations.add_block`` on all rows, which is what a straightforward implementation
  would do per trial point;
* the whole inference (default l_max 20 and l_max 10), evaluations used, and the recovered
  values against the injected truth;
* coverage (issue 14): ``--injections N`` city-map injections at SNR 10 and 100 (random
  period, axis, phase; the simulator's point-source forward model; l_max 5), the fraction
  of 68 % / 95 % intervals holding the truth, with the structure-above-l_max calibration
  (``calibrate=True``, the default) and without it (the plain evidence, as before issue 14)
  in the same run, and the time per inference of each.

``--default-product`` (issue 25) instead times ``technomap infer`` on the default ``technomap simulate``
product at SNR 200 (``--rotations 4 --snr 200``: 1200 × 600, l_max 20), plain (``injections=0``) and
with auto injections, in the same invocation, and prints both and their ratio:
``python benchmarks/bench_infer.py --default-product``.

Run it with ``PYTHONPATH=<old checkout>`` to measure the code before a change: options the
old ``infer_planet`` lacks are skipped.
"""
from __future__ import annotations

import argparse
import math
import os
import tempfile
import time


def build_store(path, rotations):
    from mission.campaign.planner import plan_campaign
    from mission.campaign.blocks import block_payload, block_task
    from mission.campaign.store import prepare_store
    from mission.campaign.spec import SIDEREAL_DAY_H, CampaignSpec

    spec = CampaignSpec.model_validate({
        "name": f"bench-infer-{rotations}", "target": {"orbit": "none", "planet": {"tilt": 20.0}},
        "observer": {"kind": "distant", "sefd": 1.7},
        "observation": {"nights": rotations, "time_step": SIDEREAL_DAY_H * 3600 / 300, "channels": 200},
        "noise": {"kind": "snr", "snr": 10.0}, "inversion": {"lmax": 10}})
    plan = plan_campaign(spec)
    prepare_store(plan, path)
    for b in plan.blocks:
        block_task(path, block_payload(plan, b))
    return plan


def main(argv=None):
    import numpy as np

    from mission.infer import infer_product, load_inputs
    from workers.grids import TimeGrid
    from workers.inference.evidence import EvidenceModel
    from workers.inference.periodogram import harmonic_periodogram
    from workers.inference.rows import blas_threads
    from workers.inversion import NormalEquations, response_kernel
    from workers.geometry import Planet

    ap = argparse.ArgumentParser()
    ap.add_argument("--rotations", type=int, default=30)
    ap.add_argument("--injections", type=int, default=12, help="city-map injections per SNR (0: skip)")
    ap.add_argument("--skip-campaign", action="store_true", help="only the coverage figures")
    ap.add_argument("--default-product", action="store_true",
                    help="only the default simulate product at SNR 200: infer plain and with auto injections")
    args = ap.parse_args(argv)
    if args.default_product:
        default_product()
        return
    if args.injections:
        coverage(args.injections)
    if args.skip_campaign:
        return
    with tempfile.TemporaryDirectory() as tmp:
        store = os.path.join(tmp, "bench.zarr")
        t0 = time.perf_counter()
        plan = build_store(store, args.rotations)
        print(f"campaign: {plan.n_blocks} rotations x {plan.n_time} bins x {plan.rest.n} channels, "
              f"built in {time.perf_counter() - t0:.1f} s (not part of the inference)")
        t0 = time.perf_counter()
        inp = load_inputs(store)
        print(f"store -> rest-frame rows: {time.perf_counter() - t0:.2f} s ({inp.rows.n} rows)")
        rows, model = inp.rows, inp.model
        with blas_threads(1):
            t0 = time.perf_counter()
            pg = harmonic_periodogram(rows, 20)
            print(f"periodogram (20 harmonics): {time.perf_counter() - t0:.2f} s -> {pg.period / 3600:.5f} h "
                  f"at {pg.significance:.0f} sigma")
            truth = inp.truth
            P, lat = truth["rotation_period"] * 3600, math.radians(truth["tilt"])
            for lmax in (10, 20):
                ev = EvidenceModel(rows, model, lmax, prior_slope=1.0)
                ev.log_evidence(P, truth["edge_offset"], lat)  # period statistics cached
                t0 = time.perf_counter()
                ev.log_evidence(P, truth["edge_offset"] * (1 + 1e-4), lat + 0.01)
                t_new = time.perf_counter() - t0
                t0 = time.perf_counter()
                planet = Planet(truth["radius"] * 1e3, P, lat + 0.01, 0.0)
                kernel = response_kernel(lmax, planet, model, rows.freqs)
                times = TimeGrid(float(rows.time.min()) - rows.step / 2, rows.step, rows.n)
                NormalEquations(lmax).add_block(rows.power, times, kernel,
                                                noise_sigma=rows.noise_sigma[0]).solve(1.0)
                t_base = time.perf_counter() - t0
                print(f"one evidence evaluation, lmax {lmax}: {t_new * 1e3:.0f} ms; baseline response_kernel + "
                      f"add_block + solve {t_base * 1e3:.0f} ms (x{t_base / t_new:.0f})")
        for lmax in (10, None):
            t0 = time.perf_counter()
            res, inp2 = infer_product(store, lmax=lmax)
            dt = time.perf_counter() - t0
            est = res.estimates
            print(f"inference lmax {res.info['lmax']}: {dt:.1f} s, {res.info['n_evaluations']} evidence evaluations")
            for name, fac, unit in (("rotation_period", 1 / 3600, "h"), ("radius", 1e-3, "km"),
                                    ("tilt", 180 / math.pi, "deg"), ("doppler_span", 1.0, "")):
                e = est[name]
                t = inp2.truth[name]
                inside = e.interval95[0] * fac <= t <= e.interval95[1] * fac
                print(f"  {name:16s} {e.value * fac:.6g} +- {e.sigma * fac:.3g} {unit}  truth {t:.6g} "
                      f"(pull {(e.value * fac - t) / (e.sigma * fac):+.2f}, {'in' if inside else 'OUTSIDE'} 95%)")
        del np


def default_product(snr=200.0, rotations=4):
    """Issue 25: ``technomap infer`` on the default simulate product at SNR ``snr``, plain and with
    auto injections, timed in one run (module notes)."""
    from click.testing import CliRunner

    from mission.cli import main as cli
    from mission.infer import infer_product

    with tempfile.TemporaryDirectory() as tmp:
        store = os.path.join(tmp, "default.zarr")
        r = CliRunner().invoke(cli, ["simulate", "--out", store, "--rotations", str(rotations), "--snr", str(snr)])
        assert r.exit_code == 0, r.output
        times = {}
        for label, inj in (("plain (injections 0)", 0), ("auto injections", "auto")):
            t0 = time.perf_counter()
            res, inp = infer_product(store, injections=inj)
            times[label] = dt = time.perf_counter() - t0
            j = res.info.get("injections") or {}
            t = res.estimates["tilt"]
            R = res.estimates["radius"]
            print(f"default product SNR {snr:g}, {label}: {dt:.1f} s, lmax {res.info['lmax']}, injections "
                  f"{j.get('n', 0)} (replicate lmax {j.get('lmax', '-')}); tilt {math.degrees(t.value):.1f} deg "
                  f"95% [{math.degrees(t.interval95[0]):.1f}, {math.degrees(t.interval95[1]):.1f}] (truth "
                  f"{inp.truth['tilt']:g}); radius {R.value / 1e3:.0f} km 95% [{R.interval95[0] / 1e3:.0f}, "
                  f"{R.interval95[1] / 1e3:.0f}] (truth {inp.truth['radius']:g})", flush=True)
        a, b = times.values()
        print(f"auto injections / plain: {b / a:.2f}x ({b:.1f} s / {a:.1f} s)")


QUANTITIES = ("rotation_period", "doppler_span", "tilt", "radius", "edge_offset")


def coverage(n_inj, snrs=(10, 100), lmax=5):
    """Coverage of the 68 % / 95 % intervals on city-map injections (module notes)."""
    import inspect
    import sys

    import numpy as np

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
    from test_infer import inject_city  # the tests' injection: the simulator, not the inference code
    from workers.emission import HorizonBeam
    from workers.inference import PeriodNotFound, infer_planet
    from workers.inference.intervals import IntervalRefused

    modes = [("calibrated", {"calibrate": True}), ("plain evidence", {"calibrate": False})]
    if "injections" in inspect.signature(infer_planet).parameters:  # issue 14: the default, auto injections
        modes = [("calibrated + auto injections", {"injections": "auto"}),
                 ("calibrated, no injections", {"injections": 0}), ("plain evidence", {"calibrate": False})]
    elif "calibrate" not in inspect.signature(infer_planet).parameters:
        modes = [("this checkout", {})]
    for snr in snrs:
        for label, kw in modes:
            hits = {q: [0, 0] for q in QUANTITIES}
            n = refused = 0
            t0 = time.perf_counter()
            for i in range(n_inj):
                rows, truth = inject_city(snr, 7000 + 1000 * snr + i)
                try:
                    res = infer_planet(rows, HorizonBeam(), lmax, **kw)
                except PeriodNotFound:  # not counted
                    continue
                except IntervalRefused:  # counted, covering nothing
                    refused += 1
                    n += 1
                    continue
                n += 1
                for q in QUANTITIES:
                    e, t = res.estimates[q], truth[q]
                    hits[q][0] += e.interval68[0] <= t <= e.interval68[1]
                    hits[q][1] += e.interval95[0] <= t <= e.interval95[1]
            dt = (time.perf_counter() - t0) / n_inj
            cells = "  ".join(f"{q} {h[0]}/{n} {h[1]}/{n}" for q, h in hits.items())
            print(f"coverage SNR {snr:g}, {label} ({dt:.1f} s per inference, {refused} refused): "
                  f"68%/95% {cells}")
    del np


if __name__ == "__main__":
    main()
