"""Bin-integrated spectrogram synthesis P(t, Δf) for point transmitters (paper Eq. 5).

The result is, per pixel, the time-bin average of the channel-integrated received power

    power[k, j] = (1/Δt) ∫_{bin k} dt Σ_i p_i g(ξ_i(t)) ∫_{channel j} L(u − u_i(t)) du,

in the units of the source powers p_i (README "Conventions"). Because it is an integral over
each bin rather than a point sample, Σ power·Δt equals the exact visible power-time on any
grid (power conservation), however coarse.

Algorithm
---------
Each transmitter follows the analytic track ξ = A cos χ + C, u = −(RΩ/c) A sin χ with
χ = Ω t + δ + β (:func:`workers.geometry.track`). The beam support ξ_lo ≤ ξ ≤ ξ_hi is
solved for the two visibility arcs in χ (rising: blueshifted, χ < 0; setting: χ > 0), the
arcs are unrolled over the rotations inside the time grid and cut at the time-bin edges.
Only visible pieces are ever evaluated: about 2·(γ/2π)·N_t pieces per source instead of N_t,
so cost is O(N_src·γ N_t / π) plus one ``bincount``. Each piece is subdivided so that the
tone drifts by at most one channel per sub-piece; a monochromatic tone is then deposited by
exact segment overlap (the track is linear within a sub-piece), a Gaussian line by the exact
channel integral of its profile.
The delta-function beam (paper Eq. 10) is integrated exactly: each limb crossing at χ_c
contributes W/(Ω A |sin χ_c|) of power-time at u(χ_c).

In a rotating observer frame (Earth seen from the Moon: ``Planet.frame_rate``) visibility
is unchanged but the Doppler is the range rate, u = (R/c) dξ/dt with the frame's rotation
included, u/(RΩ/c) = −D_s sin χ + D_c cos χ + D₀ (:func:`workers.geometry.track`, to first
order in R/d), and a delta crossing's power-time is W/|dξ/dt| with that true rate.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.special import ndtr

from .emission import DeltaModel
from .geometry import Planet
from .grids import FrequencyGrid, TimeGrid

#: sources processed together; bounds the working memory to a few hundred MB
DEFAULT_CHUNK = 100_000
_MAX_SUB = 64


class Drift:
    """A Doppler factor common to all transmitters: u_obs = (1 + β(t)) u + β(t).

    β(t) (fractional, positive = blueshift) is linearly interpolated between samples
    (``times`` [s], ``beta``); ``max_rate`` bounds |dβ/dt| so the synthesizer can keep every
    tone segment within a channel.

    ``per_bin=True`` (``times`` = the centres of the synthesized TimeGrid's bins) holds β at
    its bin-centre value inside each bin instead: the rows are then what a pipeline writes
    after removing the drift *within* each integration from native-resolution data
    (de-drifting every sub-bin spectrum to the bin centre's β before summing), so a single
    β per row corrects them exactly (issue 13: a 144-s bin of the ground example drifts by up
    to 13.6 channels).
    """

    def __init__(self, times, beta, per_bin: bool = False):
        self.times = np.asarray(times, float)
        self.beta = np.asarray(beta, float)
        self.per_bin = bool(per_bin)
        if self.times.shape != self.beta.shape or self.times.size < 1:
            raise ValueError("drift: times and beta must be equal-length 1-D arrays")
        if self.times.size > 1 and not self.per_bin:
            self.max_rate = float(np.max(np.abs(np.diff(self.beta) / np.diff(self.times))))
        else:
            self.max_rate = 0.0

    def apply(self, t, u):
        beta = np.interp(t, self.times, self.beta)
        return (1.0 + beta) * u + beta

    def shift(self, k, t, u):
        """u in the observer's frame for deposits in time bins ``k`` at times ``t`` [s]."""
        if not self.per_bin:
            return self.apply(t, u)
        beta = self.beta[np.clip(np.asarray(k), 0, self.beta.size - 1)]
        return (1.0 + beta) * u + beta


def _ragged(counts):
    """For ragged expansion: (parent index, position within parent) of every child."""
    counts = np.asarray(counts, np.int64)
    parent = np.repeat(np.arange(counts.size), counts)
    starts = np.cumsum(counts) - counts
    within = np.arange(parent.size) - starts[parent]
    return parent, within


def _deposit_tone(k, ua, ub, w, src, freqs: FrequencyGrid, line_sigma, deposit="overlap"):
    """Channel deposits of tone segments ua→ub in time bins ``k`` with weights ``w``.

    Returns (src, flat, weight) triplets, flat = k·n_chan + j, dropping out-of-band power.
    A monochromatic tone is split by exact overlap of its (linear) segment with the at most
    two channels it touches; a Gaussian line by the exact channel integral of its profile.
    ``deposit="cic"`` instead shares the segment midpoint linearly between the two nearest
    channel centres (second-order accurate input for a later smooth line profile).
    """
    nchan = freqs.n
    outs = []
    if line_sigma > 0:
        um = 0.5 * (ua + ub)
        half = int(math.ceil(6.0 * line_sigma / freqs.step)) + 1
        jm = np.floor((um - freqs.start) / freqs.step).astype(np.int64)
        for dj in range(-half, half + 1):
            j = jm + dj
            lo = freqs.start + j * freqs.step
            frac = ndtr((lo + freqs.step - um) / line_sigma) - ndtr((lo - um) / line_sigma)
            outs.append((j, frac))
    elif deposit == "cic":
        x = (0.5 * (ua + ub) - freqs.start) / freqs.step - 0.5
        j0 = np.floor(x).astype(np.int64)
        f1 = x - j0
        outs = [(j0, 1.0 - f1), (j0 + 1, f1)]
    else:
        ja = np.floor((ua - freqs.start) / freqs.step).astype(np.int64)
        jb = np.floor((ub - freqs.start) / freqs.step).astype(np.int64)
        edge = freqs.start + freqs.step * np.maximum(ja, jb)
        with np.errstate(invalid="ignore", divide="ignore"):
            fa = np.where(ja == jb, 1.0, np.abs(edge - ua) / np.abs(ub - ua))
        outs = [(ja, fa), (jb, 1.0 - fa)]
    S, F, W = [], [], []
    for j, f in outs:
        ok = (j >= 0) & (j < nchan) & (f > 0)
        S.append(src[ok])
        F.append(k[ok] * nchan + j[ok])
        W.append(w[ok] * f[ok])
    return np.concatenate(S), np.concatenate(F), np.concatenate(W)


def _beam_chunk(lat, lon, power, model, planet, times, freqs, phase0, deposit="overlap", drift=None):
    """Triplets (source, flat pixel, weight) for a beam model (horizon or Gaussian)."""
    omega, b = planet.omega, planet.doppler_span
    tr = planet.track(lat)
    A, C, beta = tr.amplitude, tr.offset, tr.beta
    lo, hi = model.support
    parts = []
    # sources on the spin axis (A = 0) sit still at ξ = C, u = 0
    pole = np.flatnonzero((A < 1e-12) & (model.gain(C) > 0))
    if pole.size:
        ps, kk = np.repeat(pole, times.n), np.tile(np.arange(times.n), pole.size)
        zero = np.zeros(kk.size) if tr.doppler_sin is None else tr.doppler(0.0, b, ps)  # a frame's D₀
        u0 = zero if drift is None else drift.shift(kk, times.start + (kk + 0.5) * times.step, zero)
        parts.append(_deposit_tone(kk, u0, u0, (power * model.gain(C))[ps], ps, freqs,
                                   model.line_sigma, deposit))
    # visibility arcs in χ: cos χ ∈ [(lo−C)/A, (hi−C)/A]
    with np.errstate(divide="ignore", invalid="ignore"):
        c_lo, c_hi = (lo - C) / A, (hi - C) / A
    a1 = np.arccos(np.clip(c_hi, -1.0, 1.0))
    a2 = np.arccos(np.clip(c_lo, -1.0, 1.0))
    vis = (A >= 1e-12) & (c_lo <= 1.0) & (c_hi >= -1.0) & (a2 > a1)
    one = np.flatnonzero(vis)
    # arc 0: χ ∈ [−a2, −a1] (rising, blueshift); arc 1: χ ∈ [a1, a2] (setting, redshift)
    src = np.concatenate([one, one])
    chi_s = np.concatenate([-a2[one], a1[one]])
    chi_e = np.concatenate([-a1[one], a2[one]])
    base = (-lon[src] - beta[src] - phase0) / omega
    t_s, t_e = base + chi_s / omega, base + chi_e / omega
    # unroll over the rotations inside the grid
    P = planet.period
    n_min = np.ceil((times.start - t_e) / P)
    cnt = np.maximum(0, np.floor((times.end - t_s) / P) - n_min + 1).astype(np.int64)
    arc, within = _ragged(cnt)
    occ_s = t_s[arc] + (n_min[arc] + within) * P
    ta = np.maximum(occ_s, times.start)
    tb = np.minimum(occ_s + (t_e - t_s)[arc], times.end)
    good = tb > ta
    arc, occ_s, ta, tb = arc[good], occ_s[good], ta[good], tb[good]
    # cut occurrences at time-bin edges
    k0 = np.clip(np.floor((ta - times.start) / times.step).astype(np.int64), 0, times.n - 1)
    k1 = np.clip(np.ceil((tb - times.start) / times.step).astype(np.int64) - 1, k0, times.n - 1)
    occ, within = _ragged(k1 - k0 + 1)
    k = k0[occ] + within
    pa = np.maximum(ta[occ], times.start + k * times.step)
    pb = np.minimum(tb[occ], times.start + (k + 1) * times.step)
    good = pb > pa
    occ, k, pa, pb = occ[good], k[good], pa[good], pb[good]
    s_p = src[arc[occ]]
    Ap = A[s_p]
    chi_a = chi_s[arc[occ]] + omega * (pa - occ_s[occ])
    dchi = omega * (pb - pa)
    # subdivide so a tone drifts <= one channel (or sigma_line/2) per sub-piece
    du_tol = freqs.step if model.line_sigma == 0 else 0.5 * min(freqs.step, model.line_sigma)
    Dp, gam = tr.doppler_rate_bound(s_p)  # |du/dχ| = b D |cos(χ − γ)| (D = A, γ = 0: fixed frame)
    mc = np.minimum(1.0, np.maximum(np.abs(np.cos(chi_a - gam)), np.abs(np.cos(chi_a - gam + dchi))) + dchi)
    nsub = 1 + np.floor(b * Dp * mc * dchi / du_tol)
    if drift is not None:
        nsub = nsub + np.floor(drift.max_rate * (pb - pa) / du_tol)
    if np.isfinite(model.resolution):
        nsub = np.maximum(nsub, 1 + np.floor(Ap * dchi / model.resolution))
    nsub = np.minimum(nsub, _MAX_SUB).astype(np.int64)
    if np.all(nsub == 1):
        piece, h, ca, within = slice(None), dchi, chi_a, 0
    else:
        piece, within = _ragged(nsub)
        h = dchi[piece] / nsub[piece]
        ca = chi_a[piece] + within * h
    s_i = s_p[piece]
    w = power[s_i] * (h / omega) / times.step
    if np.isfinite(model.resolution):
        w = w * model.gain(A[s_i] * np.cos(ca + 0.5 * h) + C[s_i])
    ua, ub = tr.doppler(ca, b, s_i), tr.doppler(ca + h, b, s_i)
    if drift is not None:
        ta = pa[piece] + within * (h / omega)
        kp = k[piece]
        ua, ub = drift.shift(kp, ta, ua), drift.shift(kp, ta + h / omega, ub)
    parts.append(_deposit_tone(k[piece], ua, ub, w, s_i, freqs, model.line_sigma, deposit))
    return tuple(np.concatenate(x) for x in zip(*parts))


def _delta_chunk(lat, lon, power, model, planet, times, freqs, phase0, deposit="overlap", drift=None):
    """Triplets for the delta beam: exact limb crossings, W/|dξ/dt| each.

    |dξ/dt| = (c/R)|u| at the crossing: Ω A |sin χ_c| for a fixed frame; in a rotating frame
    (:attr:`~workers.geometry.Planet.frame_rate`) the true rate, whose Doppler the tone also
    gets (range rate to first order in R/d, :func:`workers.geometry.track`).
    """
    omega, b = planet.omega, planet.doppler_span
    tr = planet.track(lat)
    A, C = tr.amplitude, tr.offset
    with np.errstate(divide="ignore", invalid="ignore"):
        r = -C / A
    one = np.flatnonzero((A > 1e-12) & (np.abs(r) < 1.0))
    ac = np.arccos(r[one])
    src = np.concatenate([one, one])
    chi_c = np.concatenate([-ac, ac])
    t_c = (chi_c - lon[src] - tr.beta[src] - phase0) / omega
    P = planet.period
    n_min = np.ceil((times.start - t_c) / P)
    cnt = np.maximum(0, np.ceil((times.end - t_c) / P) - n_min).astype(np.int64)
    c, within = _ragged(cnt)
    t = t_c[c] + (n_min[c] + within) * P
    k = np.clip(np.floor((t - times.start) / times.step).astype(np.int64), 0, times.n - 1)
    s = src[c]
    if tr.doppler_sin is None:
        sin_c = np.sin(chi_c[c])
        w = power[s] * model.equivalent_width / (omega * A[s] * np.abs(sin_c)) / times.step
        u = -b * A[s] * sin_c
    else:
        u = tr.doppler(chi_c[c], b, s)
        w = power[s] * model.equivalent_width / (omega * np.abs(u / b)) / times.step
    if drift is not None:
        u = drift.shift(k, t, u)
    return _deposit_tone(k, u, u, w, s, freqs, model.line_sigma, deposit)


def pixel_deposits(lat, lon, power, model, planet: Planet, times: TimeGrid, freqs: FrequencyGrid,
                   phase0: float = 0.0, deposit: str = "overlap", drift=None):
    """Sparse form of :func:`synthesize`: (source index, flat pixel k·n_chan + j, weight).

    Summing ``weight`` per flat pixel gives the spectrogram; keeping the source index gives
    each transmitter's own contribution (used for truth catalogues and kernels).
    """
    kernel = _delta_chunk if isinstance(model, DeltaModel) else _beam_chunk
    return kernel(np.asarray(lat, float), np.asarray(lon, float), np.asarray(power, float),
                  model, planet, times, freqs, phase0, deposit, drift)


def synthesize(lat, lon, power, model, planet: Planet, times: TimeGrid, freqs: FrequencyGrid,
               *, phase0: float = 0.0, chunk: int = DEFAULT_CHUNK, deposit: str = "overlap",
               drift=None) -> np.ndarray:
    """Bin-integrated spectrogram of point transmitters (paper Eqs. 1–5 and 10).

    Parameters
    ----------
    lat, lon : array_like, shape (N,)
        Transmitter latitude and east longitude [rad].
    power : array_like, shape (N,)
        Transmitter powers p_i (any unit; the result carries the same unit).
    model : HorizonBeam, GaussianModel or DeltaModel
        Emission model (:mod:`workers.emission`).
    planet : Planet
        Radius, sidereal period and axis orientation (fixed over the grid).
    times : TimeGrid
        Time bins [s since the phase origin].
    freqs : FrequencyGrid
        Channels in fractional offset u = Δf/f0 (positive = blueshift).
    phase0 : float
        Extra rotation angle [rad] added to Ω t (e.g. a planner-supplied phase).
    chunk : int
        Sources processed together (memory bound).
    drift : Drift, optional
        A common Doppler factor (orbit, observer motion) applied to every tone:
        u_obs = (1 + β(t)) u + β(t). The spectrogram is then in the observer's frame.

    Returns
    -------
    ndarray, shape (times.n, freqs.n), float64
        Time-averaged, channel-integrated power per pixel.
    """
    lat = np.asarray(lat, float).ravel()
    lon = np.asarray(lon, float).ravel()
    power = np.asarray(power, float).ravel()
    if not (lat.shape == lon.shape == power.shape):
        raise ValueError(f"sources: lat, lon and power must have equal lengths, got "
                         f"{lat.size}, {lon.size}, {power.size}")
    for name, arr in (("lat", lat), ("lon", lon), ("power", power)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"sources: {name} contains NaN or infinite values")
    if np.any(np.abs(lat) > np.pi / 2 + 1e-12):
        raise ValueError("sources: lat must be within [-90, 90] deg")
    if model.line_sigma >= 0.5 * freqs.step:  # narrower lines: exact stencil, already cheap
        fine, matrix = line_broadening(freqs, model.line_sigma)
        tone = dataclasses.replace(model, line_sigma=0.0)
        return synthesize(lat, lon, power, tone, planet, times, fine, phase0=phase0, chunk=chunk,
                          deposit="cic", drift=drift) @ matrix
    out = np.zeros(times.n * freqs.n)
    for sl in _chunks(lat, model, planet, times, freqs, chunk):
        _, flat, w = pixel_deposits(lat[sl], lon[sl], power[sl], model, planet, times, freqs, phase0,
                                    deposit, drift)
        out += np.bincount(flat, w, minlength=out.size)
    return out.reshape(times.n, freqs.n)


def _chunks(lat, model, planet, times, freqs, max_sources, budget=6_000_000):
    """Split sources into slices whose estimated number of deposits stays under ``budget``.

    The estimate follows the algorithm: visible arc length in time bins, unrolled over the
    rotations spanned, times the sub-piece factor and the line-profile stencil.
    """
    if lat.size == 0:
        return [slice(0, 0)]
    tr = planet.track(lat)
    A, C = tr.amplitude, tr.offset
    n_rot = times.n * times.step / planet.period + 1.0
    stencil = 2.0 if model.line_sigma == 0 else 2.0 * math.ceil(6 * model.line_sigma / freqs.step) + 3
    if isinstance(model, DeltaModel):
        cost = np.full(lat.size, 2.0 * n_rot * stencil)
    else:
        lo, hi = model.support
        with np.errstate(divide="ignore", invalid="ignore"):
            a1 = np.arccos(np.clip((hi - C) / A, -1, 1))
            a2 = np.arccos(np.clip((lo - C) / A, -1, 1))
        span = np.where(A > 1e-12, 2 * (a2 - a1), 2 * np.pi)
        bins = span / (planet.omega * times.step) + 4.0
        sub = 1.0 + planet.doppler_span * A * planet.omega * times.step / freqs.step
        if np.isfinite(model.resolution):
            sub += A * planet.omega * times.step / model.resolution
        cost = np.minimum(bins, times.n + 4.0) * np.minimum(n_rot, times.n) * np.minimum(sub, _MAX_SUB) * stencil
    cum = np.cumsum(cost)
    slices, start = [], 0
    while start < lat.size:
        stop = int(np.searchsorted(cum, (cum[start - 1] if start else 0.0) + budget, side="right"))
        stop = min(max(stop, start + 1), start + max_sources, lat.size)
        slices.append(slice(start, stop))
        start = stop
    return slices


def visible_power_time(lat, power, model, planet: Planet) -> np.ndarray:
    """Exact power-time Σ ∫ p g dt per rotation for each source, for conservation checks.

    For the box horizon beam this is p·(a₂ − a₁)·2/Ω (two arcs, see module notes); for the
    delta model p·W·2/(Ω A |sin χ_c|). Other profiles integrate g over the arcs numerically.
    Returns an array of shape (N,) [power units × s].
    """
    from scipy.integrate import quad

    lat = np.asarray(lat, float)
    power = np.asarray(power, float)
    tr = planet.track(lat)
    A, C = tr.amplitude, tr.offset
    omega = planet.omega
    if isinstance(model, DeltaModel):
        with np.errstate(divide="ignore", invalid="ignore"):
            r = -C / A
            if tr.doppler_sin is None:
                val = np.where(np.abs(r) < 1, 2 * model.equivalent_width / (omega * A * np.sqrt(1 - r * r)), 0.0)
            else:  # the two crossings' true rates |dξ/dt| = Ω |u/b| differ in a rotating frame
                ac = np.arccos(np.clip(r, -1, 1))
                val = sum(model.equivalent_width / (omega * np.abs(tr.doppler(x, 1.0))) for x in (-ac, ac))
                val = np.where(np.abs(r) < 1, val, 0.0)
        return power * val
    lo, hi = model.support
    out = np.empty_like(A)
    for i in range(A.size):
        if A[i] < 1e-12:
            out[i] = model.gain(C[i]) * planet.period
            continue
        c_lo, c_hi = (lo - C[i]) / A[i], (hi - C[i]) / A[i]
        a1, a2 = np.arccos(np.clip([c_hi, c_lo], -1, 1))
        if a2 <= a1:
            out[i] = 0.0
        elif not np.isfinite(model.resolution):
            out[i] = 2 * (a2 - a1) / omega
        else:
            f = lambda chi: float(model.gain(A[i] * np.cos(chi) + C[i]))
            out[i] = 2 * quad(f, a1, a2, limit=200)[0] / omega
    return power * out


def _ring_convolution(tx, model, planet: Planet, times: TimeGrid, freqs: FrequencyGrid,
                      phase0: float, max_classes: int = 16, deposit: str = "overlap"):
    """Fast path for grid catalogues: one track template per latitude ring.

    All cells of a ring share (A, β, C) and differ only in longitude, i.e. by a time shift
    Δλ/Ω. When the rotation holds an integer number N_rot of time bins and the cell spacing
    is commensurate with the bin width (gcd(N_rot, n_lon) = g), cell r + (n_lon/g)·j is the
    template of residue class r shifted by j·N_rot/g bins. The templates are computed
    exactly by :func:`pixel_deposits` and then shifted and summed (a sparse circular
    convolution), so the result equals the point-source path to rounding.
    Returns None when the grid or time sampling does not allow it.
    """
    grid = tx.grid
    if grid is None or times.n < 8:
        return None
    n_rot = int(round(planet.period / times.step))
    if n_rot < 8 or abs(n_rot * times.step - planet.period) > 1e-9 * planet.period:
        return None
    if times.n < n_rot // 4:
        return None
    g = math.gcd(n_rot, grid.n_lon)
    n_cls, shift = grid.n_lon // g, n_rot // g
    if n_cls > max_classes:
        return None
    rot = TimeGrid(times.start, times.step, n_rot)
    lat_t = np.repeat(grid.lat, n_cls)
    lon_t = np.tile(grid.lon[:n_cls], grid.n_lat)
    s, flat, w = pixel_deposits(lat_t, lon_t, np.ones(lat_t.size), model, planet, rot, freqs, phase0, deposit)
    ring, r = np.divmod(s, n_cls)
    kt, ch = np.divmod(flat, freqs.n)
    cells = np.asarray(tx.power, float).reshape(grid.n_lat, grid.n_lon)
    out = np.zeros(n_rot * freqs.n)
    step_j = max(1, 4_000_000 // max(1, s.size))
    for j0 in range(0, g, step_j):
        j = np.arange(j0, min(g, j0 + step_j))[:, None]
        idx = ((kt[None, :] - j * shift) % n_rot) * freqs.n + ch[None, :]
        wt = w[None, :] * cells[ring[None, :], r[None, :] + n_cls * j]
        out += np.bincount(idx.ravel(), wt.ravel(), minlength=out.size)
    out = out.reshape(n_rot, freqs.n)
    return out[np.arange(times.n) % n_rot]


def synthesize_catalog(tx, model, planet: Planet, times: TimeGrid, freqs: FrequencyGrid,
                       *, phase0: float = 0.0, deposit: str = "overlap") -> np.ndarray:
    """:func:`synthesize` for a :class:`~workers.transmitters.Transmitters` catalogue.

    Grid catalogues use the exact ring-convolution fast path when the sampling allows.
    """
    if model.line_sigma >= 0.5 * freqs.step:
        fine, matrix = line_broadening(freqs, model.line_sigma)
        tone = dataclasses.replace(model, line_sigma=0.0)
        return synthesize_catalog(tx, tone, planet, times, fine, phase0=phase0, deposit="cic") @ matrix
    fast = _ring_convolution(tx, model, planet, times, freqs, phase0, deposit=deposit)
    if fast is not None:
        return fast
    return synthesize(tx.lat, tx.lon, tx.power, model, planet, times, freqs, phase0=phase0, deposit=deposit)


def line_broadening(freqs: FrequencyGrid, line_sigma: float, oversample: int = 4):
    """Fine tone grid and the matrix that applies a Gaussian line profile to it.

    A finite line width is the same for every transmitter, so it is applied after the
    tone deposit: tones are deposited exactly on a grid ``oversample`` times finer than
    ``freqs`` (padded by 6σ on each side, so tones just outside the band still leak in),
    then each fine cell c spreads into coarse channel j with the exact channel integral
    Φ((e_{j+1} − v_c)/σ) − Φ((e_j − v_c)/σ) of a Gaussian centred on the cell centre v_c.
    The only approximation is to
    ~(Δu/oversample)²/(24 σ²). Power is conserved up to the 6σ truncation.

    Returns
    -------
    (FrequencyGrid, ndarray of shape (fine.n, freqs.n))
    """
    pad = int(math.ceil(6.0 * line_sigma / freqs.step)) + 1
    fine = FrequencyGrid(freqs.start - pad * freqs.step, freqs.step / oversample,
                         (freqs.n + 2 * pad) * oversample)
    v = fine.centers[:, None]
    e = freqs.edges[None, :]
    cdf = ndtr((e - v) / line_sigma)
    return fine, np.diff(cdf, axis=1)
