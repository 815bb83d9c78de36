"""Null realisations made from the data, and the false-alarm probability with the look-elsewhere effect.

Method (stated in every search output, :data:`METHOD`):

1. **Nulls.** Realisation r ≥ 1 shifts every channel's time series circularly by its own
   pseudo-random number of spectra (:func:`channel_shifts`). Each channel keeps its noise, its
   RFI and its bandpass exactly; only the alignment *between* channels changes, and the
   statistic (:mod:`.statistic`) uses nothing else: every term pairs channel c + v with
   channel c − v. Realisation 0 is the data.
2. **Standardisation.** Each grid cell (period, boxcar, span) of each realisation is put in
   units of the spread of the *other* realisations in that cell (leave-one-out,
   :func:`standardise`), so every cell counts the same.
3. **Look-elsewhere.** Each realisation is reduced to its maximum over the whole grid,
   T_r = max z_r. The false-alarm probability of the data is the rank
   p = (1 + #{r ≥ 1 : T_r ≥ T_0}) / (1 + n_null): under H0 (no rotating population) the data and
   its nulls are exchangeable and the procedure treats them symmetrically, so P(p ≤ α) ≤ α for
   every α (a permutation test) — the maximum over the grid is what is ranked, so the
   look-elsewhere effect is included, not estimated.
4. **Detection threshold at FAP α** (injections): T_α = the ⌈(1 − α)(n_null + 1)⌉-th order
   statistic of {T_r}; an injected file is detected when its maximum z, in the same cells'
   units, exceeds it.

The shifts are a counter-based hash of (seed, realisation, side, channel), so they do not depend
on how the channels are split into blocks: any chunking gives the same numbers.
"""
from __future__ import annotations

import math

import numpy as np

METHOD = ("per-channel circular time shifts (each channel keeps its noise and RFI; the pairing of channel "
          "c+v with c-v is destroyed); each grid cell standardised by the other realisations (leave-one-out); false-alarm "
          "probability = rank of the data's maximum over the whole period x width x span grid among the "
          "nulls' maxima (look-elsewhere included)")

_M1, _M2, _M3 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)


def _splitmix(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        z = x + _M1
        z = (z ^ (z >> np.uint64(30))) * _M2
        z = (z ^ (z >> np.uint64(27))) * _M3
        return z ^ (z >> np.uint64(31))


def channel_shifts(seed: int, n_real: int, v, n_samples: int) -> np.ndarray:
    """Circular shifts [spectra], shape (n_real, 2, n_v): row 0 zeros (the data); side 0 is
    channel c + v, side 1 channel c − v. Shifts are uniform on 1 … n_samples − 1 (never 0)."""
    v = np.asarray(v, np.uint64)
    out = np.zeros((int(n_real), 2, v.size), np.int64)
    if n_samples < 2:
        return out
    for r in range(1, int(n_real)):
        for side in (0, 1):
            key = _splitmix(np.uint64(seed) * np.uint64(1_000_003) + np.uint64(r) * np.uint64(4) + np.uint64(side))
            h = _splitmix(v ^ key)
            out[r, side] = 1 + (h % np.uint64(n_samples - 1)).astype(np.int64)
    return out


def standardise(stat: np.ndarray, mean=None, std=None, pool: int = 8):
    """z per cell: each realisation in units of the *other* realisations' spread (leave-one-out).

    Parameters
    ----------
    stat : ndarray, shape (n_real, ..., n_lags)
    mean, std : ndarray, optional
        Fixed cell mean and spread (an injection trial standardised like its background search).
    pool : int
        The variance is averaged over ±``pool`` neighbouring lags (it varies slowly with the
        period), so 20 nulls estimate it to a few per cent rather than 16 %.

    Returns
    -------
    z, mean, std : the cell mean and spread over *all* realisations (for later trials).

    Notes
    -----
    z_r = (S_r − m_{−r}) / s_{−r}, with m_{−r}, s_{−r} the mean and (lag-pooled) standard deviation of
    the n − 1 other realisations. The map from (S_0 … S_n) to (z_0 … z_n) is permutation-equivariant,
    so exchangeable inputs give exchangeable outputs (the rank test stays exact), and a strong
    signal in realisation 0 does not inflate its own yardstick (with a shared mean and spread, z
    could never exceed √n).
    """
    from scipy.ndimage import uniform_filter1d

    def pooled(var):
        ok = np.isfinite(var)
        num = uniform_filter1d(np.where(ok, var, 0.0), 2 * pool + 1, axis=-1, mode="nearest")
        den = uniform_filter1d(ok.astype(float), 2 * pool + 1, axis=-1, mode="nearest")
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(ok, num / den, np.nan)

    if mean is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            return (stat - mean) / np.where(std > 0, std, np.nan), mean, std
    n = stat.shape[0]
    s1 = stat.sum(0)
    s2 = (stat ** 2).sum(0)
    m_loo = (s1 - stat) / (n - 1)
    v_loo = np.maximum((s2 - stat ** 2) / (n - 1) - m_loo ** 2, 0.0) * (n - 1) / max(n - 2, 1)
    v_loo = pooled(v_loo)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = (stat - m_loo) / np.sqrt(np.where(v_loo > 0, v_loo, np.nan))
    mean = s1 / n
    with np.errstate(invalid="ignore"):  # NaN cells (boxcar wider than the lag) stay NaN
        std = np.sqrt(pooled(np.maximum(s2 / n - mean ** 2, 0.0) * n / max(n - 1, 1)))
    return z, mean, std


def grid_maxima(z: np.ndarray) -> np.ndarray:
    """T_r = max over every grid cell of realisation r (shape (n_real,))."""
    flat = z.reshape(z.shape[0], -1)
    return np.nanmax(np.where(np.isfinite(flat), flat, -np.inf), axis=1)


def false_alarm_probability(maxima: np.ndarray) -> float:
    """Rank p-value of maxima[0] among maxima[1:] (module notes, step 3)."""
    t0, nulls = maxima[0], maxima[1:]
    return float((1 + np.sum(nulls >= t0)) / (1 + nulls.size))


def threshold(maxima: np.ndarray, fap: float) -> float:
    """T_α (module notes, step 4) from all realisations' maxima; needs n_null + 1 ≥ 1/α."""
    m = np.sort(np.asarray(maxima, float))
    n = m.size
    if not (0 < fap < 1) or n * fap < 1 - 1e-9:
        raise ValueError(f"fap: must be within [{1 / n:.3g}, 1) with {n - 1} nulls, got {fap!r}; "
                         f"add nulls (--nulls) or raise --fap")
    return float(m[min(n - 1, int(math.ceil((1 - fap) * n)) - 1)])
