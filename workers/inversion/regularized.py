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

Structure above lmax, the noise scale, and what the posterior means
-------------------------------------------------------------------
A real map has power at every l; the data see it. Fitted at l ≤ lmax alone, that power is
forced into the reported modes, a bias that grows relative to σ with the SNR (issue 14). So
the normal equations are accumulated at a higher degree (:func:`default_fit_lmax`, 48 where
the grids allow), the map is fitted at the internal degree L of largest evidence among
lmax, ⌈2.4·lmax⌉, 48 and their midpoint (:mod:`.fit_degree`; L = 48 on the city map at every
SNR, L = lmax on a map with no power above lmax), with the same prior spectrum, and the
reported l ≤ lmax are the *marginal* posterior (:meth:`Posterior.truncate`): the higher modes
are integrated out, their leakage sits in the reported σ. What remains above L is absorbed
by the noise scale, which is fitted whenever that gains more than ½ ln N of evidence over
the recorded σ (:meth:`NormalEquations.solve`, ``"auto"``; on the city map at SNR 50 it is
1.11 × the recorded σ at L = 48).

The posterior is Gaussian: mean = E[a | d] under the prior N(0, τ² F), σ = its marginal
standard deviation. It is a *shrinkage* estimate: each eigen-direction of the data is
scaled by e/(e + λ) (module notes above), so poorly measured modes are pulled toward 0.
Measured on the city map (lmax 20, horizon beam, one rotation; slope of the recovered a_lm
regressed on the truth over the visible modes, ``benchmarks/bench_high_snr.py``'s truth):
0.74 (tilt 0) and 0.38 (tilt 30°) at SNR 5, 0.98 / 0.84 at SNR 20, 1.00 / 0.96 at SNR 50.
|mean − truth| includes this bias, which σ covers only as well as the prior's spectrum
describes the map. Trust it where ``constrained`` (data dominate the prior) and the SNR is
≳ 20; on the city map at SNR 50 (4 seeds) the constrained real components fall within
1σ / 2σ for 72.8% / 96.9% (tilt 0, lmax 20), 71.6% / 97.0% (tilt 0, lmax 10), 74.4% / 92.5%
(tilt 30°, lmax 20) and 81.2% / 96.6% (tilt 30°, lmax 10: σ somewhat conservative, the band
11 ≤ l ≤ 48 integrated out under the prior's single slope).

Null space
----------
A mode is *constrained* when its posterior variance is below half its prior variance
(:data:`CONSTRAINED_RATIO`: the data carry at least as much information on it as the prior),
judged against a prior that may not run away and with what no datum sees in the variance
(:func:`~.posterior.judge`, issue 25):

* the evidence's τ² is bounded by the largest squared ML amplitude along the directions the
  data measure well (:func:`~.posterior.solve_one`, ``bound_tau2``). Unbounded, it ran to
  3.7e25 on the city map at tilt 85° (the truth's a_00² is 6.8e17) and 18 modes looked
  "constrained", correlating 0.08 with the truth. Where τ² sits *at* the bound the prior is
  the bound's, not the data's, and no mode is constrained (a ``warnings`` line says why);
* the ground the beam never sees (:func:`~.conditioning.never_seen_caps`: south of s − 90°
  never rises, north of 90° + γ − s never sets into the horizon beam, s the sub-observer
  latitude) has a mean brightness the zero-mean prior sets to 0; its error falls on the zonal
  modes and is added to their covariance (tilt 60°: a_00 had been "constrained" at half
  its true value, z = −2.8).

The geometry itself (singular spectrum, effective rank, condition number, phase coverage)
is summarised by :mod:`.conditioning`.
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

from ..geometry import Planet
from ..grids import FrequencyGrid, TimeGrid
from ..harmonics import lm_arrays, n_coeffs
from .fit_degree import (FIT_LMAX_CAP, FIT_LMAX_FACTOR, default_fit_lmax, select_fit_lmax, sub_kernel,
                         truncation_tail)
from .posterior import Posterior, judge, ne_blocks, solve_one
from .kernels import (InversionResult, ResponseKernel, _check_lmax, _column_factors,
                      _kernel_pos, real_to_alm, response_kernel)

__all__ = ["NormalEquations", "Posterior", "invert_regularized", "solve_map", "default_fit_lmax", "sub_kernel",
           "PRIOR_SLOPES", "FIT_LMAX_CAP", "FIT_LMAX_FACTOR"]

#: prior slopes p tried by ``prior_slope="auto"``
PRIOR_SLOPES = (0.0, 1.0, 2.0, 3.0)
CONSTRAINED_RATIO = 0.5
#: share of the sphere the beam never sees from which a map warns that its σ may under-cover
#: (tilt 60°: 48 %; tilt 30°: 12 %): each constrained mode's truth includes the caps' structure,
#: which σ holds only through the prior (city map, tilt 60°, SNR 50, lmax 10, 600 × 300 grid:
#: 65 % / 88 % within 1 / 2σ; 68 % / 98 % on the 1200 × 600 grid)
UNSEEN_WARN_FRACTION = 0.25
#: σ widening by the extrapolated tail (``sigma_tail_factor``) and degree from which a map warns
#: that its 2σ intervals under-cover: there σ is mostly that tail, whose errors are heavier-tailed
#: than a Gaussian (city map, tilt 30°, lmax 20, SNR 200 or noise-free: widening ×1.05–1.07,
#: 65–67 % / 88–89 % within 1 / 2σ; at lmax 10 the same widening still gives 68 % / 94 %)
TAIL_WARN_FACTOR, TAIL_WARN_LMAX = 1.03, 16
#: median posterior/prior variance of the constrained modes from which a map warns that the prior
#: still shapes them (city map, 600 × 300 grid: 0.24–0.40 at SNR 5, where 45–75 % / 86–95 % of the
#: components fall within 1 / 2σ; ≤ 0.16 at SNR ≥ 20, where σ covers)
SHRINKAGE_WARN_RATIO = 0.2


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
    #: optional shared eigen-decompositions (:func:`~.posterior._whitened_eigen`): a dict kept by
    #: the caller across solves of normal equations whose H is ``eigen_scale`` × one reference H
    #: (a trade study's points: H = H₁/σ², only σ, r and dᵀWd differ), keyed (degree, slope)
    eigen: dict | None = field(default=None, repr=False, compare=False)
    eigen_scale: float = field(default=1.0, repr=False, compare=False)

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
            # K columns depend on (l, |m|) only and c columns on the signed m only: form the
            # Gram matrices on those representatives and gather (4x fewer flops for G, and M
            # costs O(n_t lmax²) instead of O(n_t n²)).
            ks, kinv = _representatives(self.lmax, "l|m|")
            cs, cinv = _representatives(self.lmax, "m")
            kR, kI, wkR, wkI = KR[:, ks], KI[:, ks], wc[:, None] * KR[:, ks], wc[:, None] * KI[:, ks]
            GRR, GRI, GII = (X.T @ Y for X, Y in ((kR, wkR), (kR, wkI), (kI, wkI)))
            gR, gI = cR[:, cs], cI[:, cs]
            MRR, MRI, MII = (X.T @ (wt[:, None] * Y) for X, Y in ((gR, gR), (gR, gI), (gI, gI)))
            for g in _coupled_groups(self.lmax, (MRR, MRI, MII), cs):
                ik, ic = np.ix_(kinv[g], kinv[g]), np.ix_(cinv[g], cinv[g])
                MRI_f, GRI_f = MRI[ic], GRI[ik]
                self.H[np.ix_(g, g)] += (MRR[ic] * GRR[ik] + MRI_f * GRI_f + MRI_f.T * GRI_f.T
                                         + MII[ic] * GII[ik])
            dw = d * wc[None, :]
            DR, DI = dw.T @ (wt[:, None] * gR), dw.T @ (wt[:, None] * gI)  # (n_chan, 2 lmax + 1)
            self.rhs += (kR[:, kinv] * DR[:, cinv]).sum(0) + (kI[:, kinv] * DI[:, cinv]).sum(0)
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

    def truncate(self, lmax: int) -> "NormalEquations":
        """The normal equations of the same data fitted at degree ``lmax`` ≤ ``self.lmax``
        (l-major packing: the leading (lmax+1)² block of H and slots of AᵀWd; dᵀWd, N kept)."""
        _check_lmax(lmax, self.lmax)
        n = n_coeffs(lmax)
        return NormalEquations(lmax, self.H[:n, :n].copy(), self.rhs[:n].copy(), self.dWd, self.n_data,
                               self.noise_known, self._empty, self.eigen, self.eigen_scale)

    def best_model(self, prior_slope="auto", *, noise_scale: str | None = None, bound_tau2: bool = False):
        """(log evidence, prior slope, noise mode "known"/"fit") of the evidence-optimal model,
        with the blocks and eigen-decompositions to solve it (:meth:`solve`); ``bound_tau2``:
        hold τ² below the data's largest well-measured amplitude (:func:`~.posterior.solve_one`)."""
        if self._empty or self.n_data == 0:
            raise ValueError("normal equations: no data accumulated (add_block first)")
        if prior_slope == "auto":
            slopes = PRIOR_SLOPES
        else:
            if not (isinstance(prior_slope, (int, float)) and np.isfinite(prior_slope) and 0 <= prior_slope <= 10):
                raise ValueError(f"prior_slope: must be 'auto' or a number in [0, 10], got {prior_slope!r}")
            slopes = (float(prior_slope),)
        if noise_scale not in (None, "known", "fit", "auto"):
            raise ValueError(f"noise_scale: must be 'known', 'fit' or 'auto', got {noise_scale!r}")
        if not self.noise_known:
            modes = ("fit",)  # unit weights: the scale must be fitted
        else:
            modes = {None: ("known",), "known": ("known",), "fit": ("fit",), "auto": ("known", "fit")}[noise_scale]
        blocks = ne_blocks(self)
        best, cache = {}, {}  # mode -> (log evidence, slope); eigen-decompositions per slope
        for mode in modes:
            for p in slopes:
                z = solve_one(self, p, blocks, CONSTRAINED_RATIO, mode == "fit", evidence_only=True, cache=cache,
                              bound_tau2=bound_tau2)
                if mode not in best or z > best[mode][0]:
                    best[mode] = (z, p)
        mode = modes[-1]
        if len(best) == 2 and best["fit"][0] - best["known"][0] <= 0.5 * math.log(self.n_data):
            mode = "known"
        return best[mode][0], best[mode][1], mode, blocks, cache

    def solve(self, prior_slope="auto", *, constrained_ratio: float = CONSTRAINED_RATIO,
              noise_scale: str | None = None, bound_tau2: bool = False) -> "Posterior":
        """Evidence-optimal posterior (module notes). ``prior_slope``: p ≥ 0 or ``"auto"``.

        ``noise_scale``: ``"known"`` trusts W = 1/σ² exactly; ``"fit"`` profiles a common
        scale s (W → W/s², s² = Q/N); ``"auto"`` fits it only when that raises the log
        evidence by more than ½ ln N (one extra parameter, the BIC penalty) — i.e. when the
        residuals are not consistent with the recorded σ, as at high SNR where structure the
        model cannot represent dominates them. None: ``"known"`` if the blocks carried σ,
        else ``"fit"``. ``bound_tau2``: the evidence's τ² held below the data's largest
        well-measured amplitude (:func:`~.posterior.solve_one`), as :func:`solve_map` does.
        """
        _, p, mode, blocks, cache = self.best_model(prior_slope, noise_scale=noise_scale, bound_tau2=bound_tau2)
        return solve_one(self, p, blocks, constrained_ratio, mode == "fit", cache=cache, bound_tau2=bound_tau2)


def _representatives(lmax, key):
    """(first slot of each class, class of every slot) for the packed slots grouped by
    ``key``: ``"l|m|"`` (kernel columns) or ``"m"`` (time-factor columns)."""
    l, m = lm_arrays(lmax)
    k = l * l + l + np.abs(m) if key == "l|m|" else m
    _, first, inv = np.unique(k, return_index=True, return_inverse=True)
    return first, inv


def _coupled_groups(lmax, Ms, cs):
    """Slot groups the time factors couple: one per |m| when whole, uniform rotations make
    the cross-|m| entries of every M vanish (then H is block diagonal and only the blocks are
    formed), else all slots."""
    _, m = lm_arrays(lmax)
    am = np.abs(m)
    ac = am[cs]
    cross = ac[:, None] != ac[None, :]
    scale = max(float(np.max(np.abs(M))) for M in Ms)
    if scale > 0 and max(float(np.max(np.abs(np.where(cross, M, 0.0)))) for M in Ms) > 1e-12 * scale:
        return [np.arange(m.size)]
    return [np.flatnonzero(am == k) for k in range(lmax + 1)]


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
                       constrained_ratio: float = CONSTRAINED_RATIO, fit_lmax: int | None = None,
                       noise_scale: str = "auto", caps_mean: bool = False) -> InversionResult:
    """Bayesian (evidence-regularized) least-squares map for any beam, axis and time coverage.

    The map is fitted at an internal degree L > lmax chosen by the evidence
    (:mod:`.fit_degree`: up to 48) and the modes l ≤ ``lmax`` are reported with the higher
    ones integrated out, so structure above lmax neither biases the reported modes nor is
    missing from their σ.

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
        Largest degree reported (default 20).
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
        Pre-built kernel (reused across calls); default :func:`~.kernels.response_kernel` at
        :func:`~.fit_degree.default_fit_lmax` (or ``fit_lmax``). A kernel built at a lower
        degree lowers the internal degrees tried to its lmax.
    constrained_ratio : float
        Posterior/prior variance below which a mode counts as constrained (default 0.5).
    fit_lmax : int, optional
        Fixed internal degree (≥ lmax); ``fit_lmax = lmax`` is the old, band-limited model.
        None: chosen by the evidence (:func:`~.fit_degree.select_fit_lmax`).
    noise_scale : {"auto", "known", "fit"}
        With ``noise_sigma``: trust it, fit a common scale, or fit it when the evidence
        calls for it (:meth:`NormalEquations.solve`). Ignored without ``noise_sigma``.
    caps_mean : bool
        Put the unknown mean brightness of the ground the beam never sees in the zonal modes'
        σ (:func:`~.posterior.judge`; ``technomap invert`` asks for it). Default False, so
        that this map stays the one a campaign and its study point make (they carry no beam
        model to find the caps with).

    Returns
    -------
    InversionResult
        ``alm`` posterior mean, ``alm_sigma`` posterior σ, ``constrained`` mask,
        ``regularization`` = τ², ``covariance`` of the real parameters, ``power_spectrum``
        of the data (whole uniform rotations) or else of the posterior model
        (``info["power_spectrum_source"]``), ``info["fit_lmax"]`` (the internal degree used).
    """
    _check_regularized_input(power, times, freqs, planet, lmax)
    if fit_lmax is None:
        top, choose = default_fit_lmax(lmax, times, freqs, planet), "auto"
        if kernel is not None:
            top = max(lmax, min(top, kernel.lmax))
    else:
        _check_lmax(fit_lmax)
        if fit_lmax < lmax:
            raise ValueError(f"fit_lmax: must be >= lmax = {lmax}, got {fit_lmax}")
        _check_regularized_input(power, times, freqs, planet, fit_lmax)
        top, choose = fit_lmax, None
    if kernel is None:
        kernel = response_kernel(top, planet, model, freqs, phase0=phase0)
    elif kernel.lmax < top or kernel.freqs != freqs:
        raise ValueError(f"kernel: built for lmax {kernel.lmax} or another frequency grid; needs lmax >= "
                         f"{top} on these channels")
    kernel = sub_kernel(kernel, top) if kernel.lmax > top else kernel
    ne = NormalEquations(top).add_block(power, times, kernel, noise_sigma=noise_sigma, mask=mask)
    return solve_map(ne, kernel, lmax, prior_slope=prior_slope, constrained_ratio=constrained_ratio,
                     noise_scale=noise_scale, power=power, times=times, planet=planet, model=model, mask=mask,
                     fit_lmax=choose, caps_mean=caps_mean)


def solve_map(ne: NormalEquations, kernel: ResponseKernel, lmax: int, *, prior_slope="auto",
              constrained_ratio: float = CONSTRAINED_RATIO, noise_scale: str | None = None, power=None,
              times=None, planet=None, model=None, mask=None, fit_lmax: str | None = "auto",
              caps_mean: bool = False) -> InversionResult:
    """The map l ≤ ``lmax`` from normal equations accumulated at ``ne.lmax`` ≥ ``lmax``: the
    evidence-optimal posterior (:meth:`NormalEquations.solve`; ``noise_scale`` None follows
    ``ne.noise_known``) at the internal degree L ≤ ``ne.lmax`` of largest evidence
    (``fit_lmax="auto"``, :func:`~.fit_degree.select_fit_lmax`; None: L = ``ne.lmax``), the
    modes above ``lmax`` integrated out (:meth:`Posterior.truncate`).

    The one solve behind every map: :func:`invert_regularized`, a campaign's map
    (:func:`mission.campaign.mapping.invert_to_store`, fixed or varying geometry) and a
    trade-study point (:func:`mission.study.point.solve_point`, from cached normal
    equations), so a study point is the map its campaign makes. ``kernel``: built at ≥
    ``lmax`` (rows above are dropped). ``power``, ``times``, ``planet``, ``model``, ``mask``:
    the data, optional, for the data power spectrum and phase coverage of
    :func:`result_from_posterior`. ``caps_mean``: put the never-seen ground's unknown mean
    brightness in the zonal modes' σ (:func:`~.posterior.judge`; needs ``model``). Only
    ``technomap invert`` asks for it (through :func:`invert_regularized`): a study point has
    no beam model, and a campaign's map must stay the map its study point makes.
    """
    if ne.lmax < lmax:
        raise ValueError(f"lmax: the normal equations are fitted at {ne.lmax} < lmax = {lmax}")
    if fit_lmax not in ("auto", None):
        raise ValueError(f"fit_lmax: must be 'auto' or None, got {fit_lmax!r}")
    top = ne.lmax
    if fit_lmax == "auto":  # the prior held to the data's amplitudes (bound_tau2: it may not run away)
        ne, (_, p, mode, blocks, cache) = select_fit_lmax(ne, lmax, prior_slope=prior_slope, noise_scale=noise_scale,
                                                          bound_tau2=True)
    else:
        _, p, mode, blocks, cache = ne.best_model(prior_slope, noise_scale=noise_scale, bound_tau2=True)
    post = solve_one(ne, p, blocks, constrained_ratio, mode == "fit", cache=cache, bound_tau2=True, lmax_out=lmax)
    tail = truncation_tail(ne, lmax, p, post.tau2, 1.0 / post.noise_scale ** 2)  # structure above L, in σ
    if tail is not None and ne.noise_known:  # only the residual's excess over the recorded noise is structure
        tail = (tail[0] * max(0.0, 1.0 - 1.0 / post.noise_scale ** 2), tail[1])
    if post.lmax > lmax:
        post = post.truncate(lmax)
    post, judged = _judge(post, ne, kernel, model, constrained_ratio, None if tail is None else tail[0], caps_mean)
    # the internal degree the grids allow sits below the rule's ⌈2.4·lmax⌉ (≤ the cap) and the
    # evidence took all of it: the structure above is then in neither the model nor σ
    wanted = min(FIT_LMAX_CAP, math.ceil(FIT_LMAX_FACTOR * lmax))
    judged.update(top_limited=fit_lmax == "auto" and top <= lmax,
                  grid_limited=fit_lmax == "auto" and lmax < top < wanted and ne.lmax == top,
                  fit_top=top,
                  tail_q=None if tail is None else tail[1],
                  tail_sigma_factor=None if tail is None else float(np.median(np.sqrt(
                      1 + tail[0] / np.maximum(np.diag(post.cov) - tail[0], 1e-300)))))
    kernel = sub_kernel(kernel, lmax) if kernel.lmax > lmax else kernel
    return result_from_posterior(post, kernel, power, times, planet, model, mask=mask, judged=judged)


def _judge(post, ne, kernel, model, ratio_cut, extra_var=None, caps_mean=True):
    """:func:`~.posterior.judge` with this geometry's never-seen ground (the kernel's axis, the
    model's beam support; none without ``model``) and the seen ground's mean intensity
    ī = â_00/√(4π), â_00 = (AᵀWd)_00/(AᵀWA)_00 (the uniform map that best fits the data).
    The mean term is used only when the map was fitted above lmax (the data show structure
    above it, as point-like transmitters do): a map the evidence finds band-limited at lmax
    is carried into the caps by its own low modes (a test map Y_21 + Y_00 keeps σ ∝ 1/SNR)."""
    from .conditioning import never_seen_caps, sub_observer_latitude

    caps, support = [], None
    if model is not None:
        support = tuple(float(v) for v in model.support)
        caps = never_seen_caps(sub_observer_latitude(kernel.tilt, kernel.azimuth), support)
    h00 = float(ne.H[0, 0])
    mean_i = abs(float(ne.rhs[0]) / h00) / math.sqrt(4 * math.pi) if h00 > 0 else 0.0
    if (post.fit_lmax or post.lmax) <= post.lmax or not caps_mean:
        mean_i = 0.0  # a band-limited fit (no power above lmax): its modes carry the caps analytically
    post, judged = judge(post, ratio_cut, caps, mean_i, extra_var)
    return post, {**judged, "caps": caps, "beam_support": support, "ratio_cut": ratio_cut}


def result_from_posterior(post: Posterior, kernel: ResponseKernel, power=None, times=None,
                          planet=None, model=None, mask=None, judged: dict | None = None) -> InversionResult:
    """Package a :class:`Posterior` as an :class:`~.kernels.InversionResult`; ``judged`` from
    :func:`_judge` adds the never-seen ground and the plain-words ``info["warnings"]``."""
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
    geometry = {}
    if post.fisher is not None:
        from .conditioning import conditioning, phase_coverage

        cond = conditioning(post.fisher)
        geometry = {k: cond[k] for k in ("effective_rank", "n_near_null", "n_exact_null", "condition_number")}
        if times is not None:
            geometry["phase_coverage"] = phase_coverage(times, kernel.period, mask)
    return InversionResult(
        method="regularized", lmax=lmax, alm=alm, alm_sigma=np.sqrt(vtot), constrained=constrained,
        variance_ratio=post.variance_ratio, regularization=post.tau2,
        regularization_name=f"prior variance tau^2 (evidence maximum), v_l = tau^2 (l+1)^-{post.prior_slope:g}",
        power_spectrum=spec, harmonics=np.arange(lmax + 1), covariance=post.cov,
        info={"prior_slope": post.prior_slope, "log_evidence": post.log_evidence,
              "noise_scale": post.noise_scale, "null_dim": post.null_dim,
              "fit_lmax": post.fit_lmax if post.fit_lmax is not None else lmax,
              "power_spectrum_source": src,
              "kernel_model": kernel.model, "tilt": kernel.tilt, "azimuth": kernel.azimuth, **geometry,
              **_trust_info(judged, constrained, l, _coverage_notes(judged, lmax, times, model, kernel.period),
                            post.variance_ratio)})


def _coverage_notes(judged, lmax, times, model, period) -> list[str]:
    """Why σ under-covers, where it is known to (issue 25 item 5): the map fitted at lmax
    itself, with no degree above it to hold the map's finer structure, and time bins longer
    than a limb crossing (the beam's dwell, (arcsin ξ_hi − arcsin ξ_lo)/Ω at the equator)."""
    notes = []
    if judged is not None and judged.get("top_limited") and lmax >= 1:
        notes.append(f"the map is fitted at lmax = {lmax} itself (the internal degree cannot exceed "
                     f"max(lmax, {FIT_LMAX_CAP}) or what the time bins and channels resolve), so structure above "
                     "lmax is not in sigma, which under-covers (city map, tilt 30 deg, lmax 60: 46-49% / 65-69% of the "
                     "constrained components within 1 / 2 sigma)")
    if judged is not None and judged.get("grid_limited"):
        notes.append(f"the map is fitted at degree {judged['fit_top']}, the most its time bins and channels resolve, "
                     f"and the evidence took all of it: structure above that degree is in neither the model nor "
                     "sigma, which under-covers (city map, tilt 0 deg, 16 channels over +-2e-6, lmax 10, internal "
                     "degree 11, SNR 50: 44% / 70% within 1 / 2 sigma); finer channels or time bins resolve more")
    if times is not None and model is not None:
        lo, hi = (max(-1.0, min(1.0, float(v))) for v in model.support)
        dwell = (math.asin(hi) - math.asin(lo)) * period / (2 * math.pi)
        if dwell > 0 and times.step > dwell:
            notes.append(f"time bins of {times.step / 60:.3g} min are longer than a limb crossing "
                         f"({dwell / 60:.3g} min): each bin smears the beam over {360 * times.step / period:.3g} deg "
                         "of rotation, which the model holds only to the bins' Nyquist degree, so sigma under-covers "
                         "(city map, tilt 30 deg, 1-h bins, lmax 10: 34% / 59% within 1 / 2 sigma)")
    return notes


def _trust_info(judged: dict | None, constrained, l, coverage_notes=(), variance_ratio=None) -> dict:
    """info entries saying where the map cannot be trusted: ``never_seen`` (text),
    ``unseen_fraction``, ``beam_support``, ``tau2_bounded``, ``coverage_notes`` (why σ
    under-covers, :func:`_coverage_notes`), ``sigma_tail_factor`` (median σ widening by the
    structure above the fitted degree) and ``warnings`` (plain lines, the coverage notes
    included); ``constrained``, ``l``: the packed modes' mask and degrees."""
    from .conditioning import caps_text

    warnings = []
    out = {"coverage_notes": list(coverage_notes)}
    if judged is not None and judged.get("tail_sigma_factor") is not None:
        out["sigma_tail_factor"] = judged["tail_sigma_factor"]
    if judged is not None:
        seen = caps_text(judged["caps"])
        out.update(never_seen=seen, unseen_fraction=judged["unseen_fraction"],
                   beam_support=judged["beam_support"], tau2_bounded=judged["tau2_bounded"])
        if judged["tau2_bounded"]:
            warnings.append("no mode is constrained: the evidence drives the prior scale tau^2 to its bound (the "
                            "largest amplitude the data show along any well-measured direction), so the data do not "
                            "determine the map in this geometry"
                            + (f" (the beam never sees {seen}, {100 * judged['unseen_fraction']:.0f}% of the sphere)"
                               if seen else ""))
    cut = judged["ratio_cut"] if judged is not None else CONSTRAINED_RATIO
    if not np.any(constrained) and not warnings:
        warnings.append(f"no mode is constrained: the data bring no mode's variance below {cut:g} of the prior's, "
                        "so the map is the prior's (mean 0), whatever the effective rank of the geometry")
    elif np.any(constrained) and not np.any(constrained & (l >= 1)):
        warnings.append(f"only the mean brightness a_00 is constrained: the data bring no mode with l >= 1 below "
                        f"{cut:g} of the prior's variance, so the map shows no structure they determine")
    if (judged is not None and np.any(constrained) and not judged["tau2_bounded"]
            and judged["unseen_fraction"] >= UNSEEN_WARN_FRACTION):
        warnings.append(f"the beam never sees {caps_text(judged['caps'])} ({100 * judged['unseen_fraction']:.0f}% "
                        "of the sphere): each constrained mode's truth includes that ground's structure, which sigma "
                        "holds only through the prior, so sigma may under-cover (city map, tilt 60 deg, SNR 50, "
                        "lmax 10: 65% / 88% within 1 / 2 sigma on a 600 x 300 grid)")
    if variance_ratio is not None and np.any(constrained):
        shrunk = float(np.median(np.asarray(variance_ratio)[np.asarray(constrained, bool)]))
        out["median_variance_ratio"] = shrunk
        if shrunk >= SHRINKAGE_WARN_RATIO:
            warnings.append(f"the prior still holds much of each constrained mode (median posterior/prior variance "
                            f"{shrunk:.2f}): amplitudes are shrunk toward 0 and sigma, right for a Gaussian map, "
                            "under-covers a clumpy one (city map, SNR 5: 45-75% / 86-95% within 1 / 2 sigma over "
                            "tilts 0-180 deg); read shapes, not amplitudes, or observe longer")
    lmax = int(np.max(l)) if np.size(l) else 0
    if out.get("sigma_tail_factor", 1.0) >= TAIL_WARN_FACTOR and lmax >= TAIL_WARN_LMAX:
        warnings.append(f"sigma is mostly the extrapolated structure above the fitted degree (widening "
                        f"x{out['sigma_tail_factor']:.3g}), whose errors are heavier-tailed than a Gaussian: 2-sigma "
                        "intervals under-cover (city map, tilt 30 deg, lmax 20, SNR 200 or noise-free: 65-67% / "
                        "88-89% within 1 / 2 sigma)")
    out["warnings"] = warnings + list(coverage_notes)
    if out.get("sigma_tail_factor", 1.0) > 1.0:  # stated, not warned: σ carries it
        out["coverage_notes"].append(
            f"sigma includes the structure above the fitted degree, extrapolated (median widening "
            f"x{out['sigma_tail_factor']:.3g}, workers.inversion.fit_degree.truncation_tail); on the city map "
            "(tilt 30 deg, lmax 20, noise-free or SNR 200) 65-67% / 88-89% of the constrained components fall "
            "within 1 / 2 sigma (59-60% / 80% without it)")
    return out
