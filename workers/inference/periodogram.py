r"""Host-planet inference from a rotational-Doppler spectrogram: period, Doppler span, axis, radius.

The paper notes that Ω "can be obtained from the periodicity of the dynamic spectrum itself"
and B "from the dynamic spectrum itself as the maximum frequency shift" (Sec. 3). This module
does both, and adds the axis inclination and the radius, each with an uncertainty, by
treating the regularized inversion's Bayesian evidence (:mod:`workers.inversion.regularized`)
as the likelihood of the non-linear planet parameters. Kernels are pure: inputs are
Doppler-corrected rest-frame rows with absolute times (:class:`RestFrameRows`); stores are read
in :mod:`mission.infer`.

Parameters and what the data see
--------------------------------
Only the axis' component toward the observer enters the spectrogram: ξ and u of every
surface point depend on the axis (θ, φ) through s = sin θ cos φ = sin(sub-observer latitude)
and through a phase offset β = atan2(sin φ, cos θ cos φ) that a longitude shift of the map
absorbs (:func:`workers.geometry.track`; rotating the axis about the line of sight changes
neither ξ nor v_los). The map mirrored in the equator with s → −s gives the same data, so only
|sub-observer latitude| is observable. For an unknown (fixed) axis the inferred ``tilt`` is
therefore θ at φ = 0, which equals |sub-observer latitude|. When the axis is known per sample
(Earth seen from the Moon: ``RestFrameRows.azimuth``/``tilt`` and ``known_phase`` from the
planner), it is used as given and only the period and the Doppler span are inferred.

The edge of the emission. A point at latitude α crosses the limb ξ = 0 of the track
ξ = A cos χ + C, u = −b A sin χ (b = RΩ/c, A = cos α √(cos²θ cos²φ + sin²φ) = cos α κ,
C = s sin α, κ = √(1 − s²) = cos(sub-observer latitude)) at cos χ = −C/A, where

.. math:: |u| = b \sqrt{A^2 - C^2} = b \sqrt{\kappa^2 \cos^2\alpha - s^2 \sin^2\alpha} \le b\,\kappa,

with equality at α = 0; inside the horizon beam (0 ≤ ξ ≤ sin γ) |u| = b √(A² − (ξ − C)²) ≤ bA
≤ bκ as well. So the largest offset the observer can see is the *edge*

.. math:: e = b \cos\beta_{\rm obs},\qquad R = \frac{c\,e}{\Omega \cos\beta_{\rm obs}}
          = \frac{c\,B_{\rm Hz}}{f_0\,\Omega\,\cos\beta_{\rm obs}},

(β_obs the sub-observer latitude; B_Hz = e f0 the edge in Hz), the issue's formula. The
evidence is evaluated on (P, e, β_obs) because the edge is what the data pin down directly and
it is nearly uncorrelated with the inclination; b = e/cos β_obs and R follow.

Method
------
1. **Period** (:func:`harmonic_periodogram`): the channel-summed multi-harmonic periodogram
   H(ν) = Σ_{μ≤M} (S(μν) − 1) of the whitened rows (zero-padded FFT, O(n_chan N log N)),
   over trial periods up to T/2; comb checks pick the fundamental among multiples and
   sub-multiples, and the spectrum must repeat one period later (r(P)/r(Δt)), so the
   harmonics of a single rotation cannot pass as a period. Less than two rotations:
   :class:`PeriodNotFound`, asking for the period.
2. **Edge** (:func:`edge_estimate`): the outermost channel whose time-averaged, ±u-folded
   power exceeds 5 σ — a starting value only.
3. **Evidence** (:class:`EvidenceModel`): for trial (P, e, β_obs) the spectrogram model is
   P(t_k, u_j) = Re Σ a_lm e^{−im(Ω t_k + χ_k)} sinc(mΩΔt/2) K̃_lm,j(s) with the exact harmonic
   kernels of :func:`workers.inversion.response_kernel` (beam, line width and channel
   integration included), evaluated for any b from one tabulation per latitude
   (:class:`KernelFamily`), χ_k the known phase (0 for an unknown axis). The data enter
   through sufficient statistics per trial period: Y = Φᵀ W d and G = Φᵀ W Φ with Φ the
   2l_max + 1 time functions {1, 2 Re E_μ, −2 Im E_μ}; H = AᵀWA and AᵀWd are assembled from
   Y, G and K̃ without forming A (the equations of
   :meth:`~workers.inversion.NormalEquations.add_block`, checked against it in the tests),
   and :meth:`~workers.inversion.NormalEquations.solve` returns the log evidence with the map
   marginalised and τ² at its evidence maximum (prior slope fixed once, so the curves are
   smooth; the mean brightness a_00 gets a flat prior, see :meth:`EvidenceModel.posterior`).
4. **Maximisation and curves**: the period and the edge are maximised conditionally, by
   bracketing and bounded Brent (the evidence in e has cusps where the sharp edge of a
   channel-integrated kernel crosses a channel boundary, so parabolas alone are unsafe); the
   inclination is *profiled* (the edge re-maximised at each trial latitude, giving the ridge
   ê(β)). logZ is even in β_obs (mirror symmetry), so the profile is symmetric about 0 and
   the interval may be one-sided [0, x].
5. **Intervals**: posteriors ∝ exp(logZ) with flat priors on P, e and β_obs ∈ [0°, 89°];
   Monte Carlo draws β ~ profile posterior, e | β ~ ê(β) + the conditional spread of e,
   P ~ its curve give every estimate (and the derived b and R) a σ and shortest 68 % / 95 %
   intervals (highest-density on the grid for the inclination).

Limits. The intervals are statistical, for a map of degree ≤ l_max: structure above l_max
(point-like cities) is not modelled and, once the noise is far below it, biases the
estimates beyond their intervals (distant example: l_max 10 misses by ~2σ, l_max 20 does
not; a 30-rotation campaign at l_max 20 leaves the inclination 2.6σ high). The emission
edge is the edge of the *emission*: with no transmitter on the equator it sits inside bκ
(cities: −0.06 %). Injection–recovery with random maps whose power falls as (l+1)⁻² — the
prior's family — gives nominal coverage (tests/test_infer.py); very sparse maps at low SNR
can tilt the inclination through the Occam factor.

Units: SI and radians throughout (times [s], offsets fractional, radius [m]).

References
----------
.. [1] MacKay, D. J. C. (1992), "Bayesian interpolation", Neural Computation 4, 415 (evidence).
.. [2] Schwarzenberg-Czerny, A. (1996), "Fast and statistically optimal period search in
   uneven sampled observations", ApJ 460, L107 (multi-harmonic periodograms).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.fft import next_fast_len, rfft
from scipy.special import ndtr, roots_legendre

from ..geometry import C_LIGHT
from ..grids import FrequencyGrid
from ..harmonics import legendre_table, lm_arrays
from ..inversion import NormalEquations

__all__ = ["RestFrameRows", "Periodogram", "PeriodNotFound", "Estimate", "Curve", "PlanetInference",
           "EvidenceModel", "harmonic_periodogram", "edge_estimate", "infer_planet",
           "shortest_interval", "hpd_interval", "blas_threads"]

#: spacing [rad] of the (nearest) kernel nodes when the sub-observer latitude varies per row (known axis)
KERNEL_NODE_SPACING = math.radians(0.25)
#: coarse grid of sub-observer latitudes [deg] searched before the profile is refined
COARSE_LATITUDES_DEG = (0.0, 12.0, 24.0, 36.0, 48.0, 60.0, 72.0, 84.0)
#: latitude ceiling [rad] of the inclination search (the kernel degenerates at the pole)
MAX_LATITUDE = math.radians(89.0)


class PeriodNotFound(ValueError):
    """The data do not repeat on any period they hold twice (one-line message)."""


@dataclass(frozen=True)
class RestFrameRows:
    """Doppler-corrected spectrogram rows in the planet's rest frame, with absolute times.

    Attributes
    ----------
    power : ndarray, shape (n, freqs.n)
        Time-bin averages of channel-integrated power (README "Power"), finite.
    time : ndarray, shape (n,)
        Bin centres [s] since the phase origin (any order; gaps allowed).
    step : float
        Time-bin width Δt [s] (all rows).
    freqs : FrequencyGrid
        Rest-frame channels (fractional offset u).
    noise_sigma : ndarray, shape (n,), or None
        Per-row noise σ [power units]; None: unknown (the evidence estimates one scale).
    known_phase : ndarray, shape (n,), or None
        Rotation-phase terms known from the observer geometry beyond Ω t [rad]
        (ψ_planner − Ω_planner t, the Moon's motion); None: 0 (an unknown, fixed axis).
    azimuth, tilt : ndarray, shape (n,), or None
        Known axis azimuth φ and polar angle θ per row [rad] (Earth seen from the Moon: the
        planner's geometry); None: an unknown, fixed axis, whose |sub-observer latitude| is
        inferred (as θ at φ = 0).
    """

    power: np.ndarray
    time: np.ndarray
    step: float
    freqs: FrequencyGrid
    noise_sigma: np.ndarray | None = None
    known_phase: np.ndarray | None = None
    azimuth: np.ndarray | None = None
    tilt: np.ndarray | None = None

    def __post_init__(self):
        p = np.asarray(self.power, float)
        n = p.shape[0] if p.ndim == 2 else -1
        if p.ndim != 2 or p.shape[1] != self.freqs.n:
            raise ValueError(f"power: expected shape (rows, {self.freqs.n}), got {p.shape}")
        if n < 2:
            raise ValueError(f"power: needs at least 2 rows, got {n}")
        if not np.all(np.isfinite(p)):
            raise ValueError("power: contains NaN or infinite values (drop gap rows first)")
        if (self.azimuth is None) != (self.tilt is None):
            raise ValueError("azimuth, tilt: give both (a known axis per row) or neither (an unknown axis)")
        for name in ("time", "noise_sigma", "known_phase", "azimuth", "tilt"):
            v = getattr(self, name)
            if v is not None and np.shape(v) != (n,):
                raise ValueError(f"{name}: expected shape ({n},), got {np.shape(v)}")
        if not (np.isfinite(self.step) and self.step > 0):
            raise ValueError(f"step: must be a positive time-bin width in s, got {self.step!r}")
        if self.noise_sigma is not None and not np.all(np.asarray(self.noise_sigma) > 0):
            raise ValueError("noise_sigma: must be > 0 for every row (or None when unknown)")

    @property
    def n(self) -> int:
        return int(np.shape(self.power)[0])

    @property
    def span(self) -> float:
        """Time covered, first bin start to last bin end [s]."""
        t = np.asarray(self.time, float)
        return float(t.max() - t.min() + self.step)

    @property
    def axis_known(self) -> bool:
        return self.azimuth is not None

    @property
    def weights(self) -> np.ndarray:
        """Row weights 1/σ² (ones when σ is unknown), shape (n,)."""
        if self.noise_sigma is None:
            return np.ones(self.n)
        return 1.0 / np.asarray(self.noise_sigma, float) ** 2


# ----------------------------------------------------------------------------- BLAS threads

def blas_threads(n: int = 1):
    """Scope BLAS (numpy's and scipy's OpenBLAS) to ``n`` threads, restoring them afterwards.

    The evidence scans are thousands of products of ~100 × 300 matrices; on a loaded machine
    BLAS threads only contend (measured: 0.3 ms single-threaded vs 8 ms with 2 threads for a
    300 × 121 Gram matrix on 2 shared cores). A context manager from ``threadpoolctl``.
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=int(n), user_api="blas")


# ----------------------------------------------------------------------------- periodogram

@dataclass(frozen=True)
class Periodogram:
    """Channel-summed harmonic periodogram of the dynamic spectrum (method step 1).

    Attributes
    ----------
    period_grid : ndarray [s]
        Trial periods, from the data span / 2 down to the harmonic Nyquist limit.
    statistic : ndarray
        Harmonic sum H(ν) = Σ_μ (S(μν) − 1) in units of its white-noise σ (module notes).
    period : float
        Fundamental period [s] (comb checks applied, parabolic peak).
    period_sigma : float
        Starting scale for the evidence refinement [s]: P²/(2 M T).
    significance : float
        statistic at ``period`` [σ].
    n_harmonics : int
        M, harmonics summed.
    channel_group : int
        Adjacent channels summed before the transform.
    repetition : float
        r(P)/r(Δt): the spectrum's correlation with itself one period later relative to the
        signal variance (≈ 1 for a rotating planet).
    """

    period_grid: np.ndarray
    statistic: np.ndarray
    period: float
    period_sigma: float
    significance: float
    n_harmonics: int
    channel_group: int
    repetition: float = float("nan")


def _lattice(rows: RestFrameRows):
    t = np.asarray(rows.time, float)
    t0 = t.min()
    idx = np.rint((t - t0) / rows.step).astype(np.int64)
    return idx, int(idx.max()) + 1


def _hump(c):
    """Lags (from 1) until a correlation sequence c(1), c(2), … falls below half of c(1)."""
    c = np.asarray(c, float)
    if c.size == 0 or not c[0] > 0:
        return 1
    below = np.flatnonzero(c < 0.5 * c[0])
    return int(below[0]) + 1 if below.size else int(c.size)


def harmonic_periodogram(rows: RestFrameRows, n_harmonics: int = 10, *, oversample: int = 4,
                         min_significance: float = 6.0, coherent: bool = True,
                         min_channels: int = 16, min_repetition: float | None = None) -> Periodogram:
    """Rotation period from the periodicity of the dynamic spectrum (paper Sec. 3).

    Parameters
    ----------
    rows : RestFrameRows
    n_harmonics : int
        M, harmonics of the trial frequency summed (use the map's l_max: a map with
        degree ≤ l_max modulates the spectrogram at m ≤ l_max harmonics).
    oversample : int
        Zero-padding factor of the FFT.
    min_significance : float
        Smallest accepted harmonic sum [σ].
    coherent : bool
        Sum adjacent channels over the signal's coherence length first (module notes).
    min_channels : int
        Keep at least this many channel groups.
    min_repetition : float, optional
        Smallest accepted r(P)/r(Δt) (default 0.5; 0.1 when the axis varies per row, as seen
        from the Moon, where the sub-observer latitude drifts by degrees per rotation and the
        spectrum does not repeat exactly).

    Returns
    -------
    Periodogram

    Raises
    ------
    PeriodNotFound
        No significant periodicity, or one whose fundamental is longer than half the data
        span (the data do not hold two rotations of it): the period must be given.

    Notes
    -----
    The rows are whitened by σ (or by a noise σ from first differences when unknown),
    centred per channel and placed on the lattice t₀ + iΔt (zero in gaps). With
    F_j(f) = Σ_i X_ij e^{−2πi f t_i} (zero-padded rFFT) and n the number of rows,
    S(f) = Σ_j |F_j(f)|² / (n_chan n) has mean 1 and σ 1/√n_chan under white noise, so
    H(ν) = Σ_{μ=1}^{M} (S(μν) − 1) has σ_H = √(M / n_chan): the multi-harmonic
    (Lomb–Scargle-like) periodogram summed over channels, O(n_chan N log N) [2]_.
    Trial frequencies run from 2/T (two rotations in the data) to 1/(2MΔt) with spacing
    1/(2MT). The maximum may sit on a multiple or a sub-multiple of the fundamental; the
    comb checks settle it: ν is replaced by kν when its comb teeth off the multiples of k
    hold no significant power (< 3σ), and by ν/k when the extra teeth of the ν/k comb
    hold significant power (> 5σ and ≥ 25 % of the comb's), tested only where those teeth are
    resolved (ν/k ≥ 1/T, the first null of the window). A fundamental below 2/T means
    fewer than two rotations: PeriodNotFound. Last, the spectrum must repeat: with
    r(τ) = Σ X_i X_{i+τ} / (n_chan pairs(τ)) on the lattice (white noise does not correlate
    across bins, so r(Δt) estimates the signal variance), a candidate with
    r(P)/r(Δt) + σ < 0.5 is rejected — the harmonics of a single rotation land on many
    combs, but the spectrum one such period later is different.
    """
    M = int(n_harmonics)
    if M < 1:
        raise ValueError(f"n_harmonics: must be >= 1, got {n_harmonics!r}")
    idx, N = _lattice(rows)
    w = rows.weights
    d = np.asarray(rows.power, float)
    mean = (w[:, None] * d).sum(0) / w.sum()
    X = (d - mean) * np.sqrt(w)[:, None]
    if rows.noise_sigma is None:  # white-noise σ from first differences (robust, MAD)
        o = np.argsort(idx)
        dd = np.diff(X[o], axis=0)[np.diff(idx[o]) == 1]
        s = 1.4826 * np.median(np.abs(dd)) / math.sqrt(2.0) if dd.size else 0.0
        X = X / (s if s > 0 else max(float(np.std(X)), 1e-300))
    g = 1
    if coherent and X.shape[1] > 2 * min_channels:
        g = _hump(np.array([np.sum(X[:, :-k] * X[:, k:]) for k in range(1, 9)])) // 2
        g = max(1, min(g, X.shape[1] // max(int(min_channels), 1)))
    if g > 1:  # sum adjacent channels (unit noise variance kept by 1/√g)
        n_g = X.shape[1] // g
        X = X[:, : n_g * g].reshape(X.shape[0], n_g, g).sum(2) / math.sqrt(g)
    nchan = X.shape[1]
    Xl = np.zeros((N, nchan))
    np.add.at(Xl, idx, X)
    n_rows = len(np.unique(idx))
    nfft = next_fast_len(int(oversample) * N)
    S = np.zeros(nfft // 2 + 1)
    for j0 in range(0, nchan, 64):
        F = rfft(Xl[:, j0:j0 + 64], n=nfft, axis=0)
        S += (F.real ** 2 + F.imag ** 2).sum(1)
    S /= nchan * n_rows
    df = 1.0 / (nfft * rows.step)
    fgrid = np.arange(S.size) * df
    T = N * rows.step
    sig_h = math.sqrt(M / nchan)

    def excess(f):  # S − 1 at frequencies f (linear interpolation), 0 beyond Nyquist
        f = np.asarray(f, float)
        return np.where(f <= fgrid[-1], np.interp(f, fgrid, S) - 1.0, 0.0)

    def H(nu, mus):
        return excess(np.multiply.outer(nu, mus)).sum(-1)

    nu_min, nu_max = 2.0 / T * (1 - 1e-9), 1.0 / (2 * M * rows.step)
    span_h = rows.span / 3600.0
    short = ("the rotation period cannot be inferred from less than two rotations: pass it with --period "
             "(e.g. --period 23.93h)")
    if nu_max <= nu_min:
        raise PeriodNotFound(f"period: the data span {span_h:.3g} h, too short to hold two rotations of any period "
                             f"resolvable with {M} harmonics; {short}")
    dnu = 1.0 / (2 * M * T)
    nus = np.arange(nu_min, nu_max, dnu)
    mus = np.arange(1, M + 1)
    Hs = H(nus, mus) / sig_h
    i = int(np.argmax(Hs))

    def refine(nu):  # parabolic peak of H on a fine local grid
        loc = nu + dnu * np.linspace(-1, 1, 9)
        v = H(loc, mus)
        k = int(np.clip(np.argmax(v), 1, 7))
        y0, y1, y2 = v[k - 1], v[k], v[k + 1]
        den = y0 - 2 * y1 + y2
        off = 0.5 * (y0 - y2) / den if den < 0 else 0.0
        return float(loc[k] + np.clip(off, -1, 1) * (loc[1] - loc[0]))

    nu = refine(nus[i])
    for _ in range(8):  # comb checks: multiples, then sub-multiples
        moved = False
        for k in (2, 3, 5):
            if k * nu >= nu_max:
                continue
            off = mus[mus % k != 0]
            if off.size and H(np.array([nu]), off)[0] < 3 * math.sqrt(off.size / nchan):
                nu, moved = refine(k * nu), True
                break
        if moved:
            continue
        base = H(np.array([nu]), mus)[0]
        for k in (2, 3, 5):
            if nu / k < (1 - 1e-6) / T:  # teeth within the window's main lobe: unresolved
                continue
            sub = np.arange(1, k * M + 1)
            extra = sub[sub % k != 0]
            e_k = H(np.array([nu / k]), extra)[0]
            if e_k > 5 * math.sqrt(extra.size / nchan) and e_k >= 0.25 * base:
                if nu / k < nu_min:
                    raise PeriodNotFound(
                        f"period: the data span {span_h:.3g} h and the spectrum does not repeat within half of that "
                        f"({span_h / 2:.3g} h); {short}")
                nu, moved = refine(nu / k), True
                break
        if not moved:
            break
    sig = float(H(np.array([nu]), mus)[0] / sig_h)
    if not sig >= min_significance:
        raise PeriodNotFound(
            f"period: the data span {span_h:.3g} h and show no periodicity up to half of that (best "
            f"{1 / (nu * 3600):.3g} h at {sig:.1f} sigma, needs {min_significance:g}); {short}")
    P = 1.0 / nu
    # repetition: the spectrum at t + P must match the one at t (a harmonic comb alone can
    # catch the lines of a single rotation)
    occ = np.zeros(N)
    occ[idx] = 1.0

    def r(k):
        k = int(k)
        if k <= 0 or k >= N:
            return np.nan, 0.0
        pairs = float(np.sum(occ[:-k] * occ[k:]))
        if pairs < 1:
            return np.nan, 0.0
        return float(np.sum(Xl[:-k] * Xl[k:])) / (nchan * pairs), pairs

    k0 = int(math.floor(P / rows.step))
    (ra, na), (rb, nb) = r(k0), r(k0 + 1)
    frac = P / rows.step - k0
    rP = (1 - frac) * ra + frac * rb
    r1, n1 = r(1)
    rep = rP / r1 if r1 > 0 else np.nan
    if r1 > 0:  # white-noise σ of the ratio (unit noise variance per whitened pixel)
        err = math.sqrt(1.0 / (nchan * max(min(na, nb), 1.0)) + rep ** 2 / (nchan * max(n1, 1.0))) / r1
    else:
        err = np.inf
    if min_repetition is None:
        min_repetition = 0.1 if rows.axis_known else 0.5
    if np.isfinite(rep) and rep + err < min_repetition:  # (no lag-1 signal correlation: nothing to test)
        raise PeriodNotFound(
            f"period: the data span {span_h:.3g} h and the spectrum does not repeat on any period up to half of that "
            f"(best {P / 3600:.3g} h: {rep:.2f} +- {err:.2f} of the signal variance repeats, needs "
            f"{min_repetition:g}); {short}")
    return Periodogram(1.0 / nus, Hs, P, P * P / (2 * M * T), sig, M, g, float(rep))


# ----------------------------------------------------------------------------- edge

def edge_estimate(rows: RestFrameRows, line_sigma: float = 0.0, nsigma: float = 5.0) -> float:
    """Starting value of the emission edge e = b cos β_obs (fractional offset; method step 2).

    The time-averaged spectrum m(u) = Σ_k w_k P(t_k, u)/Σ w_k is folded, f(v) = m(v) + m(−v),
    and the edge is the upper edge of the outermost channel with f > ``nsigma`` σ_f, less
    1.5 σ_line (a Gaussian line leaks that far past the edge at this threshold). σ_f is from
    the row σ (or, unknown, the scatter of f beyond the emission).
    """
    freqs = rows.freqs
    w = rows.weights
    m = (w[:, None] * np.asarray(rows.power, float)).sum(0) / w.sum()
    u = freqs.centers
    pos = u > 0
    v = u[pos]
    f = m[pos] + np.interp(-v, u, m)
    if rows.noise_sigma is not None:
        sig_f = math.sqrt(2.0 / w.sum())
    else:
        outer = f[v > 0.9 * v.max()]
        sig_f = 1.4826 * float(np.median(np.abs(outer - np.median(outer)))) if outer.size > 3 else 0.0
        sig_f = sig_f if sig_f > 0 else 1e-3 * float(np.max(np.abs(f)))
    hit = np.flatnonzero(f > nsigma * sig_f)
    if hit.size == 0:
        raise ValueError(f"power: no channel of the time-averaged spectrum exceeds {nsigma:g} sigma; no emission "
                         "edge (Doppler span) can be inferred")
    e = v[hit[-1]] + 0.5 * freqs.step - 1.5 * line_sigma
    return float(max(e, freqs.step))


# ----------------------------------------------------------------------------- evidence

def _tone_matrix(edges, freqs: FrequencyGrid, line_sigma: float) -> np.ndarray:
    """Cell-averaged Gaussian line profile from tone cells ``edges`` to ``freqs`` channels.

    Row c, column j: the mean over tone cell c of Φ((e_{j+1} − u)/σ) − Φ((e_j − u)/σ), the
    formula of :func:`workers.inversion.kernels._tone_grid` on a fixed tone grid.
    """
    a = edges[:-1]
    h = float(edges[1] - edges[0])
    e = freqs.edges
    s = line_sigma

    def G(z):  # ∫ Φ dz
        return z * ndtr(z) + np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)

    cdf = (s / h) * (G((e[None, :] - a[:, None]) / s) - G((e[None, :] - a[:, None] - h) / s))
    M = np.diff(cdf, axis=1)
    M[np.abs(M) < 1e-16] = 0.0
    return M


_GL4 = roots_legendre(4)


class KernelFamily:
    """K̃_lm,j(b) for any Doppler span b at one sub-observer latitude, without rebuilding.

    The response of :func:`workers.inversion.response_kernel` sums, over thin beams ξ₀ and both
    limbs, integrals of f_lm(η) = Λ_lm(sin α(η)) e^{imχ_c(η)} over the generalised-latitude
    intervals that fall in each channel; f does not depend on b — only the map from η to
    |u| = b ρ cos η does. So the antiderivative A(η) = ∫_{−π/2}^{η} f is tabulated once per
    latitude (4-point Gauss–Legendre panels no wider than 0.2/l_max, cubic Hermite between
    panel ends with A' = f: relative error ≲ 1e-6), and for any b the channel integral is
    G(v_{j+1}) − G(v_j) with G(v) = A(π/2) − A(η(v)) + A(−η(v)) − A(−π/2), η(v) = arccos(v/bρ).
    A Gaussian line is applied by one fixed matrix from a tone grid spanning the band.
    The axis phase β is not included (K̃ in the kernel's notation, e^{imβ} undone).

    Parameters
    ----------
    lmax : int
    lat : float
        Sub-observer latitude [rad] (s = sin lat; negative allowed).
    model : emission model
    freqs : FrequencyGrid
    n_beam : int, optional
        Beam nodes (as :func:`~workers.inversion.response_kernel`).
    tone_oversample : int
        Tone cells per min(channel, line σ) when a line width is applied.

    Notes
    -----
    Cost: tabulation O(n_beam l_max² · 60 l_max); each b O(n_beam l_max² n_edges).
    """

    def __init__(self, lmax: int, lat: float, model, freqs: FrequencyGrid, n_beam: int | None = None,
                 tone_oversample: int = 4):
        from ..inversion.kernels import _beam_nodes

        self.lmax, self.lat, self.freqs = int(lmax), float(lat), freqs
        s = math.sin(lat)
        kappa = math.sqrt(max(0.0, 1.0 - s * s))
        l, m = lm_arrays(self.lmax)
        self._rows = np.flatnonzero(m >= 0)
        self._mr = m[self._rows]
        self._pos = l * l + l + np.abs(m)  # slot → packed (l, |m|)
        self._rowpos = np.searchsorted(self._rows, self._pos)  # slot → row of the m ≥ 0 table
        if model.line_sigma > 0:
            h = min(freqs.step, model.line_sigma) / float(tone_oversample)
            pad = 6.0 * model.line_sigma + freqs.step
            n = int(math.ceil((freqs.end - freqs.start + 2 * pad) / h))
            self.edges = freqs.start - pad + h * np.arange(n + 1)
            self.M = _tone_matrix(self.edges, freqs, model.line_sigma)
        else:
            self.edges, self.M = freqs.edges, None
        xi0, gw = _beam_nodes(model, n_beam)
        npan = int(math.ceil(math.pi / (0.2 / max(self.lmax, 4))))
        hp = math.pi / npan
        self._hp = hp
        bnd = -math.pi / 2 + hp * np.arange(npan + 1)
        gx, gwt = _GL4
        inner = (bnd[:-1, None] + 0.5 * hp * (gx[None, :] + 1)).ravel()
        self._nodes = []
        for x0, g in zip(xi0, gw):
            rho = kappa * math.sqrt(max(0.0, 1.0 - x0 * x0))
            if rho <= 0 or g == 0:
                continue
            for sign in (1.0, -1.0):
                fb = self._f(bnd, s, x0, rho, sign)
                fi = self._f(inner, s, x0, rho, sign).reshape(fb.shape[0], npan, gx.size)
                panel = 0.5 * hp * (fi * gwt[None, None, :]).sum(2)
                A = np.concatenate([np.zeros((fb.shape[0], 1), complex), np.cumsum(panel, axis=1)], axis=1)
                self._nodes.append((rho, sign, g, A, fb))

    def _f(self, eta, s, x0, rho, sign):
        sa = np.clip(s * x0 + rho * np.sin(eta), -1.0, 1.0)
        z = (x0 - s * sa) - 1j * sign * rho * np.cos(eta)
        z = z / np.where(np.abs(z) > 0, np.abs(z), 1.0)  # e^{iχ_c}
        lam = legendre_table(self.lmax, sa, negative_m=False)[self._rows]
        zp = np.empty((self.lmax + 1, z.size), complex)
        zp[0] = 1.0
        for k in range(1, self.lmax + 1):
            zp[k] = zp[k - 1] * z
        return lam * zp[self._mr]

    def _A(self, A, fb, eta):
        """Cubic Hermite interpolation of the tabulated antiderivative at ``eta``."""
        hp = self._hp
        x = (eta + math.pi / 2) / hp
        i = np.clip(np.floor(x).astype(int), 0, A.shape[1] - 2)
        t = x - i
        h00, h10 = 2 * t ** 3 - 3 * t ** 2 + 1, t ** 3 - 2 * t ** 2 + t
        h01, h11 = -2 * t ** 3 + 3 * t ** 2, t ** 3 - t ** 2
        return A[:, i] * h00 + fb[:, i] * (hp * h10) + A[:, i + 1] * h01 + fb[:, i + 1] * (hp * h11)

    def __call__(self, b: float):
        """(K_R, K_I), each (n_chan, (l_max+1)²), in the packed real-slot layout."""
        ncell = self.edges.size - 1
        K = np.zeros((self._rows.size, ncell), complex)
        for rho, sign, g, A, fb in self._nodes:
            v = np.clip(sign * self.edges / (b * rho), 0.0, 1.0)
            eta = np.arccos(v)
            top, bot = A[:, -1:], A[:, :1]
            G = (top - self._A(A, fb, eta)) + (self._A(A, fb, -eta) - bot)
            K += g * sign * np.diff(G, axis=1)
        if self.M is not None:
            K = K @ self.M
        vals = K[self._rowpos]
        return np.ascontiguousarray(vals.real.T), np.ascontiguousarray(vals.imag.T)


def _slot_maps(lmax):
    """(aR, aI, sI) of every packed real slot: c_R = φ[aR], c_I = sI·φ[aI] (module notes)."""
    l, m = lm_arrays(lmax)
    am = np.abs(m)
    # time functions: 0 → 1; 2μ−1 → 2 Re E_μ; 2μ → −2 Im E_μ
    c_idx, s_idx = 2 * am - 1, 2 * am
    aR = np.where(m == 0, 0, np.where(m > 0, c_idx, s_idx))
    aI = np.where(m == 0, 0, np.where(m > 0, s_idx, c_idx))
    sI = np.where(m == 0, 0.0, np.where(m > 0, 1.0, -1.0))
    return aR, aI, sI, l * l + l + am


class EvidenceModel:
    """log p(d | P, e, β_obs): the regularized inversion's evidence as a planet likelihood.

    Parameters
    ----------
    rows : RestFrameRows
    model : emission model
        Beam and line width of the transmitters (assumed known).
    lmax : int
        Degree of the marginalised map.
    prior_slope : float or "auto"
        Prior shape (l+1)^(−p) of :meth:`NormalEquations.solve`; fix it (``select_prior_slope``)
        before scanning so the evidence curves are smooth.
    n_beam : int, optional
        Beam nodes of the kernels (default as :func:`~workers.inversion.response_kernel`).

    Notes
    -----
    Cost per trial period: O(n (2l_max+1) n_chan) for the sufficient statistics (cached);
    per trial (e, β_obs): one :class:`KernelFamily` evaluation (a tabulation per new
    latitude), the assembly O(n_chan (l_max+1)⁴) and the solve (an eigendecomposition of
    H, O((l_max+1)⁶) when trial periods couple the harmonics). Measured (benchmarks/
    bench_infer.py, 9000 rows × 200 channels): 29 ms at l_max 10, 164 ms at l_max 20, against
    108 ms and 1.06 s for response_kernel + add_block + solve.
    """

    def __init__(self, rows: RestFrameRows, model, lmax: int, prior_slope="auto", n_beam: int | None = None):
        self.rows, self.model, self.lmax = rows, model, int(lmax)
        self.n_beam = n_beam
        self.prior_slope = prior_slope
        self._aR, self._aI, self._sI, self._pos = _slot_maps(self.lmax)
        self._w = rows.weights
        self._d = np.asarray(rows.power, float)
        self._t = np.asarray(rows.time, float)
        self._dWd = float(np.sum(self._w[:, None] * self._d ** 2))
        self._ndata = int(self._d.size)
        self._kcache: dict = {}
        self._gcache: dict = {}
        self._fcache: dict = {}
        self._scache: dict = {}
        self.n_evaluations = 0
        self._chi = np.zeros(rows.n) if rows.known_phase is None else np.asarray(rows.known_phase, float)
        if rows.axis_known:
            az, th = np.asarray(rows.azimuth, float), np.asarray(rows.tilt, float)
            self._lat = np.arcsin(np.sin(th) * np.cos(az))
            self._chi = self._chi + np.arctan2(np.sin(az), np.cos(th) * np.cos(az))  # β(θ_k, φ_k)

    # geometry -------------------------------------------------------------------------
    def sub_observer_latitude(self, tilt: float) -> np.ndarray:
        """Per-row sub-observer latitude [rad]: θ for an unknown axis, asin(sin θ_k cos φ_k) if known."""
        if self.rows.axis_known:
            return self._lat
        return np.full(self.rows.n, float(tilt))

    def kappa(self, tilt: float) -> float:
        """Weighted mean of cos(sub-observer latitude): edge e = b κ̄."""
        return float(np.sum(self._w * np.cos(self.sub_observer_latitude(tilt))) / self._w.sum())

    # kernels --------------------------------------------------------------------------
    def _kernel(self, b: float, lat_node: float):
        """(K_R, K_I), each (n_chan, n), of K̃_lm(u) at sub-observer latitude ``lat_node``."""
        key = (round(b / self.rows.freqs.step, 9), round(lat_node, 9))
        K = self._kcache.get(key)
        if K is None:
            fam = self._fcache.get(round(lat_node, 9))
            if fam is None:
                fam = KernelFamily(self.lmax, lat_node, self.model, self.rows.freqs, n_beam=self.n_beam)
                if len(self._fcache) > 128:
                    self._fcache.clear()
                self._fcache[round(lat_node, 9)] = fam
            K = fam(b)
            if len(self._kcache) > 256:
                self._kcache.clear()
                self._gcache.clear()
            self._kcache[key] = K
        return K

    def _grams(self, b, na, nb):
        """Channel Gram matrices (K_Rᵀ K'_R, K_Rᵀ K'_I, K_Iᵀ K'_R, K_Iᵀ K'_I) of two kernel nodes."""
        key = (round(b / self.rows.freqs.step, 9), round(na, 9), round(nb, 9))
        g = self._gcache.get(key)
        if g is None:
            (KR, KI), (LR, LI) = self._kernel(b, na), self._kernel(b, nb)
            g = (KR.T @ LR, KR.T @ LI, KI.T @ LR, KI.T @ LI)
            self._gcache[key] = g
        return g

    def _segments(self, tilt):
        """Rows sharing a kernel: [(node latitude, rows or None)]; one exact node for a fixed axis,
        nearest nodes every :data:`KERNEL_NODE_SPACING` when the geometry varies per row."""
        lat = self.sub_observer_latitude(tilt)
        if not self.rows.axis_known or np.ptp(lat) < 1e-12:
            return [(float(lat[0]), None)]
        node = np.rint(lat / KERNEL_NODE_SPACING).astype(int)
        return [(k * KERNEL_NODE_SPACING, np.flatnonzero(node == k)) for k in np.unique(node)]

    # sufficient statistics --------------------------------------------------------------
    def _stats(self, omega, segments):
        """Per segment: G = Φᵀ W Φ and Y = Φᵀ W d of the time functions Φ (module notes)."""
        S = self._scache.get(omega)
        if S is None:
            L = self.lmax
            mu = np.arange(1, L + 1)
            ph = omega * self._t + self._chi
            sinc = np.sinc(mu * omega * self.rows.step / (2 * math.pi))
            E = np.exp(-1j * ph[:, None] * mu[None, :]) * sinc[None, :]
            Phi = np.empty((self.rows.n, 2 * L + 1))
            Phi[:, 0] = 1.0
            Phi[:, 1::2] = 2 * E.real
            Phi[:, 2::2] = -2 * E.imag
            S = []
            for _, sel in segments:
                Pg = Phi if sel is None else Phi[sel]
                wg = self._w if sel is None else self._w[sel]
                dg = self._d if sel is None else self._d[sel]
                PW = Pg * wg[:, None]
                S.append((PW.T @ Pg, PW.T @ dg))
            if len(self._scache) > 64:
                self._scache.clear()
            self._scache[omega] = S
        return S

    def _assemble(self, G, grams):
        aR, aI, sI = self._aR, self._aI, self._sI
        RR, RI, IR, II = grams
        return (G[np.ix_(aR, aR)] * RR
                + G[np.ix_(aR, aI)] * sI[None, :] * RI
                + G[np.ix_(aI, aR)] * sI[:, None] * IR
                + G[np.ix_(aI, aI)] * (sI[:, None] * sI[None, :]) * II)

    def _project(self, Y, b, node):
        KR, KI = self._kernel(b, node)
        return np.einsum("pj,jp->p", Y[self._aR], KR) + self._sI * np.einsum("pj,jp->p", Y[self._aI], KI)

    def normal_equations(self, period: float, edge: float, tilt: float) -> NormalEquations:
        """Normal equations of the map at trial (P [s], edge e [1], tilt θ [rad])."""
        omega = 2 * math.pi / period
        b = edge / self.kappa(tilt)
        segs = self._segments(tilt)
        n = self._aR.size
        H = np.zeros((n, n))
        rhs = np.zeros(n)
        for (node, _), (G, Y) in zip(segs, self._stats(omega, segs)):
            H += self._assemble(G, self._grams(b, node, node))
            rhs += self._project(Y, b, node)
        return NormalEquations(self.lmax, 0.5 * (H + H.T), rhs, self._dWd, self._ndata,
                               self.rows.noise_sigma is not None, False)

    def posterior(self, period, edge, tilt):
        """Map posterior (:class:`~workers.inversion.Posterior`) and log evidence at a trial point.

        Returns ``(posterior, log_evidence)``. The mean intensity a_00 gets a flat prior: it is
        eliminated from the normal equations (Schur complement, which leaves its slot with no
        data so :meth:`NormalEquations.solve` gives it no weight) and its Gaussian integral
        −½ ln(β H_00) is added to the evidence (β = 1/noise_scale²). A zero-mean prior on the
        mean brightness would otherwise tie τ² to it and make the Occam factor, not the data,
        pick the axis. Returns log evidence −inf where the kernels vanish (no emission in band).
        """
        self.n_evaluations += 1
        ne = self.normal_equations(period, edge, tilt)
        H, r = ne.H, ne.rhs
        h00 = H[0, 0]
        if not h00 > 0:
            return None, -math.inf
        h = H[:, 0].copy()
        ne.H = H - np.outer(h, h) / h00
        ne.H[0, :] = ne.H[:, 0] = 0.0
        ne.rhs = r - h * (r[0] / h00)
        ne.rhs[0] = 0.0
        ne.dWd = max(ne.dWd - r[0] ** 2 / h00, 1e-300)
        try:
            post = ne.solve(self.prior_slope)
        except ValueError:  # the data constrain no mode
            return None, -math.inf
        return post, float(post.log_evidence - 0.5 * math.log(h00 / post.noise_scale ** 2))

    def log_evidence(self, period, edge, tilt) -> float:
        """log evidence at trial (P [s], e [1], θ [rad]); constant terms dropped."""
        return self.posterior(period, edge, tilt)[1]

    def select_prior_slope(self, period, edge, tilt) -> float:
        """Choose the prior slope by evidence at one point and keep it fixed afterwards."""
        self.prior_slope = "auto"
        post, _ = self.posterior(period, edge, tilt)
        self.prior_slope = float(post.prior_slope) if post is not None else 2.0
        return self.prior_slope


# ----------------------------------------------------------------------------- 1-D scans

class _Cached:
    def __init__(self, f):
        self.f, self.v = f, {}

    def __call__(self, x):
        k = round(float(x), 12)
        if k not in self.v:
            self.v[k] = float(self.f(float(x)))
        return self.v[k]

    def points(self):
        x = np.array(sorted(self.v))
        return x, np.array([self.v[k] for k in x])


def _parabola(xs, ys):
    """Vertex and σ = 1/√(−f'') of a parabola through 3 points (σ = inf if not concave)."""
    if not np.all(np.isfinite(ys)):
        return None, math.inf
    A = np.vstack([np.asarray(xs) ** 2, xs, np.ones(3)]).T
    a, b, _ = np.linalg.solve(A, ys)
    if a >= 0:
        return None, math.inf
    return -b / (2 * a), 1.0 / math.sqrt(-2 * a)


def _maximize(f, x0, h, lo=-math.inf, hi=math.inf, mirror=False, max_iter=60, width=True, xatol=None):
    """Maximise a 1-D function that may have cusps (sharp edges crossing channel edges).

    Walks uphill from ``x0`` in steps ``h`` until the maximum is bracketed, refines it with
    bounded Brent inside the bracket, and measures the width where f has dropped by ½ on
    each side (the profile-likelihood 1σ, robust to non-quadratic curves). Returns
    (x̂, σ̂) — or (x̂, f(x̂)) with ``width=False``; x̂ is always an evaluated point no worse than
    any other evaluated one.
    ``mirror``: f is even about ``lo`` (= 0), so points below it are evaluated by reflection.
    """
    from scipy.optimize import minimize_scalar

    def clip(x):
        return min(abs(x - lo) + lo, hi) if mirror else min(max(x, lo), hi)

    seen = {}

    def g(x):
        x = clip(float(x))
        if x not in seen:
            seen[x] = f(x)
        return seen[x]

    x = clip(float(x0))
    f0 = g(x)
    for _ in range(max_iter):  # bracket
        fp, fm = g(x + h), g(x - h)
        if fp > f0 and fp >= fm and clip(x + h) != x:
            x, f0 = clip(x + h), fp
        elif fm > f0 and clip(x - h) != x:
            x, f0 = clip(x - h), fm
        else:
            break
    a, b = (x - h, x + h) if mirror else (max(x - h, lo), min(x + h, hi))
    if b > a:
        tol = xatol if xatol is not None else 0.02 * h
        res = minimize_scalar(lambda z: -g(z), bounds=(a, b), method="bounded",
                              options={"xatol": max(tol, 1e-12 * max(abs(x), 1.0)), "maxiter": 40})
        if -res.fun > f0:
            x, f0 = clip(float(res.x)), -float(res.fun)
    best = max(seen, key=seen.get)
    x, f0 = best, seen[best]

    def half_width(sign):
        d = h
        for _ in range(30):  # expand until f has dropped by 1/2 (or a bound is hit)
            z = x + sign * d
            if (not mirror and (z < lo or z > hi)) or z > hi:
                return d
            if g(z) < f0 - 0.5:
                break
            d *= 2.0
        else:
            return d
        lo_d, hi_d = 0.5 * d if d > h else 0.0, d
        for _ in range(5):  # bisection on the ½ drop (to ~3 %)
            mid = 0.5 * (lo_d + hi_d)
            if g(x + sign * mid) < f0 - 0.5:
                hi_d = mid
            else:
                lo_d = mid
        return 0.5 * (lo_d + hi_d)

    if not width:
        return float(x), float(f0)
    if width == "parabola":  # through the best point and its nearest evaluated neighbours
        xs = np.array(sorted(seen))
        i = int(np.searchsorted(xs, x))
        if 0 < i < xs.size - 1:
            _, s = _parabola(xs[i - 1:i + 2], [seen[v] for v in xs[i - 1:i + 2]])
            if math.isfinite(s):
                return float(x), float(s)
    s = 0.5 * (half_width(+1) + half_width(-1))
    return float(x), float(max(s, 1e-300))


def _curve(f, x, s, lo=-math.inf, hi=math.inf, n=15, depth=6.0):
    """f on a grid of ``n`` points covering ±4.5σ around x, clipped to [lo, hi] and widened
    (up to 8×) until f has dropped by ``depth`` at both ends."""
    half = 4.5 * s
    for _ in range(4):
        a, b = max(x - half, lo), min(x + half, hi)
        grid = np.linspace(a, b, n)
        vals = np.array([f(g) for g in grid])
        top = vals.max()
        ok_lo = a <= lo or vals[0] < top - depth
        ok_hi = b >= hi or vals[-1] < top - depth
        if ok_lo and ok_hi:
            break
        half *= 2.0
    return grid, vals


def _ridge(f, x0, h, lo=-math.inf, hi=math.inf, max_iter=4):
    """Maximum of a near-quadratic f by 3-point parabolas of half-width h: (x̂, σ̂, f(x̂)).

    The vertex value of the bracketing parabola stands in for f(x̂) (exact for a quadratic),
    so one maximisation costs 3 evaluations when x0 is within h of the maximum. Points are
    kept inside [lo + h, hi − h].
    """
    a, b = lo + h, hi - h
    x = float(np.clip(x0, a, b))
    for _ in range(max_iter):
        ys = [f(x - h), f(x), f(x + h)]
        v, s = _parabola([x - h, x, x + h], ys)
        if v is None:
            i = int(np.argmax(ys))
            if i == 1 or not np.isfinite(ys[i]):
                return x, h, ys[1]
            x = float(np.clip(x + (i - 1) * h, a, b))
            continue
        if abs(v - x) <= h:
            return float(v), s, _vertex_value([x - h, x, x + h], ys, v)
        x = float(np.clip(np.clip(v, x - 3 * h, x + 3 * h), a, b))
    ys = [f(x - h), f(x), f(x + h)]
    return x, h, max(ys)


def _vertex_value(xs, ys, v):
    A = np.vstack([np.asarray(xs) ** 2, xs, np.ones(3)]).T
    a, b, c = np.linalg.solve(A, ys)
    return float(a * v * v + b * v + c)


@dataclass(frozen=True)
class Curve:
    """A log-evidence curve: ``x`` trial values (SI/radians) and ``log_evidence`` − its max."""

    name: str
    x: np.ndarray
    log_evidence: np.ndarray
    kind: str  # "conditional" or "profile"


def _density(grid, logz, mirror=False, n=4001):
    """Fine grid and normalised density ∝ exp(logZ) (cubic spline of the curve)."""
    from scipy.interpolate import CubicSpline

    x, y = np.asarray(grid, float), np.asarray(logz, float)
    if mirror and x[0] <= 0 + 1e-15:
        xs = np.concatenate([-x[:0:-1], x])
        ys = np.concatenate([y[:0:-1], y])
    else:
        xs, ys = x, y
    cs = CubicSpline(xs, ys)
    fx = np.linspace(x[0], x[-1], n)
    fy = cs(fx)
    p = np.exp(fy - fy.max())
    p /= np.trapezoid(p, fx)
    return fx, p


def _sample(fx, p, rng, size):
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(fx))])
    cdf /= cdf[-1]
    return np.interp(rng.random(size), cdf, fx)


