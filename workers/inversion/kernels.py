r"""Harmonic response kernels K_lm(u): the linear operator from a_lm to a spectrogram.

The forward model is linear in the map, and rotation multiplies a_lm by e^{−imΩt}
(a source at longitude δ sits at rotation phase Ω t + δ, so the map seen at time t is
I(α, δ − Ω t) = Σ a_lm e^{−imΩt} Y_lm). Hence, for any axis, beam and line width,

.. math:: P(t, u) = \sum_{lm} a_{lm}\, e^{-im\Omega t} K_{lm}(u),

where K_lm(u) is the instantaneous spectrum of the map Y_lm at t = 0 (paper Eq. 12 is the
closed form of this for the delta model at θ = 0:
K_lm(u) = W A_lm (−sgn(u) i)^m [P_l^m(x) + P_l^m(−x)]/(b x), x = √(1 − (u/b)²)). For the
simulator's data — time-bin averages of channel-integrated power (README "Power") — the
time-bin average of e^{−imΩt} over a bin of width Δt centred on t_k is exactly
e^{−imΩt_k} sinc(mΩΔt/2), so

.. math:: \mathrm{power}[k, j] = \sum_{lm} a_{lm}\, e^{-im\Omega t_k}\,
          \mathrm{sinc}(m\Omega\Delta t/2)\, K_{lm, j},

with K_lm,j the channel integral of K_lm (in the units of the map's power × sr). This holds
for any set of time bins (gaps included), which is what :mod:`.regularized` uses.

How K is computed (:func:`response_kernel`)
--------------------------------------------
The emission model's beam g(ξ) is written as a superposition of thin beams,
g(ξ) = ∫ g(ξ₀) δ(ξ − ξ₀) dξ₀ (Gauss–Legendre in ξ₀ over ``model.support``; the delta
model is the single node ξ₀ = 0 with weight W). For one thin beam the response is exact:
with s = sin θ cos φ (the axis' component toward the observer), κ = √(1 − s²) and
ρ = κ √(1 − ξ₀²), the sources seen at time 0 lie on the curve

    sin α = s ξ₀ + ρ sin η,   u = ±b ρ cos η,   η ∈ [−π/2, π/2],

(+: rising/blueshifted limb, −: setting limb), a generalised latitude in which the
Jacobian cancels exactly: cos α dα / (A |sin χ_c|) = dη. So

    K_lm,j = e^{−im(β+ψ₀)} Σ_± Σ_{ξ₀} g(ξ₀) w(ξ₀) ∫_{η : u(η) ∈ channel j} Λ_lm(sin α(η)) e^{imχ_c(η)} dη,

where e^{iχ_c} = ((ξ₀ − C) ∓ i ρ cos η)/A is the crossing phase of the track
ξ = A cos χ + C, u = −bA sin χ (:func:`workers.geometry.track`), β its phase offset and ψ₀
the extra rotation angle. The η-integral is split at the channel edges (the integrand is
smooth in between; no 1/√(1 − (u/b)²) singularity appears in η) and done by 4-point
Gauss–Legendre on pieces no wider than 0.5/lmax: exact to ~1e-10 for the delta model
and box beams. A Gaussian line profile is applied afterwards as one matrix from a
sub-channel grid (width ≤ min(Δu, σ)/4, cell-averaged Gaussian CDF).

Real parametrisation
--------------------
A real map has a_{l,−m} = (−1)^m conj(a_lm). :func:`alm_to_real` / :func:`real_to_alm`
map the packed complex vector (index l² + l + m, :mod:`workers.harmonics`) to a real
vector of the same length (lmax+1)² in the *same slots*: x[idx(l,0)] = a_l0,
x[idx(l,m)] = Re a_lm and x[idx(l,−m)] = Im a_lm for m > 0. The two undo each other on
real maps. In this parametrisation a real map is Σ_i x_i B_i with B_l0 = Λ_l0,
B_{l,m} = 2Λ_lm cos mλ and B_{l,−m} = −2Λ_lm sin mλ.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr, roots_legendre

from ..emission import DeltaModel
from ..geometry import Planet
from ..grids import FrequencyGrid, TimeGrid
from ..harmonics import legendre_table, lm_arrays, n_coeffs

__all__ = ["InversionResult", "ResponseKernel", "response_kernel", "alm_to_real", "real_to_alm",
           "time_factors", "design_matrix", "real_basis_maps"]

_GL4 = roots_legendre(4)


def _check_lmax(lmax, upper=None):
    if not (isinstance(lmax, (int, np.integer)) and not isinstance(lmax, bool) and lmax >= 0
            and (upper is None or lmax <= upper)):
        rng = f"[0, {upper}]" if upper is not None else ">= 0"
        raise ValueError(f"lmax: must be an integer in {rng}, got {lmax!r}")


def alm_to_real(alm, lmax: int) -> np.ndarray:
    """Packed complex a_lm of a real map → real vector x (module notes, "Real parametrisation").

    Parameters
    ----------
    alm : array_like, complex, shape ((lmax+1)²,)
    lmax : int

    Returns
    -------
    ndarray, float, shape ((lmax+1)²,)
        x[idx(l,0)] = Re a_l0, x[idx(l,m)] = Re a_lm, x[idx(l,−m)] = Im a_lm (m > 0).
        Only the m ≥ 0 entries of ``alm`` are read.
    """
    alm = np.asarray(alm, complex)
    l, m = lm_arrays(lmax)
    pos = l * l + l + np.abs(m)
    return np.where(m >= 0, alm[pos].real, alm[pos].imag)


def real_to_alm(x, lmax: int) -> np.ndarray:
    """Inverse of :func:`alm_to_real`: the full packed complex a_lm with a_{l,−m} = (−1)^m conj(a_lm)."""
    x = np.asarray(x, float)
    l, m = lm_arrays(lmax)
    am = np.abs(m)
    re = x[l * l + l + am]
    im = np.where(am > 0, x[l * l + l - am], 0.0)
    a = re + 1j * im
    return np.where(m >= 0, a, (-1.0) ** am * np.conj(a))


def real_basis_maps(lmax: int, lat, lon) -> np.ndarray:
    """Real basis maps B_i(lat, lon) of the real parametrisation, shape ((lmax+1)², n_lat, n_lon).

    A real map with real coefficients x is Σ_i x_i B_i (module notes). ``lat``, ``lon`` [rad].
    """
    lat, lon = np.asarray(lat, float).ravel(), np.asarray(lon, float).ravel()
    lam = legendre_table(lmax, np.sin(lat), negative_m=False)
    l, m = lm_arrays(lmax)
    am = np.abs(m)
    pos = l * l + l + am
    ang = np.where((m >= 0)[:, None], np.cos(am[:, None] * lon[None, :]), -np.sin(am[:, None] * lon[None, :]))
    fac = np.where(m == 0, 1.0, 2.0)
    return fac[:, None, None] * lam[pos][:, :, None] * ang[:, None, :]


@dataclass(frozen=True)
class ResponseKernel:
    """Channel-integrated instantaneous responses K_lm,j of the maps Y_lm at t = 0.

    Attributes
    ----------
    lmax : int
    values : ndarray, complex, shape ((lmax+1)², freqs.n)
        K_lm,j: channel-integrated received power (README "Power" units, W included) of the
        map I = Y_lm [power sr⁻¹ per unit a_lm] at t = 0, already including the axis phase
        e^{−im(β+ψ₀)}. K_{l,−m} = (−1)^m conj(K_lm).
    freqs : FrequencyGrid
    period : float
        Sidereal rotation period [s] (Ω = 2π/period).
    tilt, azimuth, phase0 : float
        Axis θ, φ and extra rotation angle ψ₀ [rad] the kernel was built for.
    model : str
        Emission-model name.
    """

    lmax: int
    values: np.ndarray
    freqs: FrequencyGrid
    period: float
    tilt: float
    azimuth: float
    phase0: float
    model: str

    @property
    def omega(self) -> float:
        return 2.0 * np.pi / self.period

    def predict(self, alm, times: TimeGrid, mask=None) -> np.ndarray:
        """Spectrogram (times.n, freqs.n) of the map with packed complex ``alm`` (real part).

        ``mask`` (times.n,) bool selects time bins (others are returned as 0).
        """
        alm = np.asarray(alm, complex)
        _, m = lm_arrays(self.lmax)
        E = time_factors(self.lmax, times, self.period)  # (nt, lmax+1) for m >= 0
        Em = np.where(m[None, :] >= 0, E[:, np.abs(m)], np.conj(E[:, np.abs(m)]))
        out = ((Em * alm[None, :]) @ self.values).real
        if mask is not None:
            out = np.where(np.asarray(mask, bool)[:, None], out, 0.0)
        return out


def time_factors(lmax: int, times: TimeGrid, period: float) -> np.ndarray:
    """e^{−imΩt_k} sinc(mΩΔt/2) for m = 0..lmax: exact time-bin average of e^{−imΩt}.

    Returns complex, shape (times.n, lmax+1).
    """
    m = np.arange(lmax + 1)
    w = 2 * np.pi / period
    t = times.centers
    return np.exp(-1j * w * t[:, None] * m[None, :]) * np.sinc(m * w * times.step / (2 * np.pi))[None, :]


def _beam_nodes(model, n_beam):
    """(ξ₀, weight) nodes with Σ weight·δ(ξ − ξ₀) ≈ g(ξ)."""
    if isinstance(model, DeltaModel):
        return np.array([0.0]), np.array([model.equivalent_width])
    lo, hi = model.support
    if n_beam is None:
        n_beam = 8 if not np.isfinite(getattr(model, "resolution", math.inf)) else 32
    x, w = roots_legendre(int(n_beam))
    xi = lo + (hi - lo) * 0.5 * (x + 1.0)
    return xi, 0.5 * (hi - lo) * w * np.asarray(model.gain(xi), float)


def _tone_grid(freqs: FrequencyGrid, line_sigma: float, b: float):
    """Edges of the grid the monochromatic kernel is built on, and its map to channels."""
    if line_sigma <= 0:
        return freqs.edges, None
    h = min(freqs.step, line_sigma) / 4.0
    n = int(math.ceil(2 * b / h)) + 2
    edges = -b - h + h * np.arange(n + 1)
    a = edges[:-1]
    e = freqs.edges

    def G(z):  # ∫ Φ dz
        return z * ndtr(z) + np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)

    # mean over the sub-cell [a, a+h] of Φ((e − u)/σ)
    s = line_sigma
    cdf = (s / h) * (G((e[None, :] - a[:, None]) / s) - G((e[None, :] - a[:, None] - h) / s))
    M = np.diff(cdf, axis=1)
    M[np.abs(M) < 1e-16] = 0.0
    return edges, M


def _eta_nodes(edges, b_rho, sign, hmax):
    """η quadrature nodes, weights and tone-grid cell index for one thin beam and one limb."""
    n = edges.size - 1
    v = sign * edges  # |u| of the edges on this limb
    inner = np.sort(v[(v > 0) & (v < b_rho)])
    bnd = np.concatenate([[0.0], inner, [b_rho]])
    va, vb = bnd[:-1], bnd[1:]
    mid = sign * 0.5 * (va + vb)
    j = np.searchsorted(edges, mid, side="right") - 1
    ok = (j >= 0) & (j < n) & (vb > va)
    va, vb, j = va[ok], vb[ok], j[ok]
    e1 = np.arccos(np.clip(vb / b_rho, -1, 1))
    e2 = np.arccos(np.clip(va / b_rho, -1, 1))
    # both hemispheres of the generalised latitude: [e1, e2] and [−e2, −e1]
    lo = np.concatenate([e1, -e2])
    hi = np.concatenate([e2, -e1])
    jj = np.concatenate([j, j])
    npc = np.maximum(1, np.ceil((hi - lo) / hmax)).astype(np.int64)
    piece = np.repeat(np.arange(lo.size), npc)
    within = np.arange(piece.size) - np.repeat(np.cumsum(npc) - npc, npc)
    h = (hi - lo)[piece] / npc[piece]
    a = lo[piece] + within * h
    x, w = _GL4
    eta = (a[:, None] + 0.5 * h[:, None] * (x[None, :] + 1)).ravel()
    wt = (0.5 * h[:, None] * w[None, :]).ravel()
    return eta, wt, np.repeat(jj[piece], x.size)


def _deposit(K, vals, cells):
    """K[:, c] += Σ_{nodes in cell c} vals[:, node]. The nodes come in runs of one cell and the
    runs in monotonic cell order (:func:`_eta_nodes`): sum the runs (``reduceat``), then add
    each strictly monotonic stretch of run cells at once (no duplicate indices in a stretch)."""
    starts = np.concatenate([[0], np.flatnonzero(np.diff(cells)) + 1])
    R = np.add.reduceat(vals, starts, axis=1)
    c = cells[starts]
    d = np.sign(np.diff(c))
    breaks = np.concatenate([[0], np.flatnonzero(d[1:] != d[:-1]) + 2, [c.size]]) if c.size > 2 \
        else np.array([0, c.size])
    for a, b in zip(breaks[:-1], breaks[1:]):
        if b > a:
            K[:, c[a:b]] += R[:, a:b]


def frame_doppler(planet: Planet) -> tuple[float, float]:
    """(G, δ) of a rotating observer frame: on a thin-beam circle u = ±bρG cos(η ∓ δ).

    With e1 = p̂_⊥/κ and e2 = x̂ × e1 in the sky plane, the frame's rotation ω_f ẑ
    (:attr:`Planet.frame_rate`, ε = ω_f/Ω) turns u = ±bρ cos η (paper Eqs. 3–4) into
    u = ±b g1 ρ cos η + b g2 ρ sin η with g1 = 1 − ε cos θ/κ², g2 = ε sin θ sin φ/κ²
    (the range rate to first order in R/d, :func:`workers.geometry.track`); G = √(g1² + g2²),
    δ = atan2(g2, g1). A fixed frame (ε = 0) gives (1, 0) exactly.
    """
    eps = planet.frame_ratio
    if not eps:
        return 1.0, 0.0
    return tuple(float(x) for x in frame_gain_phase(planet.tilt, planet.azimuth, eps))


def frame_gain_phase(tilt, azimuth, frame_ratio):
    """(G, δ) of :func:`frame_doppler` for arrays of θ, φ [rad] and ε = ω_f/Ω (per row)."""
    tilt, azimuth, eps = (np.asarray(x, float) for x in (tilt, azimuth, frame_ratio))
    s = np.sin(tilt) * np.cos(azimuth)
    k2 = np.maximum(1.0 - s * s, 1e-300)
    g1 = 1.0 - eps * np.cos(tilt) / k2
    g2 = eps * np.sin(tilt) * np.sin(azimuth) / k2
    return np.hypot(g1, g2), np.arctan2(g2, g1)


def response_kernel(lmax: int, planet: Planet, model, freqs: FrequencyGrid, *,
                    phase0: float = 0.0, n_beam: int | None = None) -> ResponseKernel:
    """Build K_lm,j for every packed (l, m) ≤ lmax (module notes; exact thin-beam quadrature).

    Parameters
    ----------
    lmax : int
        Largest degree (>= 0).
    planet : Planet
        Radius, period and axis (θ, φ).
    model : HorizonBeam, GaussianModel or DeltaModel
        Any emission model with ``support``, ``gain``, ``equivalent_width``, ``line_sigma``.
    freqs : FrequencyGrid
        Channels in fractional offset u.
    phase0 : float
        Extra rotation angle ψ₀ [rad] (as in :func:`workers.spectrogram.synthesize`).
    n_beam : int, optional
        Gauss–Legendre nodes across the beam (default 8 for box beams, 32 for smooth ones).

    Returns
    -------
    ResponseKernel

    Notes
    -----
    Cost O(lmax² · N_beam · (n_chan + lmax)): ~0.1 s for the horizon beam at lmax 20.
    A rotating observer frame (``planet.frame_rate``) changes only the Doppler each point on
    a thin-beam circle gets, u = ±bρG cos(η ∓ δ) (:func:`frame_doppler`): the η nodes are
    laid out in η′ = η ∓ δ, where u = ±bρG cos η′, and the integrand is taken at η.
    """
    _check_lmax(lmax)
    b = planet.doppler_span
    s = math.sin(planet.tilt) * math.cos(planet.azimuth)
    kappa = math.sqrt(max(0.0, 1.0 - s * s))
    beta = math.atan2(math.sin(planet.azimuth), math.cos(planet.tilt) * math.cos(planet.azimuth))
    gain, delta = frame_doppler(planet)
    edges, M = _tone_grid(freqs, model.line_sigma, b * max(1.0, gain))
    ncell = edges.size - 1
    xi0, gw = _beam_nodes(model, n_beam)
    hmax = 0.5 / max(lmax, 4)
    l, m = lm_arrays(lmax)
    rows = np.flatnonzero(m >= 0)
    mr = m[rows]
    K = np.zeros((rows.size, ncell), complex)
    chunk = max(512, int(4e6 // max(rows.size, 1)))
    for x0, g in zip(xi0, gw):
        rho = kappa * math.sqrt(max(0.0, 1.0 - x0 * x0))
        if rho <= 0 or g == 0:
            continue
        for sign in (1.0, -1.0):
            eta, wt, cell = _eta_nodes(edges, b * rho * gain, sign, hmax)
            if delta:
                eta = eta + sign * delta  # u = ±bρG cos(η ∓ δ): the nodes sit at η ∓ δ = η′
            for c0 in range(0, eta.size, chunk):
                sl = slice(c0, c0 + chunk)
                e_, w_, j_ = eta[sl], wt[sl] * g, cell[sl]
                sa = np.clip(s * x0 + rho * np.sin(e_), -1.0, 1.0)
                z = (x0 - s * sa) - 1j * sign * rho * np.cos(e_)
                z = z / np.where(np.abs(z) > 0, np.abs(z), 1.0)  # = e^{iχ_c}; |z| = A analytically
                lam = legendre_table(lmax, sa, negative_m=False)[rows]
                zp = np.empty((lmax + 1, z.size), complex)  # z^m by repeated products (no complex pow)
                zp[0] = w_
                for k in range(1, lmax + 1):
                    np.multiply(zp[k - 1], z, out=zp[k])
                vals = lam * zp[mr]
                _deposit(K, vals, j_)
    K *= np.exp(-1j * mr * (beta + phase0))[:, None]
    if M is not None:
        K = K @ M
    full = np.zeros((n_coeffs(lmax), freqs.n), complex)
    full[rows] = K
    neg = np.flatnonzero(m < 0)
    full[neg] = ((-1.0) ** np.abs(m[neg]))[:, None] * np.conj(full[l[neg] ** 2 + l[neg] - m[neg]])
    return ResponseKernel(int(lmax), full, freqs, planet.period, planet.tilt, planet.azimuth,
                          float(phase0), getattr(model, "name", type(model).__name__))


def design_matrix(kernel: ResponseKernel, times: TimeGrid, mask=None) -> np.ndarray:
    """Explicit real design matrix A, shape (n_t·n_chan, (lmax+1)²), rows k·n_chan + j.

    power = A @ x for the real parametrisation x (:func:`alm_to_real`). Dense and
    O(n_t n_chan (lmax+1)²) memory: for tests and small problems only; the solver
    (:class:`~workers.inversion.regularized.NormalEquations`) never forms it.
    ``mask`` (n_t,) bool drops time bins (their rows are omitted).
    """
    cR, cI = _column_factors(kernel.lmax, times, kernel.period)
    if mask is not None:
        keep = np.asarray(mask, bool)
        cR, cI = cR[keep], cI[keep]
    KR, KI = _kernel_pos(kernel)
    A = cR[:, None, :] * KR[None] + cI[:, None, :] * KI[None]
    return A.reshape(-1, KR.shape[1])


def _column_factors(lmax: int, times: TimeGrid, period: float):
    """Per-time-bin column scalars (c_R, c_I), each (n_t, (lmax+1)²): A_k = K_R·diag(c_R) + K_I·diag(c_I).

    For the real parametrisation: m = 0 → K_R; (l, m>0, Re) → 2 Re(E K) = 2(Re E K_R − Im E K_I);
    (l, −m, Im) → −2 Im(E K) = −2(Re E K_I + Im E K_R), with E = e^{−imΩt_k} sinc(mΩΔt/2),
    and K_R, K_I the real and imaginary parts of the m ≥ 0 kernel in that slot's (l, |m|) —
    the columns are indexed with kernel values at (l, |m|) via :func:`_kernel_pos`.
    """
    E = time_factors(lmax, times, period)
    _, m = lm_arrays(lmax)
    am = np.abs(m)
    Er, Ei = E.real[:, am], E.imag[:, am]
    cR = np.where(m == 0, 1.0, np.where(m > 0, 2 * Er, -2 * Ei))
    cI = np.where(m == 0, 0.0, np.where(m > 0, -2 * Ei, -2 * Er))
    return cR, cI


def _kernel_pos(kernel: ResponseKernel):
    """(Re, Im) of K_{l,|m|} for every packed slot, each (n_chan, (lmax+1)²)."""
    l, m = lm_arrays(kernel.lmax)
    K = kernel.values[l * l + l + np.abs(m)]
    return np.ascontiguousarray(K.real.T), np.ascontiguousarray(K.imag.T)


@dataclass(frozen=True)
class InversionResult:
    """What both inversion methods return (the CLI turns it into the map product).

    Attributes
    ----------
    method : str
        ``"analytic"`` or ``"regularized"``.
    lmax : int
    alm : ndarray, complex, shape ((lmax+1)²,)
        Recovered a_lm, packed l² + l + m, with a_{l,−m} = (−1)^m conj(a_lm) (real map), in
        the power units of the input × sr⁻¹ (map I = Σ a_lm Y_lm is power per steradian).
        Analytic: NaN on unconstrained modes. Regularized: the posterior mean, which equals
        the prior mean (0) on unconstrained modes.
    alm_sigma : ndarray, float, shape ((lmax+1)²,)
        √E|a_lm − â_lm|² (Re and Im variances summed for m ≠ 0). Regularized: posterior σ
        (equal to the prior σ on unconstrained modes). Analytic: propagated noise σ, NaN
        without ``noise_sigma`` or on unconstrained modes.
    constrained : ndarray, bool, shape ((lmax+1)²,)
        Mode is constrained by the data. Analytic: l + m even. Regularized: posterior
        variance / prior variance < 0.5.
    variance_ratio : ndarray, float
        Posterior / prior variance per real parameter slot (1: data say nothing);
        NaN for the analytic method.
    regularization : float
        Value of the regularization parameter (0 for the analytic recipe).
    regularization_name : str
        What ``regularization`` is (e.g. ``"prior variance tau^2 (evidence)"``).
    power_spectrum : ndarray, float, shape (lmax+1, n_chan)
        |P̃(mΩ, u)|² for m = 0..lmax (paper Fig. 5), P̃ = (1/T)∫P e^{imΩt} dt of the paper's
        P(t, u) (unit-area beam, per unit u), i.e. (power units)².
    harmonics : ndarray, int, shape (lmax+1,)
        m of each power-spectrum row.
    covariance : ndarray or None, shape ((lmax+1)², (lmax+1)²)
        Posterior covariance of the real parameters (:func:`alm_to_real`); None (analytic).
    info : dict
        Method details: noise σ used or estimated, log evidence, prior slope, null-space
        dimension, quadrature, ...
    """

    method: str
    lmax: int
    alm: np.ndarray
    alm_sigma: np.ndarray
    constrained: np.ndarray
    variance_ratio: np.ndarray
    regularization: float
    regularization_name: str
    power_spectrum: np.ndarray
    harmonics: np.ndarray
    covariance: np.ndarray | None = None
    info: dict | None = None

    def map(self, lat, lon) -> np.ndarray:
        """Real map Σ â_lm Y_lm on the grid lat × lon [rad], shape (n_lat, n_lon) [power sr⁻¹].

        Unconstrained analytic modes (NaN) are left out: at θ = 0 this is the paper's
        north–south-symmetrised map (Sec. 3).
        """
        from ..harmonics import synthesize_map

        a = np.where(np.isfinite(self.alm), self.alm, 0.0)
        return synthesize_map(a, self.lmax, lat, lon).real

    def map_sigma(self, lat, lon, chunk: int = 2048) -> np.ndarray:
        """Pointwise σ of :meth:`map`, shape (n_lat, n_lon) [power sr⁻¹].

        Uses the full posterior covariance when present (cost O(n_pix (lmax+1)⁴) — ask for a
        coarse grid at large lmax); otherwise the per-mode variances (correlations ignored).
        """
        lat, lon = np.asarray(lat, float).ravel(), np.asarray(lon, float).ravel()
        B = real_basis_maps(self.lmax, lat, lon).reshape(n_coeffs(self.lmax), -1)
        if self.covariance is not None:
            C = self.covariance
            var = np.concatenate([np.einsum("ip,ip->p", C @ B[:, i:i + chunk], B[:, i:i + chunk])
                                  for i in range(0, B.shape[1], chunk)])
        else:
            l, m = lm_arrays(self.lmax)
            s = np.where(np.isfinite(self.alm_sigma) & self.constrained, self.alm_sigma, 0.0)
            # σ of the real slots: m = 0 → σ; m ≠ 0 → σ/√2 for Re and Im each
            sr = np.where(m == 0, s, s / np.sqrt(2.0))
            var = (sr[:, None] ** 2 * B ** 2).sum(axis=0)
        return np.sqrt(np.maximum(var, 0.0)).reshape(lat.size, lon.size)
