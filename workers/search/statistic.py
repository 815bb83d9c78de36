"""Rotational-Doppler detection statistic: the mirror correlation of a dynamic spectrum (issue 29).

A transmitter at latitude α on a planet seen equator-on (axis ⟂ line of sight, tilt 0) rises
over the limb at the largest blueshift u = +(RΩ/c) cos α and sets half a rotation later at the
mirror offset −(RΩ/c) cos α (paper Eqs. 3–4: u = −(RΩ/c) A sin χ with χ = ±π/2 at the limb),
then rises again half a rotation after that. Whatever the map, the dynamic spectrum X(t, ν_c + v)
therefore correlates with X(t + P/2, ν_c − v), and with every odd multiple (2n+1)·P/2 (later
rotations, later nights), where ν_c is the Doppler centre. The statistic sums that correlation
over all channel pairs inside a trial Doppler span and over all odd lags:

    S(k, w, V) = Σ_{1≤v≤V} Σ_{m odd} Σ_t [ Y_w(t, c+v) Y_w(t+mk, c−v) + Y_w(t, c−v) Y_w(t+mk, c+v) ],

with k = P/(2Δt) the half-period in time steps, Y_w(t) = Σ_{i<w} X(t − i)/√w (t = 0 … N + w − 2)
the whitened data X on the time lattice smoothed by a unit-norm boxcar of w steps (a matched
filter for a crossing of ≈ wΔt), and V the half-span in channels. Each pair's sum over t is
divided by its white-noise σ at that lag (:func:`lag_sigma`) and capped (:func:`correlations`). It is quadratic in the data, so a population of N crossings each of
filtered SNR y adds ≈ N y² while the noise grows as √(V · pairs): the population coheres over
the whole rotation and every night although no single crossing reaches a per-track threshold.

Why these choices
-----------------
* Only channel *pairs* enter (c+v with c−v), never a channel with itself: a per-channel
  circular time shift (:mod:`.nulls`) then destroys every term the signal feeds while keeping
  each channel's noise and RFI, so the nulls are exchangeable with the data under H0.
* Each channel is whitened by its median and MAD over time (bandpass, stationary tones,
  chi-squared noise of any dof) and clipped at ±``clip``; each spectrum's median over a
  sub-band of ``subband`` channels is then removed (a broadband burst would otherwise correlate
  every pair at the lag between two bursts); pixels on straight drifting tracks are flagged
  (:func:`drifting`): two tones of opposite drift mirrored about the centre would line up
  every pair at one lag.
* Each pair's correlation, in units of its white-noise σ, is capped at ±``cap`` before the sum
  over pairs (:func:`correlations`): a drifting tone that crosses the centre lines up exactly one
  pair at each lag, which the cap bounds, while a population adds a little to every pair.
* The boxcar is applied in the Fourier domain: conj(H A)·(H B) = |H|² conj(A)·B.

Cost O(n_chan N log N (2 + n_widths)) per realisation (two zero-padded rFFTs per channel pair,
one inverse per width); memory O(n_real · n_widths · n_span · N) for the accumulator plus one
block of channels.

Units: times in lattice steps Δt [s], frequencies in channels; the mission layer converts.

References
----------
.. [1] Schwarzenberg-Czerny, A. (1996), ApJ 460, L107 (phase-folding statistics).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft
from scipy.ndimage import maximum_filter1d


@dataclass(frozen=True)
class SearchGrid:
    """The trial grid: half-periods ``lags`` [steps], boxcar ``widths`` [steps], half-span bins.

    Attributes
    ----------
    n_lattice : int
        N, time steps of the lattice t₀ + iΔt holding every spectrum (gaps are zeros).
    step : float
        Δt [s].
    lags : ndarray of int
        k = P/(2Δt), the trial half-periods [steps].
    widths : ndarray of int
        Boxcar widths w [steps].
    span_edges : ndarray of int
        Half-span bins: bin b sums the pairs v with span_edges[b] ≤ v < span_edges[b+1]; the
        statistic at span index b covers 1 ≤ v < span_edges[b+1] (cumulative).
    """

    n_lattice: int
    step: float
    lags: np.ndarray
    widths: np.ndarray
    span_edges: np.ndarray

    @property
    def nfft(self) -> int:
        return next_fast_len(2 * self.n_lattice + int(self.widths.max()))  # linear, not circular, lags

    @property
    def periods(self) -> np.ndarray:
        """Trial periods P = 2kΔt [s]."""
        return 2.0 * self.lags * self.step

    @property
    def half_spans(self) -> np.ndarray:
        """Largest v (channels) of each cumulative span cell."""
        return self.span_edges[1:] - 1

    @property
    def shape(self):
        return (self.widths.size, self.span_edges.size - 1, self.lags.size)


def make_grid(n_lattice: int, step: float, n_pairs: int, *, lag_range=None, widths=(1, 2, 4, 8),
              n_spans: int = 8, min_pairs: int = 16) -> SearchGrid:
    """The grid the data allow: every half-period 2 ≤ k ≤ N − 1 (within ``lag_range`` [steps]),
    boxcars up to N/4, and ``n_spans`` half-spans geometric from ``min_pairs`` to ``n_pairs``.

    Raises ValueError (one line, naming the field) when the data hold no usable lag or pair.
    """
    N = int(n_lattice)
    lo, hi = 2, N - 1
    if lag_range is not None:
        lo, hi = max(lo, int(math.ceil(lag_range[0]))), min(hi, int(math.floor(lag_range[1])))
    if hi < lo:
        raise ValueError(f"rotation_period: the data ({N} steps of {step:g} s) hold no spectra half a trial period "
                         f"apart; periods between {4 * step:g} s and {2 * (N - 1) * step:g} s are searchable")
    if n_pairs < 1:
        raise ValueError("channels: no channel pair on both sides of the Doppler centre; move --center-frequency")
    w = np.array(sorted({int(x) for x in widths if 1 <= int(x) <= max(1, N // 4)}), int)
    top = int(n_pairs) + 1
    first = min(max(int(min_pairs), 1), int(n_pairs))
    ends = np.unique(np.rint(np.geomspace(first, n_pairs, max(int(n_spans), 1))).astype(int)) + 1
    edges = np.concatenate([[1], ends[ends > 1]])
    edges[-1] = top
    return SearchGrid(N, float(step), np.arange(lo, hi + 1), w, np.unique(edges))


def whiten(x, inject=None, *, clip: float = 6.0, subband: int = 256, flag: float = 5.0):
    """Whitened block: per channel (median, 1.4826·MAD over time), clipped at ±clip, minus the
    clipped mean over time, minus the per-spectrum median over sub-bands of ``subband`` channels.

    Parameters
    ----------
    x : ndarray, shape (n_samples, n_chan)
        Power in any unit, time-major.
    inject : ndarray, optional, same shape
        A signal in units of each channel's noise (per-pixel SNR), added after the channel's
        median and MAD are measured on ``x``: the same as adding inject·MAD to the file.
    flag : float
        Threshold [σ] of the drifting-tone flag (:func:`drifting`; 0: off); flagged pixels are zero.

    Returns
    -------
    ndarray float64, same shape; channels with zero MAD (flagged or constant) are zero.
    """
    x = np.asarray(x, float)
    med = np.median(x, axis=0)
    mad = 1.4826 * np.median(np.abs(x - med), axis=0)
    ok = mad > 0
    y = np.zeros_like(x)
    y[:, ok] = (x[:, ok] - med[ok]) / mad[ok]
    if inject is not None:
        y[:, ok] += np.asarray(inject, float)[:, ok]
    np.clip(y, -clip, clip, out=y)
    y -= y.mean(axis=0)  # the clipped mean: a signal's positive pedestal would correlate every lag
    for j0 in range(0, y.shape[1], subband):
        y[:, j0:j0 + subband] -= np.median(y[:, j0:j0 + subband], axis=1, keepdims=True)
    if flag > 0:
        y[drifting(y, threshold=flag)] = 0.0
    return y


#: drift rates [channels per spectrum] of the drifting-tone flag; a limb crossing drifts by far less
DRIFT_SLOPES = (-4.0, -2.0, -1.0, -0.5, 0.5, 1.0, 2.0, 4.0)


def drifting(y, *, slopes=DRIFT_SLOPES, length: int = 6, threshold: float = 5.0):
    """Pixels on straight drifting tracks (RFI): a boolean mask, shape of ``y``.

    A track of slope s [channels/spectrum] is flagged where its sum over L = max(length,
    length/|s|) spectra, D_s = Σ_{i<L} y(t + i, j + round(s i)) / √L, exceeds ``threshold`` and every
    stationary sum D_0 from the same spectrum within the ±|s|L channels the track crosses; the L
    pixels of the track are flagged (a bright population, whose crossings fill neighbouring
    channels with stationary power, is not: without the neighbourhood a bright injection lost
    a fifth of its pixels and was never detected). A track holds at
    most ⌈1/|s|⌉ pixels of any one channel, so a stationary crossing cannot raise it alone. A limb crossing drifts by
    ≲ B Ω γ (paper Eq. 3 near χ = ±π/2: 0.01 Hz/s for Earth at 1.4 GHz), far below the slopes
    tested, so its power is in D_0 and stays. Without this, two drifting tones of opposite
    drift mirrored about the centre line up every pair at one lag (seen on setigen backgrounds).
    """
    n, m = y.shape

    def cut(o):  # destination and source column slices of a shift by o channels
        return slice(max(0, -o), m - max(0, o)), slice(max(0, o), m + min(0, o))

    def track(s, L):
        out = np.zeros((n - L + 1, m))
        for i in range(L):
            dst, src = cut(int(round(s * i)))
            out[:, dst] += y[i:n - L + 1 + i, src]
        return out / math.sqrt(L)

    mask = np.zeros(y.shape, bool)
    for s in slopes:
        L = min(n, max(int(length), int(math.ceil(length / abs(s)))))  # ≤ 1/|s| + 1 spectra per channel
        hit = track(s, L)
        # the stationary alternative: the strongest D_0 over the columns the track crosses (a dense or
        # bright population fills neighbouring channels with stationary crossings; a lone RFI tone does not)
        reach = int(math.ceil(abs(s) * L))
        d0 = maximum_filter1d(track(0.0, L), 2 * reach + 1, axis=1, mode="nearest")
        hit = (hit > threshold) & (hit > d0)
        if not hit.any():
            continue
        for i in range(L):
            dst, src = cut(int(round(s * i)))
            mask[i:n - L + 1 + i, src] |= hit[:, dst]
    return mask


def _boxcar_gain(w: int, nfft: int) -> np.ndarray:
    """|H_w(f)|² of the unit-norm boxcar of w steps (Σ h² = 1), on the rFFT grid."""
    h = np.zeros(nfft)
    h[:w] = 1.0 / math.sqrt(w)
    return np.abs(rfft(h)) ** 2


def lag_sigma(lattice, grid: SearchGrid) -> np.ndarray:
    """White-noise σ of one pair's correlation c(ℓ), shape (n_widths, nfft): √(pairs(ℓ) · Σ_τ ρ_w(τ)²).

    pairs(ℓ) counts the lattice steps occupied at both t and t + ℓ; ρ_w is the boxcar's
    autocorrelation (Σ_τ ρ_w² = (2w² + 1)/(3w) for unit-variance white input).
    """
    occ = np.zeros(grid.n_lattice)
    occ[lattice] = 1.0
    f = rfft(occ, grid.nfft)
    pairs = np.maximum(np.rint(irfft(np.abs(f) ** 2, grid.nfft)), 0.0)
    w = grid.widths.astype(float)[:, None]
    return np.sqrt(pairs[None, :] * (2 * w * w + 1) / (3 * w))


def correlations(ya, yb, lattice, v, grid: SearchGrid, shifts, *, cap: float = 4.0):
    """Capped pair correlations, summed per half-span bin, for each realisation and boxcar.

    Parameters
    ----------
    ya, yb : ndarray, shape (n_samples, n_v)
        Whitened spectra (:func:`whiten`) of channels c + v and c − v, time-ordered.
    lattice : ndarray of int, shape (n_samples,)
        Lattice index of each spectrum (0 ≤ i < N).
    v : ndarray of int, shape (n_v,)
        Pair offsets (≥ 1) [channels].
    shifts : ndarray of int, shape (n_real, 2, n_v)
        Circular shifts [spectra] of each channel per realisation (row 0: the data, zeros).
    cap : float
        Each pair's correlation at each lag, in units of its white-noise σ (:func:`lag_sigma`), is
        clipped to ±cap before the sum: one channel pair (a drifting tone crossing the centre, which
        lines up one pair per lag) can then add at most ``cap`` σ to a cell, while a population, which
        adds a little to every pair, is untouched.

    Returns
    -------
    ndarray float64, shape (n_real, n_widths, n_span_bins, nfft)
        Σ_v clip(c_v(ℓ)/σ(ℓ)), c_v(ℓ) = Σ_t Y_w(t, c+v) Y_w(t+ℓ, c−v); index ℓ mod nfft (negative lags
        at the end: zero padding to ``grid.nfft`` makes the correlation linear, not circular).
    """
    n, nv = ya.shape
    N, nfft = grid.n_lattice, grid.nfft
    bins = np.searchsorted(grid.span_edges, v, side="right") - 1
    keep = (bins >= 0) & (bins < grid.span_edges.size - 1)
    onehot = np.zeros((nv, grid.span_edges.size - 1))
    onehot[np.flatnonzero(keep), bins[keep]] = 1.0
    sig = lag_sigma(lattice, grid)
    with np.errstate(divide="ignore"):
        inv = np.where(sig > 0, 1.0 / sig, 0.0)
    gains = [_boxcar_gain(int(w), nfft)[:, None] for w in grid.widths]
    out = np.zeros((shifts.shape[0], grid.widths.size, onehot.shape[1], nfft))
    rows = np.arange(n)[:, None]
    cols = np.arange(nv)[None, :]
    lat_a = np.zeros((N, nv))
    lat_b = np.zeros((N, nv))
    for r in range(shifts.shape[0]):
        sa, sb = shifts[r]
        lat_a[lattice] = ya[(rows - sa[None, :]) % n, cols] if sa.any() else ya
        lat_b[lattice] = yb[(rows - sb[None, :]) % n, cols] if sb.any() else yb
        cross = np.conj(rfft(lat_a, nfft, axis=0)) * rfft(lat_b, nfft, axis=0)
        for iw, g in enumerate(gains):
            c = irfft(cross * g, nfft, axis=0) * inv[iw][:, None]  # c[ℓ] = Σ_t Y_a(t) Y_b(t + ℓ) / σ(ℓ)
            np.clip(c, -cap, cap, out=c)
            out[r, iw] = onehot.T @ c.T  # (n_bins, nfft)
    return out


def statistic(acc, grid: SearchGrid) -> np.ndarray:
    """S(k, w, V) (module notes) from accumulated pair correlations.

    Parameters
    ----------
    acc : ndarray, shape (n_real, n_widths, n_span_bins, nfft)
        Sum of :func:`correlations` over all channel blocks.

    Returns
    -------
    ndarray float64, shape (n_real, n_widths, n_spans, n_lags)
        NaN where a boxcar is wider than the lag (k < w: the two windows would overlap).
    """
    N, nfft = grid.n_lattice, grid.nfft
    c = np.cumsum(acc, axis=2)
    k = grid.lags
    m_max = (N - 1) // int(k.min())
    s = np.zeros(c.shape[:-1] + (k.size,))
    for m in range(1, m_max + 1, 2):
        lag = m * k
        ok = lag <= N - 1
        if not ok.any():
            break
        s[..., ok] += c[..., lag[ok]] + c[..., (-lag[ok]) % nfft]
    bad = k[None, :] < grid.widths[:, None]  # (n_w, n_lags)
    s[:, bad[:, None, :].repeat(s.shape[2], 1)] = np.nan
    return s