def shortest_interval(samples, q: float) -> tuple[float, float]:
    """Shortest interval holding a fraction ``q`` of ``samples`` (HPD for a unimodal density)."""
    s = np.sort(np.asarray(samples, float))
    n = s.size
    k = max(1, int(math.ceil(q * n)) - 1)
    width = s[k:] - s[: n - k]
    i = int(np.argmin(width))
    return float(s[i]), float(s[i + k])


def hpd_interval(x, p, q: float) -> tuple[float, float]:
    """Smallest interval [a, b] holding mass ``q`` of a unimodal gridded density p(x)."""
    x, p = np.asarray(x, float), np.asarray(p, float)
    w = np.gradient(x) * p
    order = np.argsort(-p)
    keep = order[: int(np.searchsorted(np.cumsum(w[order]) / w.sum(), q)) + 1]
    return float(x[keep].min()), float(x[keep].max())


@dataclass(frozen=True)
class Estimate:
    """One inferred quantity in SI/radians: evidence-maximum ``value``, posterior ``sigma``,
    and the shortest 68 % and 95 % intervals (``fixed`` when it was given, not inferred)."""

    value: float
    sigma: float
    interval68: tuple
    interval95: tuple
    fixed: bool = False

    @classmethod
    def from_samples(cls, value, samples):
        return cls(float(value), float(np.std(samples)), shortest_interval(samples, 0.6827),
                   shortest_interval(samples, 0.9545))

    @classmethod
    def from_density(cls, value, x, p, samples):
        """Intervals as highest-density sets of a gridded density p(x) (σ from ``samples``).

        Unlike :meth:`from_samples` this keeps a boundary where the density peaks (a tilt
        whose posterior is largest at 0° gets [0, x]).
        """
        return cls(float(value), float(np.std(samples)), hpd_interval(x, p, 0.6827), hpd_interval(x, p, 0.9545))

    @classmethod
    def given(cls, value):
        v = float(value)
        return cls(v, 0.0, (v, v), (v, v), True)


