r"""Map-quality metrics of one trade-study grid point, and the algebra that lets a study reuse
its noise-free forward products.

Everything here is a pure numpy kernel: no store, no Dask, no plotting. Units: maps in
power per steradian (the campaign's power units sr⁻¹), angles in radians, σ in the same
units as the quantity it belongs to.

Metrics (:func:`point_metrics`)
-------------------------------
``snr_peak``
    Brightest-pixel SNR of the *stacked* data: max over observed pixels of
    S_kj / σ_k with S the noise-free phase-folded stack and σ_k = σ/√n_k the stack noise of a
    phase bin holding n_k rows of per-pixel noise σ. It is the paper's brightest-pixel SNR
    (Sec. 4) after co-adding; it is deterministic (the same for every noise replicate).
``map_snr``
    (I_max − Ī)/σ_I at the brightest pixel of the recovered map, with Ī its area mean and
    σ_I the posterior σ there.
``map_correlation``
    Area-weighted Pearson correlation of the recovered map with the catalogue truth, both
    made from the modes the *geometry* constrains (the constrained set of the noise-free
    inversion, e.g. all but m = 0, odd l at a tilt) with l ≥ 1 (the mean removed). By
    Parseval it equals the mode-space correlation Re Σ w a t* / √(Σ w|a|² Σ w|t|²)
    (w = 1 for m = 0, 2 for m > 0; :func:`workers.inversion.mode_correlation`), which is
    how it is computed: exactly, with no grid. (The study once reported both as
    ``mode_correlation`` and ``map_correlation``; they agreed to 1e-7 in every row.) A mode
    the noise leaves unconstrained keeps its posterior mean ≈ 0 and lowers the
    correlation; a mode no geometry can see is excluded — so a site that sees two thirds of
    the planet's longitudes can score 0.999 on the third it leaves out of the sum.
``full_map_correlation``
    The same correlation over *every* mode 1 ≤ l ≤ lmax: the whole recovered map against the
    whole truth map (the campaign map's ``truth_full_map_correlation``,
    :func:`mission.maps.report.score_lines`). Longitudes never seen hold the prior's ≈ 0 and
    count against it, so it does not reward partial coverage: the ground example at one site
    (68 % phase coverage) scores 0.671 where ``map_correlation`` says 0.9994 (issue 28). The
    trade study's default quality.
``peaks_recovered``
    Fraction of the ``top_n`` true population centres recovered within the map's
    resolution (:func:`peak_recovery`).
``median_sigma``
    Area-weighted median of the posterior σ map.

Population centres and their recovery
-------------------------------------
The true centres are the ``top_n`` brightest local maxima of the truth map band-limited to
the inversion's lmax (all modes, l ≤ lmax: the centres the map could at best show), that
exceed the truth map's area mean. A centre counts as recovered when the recovered map has
a *significant* local maximum — one that exceeds the recovered map's area mean by more than
``significance`` posterior σ at that pixel — within ``radius`` great-circle distance of it
(default 180°/lmax, the half-wavelength of the highest degree). A noisy map has local
maxima everywhere; the significance cut keeps noise wiggles from counting. When the
observer lies in the planet's equatorial plane (sub-observer latitude 0, e.g. tilt 0) the
two equal-Doppler limb points are mirror images in the equator, so the map is only defined
up to that mirror (odd l + m unconstrained): a significant maximum within ``radius`` of the
mirrored position (−lat, lon) also counts.

Reusing the forward products (:func:`noisy_normal_equations`)
-------------------------------------------------------------
Data of a grid point are d = s + n: the noise-free stack s (shared by every point with the
same forward inputs) plus the stacked noise n. With row weights W = diag(n_k)/σ² the normal
equations are linear in d, so from the cached H₁ = AᵀW₁A, r₁ = AᵀW₁s, q₁ = sᵀW₁s (W₁ = diag(n_k))

.. math:: H = H_1/σ², \quad r = (r_1 + A^T W_1 n)/σ², \quad
          d^T W d = (q_1 + 2 s^T W_1 n + n^T W_1 n)/σ²,

and only AᵀW₁n — O(n_t n_chan (lmax+1)²), no new H, no new kernel — is computed per point.
"""
from __future__ import annotations

import math

import numpy as np

from .harmonics import lm_arrays, synthesize_map

