r"""The paper's analytic inversion (paper Sec. 3, Eqs. 13–16, Appendix A), with exact quadrature.

Conventions
-----------
* Y_lm is complex, exactly paper Eq. 11, with the Condon–Shortley phase (−1)^m inside
  P_l^m — the same function as ``scipy.special.sph_harm_y(l, m, polar, azimuth)`` with
  polar = π/2 − latitude (note scipy's argument order: degree, order, polar, azimuth).
  Λ_lm(x) = A_lm P_l^m(x) = Y_lm(lat, 0) with x = sin(lat) (:func:`workers.harmonics.legendre_table`).
* Packing index(l, m) = l² + l + m (:mod:`workers.harmonics`); real maps have
  a_{l,−m} = (−1)^m conj(a_lm).
* Temporal transform (paper Eq. 13) at the harmonics ω = mΩ, normalised per unit time:
  P̃_m(u) = (1/T) ∫_T P(t, u) e^{+imΩt} dt — numpy's ``ifft`` at index m·n_rot (``fft``
  would flip the sign of odd m). Data are time-bin averages: the DFT of bin averages is
  P̃_m · sinc(mΩΔt/2) · e^{−imΩt₀} exactly for a band-limited map (|m| ≤ lmax < Nyquist),
  t₀ the first bin centre; both factors are divided out.
* P(t, u) = power / (W Δu) (README "Power"): we work with the channel integrals
  c_j = power_j / W = ∫_channel P du.

The recipe
----------
At θ = 0 (axis ⟂ line of sight, φ a longitude offset), paper Eq. 12 reads, for u > 0,
b x P̃_m(u) = (−i)^m e^{−im(φ+ψ₀)} Σ_l a_lm 2Λ_lm(x) (l + m even), x = √(1 − (u/b)²).
Eqs. 14–16 in normalised form: J_lm = ∫_0^b P̃_m(u) 2Λ_lm(x) u du, a_lm = i^m π J_lm / b.
Δf < 0 carries the same information with (−sgn(u) i)^m = i^m (the sgn(u)^m factor must be
kept, or odd m cancel): a_lm = (−i)^m π J⁻_lm / b; both halves are averaged.

Quadrature (the 1/√(1 − (u/b)²) singularity at |u| = b)
--------------------------------------------------------
Substitute the source latitude α: u = b cos α, x = sin α. Then S(α) = b x P̃_m is a smooth
(trigonometric-polynomial) function, and the cumulative channel sum from the band edge,
R(α) = ∫_{b cos α}^{b} P̃_m du = ∫_0^α S dα', is known *exactly* at every channel edge
(α_e = arccos(u_e/b)) from the binned data, with no assumption about the profile inside a
channel. R is odd about α = 0 (S is even in α: at θ = 0 only l + m even reach the data),
so the samples are mirrored to α < 0, interpolated by a cubic spline, and integrated by
parts against the smooth weight w_lm(α) = 2Λ_lm(sin α) cos α:

    J_lm = −b R(0) w_lm(0) − b ∫_0^{π/2} R(α) w'_lm(α) dα,
    w'_lm = 2[√((2l+1)(l−m)(l+m)/(2l−1)) Λ_{l−1,m}(x) − (l+1) x Λ_lm(x)],

by Gauss–Legendre (6 nodes) on every spline interval. The whole chain is one real matrix
Q (modes × channels) per half, applied per m. ``quadrature="midpoint"`` is the naive
Σ_j c_j 2Λ_lm(x_j) u_j over channel centres, which converges only as √N_chan because the
integrand ∝ 1/√(b − u) at the band edge.

Constrained
-----------
Every even l + m mode reaches the data, but only those measured above the noise are
flagged ``constrained``: with ``noise_sigma`` given, |â_lm| / σ_lm ≥ :data:`MIN_MODE_SNR`
(σ_lm propagated from the pixel σ). Mode values are kept either way; the flag says which
ones the data actually determine (issue 14: the flag used to be l + m even at any SNR).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline
from scipy.linalg import solve_banded
from scipy.special import roots_legendre

from ..geometry import Planet
from ..grids import FrequencyGrid, TimeGrid
from ..harmonics import legendre_table, lm_arrays, n_coeffs
from .kernels import InversionResult, _check_lmax

__all__ = ["invert_analytic", "temporal_harmonics", "power_spectrum", "check_analytic_input",
           "projection_matrix"]

_GL6 = roots_legendre(6)
SPLINE_ORDER = 7
QUADRATURES = ("spline", "midpoint")
#: measured |â_lm| / σ_lm at or above which an analytic mode counts as constrained
MIN_MODE_SNR = 3.0


def check_analytic_input(power, times: TimeGrid, freqs: FrequencyGrid, planet: Planet, lmax: int):
    """Validate the analytic recipe's preconditions; returns the number of rotations n_rot.

    Raises ValueError (one line, naming the field, pointing to ``method="regularized"``)
    unless: power is finite with shape (times.n, freqs.n); θ = 0; the time grid spans a
    whole number of rotations (uniform bins, no gaps); lmax < Nyquist of the time grid; the
    channels cover [0, B] or [−B, 0] with at least lmax + 1 channels inside.
    """
    _check_lmax(lmax)
    power = np.asarray(power)
    if power.shape != (times.n, freqs.n):
        raise ValueError(f"power: expected shape (times, frequency) = {(times.n, freqs.n)}, "
                         f"got {power.shape}")
    if not np.all(np.isfinite(power)):
        raise ValueError("power: contains NaN/inf (gaps); the analytic recipe needs complete, "
                         "uniformly sampled rotations — use method='regularized'")
    if abs(planet.tilt) > 1e-9:
        raise ValueError(f"tilt: the analytic recipe (paper Eqs. 13-16) needs θ = 0, got "
                         f"{math.degrees(planet.tilt):.6g} deg — use method='regularized'")
    span = times.n * times.step / planet.period
    n_rot = int(round(span))
    if n_rot < 1 or abs(span - n_rot) > 1e-6 * max(1.0, span):
        raise ValueError(f"times: the analytic recipe needs whole rotations uniformly sampled, "
                         f"got {span:.6g} rotations — use method='regularized'")
    nyq = (times.n // n_rot - 1) // 2
    if lmax > nyq:
        raise ValueError(f"lmax: the time grid ({times.n // n_rot} bins per rotation) resolves "
                         f"harmonics m <= {nyq}, got lmax={lmax}")
    b = planet.doppler_span
    e = freqs.edges
    sides = [s for s, ok in ((1, e[-1] >= b), (-1, e[0] <= -b)) if ok]
    if not sides:
        raise ValueError(f"frequency: channels must cover [0, B] or [-B, 0] with B = {b:.6g}, "
                         f"got [{e[0]:.6g}, {e[-1]:.6g}]")
    n_in = int(np.sum((freqs.centers > 0) & (freqs.centers < b)))
    if n_in < lmax + 1:
        raise ValueError(f"lmax: {n_in} channels inside (0, B) resolve lmax <= {n_in - 1}, "
                         f"got lmax={lmax}")
    return n_rot


def temporal_harmonics(power, times: TimeGrid, period: float, mmax: int, n_rot: int,
                       phase: float = 0.0) -> np.ndarray:
    """P̃_m of the channel data for m = 0..mmax (paper Eq. 13, per unit time), bin-corrected.

    Parameters
    ----------
    power : ndarray, shape (n_t, n_chan)
        Any quantity sampled as time-bin averages on whole rotations.
    phase : float
        Rotation angle ψ (axis azimuth + ψ₀) removed as e^{+imψ}, so that the result refers to
        the body-fixed longitude origin.

    Returns
    -------
    ndarray, complex, shape (mmax+1, n_chan)
        (1/T) ∫ power e^{+imΩt} dt · e^{imψ}: numpy ``ifft`` at index m·n_rot divided by the
        bin-average factor sinc(mΩΔt/2) e^{−imΩt₀}.
    """
    m = np.arange(mmax + 1)
    F = np.fft.ifft(np.asarray(power, float), axis=0)[m * n_rot]
    omega = 2 * np.pi / period
    t0 = times.start + 0.5 * times.step
    corr = np.exp(1j * m * (omega * t0 + phase)) / np.sinc(m * omega * times.step / (2 * np.pi))
    return F * corr[:, None]


def power_spectrum(power, times: TimeGrid, freqs: FrequencyGrid, planet: Planet, model,
                   mmax: int) -> np.ndarray:
    """|P̃(mΩ, u)|² for m = 0..mmax (paper Fig. 5), P = power/(W Δu); shape (mmax+1, n_chan).

    Needs whole rotations, uniformly sampled (see :func:`check_analytic_input`).
    """
    span = times.n * times.step / planet.period
    n_rot = int(round(span))
    if n_rot < 1 or abs(span - n_rot) > 1e-6 * max(1.0, span):
        raise ValueError(f"times: the power spectrum needs whole rotations, got {span:.6g}")
    Pt = temporal_harmonics(power, times, planet.period, mmax, n_rot)
    return np.abs(Pt / (model.equivalent_width * freqs.step)) ** 2


def _half_matrix(edges, b, lmax, rows, quadrature, spline_order=7):
    """(Qn, N): J_lm = Σ_n Qn[lm, n] (N c)_n for the u > 0 half of channel ``edges``.

    N (n_nodes, n_chan) maps channel values to the cumulative R at the (mirrored) spline
    nodes; Qn (len(rows), n_nodes) is the quadrature. For ``midpoint`` N is the identity.
    """
    nch = edges.size - 1
    l, m = lm_arrays(lmax)
    l, m = l[rows], m[rows]
    lower = edges[:-1]
    if quadrature == "midpoint":
        uc = 0.5 * (edges[:-1] + edges[1:])
        ok = (uc > 0) & (uc < b)
        x = np.sqrt(1 - (uc[ok] / b) ** 2)
        Q = np.zeros((rows.size, nch))
        Q[:, ok] = 2 * legendre_table(lmax, x, negative_m=False)[rows] * uc[ok][None, :]
        return Q, np.eye(nch)
    # nodes: α = 0 (cumulative beyond the first edge >= b) and every edge 0 <= u_e < b
    eb = edges[edges >= b]
    ue = edges[(edges >= 0) & (edges < b)][::-1]  # descending u → ascending α
    alpha = np.concatenate([[0.0], np.arccos(ue / b)])
    cum = (lower[None, :] >= np.concatenate([[eb[0] if eb.size else np.inf], ue])[:, None]).astype(float)
    keep = np.concatenate([[True], np.diff(alpha) > 1e-15])
    alpha, cum = alpha[keep], cum[keep]
    # odd extension about (0, R0): R(−α) = 2 R0 − R(α)
    ext_a = np.concatenate([-alpha[:0:-1], alpha])
    ext_c = np.concatenate([2 * cum[:1] - cum[:0:-1], cum])
    # spline through the nodes as a linear map: values(aq) = D(aq) Dcol⁻¹ R(nodes)
    t = make_interp_spline(ext_a, np.zeros(ext_a.size), k=spline_order).t
    knots = alpha if alpha[-1] >= np.pi / 2 - 1e-15 else np.concatenate([alpha, [np.pi / 2]])
    xg, wg = _GL6
    h = np.diff(knots)
    aq = (knots[:-1, None] + 0.5 * h[:, None] * (xg[None, :] + 1)).ravel()
    wq = (0.5 * h[:, None] * wg[None, :]).ravel()
    x = np.sin(aq)
    lam = legendre_table(lmax, np.concatenate([x, [0.0]]), negative_m=False)
    lam0, lam = lam[:, -1], lam[:, :-1]
    prev = np.zeros((rows.size, x.size))
    has = l - 1 >= m
    prev[has] = lam[(l[has] - 1) ** 2 + (l[has] - 1) + m[has]]
    coef = np.sqrt(np.where(has, (2 * l + 1) * (l - m) * (l + m) / np.maximum(2 * l - 1, 1), 0.0))
    dw = 2 * (coef[:, None] * prev - (l + 1)[:, None] * x[None, :] * lam[rows])
    Dq = BSpline.design_matrix(np.clip(aq, t[spline_order], t[-spline_order - 1]), t, spline_order,
                               extrapolate=True)
    Dc = BSpline.design_matrix(ext_a, t, spline_order).toarray()
    X = (Dq.T @ (dw * wq[None, :]).T).T  # (rows, n_ext) in B-spline coefficient space
    kb = spline_order
    DcT = Dc.T
    n = DcT.shape[0]
    ab = np.zeros((2 * kb + 1, n))  # banded storage of Dcᵀ (bandwidth <= k)
    for d in range(-kb, kb + 1):
        diag = np.diagonal(DcT, d)
        if d >= 0:
            ab[kb - d, d:] = diag
        else:
            ab[kb - d, :n + d] = diag
    Qn = -b * solve_banded((kb, kb), ab, X.T).T
    Qn[:, ext_a.size - alpha.size] -= b * 2 * lam0[rows]  # boundary term −b R(0) w(0)
    return Qn, ext_c


def projection_matrix(freqs: FrequencyGrid, b: float, lmax: int, quadrature: str = "spline",
                      spline_order: int = SPLINE_ORDER):
    """Legendre-projection operators of both halves of the band (module notes, "Quadrature").

    Returns
    -------
    halves : list of (sign, Qn, N)
        sign = +1 (u > 0) or −1 (u < 0, mirrored); J_r = Σ_n Qn[r, n] (N c)_n with c the
        channel integrals, i.e. the matrix Q = Qn @ N, shape (n_rows, n_chan).
    rows : ndarray
        Packed indices of the m ≥ 0 modes, the row order of Qn.
    """
    if quadrature not in QUADRATURES:
        raise ValueError(f"quadrature: must be one of {QUADRATURES}, got {quadrature!r}")
    if not (isinstance(spline_order, (int, np.integer)) and spline_order in (3, 5, 7)):
        raise ValueError(f"spline_order: must be 3, 5 or 7, got {spline_order!r}")
    _, m = lm_arrays(lmax)
    rows = np.flatnonzero(m >= 0)
    e = freqs.edges
    halves = []
    if e[-1] >= b:
        halves.append((1, *_half_matrix(e, b, lmax, rows, quadrature, spline_order)))
    if e[0] <= -b:
        Qn, N = _half_matrix(-e[::-1], b, lmax, rows, quadrature, spline_order)
        halves.append((-1, Qn, N[:, ::-1]))
    return halves, rows


def _dft_rows(times: TimeGrid, mmax: int, n_rot: int):
    """(1/N) e^{+2πi q k/N} at q = m·n_rot (numpy ``ifft`` rows), shape (mmax+1, N)."""
    k = np.arange(times.n)
    q = np.arange(mmax + 1) * n_rot
    return np.exp(2j * np.pi * np.outer(q, k) / times.n) / times.n


def invert_analytic(power, times: TimeGrid, freqs: FrequencyGrid, planet: Planet, model,
                    lmax: int = 20, *, phase0: float = 0.0, noise_sigma=None,
                    quadrature: str = "spline", spline_order: int = SPLINE_ORDER) -> InversionResult:
    """Recover a_lm (l + m even) with the paper's analytic recipe (paper Eqs. 13–16).

    Parameters
    ----------
    power : ndarray, shape (times.n, freqs.n)
        Spectrogram: time-bin-averaged, channel-integrated power (README "Power").
    times : TimeGrid
        Whole rotations, uniformly sampled [s since the phase origin].
    freqs : FrequencyGrid
        Channels in u = Δf/f0; must cover [0, B] and/or [−B, 0] (both halves are averaged).
    planet : Planet
        Must have tilt θ = 0; ``azimuth`` φ is then a longitude offset and is removed.
    model : emission model
        Only ``equivalent_width`` W is used (the recipe is exact for the delta model,
        paper Eq. 12; for other beams it is an approximation).
    lmax : int
        Largest degree (default 20).
    phase0 : float
        Extra rotation angle ψ₀ [rad] of the data (as in the simulator).
    noise_sigma : float or ndarray, optional
        Per-pixel noise σ [power units]: scalar, (n_chan,), (n_t, 1) or (n_t, n_chan).
        Used only to propagate ``alm_sigma``.
    quadrature : {"spline", "midpoint"}
        Legendre-projection rule (module notes); "midpoint" is the naive baseline.
    spline_order : {3, 5, 7}
        Order of the interpolating spline of the cumulative R(α) (7: ~1e-9 at l ≤ 10,
        600 channels; 3: ~1e-5).

    Returns
    -------
    InversionResult
        ``alm`` with NaN on the unobservable odd l + m modes, ``constrained`` = (l + m even)
        and, with ``noise_sigma``, a measured SNR |â_lm|/σ_lm ≥ :data:`MIN_MODE_SNR` (without
        σ nothing measures the SNR and every even mode is flagged),
        ``power_spectrum`` |P̃(mΩ, u)|² for m ≤ lmax.

    Raises
    ------
    ValueError
        Tilted axis, partial or gappy rotations, lmax beyond the grid's resolution
        (:func:`check_analytic_input`); these point to ``method="regularized"``.

    Notes
    -----
    Cost: one (lmax+1) × n_t DFT matrix product, two spline quadratures
    O(lmax² n_chan); ~20 ms for lmax 20 on 1200 × 600.
    """
    n_rot = check_analytic_input(power, times, freqs, planet, lmax)
    W = model.equivalent_width
    b = planet.doppler_span
    phase = planet.azimuth + phase0  # θ = 0: track phase β = φ
    c = np.asarray(power, float) / W
    D = _dft_rows(times, lmax, n_rot)
    mm = np.arange(lmax + 1)
    omega = planet.omega
    sinc = np.sinc(mm * times.step / planet.period)
    corr = np.exp(1j * mm * (omega * (times.start + 0.5 * times.step) + phase)) / sinc
    Pt = (D.real @ c + 1j * (D.imag @ c)) * corr[:, None]  # (lmax+1, nch), paper Eq. 13
    halves, rows = projection_matrix(freqs, b, lmax, quadrature, spline_order)
    l, m = lm_arrays(lmax)
    lr, mr = l[rows], m[rows]
    sig2 = None
    if noise_sigma is not None:
        s2 = np.asarray(noise_sigma, float) ** 2
        if np.any(~np.isfinite(s2)) or np.any(s2 < 0):
            raise ValueError("noise_sigma: must be finite and >= 0")
        try:
            s2 = np.broadcast_to(s2, np.shape(power))
        except ValueError:
            raise ValueError(f"noise_sigma: must broadcast to {np.shape(power)}, got shape "
                             f"{np.shape(noise_sigma)}") from None
        # E|ifft|² = Σ_k σ²_kj / N² per channel, then the sinc correction (paper Eq. 13)
        sig2 = (s2.sum(axis=0) / times.n ** 2 / W ** 2)[None, :] / sinc[:, None] ** 2
    est, var = 0.0, 0.0
    for sgn, Qn, N in halves:
        Rn = N @ Pt.T  # cumulative at the nodes, (n_nodes, lmax+1)
        J = np.einsum("rn,nr->r", Qn, Rn[:, mr])  # paper Eq. 14
        est = est + (sgn * 1j) ** mr * np.pi * J / b  # paper Eq. 16 (normalised)
        if sig2 is not None:
            Q = Qn @ N
            var = var + (np.pi / b) ** 2 * np.einsum("rj,rj->r", Q ** 2, sig2[mr])
    nside = len(halves)
    est, var = est / nside, var / nside ** 2
    even = (lr + mr) % 2 == 0
    alm = np.full(n_coeffs(lmax), np.nan + 0j)
    sig = np.full(n_coeffs(lmax), np.nan)
    alm[rows[even]] = np.where(mr[even] == 0, est[even].real, est[even])
    if sig2 is not None:
        sig[rows[even]] = np.sqrt(var[even])
    neg = np.flatnonzero(m < 0)
    pos = l[neg] ** 2 + l[neg] - m[neg]
    alm[neg] = (-1.0) ** np.abs(m[neg]) * np.conj(alm[pos])
    sig[neg] = sig[pos]
    constrained = (l + m) % 2 == 0
    if sig2 is not None:  # measured: |â_lm| / σ_lm ≥ MIN_MODE_SNR (module notes, "Constrained")
        with np.errstate(divide="ignore", invalid="ignore"):
            snr = np.abs(alm) / sig
        constrained &= np.where(sig > 0, snr >= MIN_MODE_SNR, True)
    spec = np.abs(Pt / freqs.step) ** 2
    return InversionResult(
        method="analytic", lmax=int(lmax), alm=alm, alm_sigma=sig, constrained=constrained,
        variance_ratio=np.full(n_coeffs(lmax), np.nan), regularization=0.0,
        regularization_name="none", power_spectrum=spec, harmonics=mm,
        covariance=None,
        info={"quadrature": quadrature, "spline_order": int(spline_order), "halves": nside,
              "rotations": n_rot, "null_space": "odd l+m (theta = 0: north-south degeneracy)",
              "noise_sigma": None if noise_sigma is None else "given"})
