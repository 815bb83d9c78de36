"""Campaign physics checked against references outside the project (issue 13).

Every reference here is computed directly: spherical harmonics with scipy, light-time and
time scales with astropy ``Time``, topocentric elevations with astropy ``AltAz``.
"""
import math

import astropy.units as u
import numpy as np
import pytest
import xarray as xr
from distributed import Client, LocalCluster
from scipy.special import sph_harm_y

from mission.campaign.blocks import run_blocks
from mission.campaign.mapping import invert_to_store
from mission.campaign.planner import plan_campaign
from mission.campaign.spec import CampaignSpec
from mission.campaign.stacking import stack_store


@pytest.fixture(scope="module")
def client():
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as c:
        yield c


def _truth_alm(lat_deg, lon_deg, power, lmax):
    """a_lm = Σ p conj(Y_lm) with scipy directly (paper Eq. 11, Condon–Shortley)."""
    polar, az = np.radians(90.0 - np.asarray(lat_deg)), np.radians(np.asarray(lon_deg))
    out = np.full((lmax + 1, 2 * lmax + 1), np.nan + 0j)
    for l in range(lmax + 1):
        for m in range(-l, l + 1):
            out[l, m + lmax] = np.sum(power * np.conj(sph_harm_y(l, m, polar, az)))
    return out


def _distant_spec(phase_deg):
    return CampaignSpec.model_validate({
        "name": "phase", "target": {"orbit": "none", "planet": {"tilt": 20.0, "phase_at_start": phase_deg}},
        "transmitters": {"min_population": 3_000_000},
        "observer": {"kind": "distant"},
        "observation": {"nights": 2, "time_step": 23.9344696 * 3600 / 240, "channels": 120},
        "inversion": {"lmax": 4}})


@pytest.mark.parametrize("phase_deg", [0.0, 40.0, 170.0])
def test_start_phase_does_not_rotate_the_distant_map(client, tmp_path, phase_deg):
    """Defect 1: the map of a noise-free campaign matches scipy's a_lm of the catalogue at any start phase."""
    from workers.blocks import cached_catalog

    plan = plan_campaign(_distant_spec(phase_deg))
    store = str(tmp_path / "c.zarr")
    run_blocks(plan, store, client)
    stack_store(plan, store, client)
    invert_to_store(plan, store, client)
    ds = xr.open_zarr(store, group="map", consolidated=False)
    tx = cached_catalog(plan.spec.transmitters.catalog_spec(), plan.spec.transmitters.min_population)
    truth = _truth_alm(np.degrees(tx.lat), np.degrees(tx.lon), tx.power, 4)
    got = ds["alm"].values
    ok = (ds["constrained"].values == 1) & np.isfinite(truth) & np.isfinite(got)
    corr = np.real(np.vdot(truth[ok], got[ok])) / (np.linalg.norm(truth[ok]) * np.linalg.norm(got[ok]))
    assert corr > 0.9, f"start phase {phase_deg} deg: map/truth correlation {corr:.3f}"


def test_moon_rotation_phase_ignores_the_spec_start_phase():
    """Defect 1, Moon: Earth's orientation comes from the ephemeris, so phase_at_start cannot rotate it.

    The reference is astropy's Earth rotation angle directly: ψ − ERA is the same for both
    specs (it is the frame's orientation, independent of the spec)."""
    from astropy.time import Time

    def spec(phase):
        return CampaignSpec.model_validate({
            "target": {"orbit": "none", "planet": {"phase_at_start": phase}}, "observer": {"kind": "moon"},
            "observation": {"nights": 1, "block_duration": 2.0, "time_step": 600.0, "channels": 64}})

    a, b = plan_campaign(spec(0.0)), plan_campaign(spec(170.0))
    era = Time(a.blocks[0].mjd, format="mjd", scale="utc").earth_rotation_angle(0.0).rad
    da = np.angle(np.exp(1j * (a.blocks[0].psi - era)))
    db = np.angle(np.exp(1j * (b.blocks[0].psi - era)))
    np.testing.assert_allclose(da, db, atol=1e-9)
    assert np.ptp(np.unwrap(da)) < 0.01  # ψ follows Earth's rotation angle (the frame moves slowly)