__all__ = ["adjoint_rows", "noisy_normal_equations", "stack_snr", "metric_grid", "area_mean",
           "area_median", "local_maxima", "top_peaks", "angular_distance", "peak_recovery",
           "map_snr", "gaussian_window", "smoothed", "point_metrics", "replicate_stats", "min_value_for_quality",
           "bracket_for_quality", "METRICS"]

#: metric names returned by :func:`point_metrics`, in table order
METRICS = ("snr_peak", "map_snr", "map_correlation", "full_map_correlation", "peaks_recovered", "median_sigma")


# --- normal equations of signal + noise ------------------------------------------------------

def adjoint_rows(kernel, times, row_weight, data) -> np.ndarray:
    """AᵀW d for row weights W = diag(w_k) — the right-hand side of
    :meth:`workers.inversion.NormalEquations.add_block` without building H.

    Parameters
    ----------
    kernel : workers.inversion.ResponseKernel
    times : workers.grids.TimeGrid
        The data's time bins (n_t of them).
    row_weight : ndarray, shape (n_t,)
        w_k ≥ 0 [power⁻²]; rows with w_k = 0 are ignored (their data may be NaN).
    data : ndarray, shape (n_t, kernel.freqs.n)
        [power units].

    Returns
    -------
    ndarray, shape ((lmax+1)²,)
        Σ_k w_k A_kᵀ d_k in the real parametrisation (:mod:`workers.inversion.kernels`):
        A_k = K_R diag(c_R(t_k)) + K_I diag(c_I(t_k)).
    """
    from .inversion.kernels import _column_factors, _kernel_pos

    w = np.asarray(row_weight, float)
    d = np.asarray(data, float)
    if d.shape != (times.n, kernel.freqs.n) or w.shape != (times.n,):
        raise ValueError(f"data: expected shape {(times.n, kernel.freqs.n)} and row_weight ({times.n},), "
                         f"got {d.shape} and {w.shape}")
    d = np.where(w[:, None] > 0, d, 0.0)
    cR, cI = _column_factors(kernel.lmax, times, kernel.period)
    KR, KI = _kernel_pos(kernel)
    return ((w[:, None] * cR) * (d @ KR)).sum(0) + ((w[:, None] * cI) * (d @ KI)).sum(0)


def noisy_normal_equations(ne_signal, signal, noise, times, kernel, row_weight, sigma, *, known: bool = True):
    """Normal equations of d = signal + noise with W = diag(row_weight)/σ², from the cached
    noise-free ones (module notes).

    Parameters
    ----------
    ne_signal : workers.inversion.NormalEquations
        Built from ``signal`` with noise σ_k = 1/√row_weight_k on the rows with weight > 0.
    signal, noise : ndarray, shape (n_t, n_chan)
        Noise-free stack and stacked noise [power units]; rows of zero weight are ignored.
    row_weight : ndarray, shape (n_t,)
        Rows per phase bin n_k (≥ 0).
    sigma : float
        Per-pixel noise σ of one block row [power units], > 0.
    known : bool
        True: σ is the noise (``noise_known``). False: σ sets the relative weights and the
        evidence fits the noise scale — robust when the band-limited model's truncation
        error exceeds the radiometer noise (high SNR).

    Returns
    -------
    workers.inversion.NormalEquations
        Equal (to rounding) to ``NormalEquations.add_block`` of ``signal + noise`` with
        σ_k = σ/√n_k (and ``noise_known = known``).
    """
    from .inversion import NormalEquations

    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma: must be a finite noise σ > 0 [power units], got {sigma!r}")
    w = np.asarray(row_weight, float)
    good = w > 0
    s = np.where(good[:, None], signal, 0.0)
    n = np.where(good[:, None], noise, 0.0)
    inv = 1.0 / (sigma * sigma)
    rhs = (ne_signal.rhs + adjoint_rows(kernel, times, w, n)) * inv
    dwd = (ne_signal.dWd + float(np.sum(w[:, None] * (2.0 * s * n + n * n)))) * inv
    # H = H₁/σ²: the noise-free equations' shared eigen-decompositions serve it, scaled
    return NormalEquations(ne_signal.lmax, ne_signal.H * inv, rhs, dwd, ne_signal.n_data, bool(known), False,
                           ne_signal.eigen, ne_signal.eigen_scale * inv)


# --- data-space SNR ----------------------------------------------------------------------------

