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


def correct_rows(power: np.ndarray, freq_start: float, channel_width: float, beta: np.ndarray,
                 rest: FrequencyGrid) -> np.ndarray:
    """Resample observed rows (n, n_obs) with Doppler factors β (n,) onto ``rest`` channels.

    Returns (n, rest.n). Rows with NaN stay NaN. Power falling outside the rest band is
    dropped (the band must be wide enough; the planner makes it so).
    """
    power = np.asarray(power, float)
    n, n_obs = power.shape
    edges = freq_start + channel_width * np.arange(n_obs + 1)
    out = np.full((n, rest.n), np.nan)
    r_edges = rest.edges
    for i in range(n):
        row = power[i]
        if not np.all(np.isfinite(row)):
            continue
        x = (edges - beta[i]) / (1.0 + beta[i])
        cum = np.concatenate([[0.0], np.cumsum(row)])
        out[i] = np.diff(np.interp(r_edges, x, cum))
    return out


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
