"""Accuracy metrics of a recovered map against catalogue truth, on the constrained modes only.

The truth coefficients come straight from the catalogue, a_lm = Σ_i p_i conj(Y_lm(n_i))
(:func:`workers.harmonics.alm_from_sources`), never through the forward model. Every metric
is restricted to the modes the configuration constrains (``result.constrained``), because
the others are unobservable (odd l + m at θ = 0, odd zonal modes at any tilt).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..harmonics import alm_from_sources, lm_arrays, synthesize_map

__all__ = ["truth_alm", "mode_correlation", "map_correlation", "mode_errors", "MapScore", "score"]


def truth_alm(tx, lmax: int) -> np.ndarray:
    """Truth a_lm of a :class:`~workers.transmitters.Transmitters` catalogue (packed, complex)."""
    return alm_from_sources(tx.lat, tx.lon, tx.power, lmax)


def _mask(alm, truth, mask, lmax, l_min):
    alm, truth = np.asarray(alm, complex), np.asarray(truth, complex)
    if alm.shape != truth.shape:
        raise ValueError(f"alm: shape {alm.shape} differs from truth {truth.shape}")
    l, m = lm_arrays(lmax)
    sel = (l >= l_min) & np.isfinite(alm)
    if mask is not None:
        sel &= np.asarray(mask, bool)
    return alm, truth, sel, l, m


def mode_correlation(alm, truth, mask=None, *, lmax: int, l_min: int = 0) -> float:
    """Correlation Re Σ a t* / √(Σ|a|² Σ|t|²) over modes in ``mask`` (m ≥ 0, l ≥ l_min).

    Counts each ±m pair once (m ≥ 0 only), so it equals the map-space correlation of the two
    real maps restricted to those modes (Parseval) when l_min = 1 removes the mean.
    """
    alm, truth, sel, l, m = _mask(alm, truth, mask, lmax, l_min)
    w = np.where(m == 0, 1.0, 2.0)  # weight m > 0 twice: it stands for ±m
    sel &= m >= 0
    a, t, w = alm[sel], truth[sel], w[sel]
    den = np.sqrt(np.sum(w * np.abs(a) ** 2) * np.sum(w * np.abs(t) ** 2))
    return float(np.sum(w * (a * np.conj(t)).real) / den) if den > 0 else float("nan")


def map_correlation(alm, truth, mask=None, *, lmax: int, n_lat: int = 90, n_lon: int = 180,
                    l_min: int = 1) -> float:
    """Area-weighted Pearson correlation of the two real maps made from the masked modes.

    Maps are synthesised on an n_lat × n_lon cell-centre grid and weighted by cos(lat).
    """
    alm, truth, sel, _, _ = _mask(alm, truth, mask, lmax, l_min)
    lat = -np.pi / 2 + np.pi * (np.arange(n_lat) + 0.5) / n_lat
    lon = -np.pi + 2 * np.pi * (np.arange(n_lon) + 0.5) / n_lon
    A = synthesize_map(np.where(sel, alm, 0), lmax, lat, lon).real
    T = synthesize_map(np.where(sel, truth, 0), lmax, lat, lon).real
    w = np.broadcast_to(np.cos(lat)[:, None], A.shape)
    A = A - np.average(A, weights=w)
    T = T - np.average(T, weights=w)
    den = np.sqrt(np.average(A * A, weights=w) * np.average(T * T, weights=w))
    return float(np.average(A * T, weights=w) / den) if den > 0 else float("nan")


def mode_errors(alm, truth, mask=None, *, lmax: int) -> dict:
    """Per-mode errors on the masked modes.

    Returns
    -------
    dict
        ``abs`` |a − t| (packed, NaN outside the mask), ``rel`` |a − t| / max|t| over the
        mask, ``max_rel`` and ``rms_rel`` (rms |a − t| / rms |t|).
    """
    alm, truth, sel, _, _ = _mask(alm, truth, mask, lmax, 0)
    err = np.where(sel, np.abs(alm - truth), np.nan)
    if not np.any(sel):  # an empty mode set has no error, not a warning
        return {"abs": err, "rel": err, "max_rel": float("nan"), "rms_rel": float("nan")}
    scale = np.max(np.abs(truth[sel])) if np.any(sel) else np.nan
    rms_t = np.sqrt(np.mean(np.abs(truth[sel]) ** 2)) if np.any(sel) else np.nan
    return {"abs": err, "rel": err / scale, "max_rel": float(np.nanmax(err) / scale),
            "rms_rel": float(np.sqrt(np.nanmean(err ** 2)) / rms_t)}


@dataclass(frozen=True)
class MapScore:
    """Summary of :func:`score`: correlations (mode, map), max/rms relative errors, n modes."""

    mode_correlation: float
    map_correlation: float
    max_rel_error: float
    rms_rel_error: float
    n_modes: int


def score(result, truth, mask=None) -> MapScore:
    """Score an :class:`~.kernels.InversionResult` against truth a_lm on its constrained modes."""
    mask = result.constrained if mask is None else np.asarray(mask, bool) & result.constrained
    e = mode_errors(result.alm, truth, mask, lmax=result.lmax)
    return MapScore(mode_correlation(result.alm, truth, mask, lmax=result.lmax, l_min=1),
                    map_correlation(result.alm, truth, mask, lmax=result.lmax),
                    e["max_rel"], e["rms_rel"], int(np.sum(mask & np.isfinite(result.alm))))
