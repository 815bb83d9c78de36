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
           "sub_kernel", "truncation_tail", "TAIL_RATIO_MAX"]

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


#: largest ratio of successive bands' leakage used to sum the tail (:func:`truncation_tail`)
TAIL_RATIO_MAX = 0.9


def _marginal_variances(ne, lmax_fit: int, n: int, p: float, tau2: float, beta: float) -> np.ndarray:
    """Posterior variances of the first ``n`` real slots when the map is fitted at degree
    ``lmax_fit`` under fixed hyperparameters (prior τ² (l+1)^(−p), noise precision β)."""
    from ..harmonics import lm_arrays
    from .posterior import _whitened_eigen, coupling_blocks, ne_blocks

    sub = ne.truncate(lmax_fit) if lmax_fit < ne.lmax else ne
    if getattr(sub, "eigen", None) is not None:
        # shared decompositions of F^{1/2} H F^{1/2} = U diag(e) Uᵀ (a study's points): the
        # precision βH + (τ²F)⁻¹ = F^{-1/2} (βH' + I/τ²) F^{-1/2} has the diagonal inverse
        # f_i Σ_k U_ik² / (β e_k + 1/τ²), the same values as the inverse below, in O(n²)
        blocks = ne_blocks(sub)
        f, _, es, Us = _whitened_eigen(sub, p, blocks)
        out = np.zeros(n)
        for g, e, U in zip(blocks, es, Us):
            keep = g < n
            if np.any(keep):
                out[g[keep]] = f[g[keep]] * ((U[keep] ** 2) @ (1.0 / (beta * e + 1.0 / tau2)))
        return out
    l, m = lm_arrays(lmax_fit)
    prec = beta * sub.H + np.diag(1.0 / (tau2 * (l + 1.0) ** (-p) * np.where(m == 0, 1.0, 0.5)))
    out = np.zeros(n)
    for g in coupling_blocks(sub.H, lmax_fit):
        keep = g < n
        if np.any(keep):
            out[g[keep]] = np.diag(np.linalg.inv(prec[np.ix_(g, g)]))[keep]
    return out


def truncation_tail(ne, lmax: int, p: float, tau2: float, beta: float) -> tuple[np.ndarray, float] | None:
    r"""Variance the structure above the fitted degree L = ``ne.lmax`` adds to the reported
    slots l ≤ ``lmax`` (real parametrisation), extrapolated from the bands the fit does hold.

    Integrating a band of degrees out widens the reported σ² by that band's leakage into
    them. With L_mid = ⌊(lmax + L)/2⌋, the two bands (lmax, L_mid] and (L_mid, L] widen it by
    d₁ and d₂ (same τ², p, β: the fitted ones). The leakage falls from band to band (the beam
    and the channels smooth high l: median ratio q = d₂/d₁ ≈ 0.4–0.55 on the city map), so
    the bands above L, which no datum-model holds, add ≈ d₂ q/(1 − q) (a geometric tail; q
    clipped to [0, :data:`TAIL_RATIO_MAX`]). Measured on the city map (tilt 30°, one rotation,
    L = 48): within 1σ / 2σ, lmax 20 noise-free 59 / 80 % → 68 / 90 %, SNR 200 60 / 80 % →
    68 / 90 %, lmax 10 noise-free 63 / 90 % → 68 / 94 %.

    The caller (:func:`~.regularized.solve_map`) weights it by the share of the residual that
    is structure, 1 − 1/s² for a fitted noise scale s against a recorded σ (1 with unit
    weights, 0 when the residual is the recorded noise): at SNR 50 (s ≈ 1.1) the unweighted
    tail made σ conservative (tilt 30°, lmax 20: 80 % within 1σ).

    Returns ``(tail, q)`` (tail per slot [(power sr⁻¹)²], median q over the slots), or None
    when L − lmax < 2 (no two bands to compare).
    """
    if ne.lmax - lmax < 2:
        return None
    n = n_coeffs(lmax)
    mid = (lmax + ne.lmax) // 2
    v0, v1, v2 = (_marginal_variances(ne, L, n, p, tau2, beta) for L in (lmax, mid, ne.lmax))
    d1, d2 = np.maximum(v1 - v0, 0.0), np.maximum(v2 - v1, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.clip(np.where(d1 > 0, d2 / d1, 0.0), 0.0, TAIL_RATIO_MAX)
    return d2 * q / (1.0 - q), float(np.median(q))