# --- light-time and time scales (defects 5 and 6), references from astropy directly ---------------
PROXIMA = dict(ra=217.42894, dec=-62.67949, pm_ra_cosdec=-3781.3, pm_dec=769.5, parallax=768.5, rv=-22.2)


def _astropy_site_and_star(times):
    import astropy.units as u
    from astropy.coordinates import Distance, EarthLocation, SkyCoord
    from astropy.time import Time

    site = EarthLocation.from_geodetic(21.4111 * u.deg, -30.7211 * u.deg, 1050 * u.m)  # SKA1-Mid (catalogue)
    star = SkyCoord(PROXIMA["ra"] * u.deg, PROXIMA["dec"] * u.deg, distance=Distance(parallax=PROXIMA["parallax"] * u.mas),
                    pm_ra_cosdec=PROXIMA["pm_ra_cosdec"] * u.mas / u.yr, pm_dec=PROXIMA["pm_dec"] * u.mas / u.yr,
                    radial_velocity=PROXIMA["rv"] * u.km / u.s, obstime=Time("J2000.0", scale="tdb"))
    return site, star.apply_space_motion(new_obstime=times)


def _ground_spec(orbit="none", nights=2, time_step=1800.0, **target):
    t = {"ra": PROXIMA["ra"], "dec": PROXIMA["dec"], "pm_ra_cosdec": PROXIMA["pm_ra_cosdec"],
         "pm_dec": PROXIMA["pm_dec"], "parallax": PROXIMA["parallax"], "radial_velocity": PROXIMA["rv"]}
    t.update(target)
    return CampaignSpec.model_validate({
        "target": {**t, "orbit": orbit, "planet": {"phase_at_start": 40.0}},
        "observer": {"kind": "ground", "telescope": "SKA1-Mid"},
        "observation": {"start": "2027-03-01T00:00:00", "nights": nights, "time_step": time_step, "channels": 64}})


def test_rotation_phase_is_at_the_emission_time():
    """Defect 5: ψ = Ω (TDB + barycentric light-time − its value at the start) + start phase (astropy directly)."""
    from astropy.time import Time

    plan = plan_campaign(CampaignSpec.model_validate({
        "target": {"name": "Proxima Cen b", "orbit": "none", "planet": {"phase_at_start": 40.0}},
        "observer": {"kind": "ground", "telescope": "SKA1-Mid"},
        "observation": {"start": "2027-03-01T00:00:00", "nights": 30, "time_step": 3600.0, "channels": 64}}))
    mjd = np.concatenate([b.mjd for b in plan.blocks])
    psi = np.concatenate([b.psi for b in plan.blocks])
    start = Time("2027-03-01T00:00:00", scale="utc")
    t = Time(np.append(mjd, start.mjd), format="mjd", scale="utc")
    site, star = _astropy_site_and_star(t)
    tau = t.light_travel_time(star, "barycentric", location=site, ephemeris="builtin").to_value("s")
    assert np.ptp(tau) > 100  # 164 s over 30 nights for Proxima (issue 13)
    t_emit = (t.tdb[:-1] - start.tdb).sec + tau[:-1] - tau[-1]
    expect = plan.planet.omega * t_emit + math.radians(40.0)
    err = np.abs(np.angle(np.exp(1j * (psi - expect))))
    assert err.max() < 1e-6, f"rotation phase off the emission time by up to {np.degrees(err.max()):.3f} deg"
    light = np.concatenate([b.light_time_s for b in plan.blocks])
    assert np.max(np.abs(light - tau[:-1])) <= 1.0


def _kepler_v(t_days, period_d, k, e, omega_rad, tp):
    """v_r = K [cos(ν + ω) + e cos ω], Kepler's equation by Newton iteration (closed form of each step)."""
    mean = 2 * np.pi * (t_days - tp) / period_d
    ecc = mean.copy()
    for _ in range(50):
        ecc -= (ecc - e * np.sin(ecc) - mean) / (1 - e * np.cos(ecc))
    nu = 2 * np.arctan2(np.sqrt(1 + e) * np.sin(ecc / 2), np.sqrt(1 - e) * np.cos(ecc / 2))
    return k * (np.cos(nu + omega_rad) + e * np.cos(omega_rad))