@dataclass(frozen=True)
class PlanetInference:
    """What :func:`infer_planet` returns (SI units, radians).

    ``estimates`` maps ``rotation_period`` [s], ``doppler_span`` [1] (b = RΩ/c),
    ``edge_offset`` [1] (e = b cos β_obs), ``tilt`` [rad], ``sub_observer_latitude`` [rad],
    ``radius`` [m] to :class:`Estimate`. ``curves`` holds the log-evidence curves, ``periodogram``
    the harmonic periodogram (None when the period was given), ``info`` the settings.
    """

    estimates: dict
    curves: dict
    periodogram: Periodogram | None
    info: dict = field(default_factory=dict)


def infer_planet(rows: RestFrameRows, model, lmax: int | None = None, *, period: float | None = None,
                 n_samples: int = 20000, seed: int = 0, coarse_latitudes=COARSE_LATITUDES_DEG,
                 default_lmax: int = 20) -> PlanetInference:
    """Infer rotation period, Doppler span, inclination and radius from rest-frame rows.

    Parameters
    ----------
    rows : RestFrameRows
        Doppler-corrected rows with absolute times (and, for a Moon observer, the known phase
        terms and axis azimuth per row).
    model : emission model
        The transmitters' beam and line width (:mod:`workers.emission`).
    lmax : int, optional
        Degree of the marginalised map (checked against the time-bin Nyquist limit). None:
        ``default_lmax`` capped by that limit and by the channels inside the edge.
    period : float, optional
        Sidereal rotation period [s] when known; it is then held fixed (``Estimate.fixed``).
        Without it the data must span at least two rotations.
    n_samples : int
        Monte Carlo draws for σ and intervals.
    seed : int
        Seed of those draws (deterministic output).
    coarse_latitudes : sequence of float
        Sub-observer latitudes [deg] of the initial inclination search.
    default_lmax : int
        See ``lmax``.

    Returns
    -------
    PlanetInference

    Raises
    ------
    PeriodNotFound
        Without ``period``, when the data do not hold two rotations of any period.
    ValueError
        Bad inputs (``lmax`` above the Nyquist limit, no detectable emission, ...).

    Notes
    -----
    See the module notes for the model, the parametrisation (P, e, β_obs) and the intervals.
    """
    with blas_threads(1):
        return _infer(rows, model, lmax, period, n_samples, seed, coarse_latitudes, default_lmax)