def stack_snr(signal, row_weight, sigma) -> float:
    """Brightest-pixel SNR of a stack: max_kj S_kj √n_k / σ over rows with n_k > 0.

    Parameters
    ----------
    signal : ndarray, shape (n_t, n_chan)
        Noise-free phase-folded stack [power units].
    row_weight : ndarray, shape (n_t,)
        Rows co-added per phase bin n_k.
    sigma : float
        Per-pixel σ of one row [power units] (> 0).
    """
    w = np.asarray(row_weight, float)
    good = w > 0
    if not good.any():
        return float("nan")
    return float(np.max(np.asarray(signal, float)[good] * np.sqrt(w[good])[:, None]) / sigma)


# --- maps on a grid ------------------------------------------------------------------------

def metric_grid(lmax: int, n_lat: int | None = None):
    """Cell-centre grid (lat (n_lat,), lon (2 n_lat,)) [rad]; default n_lat = max(36, 6 lmax)."""
    n_lat = int(n_lat) if n_lat is not None else max(36, 6 * int(lmax))
    lat = -math.pi / 2 + math.pi * (np.arange(n_lat) + 0.5) / n_lat
    lon = -math.pi + 2 * math.pi * (np.arange(2 * n_lat) + 0.5) / (2 * n_lat)
    return lat, lon


def _area_weights(lat, shape):
    return np.broadcast_to(np.cos(np.asarray(lat, float))[:, None], shape)


def area_mean(values, lat) -> float:
    """cos(lat)-weighted mean of a (n_lat, n_lon) map."""
    v = np.asarray(values, float)
    return float(np.average(v, weights=_area_weights(lat, v.shape)))


def area_median(values, lat) -> float:
    """cos(lat)-weighted median of a (n_lat, n_lon) map (the value splitting the area in half)."""
    v = np.asarray(values, float).ravel()
    w = np.asarray(_area_weights(lat, np.shape(values)), float).ravel()
    order = np.argsort(v)
    cw = np.cumsum(w[order])
    return float(v[order][np.searchsorted(cw, 0.5 * cw[-1])])


