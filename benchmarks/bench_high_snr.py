"""Maps at high SNR (issue 14): ``python benchmarks/bench_high_snr.py [--quick]``.

Prints, for the GeoNames city map (horizon beam, 1200 × 600, one rotation), against an
independent truth (a_lm = Σ p conj Y_lm with ``scipy.special.sph_harm_y`` directly):

* the truth correlation over the modes the geometry can see (l ≥ 1, not the delta-limit null
  space) at SNR 5, 20, 50, 200 and noise-free, tilt 0/20/30°, lmax 10 and 20, for the
  current model (internal degree chosen by evidence, noise scale auto) beside two baselines
  of the same run: the fixed internal degree ⌈2.4·lmax⌉ (the previous rule) and the
  band-limited model (``fit_lmax = lmax``, σ trusted: the pre-issue-14 model); goal: never
  falls as the SNR rises (0.005 slack: one noise realisation per SNR); tilt 30°, lmax 20,
  SNR 200 ≥ 0.85;
* the coverage of the constrained real components at SNR 50, tilt 0 and 30°, lmax 10 and 20,
  over 4 seeds, beside the fixed-degree rule; goal: 60–78% within 1σ and ≥ 90% within 2σ.
"""
from __future__ import annotations

import math
import sys

import numpy as np
from scipy.special import sph_harm_y

from workers.emission import HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.inversion import invert_regularized, response_kernel
from workers.inversion.regularized import default_fit_lmax
from workers.noise import add_noise, brightest_pixel_sigma
from workers.spectrogram import synthesize_catalog
from workers.transmitters import cities


def truth(tx, lmax):
    return np.array([np.sum(tx.power * np.conj(sph_harm_y(l, m, np.pi / 2 - tx.lat, tx.lon)))
                     for l in range(lmax + 1) for m in range(-l, l + 1)])


def lm(lmax):
    l = np.concatenate([[ll] * (2 * ll + 1) for ll in range(lmax + 1)])
    return l, np.concatenate([np.arange(-ll, ll + 1) for ll in range(lmax + 1)])


def visible(lmax, tilt):
    l, m = lm(lmax)
    v = ~((m == 0) & (l % 2 == 1)) & (l >= 1) & (m >= 0)
    return v & ((l + m) % 2 == 0) if tilt == 0 else v


def corr(a, t, sel, lmax):
    _, m = lm(lmax)
    w = np.where(m == 0, 1.0, 2.0)[sel]
    a, t = a[sel], t[sel]
    return float(np.sum(w * (a * np.conj(t)).real) / np.sqrt(np.sum(w * abs(a) ** 2) * np.sum(w * abs(t) ** 2)))


def fixed_rule(lmax):
    """The previous session's internal degree, ⌈2.4·lmax⌉ ≤ 48 (the in-run baseline)."""
    return min(math.ceil(2.4 * lmax), 48)


def correlation_rows(tx, model, freqs, tilts, lmaxes, snrs=(5, 20, 50, 200, None), seed=11):
    """{(tilt, lmax): (current, fixed-rule, band-limited correlations per SNR, fitted degrees)}."""
    out = {}
    for tilt in tilts:
        planet = Planet(tilt=math.radians(tilt))
        times = TimeGrid.rotations(planet.period, 1200)
        clean = synthesize_catalog(tx, model, planet, times, freqs)
        K = response_kernel(default_fit_lmax(max(lmaxes), times, freqs, planet), planet, model, freqs)
        for lmax in lmaxes:
            T, sel = truth(tx, lmax), visible(lmax, tilt)
            new, fixed, old, fls = [], [], [], []
            for snr in snrs:
                sig = brightest_pixel_sigma(clean, snr) if snr else None
                d = add_noise(clean, sig, seed) if snr else clean
                r = invert_regularized(d, times, freqs, planet, model, lmax, noise_sigma=sig, kernel=K)
                f = invert_regularized(d, times, freqs, planet, model, lmax, noise_sigma=sig, kernel=K,
                                       fit_lmax=fixed_rule(lmax))
                b = invert_regularized(d, times, freqs, planet, model, lmax, noise_sigma=sig, kernel=K,
                                       fit_lmax=lmax, noise_scale="known")
                new.append(corr(r.alm, T, sel, lmax))
                fixed.append(corr(f.alm, T, sel, lmax))
                old.append(corr(b.alm, T, sel, lmax))
                fls.append(r.info["fit_lmax"])
            out[tilt, lmax] = new, fixed, old, fls
    return out


