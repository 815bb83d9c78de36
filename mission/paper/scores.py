"""Scores and facts of the paper's simulations (pure): reconstruction accuracy and what the spectrograms show.

* :func:`accuracy_rows` — correlation of each reconstruction (Fig. 7: analytic recipe, paper
  Eqs. 13–16; Figs. 8a, 8b: regularized) with the catalogue truth, over the mode sets
  :func:`mode_masks` defines (l + m even: what tilt 0 can see; l + m odd, m ≠ 0: what the
  tilted axis adds).
* :func:`simulation_facts` — numbers read off the simulated Fig. 3 spectrogram: the outermost
  channel with signal (it contains B), the brightest pixel and its cities, the noise σ of
  Fig. 6 (paper Sec. 4), and the per-pixel contrast of the Fig. 6 power spectrum.
"""
from __future__ import annotations

import math

import numpy as np

from .config import PaperConfig
from .simulate import Products

__all__ = ["accuracy_rows", "mode_masks", "simulation_facts"]


def mode_masks(lmax: int) -> dict:
    """Boolean masks over the packed (l, m): ``even`` (l + m even), ``odd_m`` (l + m odd, m ≠ 0), ``all``."""
    from workers.harmonics import lm_arrays

    l, m = lm_arrays(lmax)
    return {"even": (l + m) % 2 == 0, "odd_m": ((l + m) % 2 == 1) & (m != 0),
            "all": np.ones(l.size, bool)}


def _metrics(result, truth, mask, lmax, grid):
    from workers.inversion import map_correlation, mode_correlation, mode_errors

    alm = np.where(np.isfinite(result.alm), result.alm, 0.0)
    n = int(np.count_nonzero(mask & np.isfinite(result.alm)))
    everything = np.ones(mask.size, bool)
    return {
        "mode_correlation": mode_correlation(result.alm, truth, mask, lmax=lmax, l_min=1),
        "map_correlation": map_correlation(result.alm, truth, mask, lmax=lmax, n_lat=grid[0], n_lon=grid[1]),
        "rms_rel_error": mode_errors(result.alm, truth, mask, lmax=lmax)["rms_rel"],
        "n_modes": n,
        "full_map_correlation": map_correlation(alm, truth, everything, lmax=lmax, n_lat=grid[0], n_lon=grid[1]),
    }


def accuracy_rows(products: Products, config: PaperConfig) -> list[dict]:
    """Correlations of each reconstruction with the catalogue truth (pure).

    Each row: ``key``, ``figure``, ``data``, ``method``, ``modes`` (the mode set scored) and
    the metrics ``mode_correlation`` (Σ a t*/√(Σ|a|²Σ|t|²) over the set, l ≥ 1),
    ``map_correlation`` (area-weighted Pearson of the maps made from the set),
    ``rms_rel_error``, ``n_modes`` and ``full_map_correlation`` (the recovered map, all of its
    finite modes, against the *full* truth map l ≤ lmax: what a reader sees in the figure).
    """
    lmax, grid = config.lmax, config.map_grid
    masks = mode_masks(lmax)
    r = products.results
    snr = f"SNR {config.snr:g}"
    tilt = f"tilt {config.tilt_deg:g}°"
    cases = [
        ("fig7_analytic_even", "Fig. 7", f"tilt 0, {snr}", "analytic (paper Eqs. 13–16)", "l+m even",
         r["analytic_noisy"], masks["even"]),
        ("fig8a_regularized_even", "Fig. 8a", f"tilt 0, {snr}", "regularized", "l+m even",
         r["regularized_noisy"], masks["even"]),
        ("fig8a_regularized_constrained", "Fig. 8a", f"tilt 0, {snr}", "regularized",
         "modes it constrains", r["regularized_noisy"], r["regularized_noisy"].constrained),
        ("ref_analytic_clean_even", "reference", "tilt 0, noise-free", "analytic", "l+m even",
         r["analytic_clean"], masks["even"]),
        ("fig8b_tilt_odd", "Fig. 8b", f"{tilt}, {snr}", "regularized", "l+m odd, m ≠ 0",
         r["regularized_tilt_noisy"], masks["odd_m"]),
        ("fig8b_tilt_odd_constrained", "Fig. 8b", f"{tilt}, {snr}", "regularized",
         "l+m odd, m ≠ 0, constrained", r["regularized_tilt_noisy"],
         masks["odd_m"] & r["regularized_tilt_noisy"].constrained),
        ("fig8b_tilt_even", "Fig. 8b", f"{tilt}, {snr}", "regularized", "l+m even",
         r["regularized_tilt_noisy"], masks["even"]),
        ("ref_tilt_clean_odd", "reference", f"{tilt}, noise-free", "regularized", "l+m odd, m ≠ 0",
         r["regularized_tilt_clean"], masks["odd_m"]),
    ]
    rows = []
    for key, fig, data, method, modes, res, mask in cases:
        row = {"key": key, "figure": fig, "data": data, "method": method, "modes": modes}
        row.update(_metrics(res, products.truth, np.asarray(mask, bool), lmax, grid))
        row["n_constrained_total"] = int(np.count_nonzero(res.constrained))
        rows.append(row)
    return rows


