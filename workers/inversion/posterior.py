"""The Gaussian posterior of the regularized inversion and its evidence-optimal solve.

Split from :mod:`.regularized` (which accumulates the normal equations and packages the
result); the maths is stated there ("Prior and the choice of regularization", "Null
space"). :func:`solve_one` maximises the evidence over τ² for one prior slope p, with the
noise scale known or profiled; :meth:`Posterior.truncate` marginalises the fitted modes
above the reported lmax.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize_scalar

from ..harmonics import lm_arrays, n_coeffs
from .kernels import _check_lmax

__all__ = ["Posterior", "solve_one", "coupling_blocks", "ne_blocks", "TAU2_BOUND_REL", "judge"]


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


def ne_blocks(ne):
    """:func:`coupling_blocks` of normal equations ``ne``, kept in ``ne.eigen`` when it is shared
    (:func:`_whitened_eigen`: a scaled H couples the same parameters)."""
    shared = getattr(ne, "eigen", None)
    if shared is None:
        return coupling_blocks(ne.H, ne.lmax)
    key = ("blocks", int(ne.lmax))
    if key not in shared:
        shared[key] = coupling_blocks(ne.H, ne.lmax)
    return shared[key]


@dataclass(frozen=True)
class Posterior:
    """Gaussian posterior of the real parameters x (:func:`~.kernels.alm_to_real`).

    Attributes: ``mean`` (n,), ``cov`` (n, n), ``prior_var`` (n,), ``variance_ratio`` (n,),
    ``constrained`` (n,) bool, ``tau2`` (prior variance scale τ² [power² sr⁻²]),
    ``prior_slope`` p, ``noise_scale`` (σ multiplier: 1 when σ was given), ``log_evidence``,
    ``null_dim`` (number of eigen-directions with posterior/prior > 0.99), ``fisher`` (the
    data's information matrix βH [power⁻² sr²], no prior), ``fit_lmax`` (the degree the model
    was fitted at; > ``lmax`` after :meth:`truncate`), ``tau2_max`` (the bound the evidence's τ²
    was held to, :func:`solve_one` ``bound_tau2``; None: unbounded) and ``tau2_bounded`` (True when the
    evidence maximum lay beyond it, so τ² = ``tau2_max``).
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
    tau2_max: float | None = None
    tau2_bounded: bool = False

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
                         self.fit_lmax if self.fit_lmax is not None else self.lmax, self.tau2_max,
                         self.tau2_bounded)


def _whitened_eigen(ne, p, blocks):
    """Per-block eigen-decomposition of F^{1/2} H F^{1/2} for prior slope p (module notes).

    When ``ne.eigen`` is a dict, H = ``ne.eigen_scale`` × H_ref for a reference H_ref shared
    by every normal equations given that dict (a study's points: H = H₁/σ²): the
    decomposition of H_ref at (degree, p) is kept there, and a scaled H has the same
    eigenvectors and its eigenvalues × the scale — the same decomposition to rounding, without
    an O(n³) eigh per point."""
    l, m = lm_arrays(ne.lmax)
    f = (l + 1.0) ** (-p) * np.where(m == 0, 1.0, 0.5)
    sf = np.sqrt(f)
    shared, key = getattr(ne, "eigen", None), (int(ne.lmax), float(p))
    if shared is not None and key in shared and len(shared[key][1]) == len(blocks):
        e_ref, Us = shared[key]
        return f, sf, [e * ne.eigen_scale for e in e_ref], Us
    Hp = ne.H * sf[:, None] * sf[None, :]
    es, Us = [], []
    for g in blocks:
        e, U = np.linalg.eigh(Hp[np.ix_(g, g)])
        es.append(np.maximum(e, 0.0))
        Us.append(U)
    if shared is not None:
        shared[key] = ([e / ne.eigen_scale for e in es], Us)
    return f, sf, es, Us


#: directions of the data whose ML amplitude bounds the prior scale (:func:`solve_one`,
#: ``bound_tau2``): eigenvalues e ≥ TAU2_BOUND_REL · e_max of F^{1/2}HF^{1/2}, i.e. singular
#: values ≥ 0.1 of the largest (measured at least a tenth as well as the best direction)
TAU2_BOUND_REL = 1e-2


