"""Orbital Doppler correction and rotation-phase stacking (paper Section 4, "co-adding").

Correction (flux conserving)
    Each observed row holds channel-integrated powers on channels [e_j, e_{j+1}) of the
    observer's frame. The rest-frame offset of an observed edge is u = (e − β)/(1 + β)
    (inverse of f_obs = f_emit (1 + β)). The cumulative power at the mapped edges is
    interpolated (linearly: the density is taken constant inside a channel) at the rest
    channel edges and differenced, so Σ power is conserved and no sample is point-sampled.

Stacking
    Corrected rows are folded on the rotation phase into ``n_phase`` bins, weighted by the
    inverse noise variance of their block: stack = Σ w x / Σ w, weight = Σ w (so the stack's
    noise σ is 1/√weight), coverage = number of rows per phase bin. The partial sums of a
    block are independent, so blocks reduce across Dask tasks by addition.
"""
from __future__ import annotations

import math

import numpy as np

from .grids import FrequencyGrid


def _observed_edges(freq_start: float, channel_width: float, beta, rest: FrequencyGrid) -> np.ndarray:
    """Fractional indices (n, rest.n + 1) of the rest edges r on the observed lattice:
    ((1 + β) r + β − e₀)/Δ, one row per Doppler factor β."""
    beta = np.asarray(beta, float)[:, None]
    return ((1.0 + beta) * rest.edges[None, :] + beta - freq_start) / channel_width


def observed_channels(freq_start: float, channel_width: float, n_obs: int, beta, rest: FrequencyGrid) -> np.ndarray:
    """(n, rest.n) bool: the rest channels into which :func:`correct_rows` puts power of row i's
    ``n_obs`` observed channels (β per row). The others receive nothing and come out 0 —
    unobserved, not measured zero (the uncorrected stack of a drifting band, the edges of
    a corrected one)."""
    q = _observed_edges(freq_start, channel_width, beta, rest)
    return (q[:, 1:] > 0.0) & (q[:, :-1] < n_obs)


def correct_rows(power: np.ndarray, freq_start: float, channel_width: float, beta: np.ndarray,
                 rest: FrequencyGrid) -> np.ndarray:
    """Resample observed rows (n, n_obs) with Doppler factors β (n,) onto ``rest`` channels.

    Returns (n, rest.n). Rows with NaN stay NaN. Power falling outside the rest band is
    dropped (the band must be wide enough; the planner makes it so).

    Notes
    -----
    A rest edge r maps to the observed position (1 + β) r + β, i.e. to the fractional
    index q = ((1 + β) r + β − e₀)/Δ on the observed channel lattice; the cumulative power
    there is C[⌊q⌋] + (q − ⌊q⌋)·row[⌊q⌋] (constant density inside a channel). All rows are
    handled at once with one cumulative sum and one gather.
    """
    power = np.asarray(power, float)
    n, n_obs = power.shape
    q = _observed_edges(freq_start, channel_width, beta, rest)
    j0 = np.clip(np.floor(q).astype(np.int64), 0, n_obs - 1)
    frac = np.clip(q - j0, 0.0, 1.0)
    cum = np.concatenate([np.zeros((n, 1)), np.cumsum(power, axis=1)], axis=1)
    rows = np.arange(n)[:, None]
    at_edges = cum[rows, j0] + frac * power[rows, j0]
    out = np.diff(at_edges, axis=1)
    out[~np.all(np.isfinite(power), axis=1)] = np.nan
    return out


def resampling_variance(freq_start: float, channel_width: float, beta: np.ndarray,
                        rest: FrequencyGrid) -> np.ndarray:
    """Per row, the mean over rest channels of Σw²/(Σw)² for :func:`correct_rows`' weights w.

    :func:`correct_rows` gives each rest channel the overlap-weighted sum of the observed
    channels under it (flux-conserving linear resampling). White noise of variance σ² per
    observed channel then has variance σ²·Σw² in a rest channel, correlated with its
    neighbours, while anything smooth across channels — every map mode the kernel resolves —
    keeps the white-equivalent variance σ²·(Σw)². For a shift by a fraction f of a channel,
    Σw²/(Σw)² = (1 − f)² + f², 2/3 on average over f. So a noise scale fitted to the
    residual of resampled rows (``noise_scale = "estimated"``) comes out √(2/3) ≈ 0.82 of the
    white σ that sets the modes' errors (measured: 0.816 on the Moon example at SNR 20, whose
    constrained components then fell 49 % / 84 % within 1 / 2σ; 58 % / 91 % with σ known).
    Scaling the residual's count of independent data by this factor
    (:func:`effective_data_count`) restores it.

    Returns ndarray (n,), in [0.5, 1] for equal channel widths.
    """
    q = _observed_edges(freq_start, channel_width, beta, rest)
    qa, qb = q[:, :-1], q[:, 1:]
    ja, jb = np.floor(qa), np.floor(qb)
    fa, fb = qa - ja, qb - jb
    span = jb - ja
    sq = np.where(span == 0, (qb - qa) ** 2, (1.0 - fa) ** 2 + fb ** 2 + np.maximum(span - 1.0, 0.0))
    return np.mean(sq / (qb - qa) ** 2, axis=1)


def effective_data_count(n_data: int, factors) -> int:
    """``n_data`` scaled by the mean :func:`resampling_variance` of the rows behind it (≥ 1)."""
    f = np.asarray(factors, float)
    f = f[np.isfinite(f)]
    return max(1, int(round(n_data * (float(np.mean(f)) if f.size else 1.0))))


def fold(rows: np.ndarray, phase: np.ndarray, weight: float | np.ndarray, n_phase: int):
    """Partial sums for a phase-folded stack.

    Parameters
    ----------
    rows : (n, n_chan) corrected rows (NaN rows are skipped)
    phase : (n,) rotation phase [rad]
    weight : inverse noise variance of the rows (scalar or (n,))
    n_phase : number of phase bins over 2π

    Returns
    -------
    (sum_wx (n_phase, n_chan), sum_w (n_phase,), count (n_phase,))
    """
    rows = np.asarray(rows, float)
    ok = np.all(np.isfinite(rows), axis=1)
    w = np.broadcast_to(np.asarray(weight, float), ok.shape)[ok]
    k = (np.floor((np.asarray(phase)[ok] % (2 * math.pi)) / (2 * math.pi) * n_phase).astype(int)) % n_phase
    sum_wx = np.zeros((n_phase, rows.shape[1]))
    np.add.at(sum_wx, k, rows[ok] * w[:, None])
    sum_w = np.bincount(k, w, minlength=n_phase)
    count = np.bincount(k, minlength=n_phase).astype(float)
    return sum_wx, sum_w, count


def add_partials(a, b):
    """Sum two partial-sum triples (associative: a tree reduction is valid)."""
    return tuple(x + y for x, y in zip(a, b))


def finish(partials):
    """(stack, weight, coverage) from summed partials; empty phase bins are NaN."""
    sum_wx, sum_w, count = partials
    with np.errstate(invalid="ignore", divide="ignore"):
        stack = np.where(sum_w[:, None] > 0, sum_wx / sum_w[:, None], np.nan)
    return stack, sum_w, count