def test_kepler_term_is_evaluated_at_bjd_tdb():
    """Defect 6: t_periastron is BJD_TDB; the Kepler velocity matches a closed-form orbit at astropy's BJD_TDB."""
    from astropy.time import Time

    orbit = {"period": 11.2, "k_planet": 47.0, "eccentricity": 0.35, "omega": 40.0, "t_periastron": 61465.3}
    plan = plan_campaign(CampaignSpec.model_validate({
        "target": {"name": "Proxima Cen b", "orbit": orbit}, "observer": {"kind": "ground", "telescope": "SKA1-Mid"},
        "observation": {"start": "2027-03-01T00:00:00", "nights": 2, "time_step": 1800.0, "channels": 64}}))
    mjd = np.concatenate([b.mjd for b in plan.blocks])
    t = Time(mjd, format="mjd", scale="utc")
    site, star = _astropy_site_and_star(t)
    bjd = (t.tdb + t.light_travel_time(star, "barycentric", location=site, ephemeris="builtin")).mjd
    expect = _kepler_v(bjd, 11.2, 47e3, 0.35, math.radians(40.0), 61465.3)
    got = np.concatenate([b.v_orbit for b in plan.blocks])
    assert np.max(np.abs(got - expect)) < 0.01, f"Kepler velocity off by {np.max(np.abs(got - expect)):.3g} m/s"


def test_explicit_coordinates_keep_proper_motion_parallax_and_rv():
    """Defect 6: explicit ra/dec with proper motion: v_bc matches astropy's propagated star to 1 mm/s."""
    from astropy.time import Time

    plan = plan_campaign(_ground_spec())
    mjd = np.concatenate([b.mjd for b in plan.blocks])
    t = Time(mjd, format="mjd", scale="utc")
    site, star = _astropy_site_and_star(t)
    from astropy.coordinates import SkyCoord

    # the star's own velocity belongs to the source terms: the correction is for its position only
    # (astropy adds 0.08 m/s for a coordinate that still carries its velocity)
    where = SkyCoord(star.ra, star.dec, distance=star.distance)
    expect = where.radial_velocity_correction("barycentric", obstime=t, location=site).to_value("m/s")
    got = np.concatenate([b.v_bary for b in plan.blocks])
    assert np.max(np.abs(got - expect)) < 1e-3
    # the observing windows use the same propagated star: identical to the catalogue target's
    cat = plan_campaign(CampaignSpec.model_validate({
        "target": {"name": "Proxima Cen b", "orbit": "none"}, "observer": {"kind": "ground", "telescope": "SKA1-Mid"},
        "observation": {"start": "2027-03-01T00:00:00", "nights": 2, "time_step": 1800.0, "channels": 64}}))
    np.testing.assert_allclose([b.start_mjd for b in plan.blocks], [b.start_mjd for b in cat.blocks], atol=0.5 / 86400)


def test_catalogue_target_with_explicit_coordinates_keeps_its_proper_motion():
    """Issue 25 item 6: a catalogue name with explicit ra/dec keeps the catalogue's proper motion and RV.

    Reference: astropy's barycentric correction toward Proxima propagated from J2000 with its
    proper motion (the catalogue values); before the fix the star was held at its J2000
    position and v_bc was off by 5.5 m/s in March 2027.
    """
    import astropy.units as u
    from astropy.coordinates import SkyCoord
    from astropy.time import Time

    spec = CampaignSpec.model_validate({
        "target": {"name": "Proxima Cen b", "ra": PROXIMA["ra"], "dec": PROXIMA["dec"], "orbit": "none"},
        "observer": {"kind": "ground", "telescope": "SKA1-Mid"},
        "observation": {"start": "2027-03-01T00:00:00", "nights": 2, "time_step": 1800.0, "channels": 64}})
    plan = plan_campaign(spec)
    t = Time(np.concatenate([b.mjd for b in plan.blocks]), format="mjd", scale="utc")
    site, star = _astropy_site_and_star(t)
    where = SkyCoord(star.ra, star.dec, distance=star.distance)
    expect = where.radial_velocity_correction("barycentric", obstime=t, location=site).to_value("m/s")
    got = np.concatenate([b.v_bary for b in plan.blocks])
    assert np.max(np.abs(got - expect)) < 0.05, f"v_bc off by {np.max(np.abs(got - expect)):.3g} m/s"
    # the star held at J2000 is measurably wrong, so the comparison above can fail
    still = SkyCoord(PROXIMA["ra"] * u.deg, PROXIMA["dec"] * u.deg, distance=star.distance)
    frozen = still.radial_velocity_correction("barycentric", obstime=t, location=site).to_value("m/s")
    assert np.max(np.abs(frozen - expect)) > 1.0


