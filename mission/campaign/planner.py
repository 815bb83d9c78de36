"""Campaign planner: spec → blocks with per-sample geometry and Doppler terms (offline astropy).

For every block (a night at a ground site, or a fixed-length block for a Moon-based or
distant observer) and every time sample it records

* ``time_s``   seconds since the phase origin (the campaign start), bin centres (UTC);
* ``t_emit``   the same instants as emission times: seconds of TDB at the source since the
               emission of the campaign start's signal, t_b − t_b(start) with
               t_b = TDB + barycentric light-time (ground); ``time_s`` itself for a distant
               observer (at rest: constant light-time, its own clock);
* ``bjd_tdb``  the barycentric arrival time as an MJD in TDB (BJD_TDB − 2400000.5), the time
               scale of ``orbit.t_periastron`` and of published ephemerides;
* ``light_time_s``  the light-time subtracted: barycentric (ground, astropy
               ``Time.light_travel_time``), Earth–Moon distance / c (Moon), 0 (distant);
* ``psi``      rotation angle of the prime meridian at the emission time (the paper's Ω t with
               t = ``t_emit``, plus the start phase; from the ephemeris at the emission time
               for Earth seen from the Moon);
* ``tilt``, ``azimuth``  the axis orientation (θ, φ) (time-varying for the Moon);
* ``frame_rate``  ω_f [rad/s], the observer frame's rotation rate about its z axis: the
               Moon's orbital rate |r × v|/|r|² for Earth seen from the Moon (the Doppler is
               then the range rate, ``workers.geometry.track``), 0 otherwise;
* ``fold_phase``  rotation phase relative to the observer, minus the sub-observer longitude,
               used for stacking (equal to ψ for a fixed axis with φ = 0);
* ``beta``     the common Doppler factor of all transmitters, f_obs = f_emit (1 + β):
               (1 + β) = (1 + v_bc/c) / ((1 + v_K/c)(1 + γ/c)(1 + v_EM/c)) with v_bc the
               observer's barycentric correction (astropy's sign: added to a measured RV),
               v_K the planet's Keplerian radial velocity and γ the systemic velocity
               (receding positive), v_EM the Earth–Moon radial velocity (Moon observer).

Each block's observed band is the rest band shifted and widened to hold β's range within
the block, on the rest channel lattice. Everything is checked before any task is
submitted; a target that never rises, or a campaign with no observable time, is an error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workers.emission import NEGLIGIBLE_DISTANCE_RATIO, at_distance, make_model
from workers.geometry import Planet
from workers.grids import FrequencyGrid
from workers.orbit import C_M_S, kepler_radial_velocity, k_planet_from_star

from .moon_reflection import MOON_KINDS
from .reference import reference_peak  # noqa: F401  (planner.reference_peak: its old home)
from .spec import CampaignSpec

#: largest block × time × channel count one campaign may have (service limit too)
MAX_PIXELS = 2_000_000_000


class PlanError(ValueError):
    """The campaign cannot be planned (one line naming the cause and the fix)."""


@dataclass
class Block:
    """One block of a campaign (arrays have one entry per valid time sample)."""

    index: int
    start_mjd: float
    t0: float  # start of the first bin, seconds since the phase origin
    n_time: int
    time_s: np.ndarray
    mjd: np.ndarray
    psi: np.ndarray
    tilt: np.ndarray
    azimuth: np.ndarray
    fold_phase: np.ndarray
    beta: np.ndarray
    v_bary: np.ndarray
    v_orbit: np.ndarray
    v_moon: np.ndarray
    freq_start: float  # observed-frame fractional offset of the lower edge of channel 0
    noise_sigma: float = 0.0
    distance_m: np.ndarray | None = None  # observer's distance from the planet's centre (inf: far)
    t_emit: np.ndarray | None = None
    bjd_tdb: np.ndarray | None = None
    light_time_s: np.ndarray | None = None
    paper_tilt: np.ndarray | None = None
    paper_azimuth: np.ndarray | None = None
    frame_rate: np.ndarray | None = None  # ω_f [rad/s] per sample (0: a fixed frame)
    v_rx: np.ndarray | None = None  # moon_reflection: receiving leg d(d2)/dt [m/s], receding positive
    d2_m: np.ndarray | None = None  # moon_reflection: Moon–telescope distance [m]
    elevation: np.ndarray | None = None  # moon_reflection: the Moon's elevation at the telescope [deg]
    spread: np.ndarray | None = None  # moon_reflection: lunar Doppler spread, semicircle half-width [1]
    site: int = 0  # index into CampaignPlan.sites of the site that observed the block (0: the only one)


@dataclass
class CampaignPlan:
    spec: CampaignSpec
    spec_hash: str
    planet: Planet
    model: object
    rest: FrequencyGrid
    time_step: float
    n_time: int  # per block (max over blocks; shorter blocks are padded)
    n_chan: int  # observed channels per block
    blocks: list = field(default_factory=list)
    target_name: str = ""
    ra_deg: float | None = None
    dec_deg: float | None = None
    distance_m: float | None = None
    telescope: str | None = None
    sefd_jy: float | None = None  # of the telescope's receiver band holding f0 (or observer.sefd)
    band: str | None = None  # that receiver band's name
    f0_hz: float = 1e9
    noise_convention: str = "none"
    eirp_per_unit_w: float | None = None
    fold_period_s: float = 0.0
    max_bin_drift_channels: float = 0.0  # largest change of β within one time bin, in rest channels
    second_order_range: float = 0.0  # range of the source's second-order shift (explicit orbits), fractional
    warnings: list = field(default_factory=list)
    sites: list = field(default_factory=list)  # mission.campaign.network.Site of a ground campaign, spec order
    windows: list = field(default_factory=list)  # (site, start, end): every observing window, s since the start (UTC)
    peak_power: float | None = None  # reference_peak (brightest noise-free pixel) once computed [power units]
    cadence: object = None  # mission.campaign.cadence.CadencePlan with observation.cadence, else None

    @property
    def n_blocks(self) -> int:
        return len(self.blocks)

    @property
    def pixels(self) -> int:
        return self.n_blocks * self.n_time * self.n_chan

    def coverage(self, n_phase: int = 72) -> np.ndarray:
        """Fraction of time samples falling in each of ``n_phase`` rotation-phase bins."""
        return phase_histogram(np.concatenate([b.fold_phase for b in self.blocks]), n_phase)


def phase_histogram(phases: np.ndarray, n_phase: int = 72) -> np.ndarray:
    """Fraction of ``phases`` [rad] in each of ``n_phase`` equal rotation-phase bins from 0."""
    ph = np.asarray(phases) % (2 * math.pi)
    counts = np.bincount((ph / (2 * math.pi) * n_phase).astype(int) % n_phase, minlength=n_phase)
    return counts / max(1, counts.sum())


def _resolve_target(spec: CampaignSpec):
    from mission.catalogs import get_target

    t = spec.target
    if t.name is not None:
        cat = get_target(t.name)
        ra, dec, dist = cat.ra.to_value("deg"), cat.dec.to_value("deg"), cat.distance.to_value("m")
        ra = t.ra if t.ra is not None else ra
        dec = t.dec if t.dec is not None else dec
        dist = t.distance * 3.0856775814913673e16 if t.distance is not None else dist
        return cat, cat.name, ra, dec, dist
    dist = t.distance * 3.0856775814913673e16 if t.distance is not None else None
    return None, spec.name, t.ra, t.dec, dist


def _target_coord(spec: CampaignSpec, cat, ra, dec, dist):
    """The target as a SkyCoord with its space motion: the catalogue's, or the spec's with explicit ra/dec.

    Proper motion, parallax (or distance) and radial velocity are kept, so the observing
    windows, the barycentric correction and the light-time all see the star where it is
    on the night observed (Proxima moves 3.9″/yr: 15.6 m/s of v_bc over a year).
    """
    if ra is None or dec is None:
        return None
    import astropy.units as u
    from astropy.coordinates import Distance, SkyCoord
    from astropy.time import Time

    t = spec.target
    if cat is not None and t.ra is None and t.dec is None:
        return cat.skycoord
    kw = {"ra": ra * u.deg, "dec": dec * u.deg, "frame": "icrs"}
    if t.distance is not None or t.parallax is None:
        if dist is not None:
            kw["distance"] = dist * u.m
    else:
        kw["distance"] = Distance(parallax=t.parallax * u.mas)
    pm = space_motion(t, cat)
    if pm is not None:
        pm_ra, pm_dec, rv = pm
        kw.update(pm_ra_cosdec=pm_ra * u.mas / u.yr, pm_dec=pm_dec * u.mas / u.yr,
                  radial_velocity=rv * u.km / u.s, obstime=Time(t.epoch, scale="tdb"))
    return SkyCoord(**kw)


def space_motion(target, cat) -> tuple[float, float, float] | None:
    """(pm_ra_cosdec [mas/yr], pm_dec [mas/yr], radial velocity [km/s]) for the target's coordinates, or None.

    The spec's own values win; a catalogue target given with explicit ``ra``/``dec`` keeps the
    catalogue's proper motion and radial velocity for any the spec leaves out (issue 25: they
    were dropped, 5.5 m/s of v_bc for Proxima in March 2027), applied from ``target.epoch``.
    """
    if target.pm_ra_cosdec is not None:
        rv = target.radial_velocity
        if rv is None and cat is not None and cat.rv is not None:
            rv = cat.rv.to_value("km/s")
        return float(target.pm_ra_cosdec), float(target.pm_dec), float(rv or 0.0)
    if cat is None or cat.pmra is None or cat.pmdec is None:
        return None
    rv = target.radial_velocity if target.radial_velocity is not None else (
        cat.rv.to_value("km/s") if cat.rv is not None else 0.0)
    return cat.pmra.to_value("mas/yr"), cat.pmdec.to_value("mas/yr"), float(rv)


def _orbit_velocity(spec: CampaignSpec, cat, mjd: np.ndarray) -> tuple[np.ndarray, float]:
    """Planet Keplerian radial velocity (m/s, receding positive) and the systemic γ (m/s).

    ``mjd`` is the barycentric arrival time in TDB (BJD_TDB − 2400000.5), the scale of
    ``orbit.t_periastron``: the Kepler phase is evaluated at the emission time, up to the
    constant light-time from the system (issue 13: topocentric UTC was off by up to 92 m/s
    for K = 47 km/s, P = 11.2 d).
    """
    o = spec.target.orbit
    if o == "none":
        return np.zeros_like(mjd), 0.0
    if o == "catalog":
        if cat is None:
            return np.zeros_like(mjd), 0.0
        if cat.k is not None and cat.mp is not None and cat.mstar is not None:
            k_pl = k_planet_from_star(cat.k.to_value("m/s"), cat.mstar.to_value("kg"), cat.mp.to_value("kg"))
        else:
            from workers.orbit import k_from_masses

            k_star = k_from_masses(cat.mp.to_value("kg"), cat.mstar.to_value("kg"), cat.period.to_value("s"))
            k_pl = k_planet_from_star(k_star, cat.mstar.to_value("kg"), cat.mp.to_value("kg"))
        # circular orbit, periastron epoch unknown: phase zero at MJD 61000 (documented estimate)
        v = kepler_radial_velocity((mjd - 61000.0) * 86400.0, cat.period.to_value("s"), float(k_pl), 0.0,
                                   math.pi / 2, 0.0)
        return v, cat.rv.to_value("m/s")
    v = kepler_radial_velocity((mjd - o.t_periastron) * 86400.0, o.period * 86400.0, o.k_planet * 1e3,
                               o.eccentricity, math.radians(o.omega), 0.0)
    return v, o.systemic_rv * 1e3


def _rest_grid(spec: CampaignSpec) -> FrequencyGrid:
    obs = spec.observation
    if obs.channel_width is not None:
        step = obs.channel_width / (obs.f0 * 1e9)
        return FrequencyGrid(-obs.channels * step / 2, step, obs.channels)
    return FrequencyGrid.symmetric(obs.span, obs.channels)


def _windows(spec: CampaignSpec, start, telescope, ra, dec, coord, analytic=True, site=None):
    """Observing windows as (start, end) seconds since ``start`` for the observer kind; a ground
    ``site`` (:class:`mission.campaign.network.Site`) with local operating windows observes only
    inside them (``telescope`` is the site's, its elevation limit applied)."""
    obs = spec.observation
    kind = spec.observer.kind
    if kind == "moon_reflection":  # the Moon's passes above the receiving telescope
        from .moon_reflection import moon_windows

        try:
            return moon_windows(spec, start, telescope)
        except ValueError as exc:
            raise PlanError(str(exc)) from None
    if kind != "ground":
        d = obs.block_duration * 3600.0
        return [(i * d, (i + 1) * d) for i in range(obs.nights)]
    from mission.campaign.ephemeris import max_altitude_deg, observing_windows

    el = telescope.min_elevation.to_value("deg")
    lat = telescope.lat.to_value("deg")
    if max_altitude_deg(lat, dec) < el:
        raise PlanError(f"target: {spec.target.name or (ra, dec)} never rises above the minimum elevation "
                        f"{el:g} deg at {telescope.name} (maximum altitude {float(max_altitude_deg(lat, dec)):.1f} deg); "
                        "choose another telescope or target")
    sun = spec.observer.sun_max_altitude
    wins = observing_windows(telescope.location, coord, start, obs.nights, el, sun, analytic=analytic, seconds=True)
    merged = []
    for a, b in wins:  # windows split at the 24-h night boundaries are merged back
        if merged and abs(a - merged[-1][1]) < 1.0:
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    if site is not None and site.windows_h:
        from .network import intersect, operating_intervals

        merged = intersect(merged, operating_intervals(site, start, obs.nights * 86400.0))
    return merged


def plan_campaign(spec: CampaignSpec, node_step_s: float | None = 3 * 3600.0) -> CampaignPlan:
    """Check and plan the whole campaign (no task is submitted here).

    ``node_step_s``: v_bc, the light-time and TDB − TT are evaluated every this many seconds
    and splined around Earth's rotation in closed form
    (:func:`~mission.campaign.ephemeris.barycentric_terms_splined`, ≤ 1 mm/s, ≤ 1 ms), and
    the window search is closed-form with edges refined on astropy's AltAz; None evaluates
    astropy at every sample and samples AltAz every 5 min for the windows (the baseline of
    ``benchmarks/bench_plan.py``).

    Raises
    ------
    PlanError
        Target never rises, no observable time, campaign too large, ...
    """
    from astropy.time import Time

    from mission.campaign.ephemeris import configure_offline

    configure_offline()
    obs, kind = spec.observation, spec.observer.kind
    p = spec.target.planet
    if kind in MOON_KINDS:
        planet = Planet()  # Earth; the axis comes from the ephemeris per sample
    else:
        planet = Planet(p.radius * 1e3, p.rotation_period * 3600.0, math.radians(p.tilt), math.radians(p.azimuth))
    em = spec.emission
    kw = {"beam_width": math.radians(em.beam_width), "line_sigma": em.line_width}
    if em.model == "horizon":
        kw["profile"] = em.beam_profile
    model = make_model(em.model, **kw)
    rest = _rest_grid(spec)
    step = obs.time_step if obs.time_step is not None else planet.period / 1200.0
    cat, name, ra, dec, dist = _resolve_target(spec)
    telescope = spec.observer.resolved_telescope()
    start = Time(obs.start, scale="utc")
    coord = _target_coord(spec, cat, ra, dec, dist)
    sites = []
    if kind == "ground":  # every site's windows, chronological (ties in site order): one block each
        from .network import resolve_sites

        sites = resolve_sites(spec)
        telescope = sites[0].telescope
        timed = sorted(((a, s.index, b) for s in sites
                        for a, b in _windows(spec, start, s.telescope, ra, dec, coord, node_step_s is not None, s)),
                       key=lambda w: (w[0], w[1]))
        windows, window_sites = [(a, b) for a, _, b in timed], [i for _, i, _ in timed]
    else:
        windows = _windows(spec, start, telescope, ra, dec, coord, analytic=node_step_s is not None)
        window_sites = [0] * len(windows)
    cadence, full_windows, full_sites = None, windows, window_sites
    if obs.cadence is not None:  # only the ON scans are blocks (mission.campaign.cadence)
        if len(sites) > 1:
            raise PlanError("observation.cadence: a cadence on a network of several sites is not supported yet; "
                            "give one telescope (observer.telescope) or drop the cadence")
        from .cadence import lay_scans, on_windows

        cadence = lay_scans(windows, obs.cadence)
        windows = on_windows(cadence)
        window_sites = [0] * len(windows)
    if kind == "ground" and ra is None:
        raise PlanError("target: a ground campaign needs coordinates")
    plan = CampaignPlan(spec=spec, spec_hash=spec.spec_hash(), planet=planet, model=model, rest=rest,
                        time_step=step, n_time=0, n_chan=0, target_name=name or spec.name,
                        ra_deg=ra, dec_deg=dec, distance_m=dist,
                        telescope=(", ".join(s.name for s in sites) if sites else telescope.name if telescope
                                   else None), f0_hz=obs.f0 * 1e9,
                        fold_period_s=planet.period if kind not in MOON_KINDS else 24.8412 * 3600.0, sites=sites,
                        windows=[(i, float(a), float(b)) for (a, b), i in zip(full_windows, full_sites)])
    sizes = [int(math.floor((b - a) / step + 1e-9)) for a, b in windows]
    if sum(max(n, 0) for n in sizes) * (rest.n + 64) > MAX_PIXELS:  # before any array is allocated
        raise PlanError(f"observation: campaign too large ({sum(sizes)} samples x {rest.n} channels > "
                        f"{MAX_PIXELS:.0e} pixels); reduce nights, channels or resolution (time_step)")
    blocks, block_sites = [], []
    for (a, b), n, where in zip(windows, sizes, window_sites):
        if n < 1:
            continue
        t0 = float(a)
        centers = t0 + step * (np.arange(n) + 0.5)
        mjd = start.mjd + centers / 86400.0
        blocks.append((t0, n, centers, mjd, start.mjd + t0 / 86400.0))
        block_sites.append(where)
    if not blocks and cadence is not None:
        raise PlanError(f"observation.cadence: no ON scan holds a whole time bin (dwell {obs.cadence.dwell:g} s, "
                        f"{len(windows)} ON scans, time_step {step:g} s); lengthen cadence.dwell to >= {step:g} s "
                        "or shorten observation.time_step")
    if not blocks:
        raise PlanError("observation: the campaign has no observable time (every window is shorter than one "
                        f"time step of {step:g} s); lower observation.time_step or add nights")
    n_max = max(b[1] for b in blocks)
    all_mjd = np.concatenate([b[3] for b in blocks])
    times_all = Time(all_mjd, format="mjd", scale="utc")
    # --- Doppler terms and geometry per sample ----------------------------------------
    v_bary = np.zeros(all_mjd.size)
    v_moon = np.zeros(all_mjd.size)
    light = np.zeros(all_mjd.size)
    if node_step_s is None:
        tdb_mjd = times_all.tdb.mjd
        tdb_s = (times_all.tdb - start.tdb).sec  # TDB seconds since the start (≈ time_s to 2 ms)
    else:  # TT per sample (leap seconds exact), TDB − TT (1.7 ms annual) splined
        from mission.campaign.ephemeris import tdb_minus_tt

        tt, dtdb = times_all.tt, tdb_minus_tt(times_all, node_step_s)
        dtdb0 = float(tdb_minus_tt(Time([start.mjd], format="mjd", scale="utc"))[0])
        tdb_s = (tt - start.tt).sec + (dtdb - dtdb0)
        tdb_mjd = tt.mjd + dtdb / 86400.0
    if kind == "ground":
        from mission.campaign.ephemeris import barycentric_light_time, barycentric_velocity

        from mission.campaign.ephemeris import barycentric_terms_splined

        # each sample's own site; the light-time origin is the first site's at the start, so every
        # site's t_emit is the barycentric arrival time on one clock
        where = np.concatenate([np.full(blk[1], k) for blk, k in zip(blocks, block_sites)])
        light = np.zeros(all_mjd.size)
        for s in sites:
            sel = where == s.index
            if not sel.any():
                continue
            loc, t_sel = s.telescope.location, times_all if sel.all() else times_all[sel]
            if node_step_s is None:
                v_bary[sel] = np.asarray(barycentric_velocity(loc, coord, t_sel), float)
                light[sel] = barycentric_light_time(loc, coord, t_sel)
            else:
                v_bary[sel], light[sel] = barycentric_terms_splined(loc, coord, all_mjd[sel], node_step_s)
        site = telescope.location
        light0 = float(barycentric_light_time(site, coord, Time([start.mjd], format="mjd", scale="utc"))[0])
        t_emit = tdb_s + (light - light0)  # barycentric arrival (≡ emission, up to a constant)
    else:  # a distant observer at rest: its clock reads the spec's times, the light-time is constant
        t_emit = np.concatenate([b[2] for b in blocks])
    bjd = tdb_mjd + light / 86400.0
    refl = None
    if kind == "moon_reflection":  # receiving leg, reflection time, lunar spread (ephemeris.moon_reflection)
        import astropy.units as u

        from .moon_reflection import reflection_terms

        refl = reflection_terms(telescope, times_all)
    if kind in MOON_KINDS:
        from mission.campaign.ephemeris import moon_view_interpolated, paper_moon_approximation

        view_times = times_all if refl is None else times_all - refl.reflect_delay_s * u.s
        view = moon_view_interpolated(view_times)  # Earth seen from the Moon when it reflects
        paper = paper_moon_approximation(view_times, start)
        light = view.distance_m / C_M_S  # Earth's orientation when the signal left it
        if refl is not None:
            tdb_s = tdb_s - (refl.reflect_delay_s - refl.reflect_delay_s[0])  # the Moon's clock at the reflection
        psi = view.psi_rad - view.psi_rate_rad_s * light
        tilt, azim = view.theta_rad, view.phi_rad
        frame = view.frame_rate_rad_s
        fold = np.unwrap(-view.sub_observer_lon_rad) - view.psi_rate_rad_s * light
        t_emit = tdb_s - (light - light[0])
        if refl is not None:
            light = light + refl.reflect_delay_s  # transmitter → Moon → telescope, ≈ 2.5 s
        v_moon = view.radial_velocity_ms
        v_orbit, gamma = np.zeros(all_mjd.size), 0.0
        distance = view.distance_m  # Earth's centre to the Moon's (the observer at the Moon's centre)
        try:
            at_distance(model, planet.radius / float(distance.min()))
        except ValueError as exc:
            raise PlanError(str(exc)) from None
    else:
        # another star's planet: ρ = R/D < 1e-9, i.e. infinitely far (the payload then does not depend on D)
        far = dist is None or planet.radius / dist < NEGLIGIBLE_DISTANCE_RATIO
        distance = np.full(all_mjd.size, np.inf if far else dist)
        psi = planet.omega * t_emit + math.radians(p.phase_at_start)
        tilt = np.full(all_mjd.size, planet.tilt)
        azim = np.full(all_mjd.size, planet.azimuth)
        frame = np.zeros(all_mjd.size)
        fold = psi
        v_orbit, gamma = _orbit_velocity(spec, cat, bjd)
    one_plus_beta = (1 + v_bary / C_M_S) / ((1 + v_orbit / C_M_S) * (1 + gamma / C_M_S) * (1 + v_moon / C_M_S))
    if refl is not None:  # the receiving leg, common to every transmitter
        one_plus_beta = one_plus_beta / (1 + refl.v2_ms / C_M_S)
    beta = one_plus_beta - 1.0
    # --- blocks and their observed bands -------------------------------------------------
    i = 0
    lo_edges, hi_edges = [], []
    for j, (t0, n, centers, mjd, start_mjd) in enumerate(blocks):
        sl = slice(i, i + n)
        i += n
        bb = beta[sl]
        lo = np.min((1 + bb) * rest.start + bb)
        hi = np.max((1 + bb) * rest.end + bb)
        k0 = math.floor((lo - rest.start) / rest.step)
        lo_edges.append(rest.start + k0 * rest.step)
        hi_edges.append(hi)
        # v_orbit: the single velocity equivalent to Keplerian ⊗ systemic, c((1+v_K/c)(1+γ/c) − 1)
        v_src = C_M_S * ((1 + v_orbit[sl] / C_M_S) * (1 + gamma / C_M_S) - 1)
        blk = Block(j, float(start_mjd), float(t0), n, centers, mjd, psi[sl], tilt[sl], azim[sl], fold[sl], bb,
                    v_bary[sl], v_src, v_moon[sl], lo_edges[-1])
        blk.t_emit, blk.bjd_tdb, blk.light_time_s, blk.distance_m = t_emit[sl], bjd[sl], light[sl], distance[sl]
        blk.frame_rate, blk.site = frame[sl], block_sites[j]
        if kind in MOON_KINDS:
            blk.paper_tilt, blk.paper_azimuth = paper.theta_rad[sl], paper.phi_rad[sl]
        if refl is not None:
            blk.v_rx, blk.d2_m, blk.elevation = refl.v2_ms[sl], refl.d2_m[sl], refl.elevation_deg[sl]
            blk.spread = 2.0 * refl.spread_rms_ms[sl] / C_M_S  # semicircle half-width, fractional
        plan.blocks.append(blk)
    _bin_drift(plan, step)
    o = spec.target.orbit
    if kind not in MOON_KINDS and not isinstance(o, str):
        from workers.orbit import second_order_shift

        shift = second_order_shift((bjd - o.t_periastron) * 86400.0, o.period * 86400.0, o.k_planet * 1e3,
                                   o.eccentricity, 0.0)
        plan.second_order_range = float(np.ptp(shift))
        if plan.second_order_range > 0.1 * rest.step:
            plan.warnings.append(
                f"target.orbit: the planet's transverse Doppler shift plus its star's gravitational redshift "
                f"(edge-on) vary by {plan.second_order_range:.2g} ({plan.second_order_range / rest.step:.2f} channels) "
                "through the campaign; they are not corrected")
    plan.n_time = n_max
    plan.n_chan = max(int(math.ceil((h - l) / rest.step - 1e-9)) for l, h in zip(lo_edges, hi_edges))
    if plan.pixels > MAX_PIXELS:
        raise PlanError(f"observation: campaign too large ({plan.pixels:.3g} pixels > {MAX_PIXELS:.0e}); the orbital "
                        "drift widens every block's band: reduce nights or use coarser channels")
    _assign_noise(plan, telescope)
    if cadence is not None:
        _cadence_coverage(plan, cadence, full_windows)
    return plan


def _cadence_coverage(plan: CampaignPlan, cadence, full_windows):
    """Tie the ON scans to their blocks and measure the cadence's cost in phase coverage."""
    from .cadence import full_window_phases

    on = [s for s in cadence.scans if s.on]
    for s, b in zip(on, plan.blocks):  # every ON scan has the same number of whole bins: all blocks or none
        s.block = b.index
    cadence.sampled_on_s = sum(b.n_time for b in plan.blocks) * plan.time_step
    cover = plan.coverage()
    cadence.coverage_with = float(np.count_nonzero(cover) / cover.size)
    phases = full_window_phases(full_windows, plan.time_step, plan.blocks, cadence)
    full = phase_histogram(phases)
    cadence.coverage_without = float(np.count_nonzero(full) / full.size)
    cadence.stack_bins = n = max(8, int(round(plan.fold_period_s / plan.time_step)))  # as the stack bins them
    cadence.stack_coverage_with = float(np.count_nonzero(plan.coverage(n)) / n)
    cadence.stack_coverage_without = float(np.count_nonzero(phase_histogram(phases, n)) / n)
    plan.cadence = cadence


def _bin_drift(plan: CampaignPlan, step: float):
    """The worst Doppler drift within one time bin, in channels, and a warning when it exceeds one.

    The drift is |dβ/dt|·Δt/Δu from adjacent samples. The blocks remove it within each bin
    before binning (``workers.spectrogram.Drift``, ``per_bin``), as a pipeline does with
    native-resolution data; data integrated without that would smear by this much.
    """
    worst = 0.0
    for b in plan.blocks:
        if b.beta.size > 1:
            worst = max(worst, float(np.max(np.abs(np.diff(b.beta)))) * step / float(np.min(np.diff(b.time_s))))
    plan.max_bin_drift_channels = worst / plan.rest.step
    if plan.max_bin_drift_channels > 1.0:
        ok = step / plan.max_bin_drift_channels
        plan.warnings.append(
            f"observation.time_step: the Doppler drift within one {step:g}-s bin reaches "
            f"{plan.max_bin_drift_channels:.1f} channels; the simulated blocks remove it before binning (as a "
            f"pipeline de-drifts native-resolution data), but data integrated without that smear: time_step "
            f"<= {math.floor(ok * 10) / 10:g} s would not")


def _assign_noise(plan: CampaignPlan, telescope):
    """Per-block noise σ in power units: target SNR (reference rotation) or link budget."""
    n = plan.spec.noise
    plan.noise_convention = n.kind
    if plan.sites:  # ground: each block takes its site's SEFD; the plan's is the one site's (None: a network)
        one = plan.sites[0] if len(plan.sites) == 1 else None
        plan.sefd_jy, plan.band = (one.sefd_jy, one.band) if one else (None, None)
    elif telescope is not None:  # the SEFD of the receiver band holding f0 (refused outside every band)
        try:
            band = telescope.band_at(plan.f0_hz / 1e9, field="observation.f0")
        except ValueError as exc:
            raise PlanError(str(exc)) from None
        plan.sefd_jy, plan.band = band.sefd_jy, band.name
    elif plan.spec.observer.sefd is not None:
        plan.sefd_jy = plan.spec.observer.sefd
    if n.kind == "none":
        return
    if n.kind == "snr":
        peak = plan.peak_power = reference_peak(plan)
        for b in plan.blocks:  # the same SNR in every block, whichever site took it
            b.noise_sigma = peak / n.snr
        return
    from workers.blocks import cached_catalog
    from workers.linkbudget import pixel_noise_sigma

    total = cached_catalog(plan.spec.transmitters.catalog_spec(), plan.spec.transmitters.min_population).total_power
    unit_w = n.eirp_per_person if n.eirp_per_person is not None else n.eirp_total / total
    plan.eirp_per_unit_w = unit_w
    dnu = plan.rest.step * plan.f0_hz
    if plan.spec.observer.kind == "moon_reflection":  # the two-leg (bistatic radar) budget
        from .moon_reflection import assign_noise

        assign_noise(plan, unit_w, dnu, n.npol)
        plan.peak_power = reference_peak(plan)  # for the expected SNR per block (describe)
        return
    for b in plan.blocks:
        # the Moon: this block's mean Earth–Moon distance (357,000–406,000 km: ±12% in σ)
        dist = plan.distance_m if plan.spec.observer.kind != "moon" else float(np.mean(b.distance_m))
        sefd = plan.sites[b.site].sefd_jy if plan.sites else plan.sefd_jy
        b.noise_sigma = float(pixel_noise_sigma(sefd, dist, unit_w, dnu, plan.time_step, n.npol))


#: why the Moon plan's theta differs from the paper's (printed once under the block lines)
THETA_NOTE = ("  theta is the angle of Earth's spin axis from the Moon's orbit normal (the frame's z), from "
              "the ephemeris; the paper fixes it at Earth's obliquity to the ecliptic, 23.4 deg. The Moon's orbit "
              "is inclined 5.1 deg to the ecliptic and its node regresses in 18.6 yr, so theta swings between about "
              "18.3 and 28.7 deg (largest at the 2025 major lunar standstill, smallest in 2034); phi is the axis' "
              "azimuth from the Earth-Moon line, turning once a month (the paper's: uniform at the sidereal month)")


def describe(plan: CampaignPlan) -> list[str]:
    """Human-readable plan: one line per block plus coverage."""
    c = C_M_S
    lines = [f"campaign {plan.spec.name!r} ({plan.spec.observer.kind}), spec hash {plan.spec_hash[:12]}",
             f"target {plan.target_name}, {plan.n_blocks} blocks x {plan.n_time} samples of {plan.time_step:g} s, "
             f"{plan.n_chan} observed channels ({plan.rest.n} rest), B/f0 = {plan.planet.doppler_span:.4g}"]
    if len(plan.sites) > 1:
        lines += [f"  {s.describe()}" for s in plan.sites]
    lines.append(f"velocities: receding positive (v_r = -c*beta, beta > 0 = blueshift); worst drift within one "
                 f"time bin {plan.max_bin_drift_channels:.2f} channels")
    for b in plan.blocks:
        ph = np.degrees(b.fold_phase % (2 * np.pi))
        v = -b.beta * c
        line = (f"  block {b.index:3d}: MJD {b.start_mjd:.4f}  {b.n_time * plan.time_step / 3600:6.2f} h  "
                f"phase {ph[0]:6.1f}..{ph[-1]:6.1f} deg  v_r {v.min() / 1e3:+.3f}..{v.max() / 1e3:+.3f} km/s  "
                f"noise sigma {b.noise_sigma:.3g}")
        if len(plan.sites) > 1:
            line += f"  site {plan.sites[b.site].name}"
        if b.paper_tilt is not None:
            line += (f"  theta {np.degrees(b.tilt.mean()):.2f} deg (paper {np.degrees(b.paper_tilt.mean()):.2f}), "
                     f"phi {np.degrees(b.azimuth.mean()):.1f} deg (paper {np.degrees(b.paper_azimuth.mean()):.1f})")
        if b.v_rx is not None:
            from .moon_reflection import describe_block

            line += describe_block(plan, b)
        lines.append(line)
    if any(b.paper_tilt is not None for b in plan.blocks):
        lines.append(THETA_NOTE)
    if plan.spec.observer.kind == "moon_reflection":
        from .moon_reflection import sub_moon_note

        lines.append(sub_moon_note(plan))
    cov = plan.coverage()
    lines.append(f"rotational-phase coverage: {np.count_nonzero(cov) / cov.size:.0%} of 5-degree bins")
    from .network import coverage_lines, longitude_coverage

    lines += coverage_lines(longitude_coverage(plan))
    if plan.cadence is not None:
        lines += plan.cadence.describe()
    lines += [f"warning: {w}" for w in plan.warnings]
    return lines