def solve_one(ne, p, blocks, ratio_cut, fit_noise=False, evidence_only=False, cache=None, bound_tau2=False,
              lmax_out=None):
    """Evidence-optimal posterior of :class:`~.regularized.NormalEquations` ``ne`` for prior
    slope ``p``; ``blocks`` from :func:`coupling_blocks`; ``fit_noise``: profile the noise
    scale (β = N/Q) instead of trusting W. ``evidence_only``: return just the maximal log
    evidence (the cheap part: the model comparison never needs the covariance). ``cache``: a
    dict reused across calls on the same ``ne`` (keeps the eigen-decompositions per p).

    ``bound_tau2``: maximise the evidence over τ² ≤ τ²_max only (a flat hyperprior on
    [0, τ²_max]), τ²_max = max (c_i/e_i)² over the well-measured directions e_i ≥
    :data:`TAU2_BOUND_REL` e_max (c = UᵀF^{1/2}AᵀWd, e the eigenvalues of F^{1/2}HF^{1/2}):
    the largest squared maximum-likelihood amplitude the data show along any direction they
    measure well. A prior wider than every amplitude the data show where they see clearly is
    not what the data say: the evidence gets there only by fitting near-null directions with
    huge amplitudes (the model's misfit, e.g. point sources seen on a narrow band of
    latitudes), and then every mode looks "constrained" against a runaway prior. Measured on
    the city map (lmax 10, one rotation): without the bound τ² ≈ 0.15–0.4 a_00² at tilts 0–60°
    (τ²_max/τ² = 3.8–16: the bound is inactive) but 10^19–10^25 at tilt 75–85° (10^3–10^9 times
    τ²_max). The bound needs no sign of the map (a single signed Y_lm keeps its amplitude).

    ``lmax_out``: return the marginal posterior of l ≤ ``lmax_out`` (``solve_one(...).truncate(lmax_out)``),
    forming only that block of the covariance — O(n_out² n) instead of O(n³) when H is dense."""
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
    qfloor = max(1e-300, 1e-15 * ne.dWd)

    def q_grid(loglams):  # Q(λ) at many λ at once (one (n_λ, n_modes) pass)
        lam = np.exp(np.atleast_1d(loglams))[:, None]
        return np.maximum(ne.dWd - np.sum(c_all ** 2 / (e_all + lam), axis=1), qfloor)

    def neg_log_ev_grid(loglams):
        loglams = np.atleast_1d(loglams)
        lam = np.exp(loglams)[:, None]
        Q = q_grid(loglams)
        occam = 0.5 * np.sum(np.log1p(e_all / lam), axis=1)
        if not fit_noise:
            return occam + 0.5 * Q
        return occam + 0.5 * N * np.log(Q / N) + 0.5 * N

    def neg_log_ev(loglam):
        return float(neg_log_ev_grid(loglam)[0])

    def log_tau2(loglams):  # τ² = 1/(β λ), β = N/Q(λ) when the noise scale is fitted
        loglams = np.atleast_1d(loglams)
        return -loglams + (np.log(q_grid(loglams) / N) if fit_noise else 0.0)

    lo, hi = math.log(emax * 1e-15), math.log(emax * 1e4)
    grid = np.linspace(lo, hi, 121)
    vals = neg_log_ev_grid(grid)
    bounded, tau2_max = False, None
    if bound_tau2:
        well = e_all >= TAU2_BOUND_REL * emax
        tau2_max = float(np.max((c_all[well] / e_all[well]) ** 2))
        tau2_max = tau2_max if tau2_max > 0 else None
    if tau2_max is not None:
        ok = log_tau2(grid) <= math.log(tau2_max)
        if ok.any():
            bounded = not ok[int(np.argmin(vals))]
            vals = np.where(ok, vals, np.inf)
        else:
            tau2_max = None
    i = int(np.argmin(vals))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    if tau2_max is not None and i > 0 and not np.isfinite(vals[i - 1]):
        from scipy.optimize import brentq  # the bound's λ between the last excluded and first allowed point

        g = lambda x: float(log_tau2(x)[0]) - math.log(tau2_max)  # noqa: E731
        a = brentq(g, grid[i - 1], grid[i], xtol=1e-10) if g(grid[i - 1]) > 0 > g(grid[i]) else grid[i]
        a = a + 1e-9  # stay on the allowed side
    res = minimize_scalar(neg_log_ev, bounds=(a, b), method="bounded", options={"xatol": 1e-4})
    loglam = float(res.x) if res.fun <= vals[i] else float(grid[i])
    if tau2_max is not None and float(log_tau2(loglam)[0]) > math.log(tau2_max) + 1e-6:
        loglam = float(grid[i])
    if evidence_only:
        return -float(neg_log_ev(loglam))
    lam = math.exp(loglam)
    Q = max(ne.dWd - float(np.sum(c_all ** 2 / (e_all + lam))), 1e-15 * ne.dWd, 1e-300)
    beta = N / Q if fit_noise else 1.0
    n = ne.H.shape[0]
    n_out = n if lmax_out is None or lmax_out >= ne.lmax else n_coeffs(lmax_out)
    mean = np.zeros(n)
    cov = np.zeros((n_out, n_out))
    ratio = np.ones(n)
    null_dim = 0
    for e, U, g in zip(es, Us, idx):
        d = 1.0 / (e + lam)
        z = U @ (d * (U.T @ rp[g]))
        mean[g] = sf[g] * z
        sel = g < n_out
        if sel.any():
            Uo, go = U[sel], g[sel]
            Cz = (Uo * d[None, :]) @ Uo.T / beta
            cov[np.ix_(go, go)] = Cz * sf[go][:, None] * sf[go][None, :]
        ratio[g] = lam * np.einsum("ik,k,ik->i", U, d, U)
        null_dim += int(np.sum(lam * d > 0.99))
    tau2 = 1.0 / (beta * lam)
    prior_var = tau2 * f
    post = Posterior(ne.lmax, mean, cov, prior_var, ratio, ratio < ratio_cut, tau2, float(p),
                     1.0 / math.sqrt(beta), -float(neg_log_ev(loglam)),
                     null_dim, beta * ne.H[:n_out, :n_out], ne.lmax, tau2_max, bounded)
    return post if n_out == n else post.truncate(lmax_out)  # truncate reads only the leading block