def test_proper_motion_without_coordinates_is_refused():
    from mission.campaign.spec import SpecError, parse_spec

    with pytest.raises(SpecError, match="target.pm_ra_cosdec: needs explicit 'ra' and 'dec'"):
        parse_spec({"target": {"name": "Proxima Cen b", "pm_ra_cosdec": 1.0, "pm_dec": 1.0}})


# --- Moon parallax and per-sample geometry (defects 3 and 4), reference: astropy topocentric AltAz ---
TWO_TX = [(8.0, -20.0, 1.0), (-41.0, 75.0, 2.0)]  # lat, lon [deg], power


def _moon_elevation_deg(lat_deg, lon_deg, times):
    """Elevation of the Moon's centre from a site on a spherical Earth (R = 6371 km), astropy directly.

    Topocentric: astropy's apparent Moon seen from the site (``get_body`` with the site's
    location), in topocentric ITRS, measured against the spherical Earth's vertical (the
    geocentric radius, as in the model; AltAz would use the WGS84 geodetic vertical).
    """
    import astropy.units as u
    from astropy.coordinates import ITRS, EarthLocation, get_body, solar_system_ephemeris

    la, lo = math.radians(lat_deg), math.radians(lon_deg)
    up = np.array([math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)])
    site = EarthLocation.from_geocentric(*(6371e3 * up), unit=u.m)
    with solar_system_ephemeris.set("builtin"):
        moon = get_body("moon", times, location=site)
    d = moon.transform_to(ITRS(obstime=times, location=site)).cartesian.xyz.to_value(u.m).T
    return np.degrees(np.arcsin((d / np.linalg.norm(d, axis=1, keepdims=True)) @ up))


def test_moon_elevation_reference_agrees_with_altaz_on_the_equator():
    """The reference itself: at a site on the equator (geodetic = geocentric vertical) it is astropy's AltAz."""
    import astropy.units as u
    from astropy.coordinates import AltAz, EarthLocation, get_body, solar_system_ephemeris
    from astropy.time import Time

    t = Time("2027-01-15T00:00:00", scale="utc") + np.linspace(0, 1, 7) * u.day
    site = EarthLocation.from_geocentric(6371e3, 0.0, 0.0, unit=u.m)
    with solar_system_ephemeris.set("builtin"):
        alt = get_body("moon", t, location=site).transform_to(AltAz(obstime=t, location=site, pressure=0)).alt.deg
    np.testing.assert_allclose(_moon_elevation_deg(0.0, 0.0, t), alt, atol=2e-3)


def _moon_plan(tmp_path, model="horizon", hours=14.0):
    path = tmp_path / "two.csv"
    path.write_text("lat,lon,power\n" + "".join(f"{a},{o},{p}\n" for a, o, p in TWO_TX))
    return plan_campaign(CampaignSpec.model_validate({
        "target": {"orbit": "none"}, "transmitters": {"catalog": "csv", "csv_path": str(path)},
        "emission": {"model": model}, "observer": {"kind": "moon"},
        "observation": {"start": "2027-01-15T00:00:00", "nights": 1, "block_duration": hours, "time_step": 144.0,
                        "channels": 200}}))


