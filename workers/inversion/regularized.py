r"""General regularized inversion: any beam, line width, axis tilt, and gaps in time.

Model (:mod:`.kernels`): power[k, j] = Σ_i A[(k, j), i] x_i + noise, with x the real
parametrisation of a real map's a_lm (:func:`~.kernels.alm_to_real`) and
A_k = K_R diag(c_R(t_k)) + K_I diag(c_I(t_k)) built on the *actual* time bins, so partial
rotational-phase coverage (where the harmonics mix) is modelled exactly.

Normal equations
----------------
H = AᵀWA and r = AᵀWd (W = 1/σ² per pixel) are accumulated block by block
(:class:`NormalEquations`; ``a + b`` merges two, so Dask tasks can tree-reduce them). For
weights that factor as w_t(k) w_c(j) (scalar σ, σ per time bin, σ per channel, whole-bin
gaps) a block costs O(n_t n² + n_chan n²) without forming A:
H = M_RR∘G_RR + M_RI∘G_RI + M_RIᵀ∘G_RIᵀ + M_II∘G_II, with G_XY = K_Xᵀ diag(w_c) K_Y and
M_XY = c_Xᵀ diag(w_t) c_Y (∘: elementwise). Other weight patterns use an explicit loop.

Prior and the choice of regularization
--------------------------------------
Gaussian prior x ~ N(0, τ² F), F diagonal with per-l variance shape f_l = (l + 1)^(−p),
shared equally by Re and Im (E|a_lm|² = τ² f_l for every m). τ² (and the noise scale
when σ is not given, profiled analytically) maximise the Bayesian evidence
p(d | τ², p) [1]_ [2]_; with ``prior_slope="auto"`` p ∈ {0, 1, 2, 3} is also chosen by
evidence. With H' = F^{1/2} H F^{1/2} = U diag(e) Uᵀ and λ = 1/(β τ²), the log evidence is
−½ Σ ln(1 + e_i/λ) − ½ β Q(λ) + (N/2) ln β with Q(λ) = dᵀWd − Σ (U_iᵀ F^{1/2} r)²/(e_i + λ);
for unknown noise β = N/Q(λ). H is block diagonal in |m| for whole, uniform rotations
and is then diagonalised block by block.

Null space
----------
A mode is *constrained* when its posterior variance is below half its prior variance.
Directions with e_i = 0 keep posterior = prior exactly (mean 0, σ = prior σ): never a
confident zero. In the limb (delta-beam) limit the null space is: at θ = 0 every odd l + m
(the two equal-Doppler limb points are mirror images in the equator); at any tilt the
zonal odd modes m = 0, l odd, because the two limb points with the same Doppler shift are
related by a half-turn about the axis perpendicular to the line of sight and the spin,
which maps Y_l0 → (−1)^l Y_l0. A finite beam lifts these degeneracies only weakly.

References
----------
.. [1] MacKay, D. J. C. (1992), "Bayesian interpolation", Neural Computation 4, 415.
.. [2] Luger, R. et al. (2021), "Mapping stellar surfaces III: an efficient, scalable and
   open-source Doppler imaging model" (starry), Sec. on the linear solve.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from ..geometry import Planet
from ..grids import FrequencyGrid, TimeGrid
from ..harmonics import lm_arrays, n_coeffs
from .kernels import (InversionResult, ResponseKernel, _check_lmax, _column_factors,
                      _kernel_pos, real_to_alm, response_kernel)

__all__ = ["NormalEquations", "Posterior", "invert_regularized", "PRIOR_SLOPES"]

#: prior slopes p tried by ``prior_slope="auto"``
PRIOR_SLOPES = (0.0, 1.0, 2.0, 3.0)
CONSTRAINED_RATIO = 0.5


def _weights(noise_sigma, shape, power):
    """Split 1/σ² into (w_t (n_t,), w_c (n_c,)) or a full (n_t, n_c) array; NaN data → 0."""
    nt, nc = shape
    finite = np.isfinite(power)
    if noise_sigma is None:
        s = np.ones(())
    else:
        s = np.asarray(noise_sigma, float)
        if np.any(~np.isfinite(s)) or np.any(s <= 0):
            raise ValueError("noise_sigma: must be finite and > 0 [power units]")
    if s.ndim == 1 and s.size == nt and nt != nc:
        s = s[:, None]
    try:
        s = np.broadcast_to(s, shape) if s.ndim == 2 else s
    except ValueError:
        raise ValueError(f"noise_sigma: must be a scalar or broadcast to {shape}, got shape "
                         f"{np.shape(noise_sigma)}") from None
    rows_ok = finite.all(axis=1)
    if not np.all(finite | ~rows_ok[:, None]):  # scattered NaN pixels → full weights
        w = np.where(finite, 1.0 / np.broadcast_to(s, shape) ** 2, 0.0)
        return None, None, w
    wt = rows_ok.astype(float)
    wc = np.ones(nc)
    if s.ndim == 0:
        wt = wt / float(s) ** 2
    elif s.ndim == 1:
        wc = 1.0 / s ** 2
    else:
        s2 = s * s
        sep = s2[:, :1] * s2[:1, :] / s2[0, 0]
        if np.allclose(s2, sep, rtol=1e-12, atol=0):
            wt, wc = wt / s2[:, 0], s2[0, 0] / s2[0, :]
        else:
            return None, None, np.where(finite, 1.0 / s2, 0.0)
    return wt, wc, None


@dataclass
class NormalEquations:
    """Accumulated normal equations of the real-parametrised problem (module notes).

    Attributes
    ----------
    lmax : int
    H : ndarray, shape (n, n)
        AᵀWA, n = (lmax+1)².
    rhs : ndarray, shape (n,)
        AᵀWd.
    dWd : float
        dᵀWd (needed by the evidence).
    n_data : int
        Number of data with non-zero weight.
    noise_known : bool
        True when W = 1/σ² with the true σ; False for unit weights (the noise scale is then
        estimated by the evidence). Blocks of both kinds cannot be merged.
    """

    lmax: int
    H: np.ndarray = None
    rhs: np.ndarray = None
    dWd: float = 0.0
    n_data: int = 0
    noise_known: bool = False
    _empty: bool = field(default=True, repr=False)

    def __post_init__(self):
        _check_lmax(self.lmax)
        n = n_coeffs(self.lmax)
        if self.H is None:
            self.H = np.zeros((n, n))
        if self.rhs is None:
            self.rhs = np.zeros(n)

    def add_block(self, power, times: TimeGrid, kernel: ResponseKernel, *, noise_sigma=None,
                  mask=None) -> "NormalEquations":
        """Accumulate one block of spectrogram rows (in place; returns ``self``).

        Parameters
        ----------
        power : ndarray, shape (times.n, kernel.freqs.n)
            Data [power units]; NaN marks missing pixels (whole NaN rows: gaps in time).
        times : TimeGrid
            The block's time bins (any start: blocks may be disjoint or overlapping).
        kernel : ResponseKernel
            Built for the same lmax, channels and axis.
        noise_sigma : float or ndarray, optional
            σ per pixel [power units]: scalar, (n_t,), (n_chan,) or (n_t, n_chan). None: unit
            weights, noise scale estimated in :meth:`solve`.
        mask : ndarray of bool, shape (times.n,), optional
            Time bins to use (False: gap).
        """
        if kernel.lmax != self.lmax:
            raise ValueError(f"kernel: lmax {kernel.lmax} differs from the normal equations' {self.lmax}")
        power = np.asarray(power, float)
        shape = (times.n, kernel.freqs.n)
        if power.shape != shape:
            raise ValueError(f"power: expected shape (times, frequency) = {shape}, got {power.shape}")
        known = noise_sigma is not None
        if not self._empty and known != self.noise_known:
            raise ValueError("noise_sigma: cannot mix blocks with and without noise_sigma")
        if mask is not None:
            mask = np.asarray(mask, bool)
            if mask.shape != (times.n,):
                raise ValueError(f"mask: expected shape ({times.n},), got {mask.shape}")
            power = np.where(mask[:, None], power, np.nan)
        wt, wc, w2 = _weights(noise_sigma, shape, power)
        d = np.where(np.isfinite(power), power, 0.0)
        cR, cI = _column_factors(self.lmax, times, kernel.period)
        KR, KI = _kernel_pos(kernel)
        if w2 is None:
            GRR = KR.T @ (wc[:, None] * KR)
            GRI = KR.T @ (wc[:, None] * KI)
            GII = KI.T @ (wc[:, None] * KI)
            MRR = cR.T @ (wt[:, None] * cR)
            MRI = cR.T @ (wt[:, None] * cI)
            MII = cI.T @ (wt[:, None] * cI)
            self.H += MRR * GRR + MRI * GRI + MRI.T * GRI.T + MII * GII
            dw = d * wc[None, :]
            self.rhs += ((wt[:, None] * cR) * (dw @ KR)).sum(0) + ((wt[:, None] * cI) * (dw @ KI)).sum(0)
            self.dWd += float(np.sum(wt[:, None] * wc[None, :] * d * d))
            self.n_data += int(np.count_nonzero(wt)) * int(np.count_nonzero(wc))
        else:
            n = KR.shape[1]
            step = max(1, int(2e7 // (shape[1] * n)))
            for k0 in range(0, times.n, step):
                sl = slice(k0, k0 + step)
                A = cR[sl, None, :] * KR[None] + cI[sl, None, :] * KI[None]  # (nk, nch, n)
                Aw = A * w2[sl, :, None]
                self.H += np.einsum("kjp,kjq->pq", Aw, A)
                self.rhs += np.einsum("kjp,kj->p", Aw, d[sl])
            self.dWd += float(np.sum(w2 * d * d))
            self.n_data += int(np.count_nonzero(w2))
        self.noise_known = known
        self._empty = False
        return self

    @classmethod
    def from_block(cls, power, times, kernel, **kw) -> "NormalEquations":
        """Pure form of :meth:`add_block` (a new object), convenient as a Dask task."""
        return cls(kernel.lmax).add_block(power, times, kernel, **kw)

    def __add__(self, other: "NormalEquations") -> "NormalEquations":
        if not isinstance(other, NormalEquations):
            return NotImplemented
        if other.lmax != self.lmax:
            raise ValueError(f"lmax: cannot merge normal equations of lmax {self.lmax} and {other.lmax}")
        if not (self._empty or other._empty) and self.noise_known != other.noise_known:
            raise ValueError("noise_sigma: cannot merge blocks with and without noise_sigma")
        out = NormalEquations(self.lmax, self.H + other.H, self.rhs + other.rhs,
                              self.dWd + other.dWd, self.n_data + other.n_data,
                              self.noise_known if not self._empty else other.noise_known,
                              self._empty and other._empty)
        return out

    merge = __add__

    def solve(self, prior_slope="auto", *, constrained_ratio: float = CONSTRAINED_RATIO) -> "Posterior":
        """Evidence-optimal posterior (module notes). ``prior_slope``: p ≥ 0 or ``"auto"``."""
        if self._empty or self.n_data == 0:
            raise ValueError("normal equations: no data accumulated (add_block first)")
        if prior_slope == "auto":
            slopes = PRIOR_SLOPES
        else:
            if not (isinstance(prior_slope, (int, float)) and np.isfinite(prior_slope) and 0 <= prior_slope <= 10):
                raise ValueError(f"prior_slope: must be 'auto' or a number in [0, 10], got {prior_slope!r}")
            slopes = (float(prior_slope),)
        best = None
        blocks = _blocks(self.H, self.lmax)
        for p in slopes:
            post = _solve_one(self, p, blocks, constrained_ratio)
            if best is None or post.log_evidence > best.log_evidence:
                best = post
        return best


def _blocks(H, lmax):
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
    ``null_dim`` (number of eigen-directions with posterior/prior > 0.99).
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


def _solve_one(ne: NormalEquations, p, blocks, ratio_cut):
    l, _ = lm_arrays(ne.lmax)
    _, m = lm_arrays(ne.lmax)
    f = (l + 1.0) ** (-p) * np.where(m == 0, 1.0, 0.5)
    sf = np.sqrt(f)
    Hp = ne.H * sf[:, None] * sf[None, :]
    rp = ne.rhs * sf
    es, Us, idx = [], [], []
    for g in blocks:
        e, U = np.linalg.eigh(Hp[np.ix_(g, g)])
        es.append(np.maximum(e, 0.0))
        Us.append(U)
        idx.append(g)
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
        if ne.noise_known:
            return occam + 0.5 * Q
        return occam + 0.5 * N * math.log(Q / N) + 0.5 * N

    lo, hi = math.log(emax * 1e-15), math.log(emax * 1e4)
    grid = np.linspace(lo, hi, 121)
    vals = np.array([neg_log_ev(g) for g in grid])
    i = int(np.argmin(vals))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = minimize_scalar(neg_log_ev, bounds=(a, b), method="bounded", options={"xatol": 1e-4})
    loglam = float(res.x) if res.fun <= vals[i] else float(grid[i])
    lam = math.exp(loglam)
    Q = max(ne.dWd - float(np.sum(c_all ** 2 / (e_all + lam))), 1e-15 * ne.dWd, 1e-300)
    beta = 1.0 if ne.noise_known else N / Q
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
                     1.0 if ne.noise_known else 1.0 / math.sqrt(beta), -float(neg_log_ev(loglam)),
                     null_dim)


def _check_regularized_input(power, times, freqs, planet, lmax):
    _check_lmax(lmax)
    power = np.asarray(power)
    if power.shape != (times.n, freqs.n):
        raise ValueError(f"power: expected shape (times, frequency) = {(times.n, freqs.n)}, "
                         f"got {power.shape}")
    nyq = int(math.floor(planet.period / (2 * times.step) - 1e-9))
    if lmax > nyq:
        raise ValueError(f"lmax: time bins of {times.step:g} s resolve harmonics m <= {nyq}, "
                         f"got lmax={lmax}")
    b = planet.doppler_span
    n_in = int(np.sum(np.abs(freqs.centers) < b))
    if n_in < lmax + 1:
        raise ValueError(f"lmax: {n_in} channels inside (-B, B) resolve lmax <= {max(n_in - 1, 0)}, "
                         f"got lmax={lmax}")


def invert_regularized(power, times: TimeGrid, freqs: FrequencyGrid, planet: Planet, model,
                       lmax: int = 20, *, noise_sigma=None, mask=None, phase0: float = 0.0,
                       prior_slope="auto", kernel: ResponseKernel | None = None,
                       constrained_ratio: float = CONSTRAINED_RATIO) -> InversionResult:
    """Bayesian (evidence-regularized) least-squares map for any beam, axis and time coverage.

    Parameters
    ----------
    power : ndarray, shape (times.n, freqs.n)
        Spectrogram (README "Power"); NaN marks missing pixels/rows.
    times : TimeGrid
        Time bins of ``power`` [s since the phase origin]; any coverage.
    freqs : FrequencyGrid
    planet : Planet
        Radius, period and axis (θ, φ) — any tilt.
    model : emission model
        Horizon, Gaussian or delta, with any line width.
    lmax : int
        Largest degree (default 20).
    noise_sigma : float or ndarray, optional
        σ per pixel [power units] (scalar, (n_t,), (n_chan,), (n_t, n_chan)). None: unit
        weights, noise scale estimated by the evidence.
    mask : ndarray of bool, shape (times.n,), optional
        Time bins to use (False: gap).
    phase0 : float
        Extra rotation angle ψ₀ [rad].
    prior_slope : float or "auto"
        p of the per-l prior variance shape (l+1)^(−p); "auto" picks from
        :data:`PRIOR_SLOPES` by evidence.
    kernel : ResponseKernel, optional
        Pre-built kernel (reused across calls); default :func:`~.kernels.response_kernel`.
    constrained_ratio : float
        Posterior/prior variance below which a mode counts as constrained (default 0.5).

    Returns
    -------
    InversionResult
        ``alm`` posterior mean, ``alm_sigma`` posterior σ, ``constrained`` mask,
        ``regularization`` = τ², ``covariance`` of the real parameters, ``power_spectrum``
        of the data (whole uniform rotations) or else of the posterior model
        (``info["power_spectrum_source"]``).
    """
    _check_regularized_input(power, times, freqs, planet, lmax)
    if kernel is None:
        kernel = response_kernel(lmax, planet, model, freqs, phase0=phase0)
    elif kernel.lmax != lmax or kernel.freqs != freqs:
        raise ValueError("kernel: built for a different lmax or frequency grid")
    ne = NormalEquations(lmax).add_block(power, times, kernel, noise_sigma=noise_sigma, mask=mask)
    post = ne.solve(prior_slope, constrained_ratio=constrained_ratio)
    return result_from_posterior(post, kernel, power, times, planet, model, mask=mask)


def result_from_posterior(post: Posterior, kernel: ResponseKernel, power=None, times=None,
                          planet=None, model=None, mask=None) -> InversionResult:
    """Package a :class:`Posterior` as an :class:`~.kernels.InversionResult`."""
    lmax = post.lmax
    l, m = lm_arrays(lmax)
    alm = real_to_alm(post.mean, lmax)
    var = np.diag(post.cov)
    pos = l * l + l + np.abs(m)
    negi = l * l + l - np.abs(m)
    vtot = np.where(m == 0, var[pos], var[pos] + var[negi])
    constrained = np.where(m == 0, post.constrained[pos], post.constrained[pos] & post.constrained[negi])
    spec, src = None, "model"
    if power is not None and times is not None and planet is not None and model is not None \
            and np.all(np.isfinite(power)) and (mask is None or np.all(mask)):
        from .analytic import power_spectrum
        try:
            spec, src = power_spectrum(power, times, kernel.freqs, planet, model, lmax), "data"
        except ValueError:
            spec = None
    if spec is None:
        W = model.equivalent_width if model is not None else 1.0
        Pt = np.zeros((lmax + 1, kernel.freqs.n), complex)
        for mm in range(lmax + 1):
            sel = m == mm
            Pt[mm] = alm[sel] @ kernel.values[sel]
        spec = np.abs(Pt / (W * kernel.freqs.step)) ** 2
    return InversionResult(
        method="regularized", lmax=lmax, alm=alm, alm_sigma=np.sqrt(vtot), constrained=constrained,
        variance_ratio=post.variance_ratio, regularization=post.tau2,
        regularization_name=f"prior variance tau^2 (evidence maximum), v_l = tau^2 (l+1)^-{post.prior_slope:g}",
        power_spectrum=spec, harmonics=np.arange(lmax + 1), covariance=post.cov,
        info={"prior_slope": post.prior_slope, "log_evidence": post.log_evidence,
              "noise_scale": post.noise_scale, "null_dim": post.null_dim,
              "power_spectrum_source": src,
              "kernel_model": kernel.model, "tilt": kernel.tilt, "azimuth": kernel.azimuth})
