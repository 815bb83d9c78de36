"""Inversion benchmarks with in-run baselines: ``python benchmarks/bench_inversion.py``.

Figures printed:
* analytic recipe, lmax 20 on 1200 × 600 (goal ≤ 50 ms), vs a plain midpoint-sum recipe;
* regularized, lmax 20 fitted at the internal degree the evidence picks among 20 and 48
  (48 on the city map, issue 14; kernel and normal equations at 48), kernel build included
  (goal ≤ 2 s), vs the band-limited fit at lmax 20 and a naive dense
  least-squares solve (explicit design matrix + ``numpy.linalg.lstsq``) on a reduced
  problem, extrapolated by its O(N_pix n²) scaling;
* lmax 60 (must work);
* accuracy: closed-form delta data (spline vs midpoint), population map, SNR 5.
"""
from __future__ import annotations

import time

import numpy as np

from workers.emission import DeltaModel, HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.harmonics import lm_arrays, n_coeffs
from workers.inversion import (design_matrix, invert_analytic, invert_regularized, mode_errors,
                               real_to_alm, response_kernel, score, truth_alm)
from workers.spectrogram import synthesize_catalog
from workers.transmitters import cities


def best(f, n=5):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def main():
    planet = Planet()
    freqs = FrequencyGrid.symmetric(2e-6, 600)
    times = TimeGrid.rotations(planet.period, 1200)
    tx = cities()
    d = synthesize_catalog(tx, HorizonBeam(), planet, times, freqs)
    truth = truth_alm(tx, 20)
    model = HorizonBeam()

    t_an, ra = best(lambda: invert_analytic(d, times, freqs, planet, model, 20))
    t_mid, _ = best(lambda: invert_analytic(d, times, freqs, planet, model, 20, quadrature="midpoint"))
    print(f"analytic lmax 20, 1200x600: {t_an * 1e3:.1f} ms (goal <= 50 ms); "
          f"midpoint baseline {t_mid * 1e3:.1f} ms, ratio {t_an / t_mid:.2f}")

    def reg():
        return invert_regularized(d, times, freqs, planet, model, 20)
    t_reg, rr = best(reg, 3)
    fl = rr.info["fit_lmax"]
    t_band, _ = best(lambda: invert_regularized(d, times, freqs, planet, model, 20, fit_lmax=20), 3)
    t_kf, _ = best(lambda: response_kernel(fl, planet, model, freqs), 3)
    t_k, K = best(lambda: response_kernel(20, planet, model, freqs), 3)
    print(f"regularized lmax 20 (fitted at internal lmax {fl}, chosen by evidence) incl. kernel: {t_reg:.2f} s (goal <= 2 s); "
          f"kernel at {fl} alone {t_kf:.2f} s; band-limited baseline (fit_lmax 20, the pre-issue-14 model) "
          f"{t_band:.2f} s, ratio {t_reg / t_band:.1f}")
    # naive baseline: explicit design matrix + lstsq on 1/10 of the time bins, scaled x10
    sub = TimeGrid(times.start, times.step * 10, times.n // 10)
    t0 = time.perf_counter()
    A = design_matrix(K, sub)
    np.linalg.lstsq(A, d[::10].ravel(), rcond=None)
    t_naive = (time.perf_counter() - t0) * 10
    print(f"  naive dense lstsq baseline (extrapolated to 1200 bins): {t_naive:.1f} s, "
          f"speed-up {t_naive / (t_band - t_k):.0f}x on the band-limited solve")

    t60, r60 = best(lambda: invert_regularized(d, times, freqs, planet, model, 60), 1)
    ta60, _ = best(lambda: invert_analytic(d, times, freqs, planet, model, 60), 3)
    print(f"lmax 60: regularized {t60:.1f} s (prior slope {r60.info['prior_slope']:g}), analytic {ta60 * 1e3:.0f} ms")

    # accuracy on closed-form delta data (l <= 10), both quadratures
    lmax = 10
    alm = real_to_alm(np.random.default_rng(0).normal(size=n_coeffs(lmax)), lmax)
    l, m = lm_arrays(lmax)
    even = (l + m) % 2 == 0
    pd = Planet(azimuth=0.4)
    Kd = response_kernel(lmax, pd, DeltaModel(), freqs)
    tt = TimeGrid.rotations(pd.period, 96)
    dd = Kd.predict(alm, tt)
    for q in ("spline", "midpoint"):
        r = invert_analytic(dd, tt, freqs, pd, DeltaModel(), lmax, quadrature=q)
        print(f"closed-form delta l<=10, 600 ch, {q}: max rel error "
              f"{np.max(np.abs(r.alm[even] - alm[even])) / np.max(np.abs(alm[even])):.2e}")
    rr_d = invert_regularized(dd, tt, freqs, pd, DeltaModel(), lmax, kernel=Kd)
    print(f"closed-form delta l<=10, regularized: max rel error "
          f"{np.max(np.abs(rr_d.alm[even] - alm[even])) / np.max(np.abs(alm[even])):.2e}")

    sa, sr = score(ra, truth), score(rr, truth)
    print(f"population map, noise-free, l<=20: analytic corr {sa.mode_correlation:.4f} (map "
          f"{sa.map_correlation:.4f}), regularized corr {sr.mode_correlation:.4f} (map {sr.map_correlation:.4f})")
    l, m = lm_arrays(20)
    even = (l + m) % 2 == 0
    sig = d.max() / 5
    ea, er = [], []
    for seed in range(5):
        dn = d + np.random.default_rng(seed).normal(size=d.shape) * sig
        a = invert_analytic(dn, times, freqs, planet, model, 20)
        r = invert_regularized(dn, times, freqs, planet, model, 20, kernel=K, noise_sigma=sig)
        ea.append(mode_errors(a.alm, truth, even, lmax=20)["rms_rel"])
        er.append(mode_errors(r.alm, truth, even, lmax=20)["rms_rel"])
    print(f"SNR 5, 5 seeds, rms rel error on even modes: analytic {np.mean(ea):.3f} ± {np.std(ea):.3f}, "
          f"regularized {np.mean(er):.3f} ± {np.std(er):.3f}")


if __name__ == "__main__":
    main()