def _infer(rows, model, lmax, period, n_samples, seed, coarse_latitudes, default_lmax):
    auto = lmax is None
    if not auto and not (isinstance(lmax, (int, np.integer)) and 1 <= lmax):
        raise ValueError(f"lmax: must be an integer >= 1, got {lmax!r}")
    e0 = edge_estimate(rows, model.line_sigma)
    n_in = int(np.sum(np.abs(rows.freqs.centers) < e0))
    if auto:
        lmax = max(1, min(int(default_lmax), n_in - 1))
    known = rows.axis_known
    pgram = None
    if period is None:
        pgram = harmonic_periodogram(rows, lmax)
        P0, sP0 = pgram.period, pgram.period_sigma
        if known or rows.known_phase is not None:
            # the periodogram sees the apparent rate Ω + <dχ/dt>; remove the known part
            chi = EvidenceModel(rows, model, 1)._chi
            o = np.argsort(rows.time)
            rate = np.polyfit(np.asarray(rows.time, float)[o], np.unwrap(chi[o]), 1)[0]
            P0 = 2 * math.pi / (2 * math.pi / P0 - rate)
    else:
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period: must be a positive time in s, got {period!r}")
        P0, sP0 = float(period), 0.0
    nyq = int(math.floor(P0 / (2 * rows.step) - 1e-9))
    if auto:
        lmax = max(1, min(lmax, nyq))
    if lmax > nyq:
        raise ValueError(f"lmax: time bins of {rows.step:g} s resolve harmonics m <= {nyq} of a {P0 / 3600:.3g} h "
                         f"rotation, got lmax={lmax}; lower --lmax")
    if n_in < lmax + 1:
        raise ValueError(f"lmax: {n_in} channels inside the emission edge resolve lmax <= {max(n_in - 1, 0)}, "
                         f"got lmax={lmax}")
    ev = EvidenceModel(rows, model, lmax)
    du = rows.freqs.step
    e_lo, e_hi = 0.2 * e0, rows.freqs.end
    P_lo, P_hi = 0.5 * P0, 2.0 * P0
    coarse = [math.radians(x) for x in coarse_latitudes if math.radians(x) <= MAX_LATITUDE]
    if known:
        coarse = [0.0]  # the axis is given per row: the tilt argument is unused
    ev.select_prior_slope(P0, e0, coarse[len(coarse) // 3])
    # 1. coarse inclination at the starting values; the edge; the period
    lat_c = coarse[int(np.argmax([ev.log_evidence(P0, e0, x) for x in coarse]))] if len(coarse) > 1 else coarse[0]
    e1, se = _maximize(_Cached(lambda e: ev.log_evidence(P0, e, lat_c)), e0, du, lo=e_lo, hi=e_hi)
    if period is None:
        hP = max(0.5 * sP0, 1e-7 * P0)
        P1, sP = _maximize(_Cached(lambda p: ev.log_evidence(p, e1, lat_c)), P0, hP, lo=P_lo, hi=P_hi)
    else:
        P1, sP = P0, 0.0
    # 2. inclination profile: the edge re-maximised at every trial latitude
    e_at: dict = {}
    h_e = max(se, 0.01 * du) if math.isfinite(se) else du

    def profile(lat):
        key = round(lat, 12)
        if key not in e_at:
            near = sorted(e_at, key=lambda k: abs(k - key))[:2]
            starts = [e_at[near[0]][0] if near else e1]
            if len(near) == 2:  # linear extrapolation of the ridge ê(β)
                k0, k1 = near
                starts.append(e_at[k0][0] + (e_at[k1][0] - e_at[k0][0]) * (key - k0) / (k1 - k0))
            fe = _Cached(lambda e: ev.log_evidence(P1, e, lat))
            start = max((float(np.clip(x, e_lo, e_hi)) for x in starts), key=fe)
            eh, val = _maximize(fe, start, h_e, lo=e_lo, hi=e_hi, width=False, xatol=0.2 * h_e)
            e_at[key] = (eh, h_e, val)
        return e_at[key][2]

    curves = {}
    if known:
        lat1 = lat_c
        e_at[round(lat1, 12)] = (e1, se, None)
    else:
        fl = _Cached(profile)
        best = coarse[int(np.argmax([ev.log_evidence(P1, e1, x) for x in coarse]))]
        spacing = float(np.min(np.diff(coarse))) if len(coarse) > 1 else math.radians(10.0)
        lat1, slat = _maximize(fl, best, 0.5 * spacing, lo=0.0, hi=MAX_LATITUDE, mirror=True, width="parabola",
                               xatol=0.05 * spacing)
        lat_grid, lat_vals = _curve(fl, lat1, max(slat, math.radians(0.1)), lo=0.0, hi=MAX_LATITUDE, n=9)
        i = int(np.argmax(lat_vals))
        if lat_vals[i] > fl(lat1):
            lat1 = float(lat_grid[i])
        fl(lat1)
        curves["tilt"] = Curve("tilt", lat_grid, lat_vals - lat_vals.max(), "profile")
    e_hat, s_e, _ = e_at[round(lat1, 12)]
    # 3. conditional curves of the edge and the period at the maximum
    fe2 = _Cached(lambda e: ev.log_evidence(P1, e, lat1))
    e_grid, e_vals = _curve(fe2, e_hat, s_e if math.isfinite(s_e) else h_e, lo=e_lo, hi=e_hi, n=11)
    if e_vals.max() > fe2(e_hat):
        e_hat = float(e_grid[np.argmax(e_vals)])
    curves["edge_offset"] = Curve("edge_offset", e_grid, e_vals - e_vals.max(), "conditional")
    if period is None:
        fP2 = _Cached(lambda p: ev.log_evidence(p, e_hat, lat1))
        P_grid, P_vals = _curve(fP2, P1, sP, lo=P_lo, hi=P_hi, n=11)
        curves["rotation_period"] = Curve("rotation_period", P_grid, P_vals - P_vals.max(), "conditional")
        if P_vals.max() > fP2(P1):
            P1 = float(P_grid[np.argmax(P_vals)])
    # --- Monte Carlo over the approximate posterior --------------------------------------
    rng = np.random.default_rng(seed)
    fxe, pe = _density(e_grid, e_vals)
    if known:
        lat_s = np.full(n_samples, lat1)
        e_s = _sample(fxe, pe, rng, n_samples)
        kap_s = np.full(n_samples, ev.kappa(lat1))
    else:
        fx, p = _density(lat_grid, lat_vals, mirror=True)
        lat_s = _sample(fx, p, rng, n_samples)
        keys = np.array(sorted(e_at))
        eh = np.array([e_at[k][0] for k in keys])
        # e | β ~ ê(β) (the profile's ridge) + the conditional spread at the maximum
        e_s = np.interp(lat_s, keys, eh) - e_hat + _sample(fxe, pe, rng, n_samples)
        kap_s = np.cos(lat_s)
    if period is None:
        fxp, pp = _density(P_grid, P_vals)
        P_s = _sample(fxp, pp, rng, n_samples)
    else:
        P_s = np.full(n_samples, P1)
    b_s = e_s / kap_s
    R_s = C_LIGHT * b_s * P_s / (2 * math.pi)
    b_hat = e_hat / ev.kappa(lat1)
    R_hat = C_LIGHT * b_hat * P1 / (2 * math.pi)
    est = {
        "rotation_period": Estimate.from_samples(P1, P_s) if period is None else Estimate.given(P1),
        "edge_offset": Estimate.from_samples(e_hat, e_s),
        "doppler_span": Estimate.from_samples(b_hat, b_s),
        "radius": Estimate.from_samples(R_hat, R_s),
    }
    if known:  # the planner's axis, weighted over the rows
        w = rows.weights / rows.weights.sum()
        est["tilt"] = Estimate.given(float(np.sum(w * np.asarray(rows.tilt, float))))
        est["sub_observer_latitude"] = Estimate.given(float(np.sum(w * ev.sub_observer_latitude(0.0))))
    else:
        est["tilt"] = Estimate.from_density(lat1, fx, p, lat_s)
        est["sub_observer_latitude"] = Estimate.from_density(lat1, fx, p, lat_s)
    post, logz = ev.posterior(P1, e_hat, lat1)
    info = {"lmax": int(lmax), "prior_slope": ev.prior_slope, "noise_known": rows.noise_sigma is not None,
            "noise_scale": post.noise_scale if post is not None else float("nan"), "log_evidence": logz,
            "n_evaluations": ev.n_evaluations, "n_rows": rows.n, "n_channels": rows.freqs.n,
            "span_s": rows.span,
            "axis": ("known per row (planner geometry); tilt and sub-observer latitude given" if known
                     else "unknown, fixed (tilt = |sub-observer latitude|)"),
            "edge_start": e0, "period_start": P0}
    return PlanetInference(est, curves, pgram, info)
