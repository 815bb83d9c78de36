"""Rotation period from the periodicity of the dynamic spectrum (inference step 1, paper Sec. 3).

The paper notes that Ω "can be obtained from the periodicity of the dynamic spectrum itself"
(Sec. 3): a map of degree ≤ l_max modulates the spectrogram only at the harmonics ω = mΩ,
m ≤ l_max (paper Eq. 13). :func:`harmonic_periodogram` sums them: the channel-summed
multi-harmonic periodogram H(ν) = Σ_{μ≤M} (S(μν) − 1) of the whitened rows (zero-padded FFT,
O(n_chan N log N)), over trial periods up to T/2; comb checks pick the fundamental among
multiples and sub-multiples, and the spectrum must repeat one period later (r(P)/r(Δt)), so
the harmonics of a single rotation cannot pass as a period. Less than two rotations:
:class:`PeriodNotFound`, asking for the period. The result (:class:`Periodogram`) is the
starting value of the evidence maximisation (:mod:`.driver`).

Units: SI (times [s], frequencies [Hz]).

References
----------
.. [1] Schwarzenberg-Czerny, A. (1996), "Fast and statistically optimal period search in
   uneven sampled observations", ApJ 460, L107 (multi-harmonic periodograms).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.fft import next_fast_len, rfft

from .rows import RestFrameRows


class PeriodNotFound(ValueError):
    """The data do not repeat on any period they hold twice (one-line message)."""


@dataclass(frozen=True)
class Periodogram:
    """Channel-summed harmonic periodogram of the dynamic spectrum (method step 1).

    Attributes
    ----------
    period_grid : ndarray [s]
        Trial periods, from the data span / 2 down to the harmonic Nyquist limit.
    statistic : ndarray
        Harmonic sum H(ν) = Σ_μ (S(μν) − 1) in units of its white-noise σ (module notes).
    period : float
        Fundamental period [s] (comb checks applied, parabolic peak).
    period_sigma : float
        Starting scale for the evidence refinement [s]: P²/(2 M T).
    significance : float
        statistic at ``period`` [σ].
    n_harmonics : int
        M, harmonics summed.
    channel_group : int
        Adjacent channels summed before the transform.
    repetition : float
        r(P)/r(Δt): the spectrum's correlation with itself one period later relative to the
        signal variance (≈ 1 for a rotating planet).
    """

    period_grid: np.ndarray
    statistic: np.ndarray
    period: float
    period_sigma: float
    significance: float
    n_harmonics: int
    channel_group: int
    repetition: float = float("nan")


def _lattice(rows: RestFrameRows):
    t = np.asarray(rows.time, float)
    t0 = t.min()
    idx = np.rint((t - t0) / rows.step).astype(np.int64)
    return idx, int(idx.max()) + 1


def _hump(c):
    """Lags (from 1) until a correlation sequence c(1), c(2), … falls below half of c(1)."""
    c = np.asarray(c, float)
    if c.size == 0 or not c[0] > 0:
        return 1
    below = np.flatnonzero(c < 0.5 * c[0])
    return int(below[0]) + 1 if below.size else int(c.size)


def harmonic_periodogram(rows: RestFrameRows, n_harmonics: int = 10, *, oversample: int = 4,
                         min_significance: float = 6.0, coherent: bool = True,
                         min_channels: int = 16, min_repetition: float | None = None) -> Periodogram:
    """Rotation period from the periodicity of the dynamic spectrum (paper Sec. 3).

    Parameters
    ----------
    rows : RestFrameRows
    n_harmonics : int
        M, harmonics of the trial frequency summed (use the map's l_max: a map with
        degree ≤ l_max modulates the spectrogram at m ≤ l_max harmonics).
    oversample : int
        Zero-padding factor of the FFT.
    min_significance : float
        Smallest accepted harmonic sum [σ].
    coherent : bool
        Sum adjacent channels over the signal's coherence length first (module notes).
    min_channels : int
        Keep at least this many channel groups.
    min_repetition : float, optional
        Smallest accepted r(P)/r(Δt) (default 0.5; 0.1 when the axis varies per row, as seen
        from the Moon, where the sub-observer latitude drifts by degrees per rotation and the
        spectrum does not repeat exactly).

    Returns
    -------
    Periodogram

    Raises
    ------
    PeriodNotFound
        No significant periodicity, or one whose fundamental is longer than half the data
        span (the data do not hold two rotations of it): the period must be given.

    Notes
    -----
    The rows are whitened by σ (or by a noise σ from first differences when unknown),
    centred per channel and placed on the lattice t₀ + iΔt (zero in gaps). With
    F_j(f) = Σ_i X_ij e^{−2πi f t_i} (zero-padded rFFT) and n the number of rows,
    S(f) = Σ_j |F_j(f)|² / (n_chan n) has mean 1 and σ 1/√n_chan under white noise, so
    H(ν) = Σ_{μ=1}^{M} (S(μν) − 1) has σ_H = √(M / n_chan): the multi-harmonic
    (Lomb–Scargle-like) periodogram summed over channels, O(n_chan N log N) [1]_.
    Trial frequencies run from 2/T (two rotations in the data) to 1/(2MΔt) with spacing
    1/(2MT). The maximum may sit on a multiple or a sub-multiple of the fundamental; the
    comb checks settle it: ν is replaced by kν when its comb teeth off the multiples of k
    hold no significant power (< 3σ), and by ν/k when the extra teeth of the ν/k comb
    hold significant power (> 5σ and ≥ 25 % of the comb's), tested only where those teeth are
    resolved (ν/k ≥ 1/T, the first null of the window). A fundamental below 2/T means
    fewer than two rotations: PeriodNotFound. Last, the spectrum must repeat: with
    r(τ) = Σ X_i X_{i+τ} / (n_chan pairs(τ)) on the lattice (white noise does not correlate
    across bins, so r(Δt) estimates the signal variance), a candidate with
    r(P)/r(Δt) + σ < 0.5 is rejected — the harmonics of a single rotation land on many
    combs, but the spectrum one such period later is different.
    """
    M = int(n_harmonics)
    if M < 1:
        raise ValueError(f"n_harmonics: must be >= 1, got {n_harmonics!r}")
    idx, N = _lattice(rows)
    w = rows.weights
    d = np.asarray(rows.power, float)
    mean = (w[:, None] * d).sum(0) / w.sum()
    X = (d - mean) * np.sqrt(w)[:, None]
    if rows.noise_sigma is None:  # white-noise σ from first differences (robust, MAD)
        o = np.argsort(idx)
        dd = np.diff(X[o], axis=0)[np.diff(idx[o]) == 1]
        s = 1.4826 * np.median(np.abs(dd)) / math.sqrt(2.0) if dd.size else 0.0
        X = X / (s if s > 0 else max(float(np.std(X)), 1e-300))
    g = 1
    if coherent and X.shape[1] > 2 * min_channels:
        g = _hump(np.array([np.sum(X[:, :-k] * X[:, k:]) for k in range(1, 9)])) // 2
        g = max(1, min(g, X.shape[1] // max(int(min_channels), 1)))
    if g > 1:  # sum adjacent channels (unit noise variance kept by 1/√g)
        n_g = X.shape[1] // g
        X = X[:, : n_g * g].reshape(X.shape[0], n_g, g).sum(2) / math.sqrt(g)
    nchan = X.shape[1]
    Xl = np.zeros((N, nchan))
    np.add.at(Xl, idx, X)
    n_rows = len(np.unique(idx))
    nfft = next_fast_len(int(oversample) * N)
    S = np.zeros(nfft // 2 + 1)
    for j0 in range(0, nchan, 64):
        F = rfft(Xl[:, j0:j0 + 64], n=nfft, axis=0)
        S += (F.real ** 2 + F.imag ** 2).sum(1)
    S /= nchan * n_rows
    df = 1.0 / (nfft * rows.step)
    fgrid = np.arange(S.size) * df
    T = N * rows.step
    sig_h = math.sqrt(M / nchan)

    def excess(f):  # S − 1 at frequencies f (linear interpolation), 0 beyond Nyquist
        f = np.asarray(f, float)
        return np.where(f <= fgrid[-1], np.interp(f, fgrid, S) - 1.0, 0.0)

    def H(nu, mus):
        return excess(np.multiply.outer(nu, mus)).sum(-1)

    nu_min, nu_max = 2.0 / T * (1 - 1e-9), 1.0 / (2 * M * rows.step)
    span_h = rows.span / 3600.0
    short = ("the rotation period cannot be inferred from less than two rotations: pass it with --rotation-period "
             "(e.g. --rotation-period 23.93h)")
    if nu_max <= nu_min:
        raise PeriodNotFound(f"period: the data span {span_h:.3g} h, too short to hold two rotations of any period "
                             f"resolvable with {M} harmonics; {short}")
    dnu = 1.0 / (2 * M * T)
    nus = np.arange(nu_min, nu_max, dnu)
    mus = np.arange(1, M + 1)
    Hs = H(nus, mus) / sig_h
    i = int(np.argmax(Hs))

    def refine(nu):  # parabolic peak of H on a fine local grid
        loc = nu + dnu * np.linspace(-1, 1, 9)
        v = H(loc, mus)
        k = int(np.clip(np.argmax(v), 1, 7))
        y0, y1, y2 = v[k - 1], v[k], v[k + 1]
        den = y0 - 2 * y1 + y2
        off = 0.5 * (y0 - y2) / den if den < 0 else 0.0
        return float(loc[k] + np.clip(off, -1, 1) * (loc[1] - loc[0]))

    nu = refine(nus[i])
    for _ in range(8):  # comb checks: multiples, then sub-multiples
        moved = False
        for k in (2, 3, 5):
            if k * nu >= nu_max:
                continue
            off = mus[mus % k != 0]
            if off.size and H(np.array([nu]), off)[0] < 3 * math.sqrt(off.size / nchan):
                nu, moved = refine(k * nu), True
                break
        if moved:
            continue
        base = H(np.array([nu]), mus)[0]
        for k in (2, 3, 5):
            if nu / k < (1 - 1e-6) / T:  # teeth within the window's main lobe: unresolved
                continue
            sub = np.arange(1, k * M + 1)
            extra = sub[sub % k != 0]
            e_k = H(np.array([nu / k]), extra)[0]
            if e_k > 5 * math.sqrt(extra.size / nchan) and e_k >= 0.25 * base:
                if nu / k < nu_min:
                    raise PeriodNotFound(
                        f"period: the data span {span_h:.3g} h and the spectrum does not repeat within half of that "
                        f"({span_h / 2:.3g} h); {short}")
                nu, moved = refine(nu / k), True
                break
        if not moved:
            break
    sig = float(H(np.array([nu]), mus)[0] / sig_h)
    if not sig >= min_significance:
        raise PeriodNotFound(
            f"period: the data span {span_h:.3g} h and show no periodicity up to half of that (best "
            f"{1 / (nu * 3600):.3g} h at {sig:.1f} sigma, needs {min_significance:g}); {short}")
    P = 1.0 / nu
    # repetition: the spectrum at t + P must match the one at t (a harmonic comb alone can
    # catch the lines of a single rotation)
    occ = np.zeros(N)
    occ[idx] = 1.0

    def r(k):
        k = int(k)
        if k <= 0 or k >= N:
            return np.nan, 0.0
        pairs = float(np.sum(occ[:-k] * occ[k:]))
        if pairs < 1:
            return np.nan, 0.0
        return float(np.sum(Xl[:-k] * Xl[k:])) / (nchan * pairs), pairs

    k0 = int(math.floor(P / rows.step))
    (ra, na), (rb, nb) = r(k0), r(k0 + 1)
    frac = P / rows.step - k0
    rP = (1 - frac) * ra + frac * rb
    r1, n1 = r(1)
    rep = rP / r1 if r1 > 0 else np.nan
    if r1 > 0:  # white-noise σ of the ratio (unit noise variance per whitened pixel)
        err = math.sqrt(1.0 / (nchan * max(min(na, nb), 1.0)) + rep ** 2 / (nchan * max(n1, 1.0))) / r1
    else:
        err = np.inf
    if min_repetition is None:
        min_repetition = 0.1 if rows.axis_known else 0.5
    if np.isfinite(rep) and rep + err < min_repetition:  # (no lag-1 signal correlation: nothing to test)
        raise PeriodNotFound(
            f"period: the data span {span_h:.3g} h and the spectrum does not repeat on any period up to half of that "
            f"(best {P / 3600:.3g} h: {rep:.2f} +- {err:.2f} of the signal variance repeats, needs "
            f"{min_repetition:g}); {short}")
    return Periodogram(1.0 / nus, Hs, P, P * P / (2 * M * T), sig, M, g, float(rep))