def judge(post: Posterior, ratio_cut: float, caps=(), mean_intensity: float = 0.0,
          extra_var=None) -> tuple[Posterior, dict]:
    """What the data determine: the posterior with the never-seen ground's mean brightness in
    its covariance, and ``constrained`` re-judged (module :mod:`.regularized`, "Null space").

    * The prior is zero-mean, but a transmitter map is not: the ground the beam never sees
      (``caps``, :func:`~.conditioning.never_seen_caps`) has some mean intensity c that no
      datum measures, and the posterior mean silently takes c = 0 there. That error
      c ∫_caps Y_l0 dΩ falls on the zonal modes only (the caps are whole rings): with c of the
      size of the seen ground's mean, ``mean_intensity`` ī = â_00/√(4π) [power sr⁻¹], the
      rank-one term s sᵀ, s_(l,0) = ī ∫_caps Y_l0 dΩ, is added to the covariance (in the pixel
      σ it sits on the caps). On the city map at tilt 60° (caps south of −30°, north of
      +32.9°: 48% of the sphere) a_00 was "constrained" at 0.5–0.64 × the truth (z = −1.9 /
      −2.8, noise-free / SNR 50); with the term its σ covers the error and it is not.
    * When the evidence's τ² sits at its bound (``post.tau2_bounded``, :func:`solve_one`), the
      prior's scale is set by the bound, not by the data, which the model then fits with
      near-null combinations: no mode is constrained (tilt 75–85° on the city map: the
      "constrained" modes correlated −0.3…−0.7 with the truth, 3–6σ off).

    * ``extra_var`` (per real slot, optional): variance no fitted mode holds, added to the
      diagonal (:func:`~.fit_degree.truncation_tail`: the structure above the fitted degree).

    Returns the judged posterior and a dict: ``unseen_fraction`` (area fraction of the caps),
    ``tau2_bounded``, ``n_constrained`` (real slots).
    """
    from .conditioning import cap_projections

    u, y0 = cap_projections(post.lmax, caps)
    l, m = lm_arrays(post.lmax)
    sv = np.zeros(l.size)
    sv[m == 0] = mean_intensity * y0
    cov, ratio = post.cov, post.variance_ratio
    if np.any(sv != 0):
        cov = cov + np.outer(sv, sv)
        ratio = ratio + sv ** 2 / post.prior_var
    if extra_var is not None:
        cov = cov + np.diag(extra_var)
        ratio = ratio + extra_var / post.prior_var
    constrained = (ratio < ratio_cut) & (not post.tau2_bounded)
    out = replace(post, cov=cov, variance_ratio=ratio, constrained=constrained)
    return out, {"unseen_fraction": float(u[0]) if u.size else 0.0, "tau2_bounded": bool(post.tau2_bounded),
                 "n_constrained": int(np.count_nonzero(constrained))}