def test_moon_row_power_matches_astropy_topocentric(tmp_path):
    """Defects 3 and 4: each row's in-beam power (two transmitters, noise-free) within 0.05 of a row of astropy's.

    Reference: the fraction of each 144-s bin during which the Moon's topocentric elevation
    from each site (astropy, above) lies in the 2.9° box beam, at the emission time (the row's
    time minus the Earth–Moon light-time, from astropy's distance), weighted by the powers.
    """
    from astropy.coordinates import get_body, solar_system_ephemeris
    from astropy.time import Time

    from mission.campaign.blocks import block_payload
    from workers.blocks import block_signal

    plan = _moon_plan(tmp_path)
    b = plan.blocks[0]
    rows = np.nansum(block_signal(block_payload(plan, b))[:b.n_time], axis=1)
    start = Time(plan.spec.observation.start, scale="utc")
    fine = b.t0 + np.arange(0.0, b.n_time * plan.time_step + 60.0, 60.0)  # astropy every 60 s, linear in between
    tf = start + fine / 86400.0 * u.day
    with solar_system_ephemeris.set("builtin"):
        light = get_body("moon", tf).distance.to_value("m") / 299792458.0
    sub = b.t0 + (np.arange(b.n_time * 144) + 0.5)  # 1-s sub-samples of every bin
    expect = np.zeros(b.n_time)
    for lat, lon, p in TWO_TX:
        el = _moon_elevation_deg(lat, lon, tf - light * u.s)
        inside = (np.interp(sub, fine, el) >= 0.0) & (np.interp(sub, fine, el) <= 2.9)
        expect += p * inside.reshape(b.n_time, 144).mean(axis=1)
    assert expect.max() > 0.9 and np.count_nonzero(expect) >= 10  # both transmitters cross the beam
    err = np.abs(rows - expect) / max(p for *_, p in TWO_TX)
    print(f"largest row error {err.max():.4f} of a row")
    assert err.max() <= 0.05, f"row power off astropy by up to {err.max():.2f} of a row (rows {np.flatnonzero(err > 0.05)})"


def test_per_row_normal_equations_match_explicit_per_row_design_matrices():
    """Defect 4, inversion: the Moon's normal equations follow the geometry row by row.

    Reference: the explicit design matrix of every row, each from a kernel built exactly for
    that row's (θ, φ, ψ, Moon distance); interpolation between 1-h nodes stays within 5e-3.
    The old 3-h segments are far off (one kernel per segment)."""
    from workers.emission import at_distance
    from workers.geometry import Planet
    from workers.grids import TimeGrid
    from workers.inversion import response_kernel
    from workers.inversion.kernels import design_matrix
    from workers.varying_geometry import varying_normal_equations

    plan = plan_campaign(CampaignSpec.model_validate({
        "target": {"orbit": "none"}, "observer": {"kind": "moon"},
        "observation": {"start": "2027-01-15T00:00:00", "nights": 1, "block_duration": 4.0, "time_step": 300.0,
                        "channels": 100}}))
    b, lmax = plan.blocks[0], 4
    rows = np.random.default_rng(0).normal(size=(b.n_time, plan.rest.n))
    rho = plan.planet.radius / b.distance_m
    H, r = 0.0, 0.0
    for i in range(b.n_time):
        k = response_kernel(lmax, Planet(plan.planet.radius, plan.planet.period, b.tilt[i], b.azimuth[i]),
                            at_distance(plan.model, rho[i]), plan.rest, phase0=b.psi[i] - plan.planet.omega * b.time_s[i])
        A = design_matrix(k, TimeGrid(b.time_s[i] - plan.time_step / 2, plan.time_step, 1))
        H, r = H + A.T @ A, r + A.T @ rows[i]
    ne = varying_normal_equations(rows, b.time_s, plan.time_step, lmax, plan.model, plan.rest, b.psi, b.tilt,
                                  b.azimuth, rho, plan.planet.radius, plan.planet.period, 1.0)
    assert np.abs(ne.H - H).max() <= 5e-3 * np.abs(H).max()
    assert np.abs(ne.rhs - r).max() <= 1e-2 * np.abs(r).max()


def test_delta_model_is_refused_for_a_moon_observer():
    from mission.campaign.planner import PlanError

    with pytest.raises(PlanError, match="'delta' is the distant-observer limit"):
        plan_campaign(CampaignSpec.model_validate({
            "target": {"orbit": "none"}, "emission": {"model": "delta"}, "observer": {"kind": "moon"},
            "observation": {"nights": 1, "block_duration": 1.0, "time_step": 600.0, "channels": 64}}))


