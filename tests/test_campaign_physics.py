"""Campaign physics checked against references outside the project (issue 13).

Every reference here is computed directly: spherical harmonics with scipy, light-time and
time scales with astropy ``Time``, topocentric elevations with astropy ``AltAz``.
"""
import math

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


def _ground_spec(orbit="none", nights=2, **target):
    t = {"ra": PROXIMA["ra"], "dec": PROXIMA["dec"], "pm_ra_cosdec": PROXIMA["pm_ra_cosdec"],
         "pm_dec": PROXIMA["pm_dec"], "parallax": PROXIMA["parallax"], "radial_velocity": PROXIMA["rv"]}
    t.update(target)
    return CampaignSpec.model_validate({
        "target": {**t, "orbit": orbit, "planet": {"phase_at_start": 40.0}},
        "observer": {"kind": "ground", "telescope": "SKA1-Mid"},
        "observation": {"start": "2027-03-01T00:00:00", "nights": nights, "time_step": 1800.0, "channels": 64}})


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


def test_proper_motion_without_coordinates_is_refused():
    from mission.campaign.spec import SpecError, parse_spec

    with pytest.raises(SpecError, match="target.pm_ra_cosdec: needs explicit 'ra' and 'dec'"):
        parse_spec({"target": {"name": "Proxima Cen b", "pm_ra_cosdec": 1.0, "pm_dec": 1.0}})
