"""The host-planet inference driver: :func:`infer_planet` runs steps 1–6 on rest-frame rows.

Starting values from the periodogram (:mod:`.periodogram`) and the edge (:mod:`.edge`); then
the evidence (:mod:`.evidence`) is maximised in the period and the edge and profiled in the
inclination (:mod:`.scans`). At that maximum the residual gives each parameter a temperature
T ≥ 1 (:mod:`.calibration`: the sandwich ratio of the structure above l_max) resting on ν
effective degrees of freedom, and each curve log Z/T (a Student t of ν dof once T is
marginalised, :func:`_student`) is tabulated on a grid refined until it is smooth (:func:`~.scans._smooth_curve`:
±4.5 calibrated σ, widened until it has dropped by 8 at both ends, bisected wherever two
neighbours within 8 of the maximum differ by more than 0.5); the estimate is the curve's
*global* maximum on that grid. Monte Carlo draws over the approximate posterior give every
estimate a σ and intervals (:mod:`.intervals`): posteriors ∝ exp(log Z/T) (log-linear between
grid nodes) with flat priors on P, e and β_obs ∈ [0°, 89°]; draws β ~ profile posterior,
e | β ~ ê(β) + the conditional spread of e, P ~ its curve give every estimate (and the derived
b and R) a σ and 68 % / 95 % intervals: highest-density sets on the grid for the inclination
(the estimate is the density's maximum, so it is inside), shortest intervals of the draws that
contain the estimate for the rest. The Doppler span and radius invert B ≡ f0 R Ω / c (paper
Sec. 3, Eq. 9) at the sub-observer latitude: b = e / cos β_obs, R = c b / Ω (:mod:`.edge`).
Returns a :class:`PlanetInference`.

Units: SI and radians throughout (times [s], offsets fractional, radius [m]).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..geometry import C_LIGHT
from .edge import check_edge_resolved, edge_estimate
from .evidence import EvidenceModel
from .injections import check_injections, injection_errors, widen
from .intervals import Curve, Estimate, _density, _sample, check_estimates_inside, shortest_interval
from .periodogram import Periodogram, harmonic_periodogram
from .rows import RestFrameRows, blas_threads
from .calibration import residual_temperatures
from .scans import _Cached, _maximize, _smooth_curve

#: coarse grid of sub-observer latitudes [deg] searched before the profile is refined
COARSE_LATITUDES_DEG = (0.0, 12.0, 24.0, 36.0, 48.0, 60.0, 72.0, 84.0)
#: latitude ceiling [rad] of the inclination search (the kernel degenerates at the pole)
MAX_LATITUDE = math.radians(89.0)


#: floor of the calibration's effective degrees of freedom (below 2 a Student t has no variance)
MIN_DOF = 2.0
#: how far [log posterior] each curve must drop at both ends of its grid
CURVE_DEPTH = 8.0
#: systematic σ [channels] of the emission edge (added to its draws, so the Doppler span and the
#: radius carry it): the evidence in e has one local maximum per channel (the outermost
#: channel's share of the edge's pile-up changes steeply as e crosses a channel boundary), and
#: which wins depends on how much emission the equator puts in that channel, which no
#: band-limited map models. Measured on city maps (lmax 5): the estimate inside the truth by
#: 0–0.4 channel, and by one mode (0.6–1.0 channel) in 3/24 at SNR 10 and more at SNR 100, each
#: with a curve σ of 0.03–0.15 channel (95 % coverage 17/24 at SNR 10 without this term).
#: Half a channel: the 68 % / 95 % intervals are at least ±½ / ±1 channel.
EDGE_SYSTEMATIC_CHANNELS = 0.5
#: edge/tilt temperature above which the curve-based intervals under-cover (city maps, lmax 5: 95 %
#: intervals held the truth in 16–18 of 24 injections at SNR 100, T 40–1100; SNR 10: T ≤ 7, covered)
HIGH_TEMPERATURE = 10.0
#: injections run by ``injections="auto"`` where an edge/tilt temperature exceeds AUTO_TEMPERATURE
AUTO_INJECTIONS = 16
#: edge/tilt temperature above which ``injections="auto"`` runs them: the sandwich temperature sees
#: the residual's scatter, not the bias the structure above l_max puts on the maximum, and that bias
#: is there well below HIGH_TEMPERATURE. Measured on the first 12 seeds of the SNR-10 city grid
#: (tests/test_infer.py, l_max 5; T 2.0–6.9): tilt 95 % intervals held the truth in 9/12 (rms pull
#: 1.33) without injections, 12/12 with 16. Below 2 (the distant example: 1.1–1.3; the CLI test
#: product: ≈ 1.5) the curves cover on their own.
AUTO_TEMPERATURE = 2.0
#: sub-observer latitude [rad] from which the geometry is degenerate: a point at latitude α crosses
#: the limb only if |α| < 90° − |β_obs| (:mod:`.edge`), so at β_obs ≥ 60° only the band within 30°
#: of the equator is ever seen, and its limb tracks barely change with β_obs. Measured (SNR 20,
#: 6 rotations, l_max 20): a smooth map's profile log Z varies by < 4 over β_obs 64–78° (truth 75°),
#: while on city maps the point sources pin a biased maximum (68.6 ± 0.35° at truth 75°, 78.8 ±
#: 0.27° at 85°; radius 4519 / 2856 km for 6371, since R ∝ 1/cos β_obs). Where the tilt's 95 %
#: interval reaches it, ``injections="auto"`` runs the injections and the report warns.
POLAR_LATITUDE = math.radians(60.0)
#: degree of the replicates' map (min with the data's l_max). The replicates measure the bias that
#: structure above l_max puts on the maxima; a lower l_max leaves more structure above it, so their
#: spread is, if anything, larger (conservative). Measured on the default product at SNR 200
#: (tilt 0°): replicate tilt errors 9.4, 23.3, 6.8° at l_max 10 against 6.1, 18.3, 8.4° at l_max 20
#: on the same three maps, at 1/12 of the cost (1–2 s against 12–20 s per replicate, loaded machine)
INJECTION_LMAX = 10


def _student(g, nu):
    """Log posterior of a calibrated curve g = log Z/T whose temperature T rests on ν effective
    degrees of freedom: T marginalised (scaled-inverse-χ²_ν about its estimate) turns
    exp(g − g_max) into the Student-t kernel (1 − 2(g − g_max)/ν)^(−(ν+1)/2) (module notes)."""
    d = np.asarray(g, float) - np.max(g)
    if not math.isfinite(nu):
        return d
    return -0.5 * (nu + 1.0) * np.log1p(-2.0 * d / nu)


def _depth(nu):
    """Drop of g = log Z/T at which :func:`_student` has fallen by :data:`CURVE_DEPTH`."""
    if not math.isfinite(nu):
        return CURVE_DEPTH
    return 0.5 * nu * math.expm1(2.0 * CURVE_DEPTH / (nu + 1.0))


@dataclass(frozen=True)
class PlanetInference:
    """What :func:`infer_planet` returns (SI units, radians).

    ``estimates`` maps ``rotation_period`` [s], ``doppler_span`` [1] (b = RΩ/c),
    ``edge_offset`` [1] (e = b cos β_obs), ``tilt`` [rad], ``sub_observer_latitude`` [rad],
    ``radius`` [m] to :class:`Estimate`. ``curves`` holds the calibrated log-likelihood curves
    (log Z/T − max, as a Student t of the temperature's ν dof, :func:`_student`), ``periodogram`` the harmonic periodogram (None when the period was given),
    ``info`` the settings, with ``temperatures`` (T per curve) and ``degrees_of_freedom`` (ν; inf: T = 1).
    """

    estimates: dict
    curves: dict
    periodogram: Periodogram | None
    info: dict = field(default_factory=dict)


def infer_planet(rows: RestFrameRows, model, lmax: int | None = None, *, period: float | None = None,
                 n_samples: int = 20000, seed: int = 0, coarse_latitudes=COARSE_LATITUDES_DEG,
                 default_lmax: int = 20, calibrate: bool = True, injections: int | str = 0, catalogue=None,
                 on_progress=None) -> PlanetInference:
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
    calibrate : bool
        Divide each log-evidence curve by its residual temperature (:mod:`.calibration`; the
        structure-above-l_max term). False: the plain evidence (as before issue 14: intervals
        too narrow at high SNR); kept for benchmarks/bench_infer.py.
    injections : int or "auto"
        K ≥ 4: widen the intervals of the edge, Doppler span, radius and tilt to the spread of
        the estimator over K injections of a clumpy map at the estimate (:mod:`.injections`:
        the bias that structure above l_max puts on the maximum, which the temperatures do not
        see). 0: off. ``"auto"``: :data:`AUTO_INJECTIONS` where an edge or tilt temperature
        exceeds :data:`AUTO_TEMPERATURE`, or the tilt's 95 % interval reaches
        :data:`POLAR_LATITUDE`, and the rows allow it (unknown fixed axis, times on
        one lattice), else off; ``info["injections"]`` says which.
    catalogue : Transmitters, optional
        The point-source map family of the injections (default: cities ≥ 100,000).
    on_progress : callable, optional
        ``on_progress(k, K)`` after each injection.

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
    See the package notes (:mod:`workers.inference`) for the model, the parametrisation (P, e, β_obs)
    and the intervals.
    """
    auto = isinstance(injections, str)
    if auto and injections != "auto":
        raise ValueError(f"injections: must be 'auto', 0 or an integer >= 4, got {injections!r}")
    if injections and not auto:
        check_injections(rows, injections)
    with blas_threads(1):
        res, ridge = _infer(rows, model, lmax, period, n_samples, seed, coarse_latitudes, default_lmax, calibrate)
        if auto:
            t_geo = max(res.info["temperatures"][k] for k in ("edge_offset", "tilt"))
            reason = None
            try:
                check_injections(rows, AUTO_INJECTIONS)
            except ValueError as e:
                reason = str(e)
            polar = _reaches_polar(res)
            if (t_geo <= AUTO_TEMPERATURE and not polar) or reason:
                why = reason or (f"edge/tilt temperature {t_geo:.3g} <= {AUTO_TEMPERATURE:g} and the tilt's 95% "
                                 f"interval below {math.degrees(POLAR_LATITUDE):g} deg")
                return PlanetInference(res.estimates, res.curves, res.periodogram,
                                       dict(res.info, injections={"n": 0, "skipped": why}))
            injections = AUTO_INJECTIONS
        if not injections:
            return res
        return _with_injections(res, ridge, rows, model, n_samples, seed, coarse_latitudes, injections,
                                catalogue, on_progress)


def _reaches_polar(res) -> bool:
    """Whether the estimate's own 95 % tilt interval reaches :data:`POLAR_LATITUDE` (unknown axis)."""
    t = res.estimates["tilt"]
    return not t.fixed and t.interval95[1] >= POLAR_LATITUDE


def _with_injections(res, ridge, rows, model, n_samples, seed, coarse_latitudes, injections, catalogue,
                     on_progress):
    """``res`` with the intervals widened to the replicate spread of :mod:`.injections`, then the
    edge, span and radius marginalised over the widened tilt along the ridge ê(β)."""
    lmax = min(res.info["lmax"], INJECTION_LMAX)
    kernels: dict = {}  # the replicates share times, channels and model: one kernel cache for all

    def estimator(rep, p):  # the same maximiser, period held at the estimate, no temperatures
        return _infer(rep, model, lmax, p, 0, seed, coarse_latitudes, lmax, False, point_only=True,
                      kernels=kernels)[0]

    errors = injection_errors(rows, model, res.estimates, injections, estimator, seed=seed, catalogue=catalogue,
                              noise_sigma=res.info["noise_scale"], on_progress=on_progress)
    est = widen(res.estimates, errors, hi_tilt=MAX_LATITUDE)
    est = _along_ridge(est, res, ridge, n_samples, seed, EDGE_SYSTEMATIC_CHANNELS * rows.freqs.step)
    est = _span_floor(est)
    rms = {q: float(np.sqrt(np.mean(d * d))) for q, d in errors.items()}
    info = dict(res.info, injections={"n": int(injections), "n_used": int(next(iter(errors.values())).size),
                                      "rms_error": rms, "period_held": True, "lmax": lmax})
    return PlanetInference(est, res.curves, res.periodogram, info)


def _span_floor(est):
    """Span and radius lower bounds no lower than the edge's: b = e / cos β_obs ≥ e at any tilt, and
    R = c b P / 2π ≥ c e P / 2π (paper Sec. 3, Eq. 9). The symmetric widening of :func:`~.injections.widen`
    in relative error otherwise runs to zero where the replicates' tilt errors are large (default
    product, SNR 200: radius 95 % [0, 14083] km for a truth of 6371)."""
    out = dict(est)
    e, P = est["edge_offset"], est["rotation_period"]
    for q, scale in (("doppler_span", lambda lo, p: lo), ("radius", lambda lo, p: C_LIGHT * lo * p / (2 * math.pi))):
        x = est[q]
        lo68 = max(x.interval68[0], scale(e.interval68[0], P.interval68[0]))
        lo95 = max(x.interval95[0], scale(e.interval95[0], P.interval95[0]))
        out[q] = Estimate(x.value, x.sigma, (min(lo68, x.value), x.interval68[1]), (min(lo95, x.value), x.interval95[1]),
                          x.fixed)
    check_estimates_inside(out)
    return out


def _along_ridge(est, res, ridge, n_samples, seed, e_sys, n_nodes=15):
    """Edge, span and radius intervals joined with their marginal over the *widened* tilt.

    The curve-based draws take e | β from the ridge ê(β) of the profile, but over the narrow
    curve-based tilt; once the injections widen the tilt, the edge must follow the ridge over
    that range too: β ~ N(β̂, σ_β²) (σ_β the widened σ, reflected into [0°, 89°]), e = ê(β) −
    ê(β̂) + e_cond (the edge's conditional draws) + the edge's systematic term (σ ``e_sys``),
    b = e / cos β, R = c b P̂ / 2π. Intervals are the shortest containing the estimate; each is
    joined with the one it replaces."""
    t = est["tilt"]
    lo, hi = t.interval95
    nodes = np.union1d(np.linspace(lo, hi, n_nodes), [t.value])
    e_nodes = np.array([ridge(float(x)) for x in nodes])
    rng = np.random.default_rng([int(seed), 15])
    beta = t.value + t.sigma * rng.standard_normal(n_samples)
    beta = np.abs(beta)
    beta = np.where(beta > MAX_LATITUDE, 2 * MAX_LATITUDE - beta, beta)
    beta = np.clip(beta, lo, hi)  # the ridge is tabulated over the widened 95 % interval
    c = res.curves["edge_offset"]
    fxe, pe = _density(c.x, c.log_evidence)
    e_s = np.interp(beta, nodes, e_nodes) - ridge(t.value) + _sample(fxe, pe, rng, n_samples)
    e_s = e_s + e_sys * rng.standard_normal(n_samples)
    keep = e_s > 0  # the flat prior on e > 0
    e_s, beta = e_s[keep], beta[keep]
    b_s = e_s / np.cos(beta)
    P = est["rotation_period"].value
    draws = {"edge_offset": e_s, "doppler_span": b_s, "radius": C_LIGHT * b_s * P / (2 * math.pi)}
    out = dict(est)
    for q, s in draws.items():
        e = est[q]
        i68, i95 = shortest_interval(s, 0.6827, e.value), shortest_interval(s, 0.9545, e.value)
        out[q] = Estimate(e.value, max(e.sigma, float(np.std(s))),
                          (min(e.interval68[0], i68[0]), max(e.interval68[1], i68[1])),
                          (min(e.interval95[0], i95[0]), max(e.interval95[1], i95[1])), e.fixed)
    check_estimates_inside(out)
    return out


def _infer(rows, model, lmax, period, n_samples, seed, coarse_latitudes, default_lmax, calibrate,
           point_only=False, kernels=None):
    """Steps 1–6 (module notes). ``point_only``: the estimator's maxima only, as
    :meth:`Estimate.given` values (no calibration, curves or draws: the injections' replicates);
    ``kernels``: a kernel cache shared between :class:`EvidenceModel` instances on the same
    channels and emission model (:meth:`EvidenceModel.share_kernels`)."""
    auto = lmax is None
    if not auto and not (isinstance(lmax, (int, np.integer)) and 1 <= lmax):
        raise ValueError(f"lmax: must be an integer >= 1, got {lmax!r}")
    e0 = edge_estimate(rows, model.line_sigma)
    check_edge_resolved(rows, e0, None if auto else int(lmax))
    n_in = rows.freqs.channels_inside(e0)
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
    ev = EvidenceModel(rows, model, lmax)
    if kernels is not None:
        ev.share_kernels(kernels)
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
        fl(lat1)
    if point_only:
        e_pt = e_at[round(lat1, 12)][0]
        b_pt = e_pt / ev.kappa(lat1)
        vals = {"rotation_period": P1, "edge_offset": e_pt, "doppler_span": b_pt, "tilt": lat1,
                "sub_observer_latitude": lat1, "radius": C_LIGHT * b_pt * P1 / (2 * math.pi)}
        return PlanetInference({q: Estimate.given(v) for q, v in vals.items()}, {}, pgram,
                               {"lmax": int(lmax), "n_evaluations": ev.n_evaluations}), None
    # 3. structure above lmax: sandwich temperatures from the residual at the maximum (.calibration)
    s_e = e_at[round(lat1, 12)][1]
    s_e = s_e if math.isfinite(s_e) and s_e > 0 else h_e
    temps = {"rotation_period": 1.0, "edge_offset": 1.0, "tilt": 1.0}
    dof = {k: math.inf for k in temps}
    if calibrate:
        e_h = e_at[round(lat1, 12)][0]
        steps = {"edge_offset": ((0.0, 1.0, 0.0), s_e)}
        if period is None:
            steps["rotation_period"] = ((1.0, 0.0, 0.0), max(sP, 1e-7 * P1))
        if not known:
            h_l = float(np.clip(slat if math.isfinite(slat) else 0.0, math.radians(0.1), math.radians(5.0)))
            fl(lat1 + h_l), fl(abs(lat1 - h_l))
            slope = (e_at[round(lat1 + h_l, 12)][0] - e_at[round(abs(lat1 - h_l), 12)][0]) / (2 * h_l)
            steps["tilt"] = ((0.0, slope, 1.0), h_l)
        for k, (t, nu) in residual_temperatures(ev, (P1, e_h, lat1), steps).items():
            temps[k], dof[k] = t, max(nu, MIN_DOF)
    # 4. calibrated curves on grids refined until smooth; estimates at their global maxima
    if not known:
        lat_grid, lat_vals = _smooth_curve(fl, lat1, max(slat, math.radians(0.1)) if math.isfinite(slat)
                                           else math.radians(1.0), lo=0.0, hi=MAX_LATITUDE, temp=temps["tilt"],
                                           max_points=15, depth=_depth(dof["tilt"]))
        lat_vals = _student(lat_vals, dof["tilt"])
        lat1 = float(lat_grid[np.argmax(lat_vals)])
        fl(lat1)
        curves["tilt"] = Curve("tilt", lat_grid, lat_vals - lat_vals.max(), "profile")
    e_ridge = e_at[round(lat1, 12)][0]
    fe2 = _Cached(lambda e: ev.log_evidence(P1, e, lat1))
    e_grid, e_vals = _smooth_curve(fe2, e_ridge, s_e, lo=e_lo, hi=e_hi, temp=temps["edge_offset"],
                                   depth=_depth(dof["edge_offset"]))
    e_vals = _student(e_vals, dof["edge_offset"])
    e_hat = float(e_grid[np.argmax(e_vals)])
    curves["edge_offset"] = Curve("edge_offset", e_grid, e_vals - e_vals.max(), "conditional")
    if period is None:
        fP2 = _Cached(lambda p: ev.log_evidence(p, e_hat, lat1))
        P_grid, P_vals = _smooth_curve(fP2, P1, sP, lo=P_lo, hi=P_hi, temp=temps["rotation_period"],
                                       depth=_depth(dof["rotation_period"]))
        P_vals = _student(P_vals, dof["rotation_period"])
        P1 = float(P_grid[np.argmax(P_vals)])
        curves["rotation_period"] = Curve("rotation_period", P_grid, P_vals - P_vals.max(), "conditional")
    # --- Monte Carlo over the approximate posterior --------------------------------------
    rng = np.random.default_rng(seed)
    fxe, pe = _density(e_grid, e_vals)
    if known:
        lat_s = np.full(n_samples, lat1)
        e_s = _sample(fxe, pe, rng, n_samples)
        kap_s = np.full(n_samples, ev.kappa(lat1))
    else:
        fx, p = _density(lat_grid, lat_vals)
        lat_s = _sample(fx, p, rng, n_samples)
        keys = np.array(sorted(e_at))
        eh = np.array([e_at[k][0] for k in keys])
        # e | β ~ ê(β) (the profile's ridge) + the conditional spread at the maximum
        e_s = np.interp(lat_s, keys, eh) - e_ridge + _sample(fxe, pe, rng, n_samples)
        kap_s = np.cos(lat_s)
    # the edge's position within its channel (EDGE_SYSTEMATIC_CHANNELS)
    e_s = e_s + EDGE_SYSTEMATIC_CHANNELS * rows.freqs.step * rng.standard_normal(n_samples)
    if period is None:
        fxp, pp = _density(P_grid, P_vals)
        P_s = _sample(fxp, pp, rng, n_samples)
    else:
        P_s = np.full(n_samples, P1)
    keep = e_s > 0  # the flat prior on e > 0: no negative span or radius
    e_s, kap_s, P_s = e_s[keep], kap_s[keep], P_s[keep]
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
    check_estimates_inside(est)
    post, logz = ev.posterior(P1, e_hat, lat1)
    info = {"lmax": int(lmax), "prior_slope": ev.prior_slope, "noise_known": rows.noise_sigma is not None,
            "noise_scale": post.noise_scale if post is not None else float("nan"), "log_evidence": logz,
            "n_evaluations": ev.n_evaluations, "n_rows": rows.n, "n_channels": rows.freqs.n,
            "span_s": rows.span,
            "axis": ("known per row (planner geometry); tilt and sub-observer latitude given" if known
                     else "unknown, fixed (tilt = |sub-observer latitude|)"),
            "edge_start": e0, "period_start": P0, "temperatures": temps, "degrees_of_freedom": dof,
            "edge_systematic": EDGE_SYSTEMATIC_CHANNELS * rows.freqs.step}
    ridge = None if known else (lambda lat: (fl(lat), e_at[round(lat, 12)][0])[1])  # ê(β) on the profile
    return PlanetInference(est, curves, pgram, info), ridge
