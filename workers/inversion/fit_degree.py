"""The internal degree a map is fitted at, chosen by the evidence (issue 14).

A real map (a city catalogue) has power at every l, and the data see it. Fitted at l ≤ lmax
alone, that power is forced into the reported modes — a bias that grows relative to σ with
the SNR (tilt 30°, lmax 20: truth correlation 0.93 → 0.08 from SNR 50 to 200). So the normal
equations are accumulated at a higher degree ``top`` (:func:`default_fit_lmax`) and the map
is fitted at the internal degree L ∈ :func:`fit_lmax_candidates` of largest Bayesian
evidence p(d | L) (the prior slope, τ² and noise scale maximised for each L, as in
:meth:`~.regularized.NormalEquations.solve`); the modes lmax < l ≤ L are then integrated out
(:meth:`~.posterior.Posterior.truncate`). The normal equations at L are the leading block of
those at ``top`` (l-major packing), so trying several L costs only their eigen-decompositions.

Why by evidence and not a fixed factor: a fixed L = ⌈2.4·lmax⌉ = 24 at lmax 10 left the
tilt-30° correlation falling from 0.982 (SNR 50) to 0.966 (noise-free), while the city map's
evidence keeps rising up to L = 48 (by ≈ 10⁴ at SNR 200) and L = 48 gives 0.987 → 0.989. A
map with no power above a few l gains no evidence from the extra modes (their Occam factor
costs it), so the evidence does not force a high L where nothing is there to fit.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..geometry import Planet
from ..grids import FrequencyGrid, TimeGrid
from ..harmonics import n_coeffs
from .kernels import ResponseKernel

__all__ = ["FIT_LMAX_FACTOR", "FIT_LMAX_CAP", "default_fit_lmax", "fit_lmax_candidates", "select_fit_lmax",
           "sub_kernel"]

#: smallest internal degree tried, as a multiple of the reported lmax. Measured on the city
#: map (tilt 30°, lmax 20, SNR 50, 4 seeds): 2.0 leaves 66% / 86% of the components within
#: 1σ / 2σ, 2.4 gives 74% / 92%
FIT_LMAX_FACTOR = 2.4
#: largest internal degree (cost: the kernel build grows ~L³, the covariance L⁴ in memory);
#: the grids can lower it (Nyquist in time, channels inside ±B)
FIT_LMAX_CAP = 48


def default_fit_lmax(lmax: int, times: TimeGrid, freqs: FrequencyGrid, planet: Planet) -> int:
    """Degree to build the kernel and normal equations at: :data:`FIT_LMAX_CAP`, lowered to
    what the grids resolve (Nyquist in time, channels inside ±B), never below ``lmax``. The
    internal degree the map is fitted at is then chosen ≤ this by :func:`select_fit_lmax`."""
    nyq = int(math.floor(planet.period / (2 * times.step) - 1e-9))
    n_in = int(np.sum(np.abs(freqs.centers) < planet.doppler_span))
    return max(lmax, min(FIT_LMAX_CAP, nyq, n_in - 1))


def fit_lmax_candidates(lmax: int, top: int) -> list[int]:
    """Internal degrees tried: lmax itself (the band-limited model, right for a map with no
    power above lmax), ⌈:data:`FIT_LMAX_FACTOR`·lmax⌉, ``top`` and the midpoint of the last
    two (all clipped to [lmax, top]; lmax 20, top 48: 20 and 48)."""
    lo = max(lmax, min(math.ceil(FIT_LMAX_FACTOR * lmax), top))
    return sorted({lmax, lo, (lo + top) // 2, top})


def select_fit_lmax(ne, lmax: int, *, prior_slope="auto", noise_scale=None, bound_tau2=False):
    """The normal equations ``ne`` (fitted at ``ne.lmax``) truncated to the candidate internal
    degree (:func:`fit_lmax_candidates`) of largest log evidence, and that degree's
    (log evidence, slope, noise mode, blocks, cache) from
    :meth:`~.regularized.NormalEquations.best_model`, so the solve reuses its eigenvectors.
    ``bound_tau2``: every candidate's τ² bounded (:func:`~.posterior.solve_one`)."""
    best = None
    for fl in fit_lmax_candidates(lmax, ne.lmax):
        sub = ne if fl == ne.lmax else ne.truncate(fl)
        model = sub.best_model(prior_slope, noise_scale=noise_scale, bound_tau2=bound_tau2)
        if best is None or model[0] > best[1][0]:
            best = (sub, model)
    return best


def sub_kernel(kernel: ResponseKernel, lmax: int) -> ResponseKernel:
    """The rows l ≤ ``lmax`` of a kernel (l-major packing: the first (lmax+1)² rows)."""
    return replace(kernel, lmax=lmax, values=kernel.values[:n_coeffs(lmax)])