# --- drift inside a time bin (defect 2) -------------------------------------------------------------
def _tone_width(client, tmp_path, orbit):
    """rms width [channels] of a single equatorial tone in the Doppler-corrected stack (power-weighted)."""
    path = tmp_path / "one.csv"
    path.write_text("lat,lon,power\n0.0,0.0,1.0\n")
    plan = plan_campaign(CampaignSpec.model_validate({
        "target": {"name": "Proxima Cen b", "orbit": orbit}, "transmitters": {"catalog": "csv", "csv_path": str(path)},
        "observer": {"kind": "ground", "telescope": "SKA1-Mid"},
        "observation": {"start": "2027-03-01T00:00:00", "nights": 2, "time_step": 144.0, "channels": 400, "f0": 1.42}}))
    store = str(tmp_path / f"{orbit}.zarr")
    run_blocks(plan, store, client)
    stack_store(plan, store, client)
    p = np.nan_to_num(xr.open_zarr(store, group="stack", consolidated=False)["folded_power"].values)
    tot = p.sum(axis=1)
    lit = tot > 0.2 * tot.max()
    j = np.arange(p.shape[1])
    mean = (p[lit] @ j) / tot[lit]
    return float(np.mean(np.sqrt((p[lit] @ j ** 2) / tot[lit] - mean ** 2))), plan


def test_single_tone_stack_is_as_narrow_as_without_an_orbit(client, tmp_path):
    """Defect 2: with Proxima b's orbit (13.6 channels of drift per 144-s bin) the corrected tone is no wider
    than the same campaign with no orbit, within 1 channel rms (it was 14-15 channels wide)."""
    with_orbit, plan = _tone_width(client, tmp_path, "catalog")
    without, _ = _tone_width(client, tmp_path, "none")
    assert without < 5
    assert abs(with_orbit - without) <= 1.0, f"tone {with_orbit:.1f} channels rms wide, {without:.1f} without orbit"


def test_planner_reports_the_in_bin_drift_and_names_a_time_step():
    """Defect 2, planner: the ground example drifts by > 1 channel per 144-s bin; the warning names a time step.

    Closed-form bound: |dv/dt| ≤ K_p·2π/P (Proxima b, circular, K_p = 47 km/s at P = 11.184 d)
    + 183 m/s·Ω⊕ (diurnal) + 29.8 km/s·2π/yr (annual), over c·Δu per channel."""
    from mission.campaign.planner import describe
    from mission.campaign.spec import example_spec

    plan = plan_campaign(example_spec("ground"))
    bound = (47.2e3 * 2 * np.pi / (11.18427 * 86400) + 183 * 7.292e-5 + 29.8e3 * 2 * np.pi / 3.156e7) * 144.0
    bound /= 299792458.0 * plan.rest.step
    assert 5.0 < plan.max_bin_drift_channels <= bound
    text = "\n".join(describe(plan))
    ok = 144.0 / plan.max_bin_drift_channels
    assert "warning: observation.time_step" in text
    named = float(text.split("time_step <= ")[1].split(" s")[0])
    assert 0.9 * ok <= named <= ok
    assert "receding positive" in text and "v_total" not in text


def test_moon_link_budget_uses_each_blocks_distance():
    """Also: the Moon's noise σ ∝ d² per block, d the Earth–Moon distance from astropy (not a fixed 384,400 km)."""
    from astropy.coordinates import get_body, solar_system_ephemeris
    from astropy.time import Time

    plan = plan_campaign(CampaignSpec.model_validate({
        "target": {"orbit": "none"}, "transmitters": {"min_population": 3_000_000},
        "observer": {"kind": "moon", "sefd": 10.0},
        "noise": {"kind": "link_budget", "eirp_per_person": 1e5},
        "observation": {"start": "2027-01-26T00:00:00", "nights": 3, "block_duration": 24.0, "time_step": 1800.0,
                        "channels": 64}}))
    with solar_system_ephemeris.set("builtin"):
        d = np.array([get_body("moon", Time(b.mjd, format="mjd", scale="utc")).distance.to_value("m").mean()
                      for b in plan.blocks])
    sigma = np.array([b.noise_sigma for b in plan.blocks])
    assert np.ptp(d) / d.mean() > 0.01
    np.testing.assert_allclose(sigma / d ** 2, sigma[0] / d[0] ** 2, rtol=2e-3)