def local_maxima(values) -> np.ndarray:
    """Boolean mask of pixels ≥ all 8 neighbours (and > at least one) of a (n_lat, n_lon) map.

    Longitude wraps; the first and last latitude rows compare with the rows that exist.
    """
    v = np.asarray(values, float)
    lo = np.pad(v, ((1, 1), (0, 0)), constant_values=-np.inf)  # missing rows never beat v ...
    hi = np.pad(v, ((1, 1), (0, 0)), constant_values=np.inf)  # ... nor count as lower than v
    ge = np.ones(v.shape, bool)
    gt = np.zeros(v.shape, bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == 0 and dj == 0:
                continue
            rows = slice(1 + di, 1 + di + v.shape[0])
            ge &= v >= np.roll(lo, -dj, axis=1)[rows]
            gt |= v > np.roll(hi, -dj, axis=1)[rows]
    return ge & gt


def top_peaks(values, lat, lon, n: int = 10):
    """(lat, lon, value) of the ``n`` brightest local maxima above the area mean [rad].

    Fewer than ``n`` are returned when the map has fewer such maxima.
    """
    v = np.asarray(values, float)
    mask = local_maxima(v) & (v > area_mean(v, lat))
    i, j = np.nonzero(mask)
    order = np.argsort(v[i, j])[::-1][:int(n)]
    i, j = i[order], j[order]
    return np.asarray(lat)[i], np.asarray(lon)[j], v[i, j]


def angular_distance(lat1, lon1, lat2, lon2):
    """Great-circle distance [rad] by the Vincenty formula (stable at all separations).

    Inputs in radians, broadcast together.
    """
    dlon = np.asarray(lon2, float) - np.asarray(lon1, float)
    s1, c1 = np.sin(lat1), np.cos(lat1)
    s2, c2 = np.sin(lat2), np.cos(lat2)
    num = np.hypot(c2 * np.sin(dlon), c1 * s2 - s1 * c2 * np.cos(dlon))
    return np.arctan2(num, s1 * s2 + c1 * c2 * np.cos(dlon))


def peak_recovery(recovered, sigma, peaks_lat, peaks_lon, lat, lon, radius: float, *,
                  mirror: bool = False, significance: float = 2.0) -> float:
    """Fraction of true centres with a significant recovered local maximum within ``radius``.

    Parameters
    ----------
    recovered, sigma : ndarray, shape (n_lat, n_lon)
        Recovered map and its posterior σ [power sr⁻¹].
    peaks_lat, peaks_lon : ndarray, shape (n_peaks,)
        True centres [rad] (:func:`top_peaks` of the band-limited truth).
    lat, lon : ndarray
        Grid [rad].
    radius : float
        Match radius [rad] (module notes: 180°/lmax by default in :func:`point_metrics`).
    mirror : bool
        Also accept a maximum near (−lat, lon): the north–south ambiguity of an observer in
        the equatorial plane.
    significance : float
        A recovered maximum must exceed the area mean by this many σ.

    Returns
    -------
    float
        In [0, 1]; NaN when there are no true centres.
    """
    rec = np.asarray(recovered, float)
    sig = np.asarray(sigma, float)
    if len(peaks_lat) == 0:
        return float("nan")
    cand = local_maxima(rec) & (rec - area_mean(rec, lat) > significance * sig)
    i, j = np.nonzero(cand)
    if i.size == 0:
        return 0.0
    clat, clon = np.asarray(lat)[i], np.asarray(lon)[j]
    plat, plon = np.asarray(peaks_lat, float)[:, None], np.asarray(peaks_lon, float)[:, None]
    hit = np.any(angular_distance(plat, plon, clat[None], clon[None]) <= radius, axis=1)
    if mirror:
        hit |= np.any(angular_distance(-plat, plon, clat[None], clon[None]) <= radius, axis=1)
    return float(np.mean(hit))


def map_snr(recovered, sigma, lat) -> float:
    """(I_max − Ī)/σ at the brightest recovered pixel (Ī: area mean)."""
    rec = np.asarray(recovered, float)
    k = np.unravel_index(np.argmax(rec), rec.shape)
    s = float(np.asarray(sigma, float)[k])
    return float((rec[k] - area_mean(rec, lat)) / s) if s > 0 else float("nan")


def gaussian_window(lmax: int, fwhm: float) -> np.ndarray:
    """Harmonic Gaussian beam b_l = exp(−l(l+1) s²/2), s = fwhm/√(8 ln 2), for every packed mode.

    ``fwhm`` [rad]. Smoothing a map is a_lm → b_l a_lm (the real-slot covariance → b b^T ∘ C).
    """
    l, _ = lm_arrays(lmax)
    s = float(fwhm) / math.sqrt(8 * math.log(2))
    return np.exp(-0.5 * l * (l + 1.0) * s * s)


def smoothed(result, window):
    """``result`` with its map smoothed by the per-mode ``window`` (mean and covariance)."""
    import dataclasses

    w = np.asarray(window, float)
    cov = None if result.covariance is None else result.covariance * w[:, None] * w[None, :]
    return dataclasses.replace(result, alm=result.alm * w, alm_sigma=result.alm_sigma * w, covariance=cov)


def point_metrics(result, truth, *, signal, row_weight, sigma, modes=None, top_n: int = 10,
                  radius: float | None = None, mirror: bool = False, significance: float = 2.0,
                  n_lat: int | None = None) -> dict:
    """Every metric of one grid point (module notes), as a dict of floats keyed by :data:`METRICS`.

    Parameters
    ----------
    result : workers.inversion.InversionResult
        Regularized inversion of the noisy stack (with its posterior covariance).
    truth : ndarray, complex, shape ((lmax+1)²,)
        Catalogue truth a_lm (:func:`workers.inversion.truth_alm`).
    signal, row_weight, sigma
        As in :func:`stack_snr`.
    modes : ndarray of bool, shape ((lmax+1)²,), optional
        The modes the geometry constrains (the noise-free inversion's constrained set); the
        correlations are taken over them. Default: ``result.constrained`` (which shrinks with
        the SNR, so that few, low modes can correlate well at very low SNR).
    top_n, radius, mirror, significance
        As in :func:`peak_recovery`; ``radius`` [rad] defaults to π/lmax.
    n_lat : int, optional
        Metric grid (:func:`metric_grid`).

    Returns
    -------
    dict
        Also ``n_constrained`` (number of constrained packed modes) and ``n_peaks`` (true
        centres found in the truth map, ≤ ``top_n``).

    Notes
    -----
    Peaks are found on both maps smoothed by the Gaussian window of FWHM = ``radius``
    (:func:`gaussian_window`): a sharply band-limited map rings (Gibbs), and its ringing
    maxima are neither population centres nor features a map at this resolution can be
    asked to recover. The significance uses the smoothed map's own posterior σ.
    """
    from .inversion import mode_correlation

    lmax = result.lmax
    modes = result.constrained if modes is None else np.asarray(modes, bool)
    lat, lon = metric_grid(lmax, n_lat)
    rad = math.pi / lmax if radius is None else float(radius)
    rec = result.map(lat, lon)
    sig = result.map_sigma(lat, lon)
    win = gaussian_window(lmax, rad)
    smooth = smoothed(result, win)
    t_map = synthesize_map(np.asarray(truth) * win, lmax, lat, lon).real
    plat, plon, _ = top_peaks(t_map, lat, lon, top_n)
    return {
        "snr_peak": stack_snr(signal, row_weight, sigma),
        "map_snr": map_snr(rec, sig, lat),
        "map_correlation": mode_correlation(result.alm, truth, modes, lmax=lmax, l_min=1),  # = map space (Parseval)
        "full_map_correlation": mode_correlation(np.where(np.isfinite(result.alm), result.alm, 0), truth, None,
                                                 lmax=lmax, l_min=1),
        "peaks_recovered": peak_recovery(smooth.map(lat, lon), smooth.map_sigma(lat, lon), plat, plon, lat, lon, rad,
                                         mirror=mirror, significance=significance),
        "median_sigma": area_median(sig, lat),
        "n_constrained": int(np.count_nonzero(result.constrained)),
        "n_peaks": int(len(plat)),
    }


# --- aggregation over replicates and axes --------------------------------------------------------

def replicate_stats(values, axis: int = -1):
    """(mean, spread, n) over ``axis`` ignoring NaN (not-yet-computed replicates).

    The spread is the sample standard deviation (ddof = 1); NaN with fewer than two values.
    """
    v = np.asarray(values, float)
    n = np.sum(np.isfinite(v), axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        tot = np.nansum(v, axis=axis)
        mean = np.where(n > 0, tot / np.maximum(n, 1), np.nan)
        dev = np.nansum((v - np.expand_dims(mean, axis)) ** 2, axis=axis)
        std = np.where(n > 1, np.sqrt(dev / np.maximum(n - 1, 1)), np.nan)
    return mean, std, n


def min_value_for_quality(x, quality, threshold: float, *, log: bool = True) -> float:
    """Smallest x at which ``quality`` reaches ``threshold`` (linear interpolation in log x).

    Parameters
    ----------
    x : array_like, shape (n,)
        Increasing axis values (e.g. EIRP [W]), > 0 when ``log``.
    quality : array_like, shape (n,)
        Quality at each x (NaN: unknown, skipped).
    threshold : float

    Returns
    -------
    float
        x[0] if the first finite point already passes; the interpolated first upward
        crossing otherwise; NaN if the threshold is never reached.
    """
    return bracket_for_quality(x, quality, threshold, log=log)[0]


def bracket_for_quality(x, quality, threshold: float, *, log: bool = True):
    """Where ``quality`` first reaches ``threshold`` along x, and how well the grid pins it.

    Parameters as :func:`min_value_for_quality` (x need not be sorted; NaN quality skipped).

    Returns
    -------
    (value, kind, lo, hi)
        ``kind`` is ``"at_most"`` (met at the lowest finite grid value: value = x_lo, the true
        requirement is ≤ it), ``"interpolated"`` (value between the grid points lo and hi,
        linear in log x), ``"more_than"`` (not met on the grid: value NaN, the requirement
        is > x_hi, the largest finite grid value) or ``"unknown"`` (no finite quality).
        ``lo`` is the index (into the *input* x) of the last grid point below the threshold,
        ``hi`` of the first one at or above it (None when there is none).
    """
    x = np.asarray(x, float)
    q = np.asarray(quality, float)
    idx = np.flatnonzero(np.isfinite(q))
    if idx.size == 0:
        return float("nan"), "unknown", None, None
    idx = idx[np.argsort(x[idx])]
    xs, qs = x[idx], q[idx]
    above = qs >= threshold
    if not above.any():
        return float("nan"), "more_than", int(idx[-1]), None
    k = int(np.argmax(above))
    if k == 0:
        return float(xs[0]), "at_most", None, int(idx[0])
    xa, xb = (np.log(xs[k - 1]), np.log(xs[k])) if log else (xs[k - 1], xs[k])
    f = (threshold - qs[k - 1]) / (qs[k] - qs[k - 1])
    v = xa + f * (xb - xa)
    return float(np.exp(v) if log else v), "interpolated", int(idx[k - 1]), int(idx[k])