def _spectrum_contrast(products: Products, harmonics=(1, 5, 20)) -> dict:
    """Median |P̃_m|² of the noise-free signal over the populated band (0.8e-6 < |u| < B) divided by
    the noisy spectrum's median where there is no signal (|u| < 0.5e-6): the per-pixel contrast of Fig. 6 right."""
    u = np.abs(products.freqs.centers)
    band = (u > 0.8e-6) & (u < products.planet.doppler_span)
    empty = u < 0.5e-6
    out = {}
    for m in harmonics:
        if m < products.spectrum.shape[0] and band.any() and empty.any():
            out[f"m{m}"] = float(np.median(products.spectrum[m, band]) / np.median(products.spectrum_noisy[m, empty]))
    return out


def simulation_facts(products: Products, config: PaperConfig, n_top: int = 3) -> dict:
    """Numbers read off the simulated spectrograms (pure): band edge, brightest pixel, σ.

    Returns
    -------
    dict
        ``grid`` (pixels, bin widths), ``observed_max_offset`` (centre of the outermost
        channel with signal) and its channel edges, ``doppler_span`` B, ``brightest_pixel``
        (value [population], time [h], offset, |latitude| = acos(|u|/B), the limb longitude
        and the cities contributing most), ``noise_sigma`` and ``noise_sigma_tilt``.
    """
    from workers.spectrogram import pixel_deposits

    p, times, freqs, planet = products.signal, products.times, products.freqs, products.planet
    b = planet.doppler_span
    nz = np.flatnonzero((p.max(axis=0) > 0) & (freqs.centers > 0))
    j_out = int(nz[np.argmax(freqs.centers[nz])])
    k, j = np.unravel_index(int(np.argmax(p)), p.shape)
    t_h = float(times.centers[k]) / 3600.0
    u = float(freqs.centers[j])
    lat = math.degrees(math.acos(min(1.0, abs(u) / b)))
    # limb longitude: rising limb at −90° − Ωt (u > 0), setting limb at +90° − Ωt (u < 0)
    lon = math.degrees(-math.copysign(math.pi / 2, u) - planet.omega * times.centers[k])
    lon = (lon + 180.0) % 360.0 - 180.0
    tx = products.tx
    src, flat, w = pixel_deposits(tx.lat, tx.lon, tx.power, products.model, planet, times, freqs)
    sel = flat == k * freqs.n + j
    contrib = np.bincount(src[sel], w[sel], minlength=len(tx))
    top = np.argsort(-contrib)[:n_top]
    names = tx.names or tuple(str(i) for i in range(len(tx)))
    return {
        "grid": {"n_times": times.n, "n_channels": freqs.n, "time_bin_s": times.step,
                 "channel_width": freqs.step, "half_span": config.half_span},
        "doppler_span": b,
        "observed_max_offset": float(freqs.centers[j_out]),
        "observed_max_channel": [float(freqs.edges[j_out]), float(freqs.edges[j_out + 1])],
        "brightest_pixel": {
            "value": float(p[k, j]), "time_h": t_h, "offset": u, "abs_latitude_deg": lat,
            "limb_longitude_deg": lon,
            "top_cities": [{"name": names[i], "lat_deg": math.degrees(tx.lat[i]),
                            "lon_deg": math.degrees(tx.lon[i]), "share": float(contrib[i] / p[k, j])}
                           for i in top if contrib[i] > 0]},
        "spectrum_signal_to_noise": _spectrum_contrast(products),
        "noise_sigma": products.sigma,
        "noise_sigma_tilt": products.sigma_tilt,
        "snr": config.snr,
    }