def test_interpolated_smooth_terms_match_per_sample_astropy():
    """Planning speed: v_bc and light-time splined from 20-min nodes stay within 1 mm/s and 1 ms of astropy per sample."""
    from astropy.time import Time

    plan = plan_campaign(_ground_spec(nights=3, time_step=60.0))
    mjd = np.concatenate([b.mjd for b in plan.blocks])
    t = Time(mjd, format="mjd", scale="utc")
    site, star = _astropy_site_and_star(t)
    from astropy.coordinates import SkyCoord

    where = SkyCoord(star.ra, star.dec, distance=star.distance)
    v = where.radial_velocity_correction("barycentric", obstime=t, location=site).to_value("m/s")
    tau = t.light_travel_time(where, "barycentric", location=site, ephemeris="builtin").to_value("s")
    assert np.max(np.abs(np.concatenate([b.v_bary for b in plan.blocks]) - v)) <= 1e-3
    assert np.max(np.abs(np.concatenate([b.light_time_s for b in plan.blocks]) - tau)) <= 1e-3


def test_plan_prints_the_second_order_source_terms_when_they_exceed_a_tenth_of_a_channel():
    """Also: transverse Doppler + gravitational redshift, closed form −(GM/c²)(2/r − 1/2a), edge-on."""
    from mission.campaign.planner import describe

    orbit = {"period": 11.2, "k_planet": 47.0, "eccentricity": 0.35, "omega": 40.0, "t_periastron": 61465.6}
    spec = CampaignSpec.model_validate({
        "target": {"name": "Proxima Cen b", "orbit": orbit}, "observer": {"kind": "ground", "telescope": "SKA1-Mid"},
        "observation": {"start": "2027-03-01T00:00:00", "nights": 2, "time_step": 600.0, "channels": 400}})
    plan = plan_campaign(spec)
    bjd = np.concatenate([b.bjd_tdb for b in plan.blocks])
    P, e, c = 11.2 * 86400, 0.35, 299792458.0
    a = 47e3 * P * math.sqrt(1 - e * e) / (2 * math.pi)
    gm = (2 * math.pi / P) ** 2 * a ** 3
    mean = 2 * np.pi * (bjd - 61465.6) / 11.2
    ecc = mean.copy()
    for _ in range(50):
        ecc -= (ecc - e * np.sin(ecc) - mean) / (1 - e * np.cos(ecc))
    delta = -(gm / c ** 2) * (2 / (a * (1 - e * np.cos(ecc))) - 0.5 / a)
    assert np.ptp(delta) > 1e-8
    assert plan.second_order_range == pytest.approx(np.ptp(delta), rel=1e-6)
    assert any("gravitational redshift" in line and "not corrected" in line for line in describe(plan))


def test_stored_v_bary_is_receding_positive_like_the_other_velocities():
    """Outside reference: astropy's ``radial_velocity_correction`` (positive when the observer
    approaches the target). The store holds every velocity receding positive, so ``v_bary`` is
    its negative (before: stored with astropy's sign under a "receding positive" label)."""
    import astropy.units as u
    from astropy.coordinates import SkyCoord, solar_system_ephemeris
    from astropy.time import Time

    from mission.campaign.planner import plan_campaign
    from mission.campaign.spec import example_spec
    from mission.campaign.store import template_dataset
    from mission.catalogs import get_telescope

    spec = example_spec("ground")
    spec = spec.model_copy(update={"observation": spec.observation.model_copy(update={"nights": 1})})
    plan = plan_campaign(spec)
    ds = template_dataset(plan)
    b = plan.blocks[0]
    t = Time(b.mjd[::40], format="mjd", scale="utc")
    star = SkyCoord(plan.ra_deg * u.deg, plan.dec_deg * u.deg)
    with solar_system_ephemeris.set("builtin"):
        v = star.radial_velocity_correction("barycentric", obstime=t,
                                            location=get_telescope(spec.observer.telescope).location).to_value("m/s")
    stored = ds["v_bary"].values[0, : b.n_time][::40]
    assert "receding positive" in ds["v_bary"].attrs["long_name"]
    assert np.min(np.abs(v)) > 1e3  # a sign error would be off by 2|v| > 2 km/s
    np.testing.assert_allclose(stored, -v, atol=20.0)  # catalogue vs propagated position: < 20 m/s
