"""The Gaussian posterior of the regularized inversion and its evidence-optimal solve.

Split from :mod:`.regularized` (which accumulates the normal equations and packages the
result); the maths is stated there ("Prior and the choice of regularization", "Null
space"). :func:`solve_one` maximises the evidence over τ² for one prior slope p, with the
noise scale known or profiled; :meth:`Posterior.truncate` marginalises the fitted modes
above the reported lmax.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from ..harmonics import lm_arrays, n_coeffs
from .kernels import _check_lmax

__all__ = ["Posterior", "solve_one", "coupling_blocks"]


def coupling_blocks(H, lmax):
    """Index groups of parameters that H couples: per |m| if cross-|m| terms vanish, else all."""
    _, m = lm_arrays(lmax)
    am = np.abs(m)
    groups = [np.flatnonzero(am == k) for k in range(lmax + 1)]
    scale = np.max(np.abs(H)) if H.size else 0.0
    if scale == 0:
        return groups
    same = am[:, None] == am[None, :]
    if np.max(np.where(same, 0.0, np.abs(H))) <= 1e-12 * scale:
        return groups
    return [np.arange(H.shape[0])]


@dataclass(frozen=True)
class Posterior:
    """Gaussian posterior of the real parameters x (:func:`~.kernels.alm_to_real`).

    Attributes: ``mean`` (n,), ``cov`` (n, n), ``prior_var`` (n,), ``variance_ratio`` (n,),
    ``constrained`` (n,) bool, ``tau2`` (prior variance scale τ² [power² sr⁻²]),
    ``prior_slope`` p, ``noise_scale`` (σ multiplier: 1 when σ was given), ``log_evidence``,
    ``null_dim`` (number of eigen-directions with posterior/prior > 0.99), ``fisher`` (the
    data's information matrix βH [power⁻² sr²], no prior), ``fit_lmax`` (the degree the model
    was fitted at; > ``lmax`` after :meth:`truncate`).
    """

    lmax: int
    mean: np.ndarray
    cov: np.ndarray
    prior_var: np.ndarray
    variance_ratio: np.ndarray
    constrained: np.ndarray
    tau2: float
    prior_slope: float
    noise_scale: float
    log_evidence: float
    null_dim: int
    fisher: np.ndarray | None = None
    fit_lmax: int | None = None

    def truncate(self, lmax: int) -> "Posterior":
        """The marginal posterior of the modes l ≤ ``lmax`` (a Gaussian's marginal is its
        sub-vector and sub-block: the packing is l-major, so these are the first
        (lmax+1)² slots). The higher modes stay in the fit and are integrated out."""
        _check_lmax(lmax, self.lmax)
        n = n_coeffs(lmax)
        cov, pv = self.cov[:n, :n], self.prior_var[:n]
        sp = 1.0 / np.sqrt(pv)
        w = np.linalg.eigvalsh(cov * sp[:, None] * sp[None, :])  # posterior/prior per direction
        return Posterior(lmax, self.mean[:n], cov, pv, self.variance_ratio[:n], self.constrained[:n],
                         self.tau2, self.prior_slope, self.noise_scale, self.log_evidence,
                         int(np.sum(w > 0.99)), None if self.fisher is None else self.fisher[:n, :n],
                         self.fit_lmax if self.fit_lmax is not None else self.lmax)


def _whitened_eigen(ne, p, blocks):
    """Per-block eigen-decomposition of F^{1/2} H F^{1/2} for prior slope p (module notes)."""
    l, m = lm_arrays(ne.lmax)
    f = (l + 1.0) ** (-p) * np.where(m == 0, 1.0, 0.5)
    sf = np.sqrt(f)
    Hp = ne.H * sf[:, None] * sf[None, :]
    es, Us = [], []
    for g in blocks:
        e, U = np.linalg.eigh(Hp[np.ix_(g, g)])
        es.append(np.maximum(e, 0.0))
        Us.append(U)
    return f, sf, es, Us


def solve_one(ne, p, blocks, ratio_cut, fit_noise=False, evidence_only=False, cache=None):
    """Evidence-optimal posterior of :class:`~.regularized.NormalEquations` ``ne`` for prior
    slope ``p``; ``blocks`` from :func:`coupling_blocks`; ``fit_noise``: profile the noise
    scale (β = N/Q) instead of trusting W. ``evidence_only``: return just the maximal log
    evidence (the cheap part: the model comparison never needs the covariance). ``cache``: a
    dict reused across calls on the same ``ne`` (keeps the eigen-decompositions per p)."""
    cache = {} if cache is None else cache
    if p not in cache:
        cache[p] = _whitened_eigen(ne, p, blocks)
    f, sf, es, Us = cache[p]
    rp = ne.rhs * sf
    idx = list(blocks)
    e_all = np.concatenate(es)
    c_all = np.concatenate([U.T @ rp[g] for U, g in zip(Us, idx)])
    emax = float(e_all.max()) if e_all.size else 0.0
    N = ne.n_data
    if emax <= 0:
        raise ValueError("normal equations: the data constrain no mode (all kernels vanish)")

    def neg_log_ev(loglam):
        lam = math.exp(loglam)
        Q = max(ne.dWd - float(np.sum(c_all ** 2 / (e_all + lam))), 1e-300, 1e-15 * ne.dWd)
        occam = 0.5 * float(np.sum(np.log1p(e_all / lam)))
        if not fit_noise:
            return occam + 0.5 * Q
        return occam + 0.5 * N * math.log(Q / N) + 0.5 * N

    def neg_log_ev_grid(loglams):  # neg_log_ev at many λ at once (one (n_λ, n_modes) pass)
        lam = np.exp(loglams)[:, None]
        Q = np.maximum(ne.dWd - np.sum(c_all ** 2 / (e_all + lam), axis=1), max(1e-300, 1e-15 * ne.dWd))
        occam = 0.5 * np.sum(np.log1p(e_all / lam), axis=1)
        if not fit_noise:
            return occam + 0.5 * Q
        return occam + 0.5 * N * np.log(Q / N) + 0.5 * N

    lo, hi = math.log(emax * 1e-15), math.log(emax * 1e4)
    grid = np.linspace(lo, hi, 121)
    vals = neg_log_ev_grid(grid)
    i = int(np.argmin(vals))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = minimize_scalar(neg_log_ev, bounds=(a, b), method="bounded", options={"xatol": 1e-4})
    loglam = float(res.x) if res.fun <= vals[i] else float(grid[i])
    if evidence_only:
        return -float(neg_log_ev(loglam))
    lam = math.exp(loglam)
    Q = max(ne.dWd - float(np.sum(c_all ** 2 / (e_all + lam))), 1e-15 * ne.dWd, 1e-300)
    beta = N / Q if fit_noise else 1.0
    n = ne.H.shape[0]
    mean = np.zeros(n)
    cov = np.zeros((n, n))
    ratio = np.ones(n)
    null_dim = 0
    for e, U, g in zip(es, Us, idx):
        d = 1.0 / (e + lam)
        z = U @ (d * (U.T @ rp[g]))
        mean[g] = sf[g] * z
        Cz = (U * d[None, :]) @ U.T / beta
        cov[np.ix_(g, g)] = Cz * sf[g][:, None] * sf[g][None, :]
        ratio[g] = lam * np.einsum("ik,k,ik->i", U, d, U)
        null_dim += int(np.sum(lam * d > 0.99))
    tau2 = 1.0 / (beta * lam)
    prior_var = tau2 * f
    return Posterior(ne.lmax, mean, cov, prior_var, ratio, ratio < ratio_cut, tau2, float(p),
                     1.0 / math.sqrt(beta), -float(neg_log_ev(loglam)),
                     null_dim, beta * ne.H, ne.lmax)