def non_decreasing(c, slack=0.005):
    return all(b >= a - slack for a, b in zip(c, c[1:]))


def coverage(tx, model, freqs, tilt, lmax, seeds, snr=50, fit_lmax=None):
    """|z| of the constrained real components (Re and Im of m > 0, a_l0) over ``seeds``."""
    planet = Planet(tilt=math.radians(tilt))
    times = TimeGrid.rotations(planet.period, 1200)
    clean = synthesize_catalog(tx, model, planet, times, freqs)
    T = truth(tx, lmax)
    K = response_kernel(fit_lmax or default_fit_lmax(lmax, times, freqs, planet), planet, model, freqs)
    sig = brightest_pixel_sigma(clean, snr)
    _, m = lm(lmax)
    z = []
    for seed in seeds:
        r = invert_regularized(add_noise(clean, sig, seed), times, freqs, planet, model, lmax,
                               noise_sigma=sig, kernel=K, fit_lmax=fit_lmax)
        c = r.constrained & (m >= 0)
        s = np.where(m == 0, r.alm_sigma, r.alm_sigma / np.sqrt(2))  # σ of each real component
        z += [((r.alm - T).real / s)[c], ((r.alm - T).imag / s)[c & (m > 0)]]
    return np.abs(np.concatenate(z))


def main(quick=False):
    tx, model = cities(), HorizonBeam()
    freqs = FrequencyGrid.symmetric(2e-6, 600)
    rows = correlation_rows(tx, model, freqs, (30,) if quick else (0, 20, 30), (10,) if quick else (10, 20))
    ok = True
    for (tilt, lmax), (new, fixed, old, fls) in rows.items():
        mono = non_decreasing(new)
        ok &= mono
        print(f"tilt {tilt:2d}, lmax {lmax}: SNR 5/20/50/200/noise-free {' '.join(f'{c:.3f}' for c in new)} "
              f"(internal degree {'/'.join(map(str, fls))}); non-decreasing (0.005 slack): {mono} "
              f"[fixed {fixed_rule(lmax)}: {' '.join(f'{c:.3f}' for c in fixed)} "
              f"{non_decreasing(fixed)}; band-limited: {' '.join(f'{c:.3f}' for c in old)}]", flush=True)
    if (30, 20) in rows:
        print(f"tilt 30, lmax 20, SNR 200: {rows[30, 20][0][3]:.3f} (goal >= 0.85)")
    print(f"never falls as SNR rises, all rows: {ok}")
    seeds = range(2) if quick else range(4)
    for tilt in (0, 30):
        for lmax in ((10,) if quick else (10, 20)):
            z = coverage(tx, model, freqs, tilt, lmax, seeds)
            zf = coverage(tx, model, freqs, tilt, lmax, seeds, fit_lmax=fixed_rule(lmax))
            print(f"coverage, tilt {tilt}, SNR 50, lmax {lmax}, {len(seeds)} seeds: {100 * np.mean(z < 1):.1f}% within "
                  f"1 sigma, {100 * np.mean(z < 2):.1f}% within 2 sigma (goal 60-78%, >= 90%), {z.size} components "
                  f"[fixed {fixed_rule(lmax)}: {100 * np.mean(zf < 1):.1f}% / {100 * np.mean(zf < 2):.1f}%]",
                  flush=True)


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
