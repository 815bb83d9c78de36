"""Forward-model benchmark (issue 2).

Run:  python benchmarks/bench_forward.py [--full-baseline]

Prints, on one core after import:
* the paper default (6,204 cities, 1200 × 600, horizon beam) — goal ≤ 0.2 s;
* 10^6 grid pixels (834 × 1200 lat–lon cells) — goal ≤ 3 s;
* peak memory for 10^6 point sources (random catalogue, point-source path) — goal < 1 GB;
* the baseline measured in the same run: direct dense evaluation of paper Eq. 5
  (sources × times × channels, chunked over time, Gaussian beam and line) against the same
  model through the analytic-arc synthesizer; ratio goal ≥ 100×. By default the dense
  baseline runs on every 20th time bin and is scaled ×20 (it is linear in the number of
  time bins); ``--full-baseline`` runs all 1200 bins.
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from workers.emission import GaussianModel, HorizonBeam  # noqa: E402
from workers.geometry import Planet, fractional_offset, los_coordinate  # noqa: E402
from workers.grids import FrequencyGrid, TimeGrid  # noqa: E402
from workers.spectrogram import synthesize, synthesize_catalog  # noqa: E402
from workers.transmitters import LatLonGrid, cities, grid_map  # noqa: E402


def best_of(fn, n=3):
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return min(out)


def dense_eq5(tx, model, planet, times, freqs, every=1):
    """Paper Eq. 5 evaluated densely at bin centres: Σ_i p_i g(ξ) N(f − f′; σ_f) Δf."""
    f = freqs.centers
    out = []
    for k in range(0, times.n, every):
        phase = planet.omega * times.centers[k]
        xi = los_coordinate(tx.lat, tx.lon, phase, planet.tilt, planet.azimuth)
        u = fractional_offset(tx.lat, tx.lon, phase, planet.tilt, planet.azimuth, planet.doppler_span)
        g = tx.power * model.gain(xi)
        s = model.line_sigma
        prof = np.exp(-0.5 * ((f[None, :] - u[:, None]) / s) ** 2) / (np.sqrt(2 * np.pi) * s) * freqs.step
        out.append(g @ prof)
    return np.array(out)


def peak_memory_child():
    rng = np.random.default_rng(0)
    n = 10**6
    planet = Planet()
    times, freqs = TimeGrid.rotations(planet.period, 1200), FrequencyGrid.symmetric(2e-6, 600)
    lat, lon = np.arcsin(rng.uniform(-1, 1, n)), rng.uniform(-np.pi, np.pi, n)
    t = time.perf_counter()
    synthesize(lat, lon, np.ones(n), HorizonBeam(), planet, times, freqs)
    dt = time.perf_counter() - t
    print(f"{dt:.3f} {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.1f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--full-baseline", action="store_true")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return peak_memory_child()
    planet = Planet()
    times, freqs = TimeGrid.rotations(planet.period, 1200), FrequencyGrid.symmetric(2e-6, 600)
    tx = cities()
    synthesize_catalog(tx, HorizonBeam(), planet, times, freqs)  # warm-up
    t_default = best_of(lambda: synthesize_catalog(tx, HorizonBeam(), planet, times, freqs))
    print(f"paper default ({len(tx)} cities, 1200x600, horizon): {t_default:.3f} s  (goal <= 0.2 s)")

    grid = grid_map(lambda la, lo: 1.0 + 0.0 * la, LatLonGrid(834, 1200))
    t_grid = best_of(lambda: synthesize_catalog(grid, HorizonBeam(), planet, times, freqs), 2)
    print(f"1e6 grid pixels ({len(grid)} cells, ring path): {t_grid:.3f} s  (goal <= 3 s)")

    res = subprocess.run([sys.executable, __file__, "--child"], capture_output=True, text=True, check=True)
    t_pts, rss = map(float, res.stdout.split())
    print(f"1e6 point sources (point path): {t_pts:.2f} s, peak RSS {rss:.0f} MB  (goal < 1024 MB)")

    gauss = GaussianModel(line_sigma=2 * freqs.step)
    t_fast = best_of(lambda: synthesize_catalog(tx, gauss, planet, times, freqs))
    every = 1 if args.full_baseline else 20
    t = time.perf_counter()
    dense = dense_eq5(tx, gauss, planet, times, freqs, every=every)
    t_dense = (time.perf_counter() - t) * every
    fast = synthesize_catalog(tx, gauss, planet, times, freqs)[::every]
    diff = np.abs(fast - dense).sum() / np.abs(dense).sum()
    label = "all bins" if every == 1 else f"every {every}th bin, x{every}"
    print(f"Gaussian model (Eq. 5): analytic arcs {t_fast:.3f} s vs dense baseline {t_dense:.1f} s "
          f"({label}): ratio {t_dense / t_fast:.0f}x  (goal >= 100x); "
          f"L1 difference {diff:.2%} (dense is point-sampled in time)")


if __name__ == "__main__":
    main()
