"""Planner geometry against astropy computed directly, and its up-front errors."""
import math

import numpy as np
import pytest

from mission.campaign.planner import PlanError, describe, plan_campaign
from mission.campaign.spec import CampaignSpec, example_spec


def test_ground_barycentric_and_orbit_terms_match_astropy():
    import astropy.units as u
    from astropy.coordinates import EarthLocation, SkyCoord
    from astropy.time import Time

    plan = plan_campaign(example_spec("ground"))
    b = plan.blocks[0]
    t = Time(b.mjd[::50], format="mjd", scale="utc")
    site = EarthLocation.from_geodetic(21.4111 * u.deg, -30.7211 * u.deg, 1050 * u.m)
    # Proxima Cen at J2000 with its proper motion, propagated to each sample by astropy
    star = SkyCoord(217.42894 * u.deg, -62.67949 * u.deg, distance=1.3012 * u.pc,
                    pm_ra_cosdec=-3781.3 * u.mas / u.yr, pm_dec=769.5 * u.mas / u.yr,
                    radial_velocity=-22.2 * u.km / u.s, obstime=Time("J2000.0"))
    expect = np.array([star.apply_space_motion(new_obstime=ti).radial_velocity_correction(
        "barycentric", obstime=ti, location=site).to_value("m/s") for ti in t])
    np.testing.assert_allclose(b.v_bary[::50], expect, atol=0.1)
    # Keplerian planet velocity, rebuilt here: circular orbit, K_p = K* M*/m_p, phase 0 at BJD_TDB MJD 61000,
    # evaluated at the barycentric arrival time BJD_TDB = TDB + light-time (astropy directly)
    c = 299792458.0
    k_p = 1.38 * 0.120 / (1.17 * 5.9722e24 / 1.98841e30)  # m/s: K* M*/m_p (IAU 2015 Earth and Sun masses)
    tt = Time(b.mjd, format="mjd", scale="utc")
    bjd = (tt.tdb + tt.light_travel_time(star.apply_space_motion(new_obstime=tt), "barycentric", location=site,
                                         ephemeris="builtin")).mjd
    v_k = k_p * np.cos(2 * np.pi * (bjd - 61000.0) / 11.18427 + np.pi / 2)  # ν + ω with ω = 90°
    gamma = -22.2e3
    beta = (1 + b.v_bary / c) / ((1 + v_k / c) * (1 + gamma / c)) - 1
    np.testing.assert_allclose(b.beta, beta, rtol=0, atol=1e-9)  # 0.3 m/s (mass constants); a missing term is ~1e-4
    assert 46e3 < k_p < 48e3  # Proxima b's orbital speed, ~47 km/s (facts.md)


def test_moon_geometry_matches_astropy_directly():
    from astropy.coordinates import CartesianRepresentation, get_body
    from astropy.time import Time, TimeDelta
    import astropy.units as u

    plan = plan_campaign(example_spec("moon"))
    b = plan.blocks[1]
    i = 100
    t = Time(b.mjd[i], format="mjd", scale="utc")
    dt = TimeDelta(60, format="sec")
    moon = [get_body("moon", tt).cartesian.xyz.to_value("m") for tt in (t - dt, t, t + dt)]  # GCRS geocentric
    r = moon[1]
    v = (moon[2] - moon[0]) / 120.0
    x = r / np.linalg.norm(r)
    z = np.cross(r, v)
    z /= np.linalg.norm(z)
    # Earth's spin axis: ITRS z transformed to GCRS at t
    from astropy.coordinates import ITRS, GCRS
    pole = ITRS(CartesianRepresentation([0, 0, 1e6] * u.m), obstime=t).transform_to(GCRS(obstime=t)).cartesian.xyz.to_value("m")
    pole /= np.linalg.norm(pole)
    theta = math.degrees(math.acos(np.dot(pole, z)))
    assert math.degrees(b.tilt[i]) == pytest.approx(theta, abs=0.05)
    assert 18.0 < theta < 29.0
    # sub-observer latitude = 90° − angle(pole, Earth→Moon)
    sub = 90 - math.degrees(math.acos(np.dot(pole, x)))
    assert math.degrees(math.asin(math.sin(b.tilt[i]) * math.cos(b.azimuth[i]))) == pytest.approx(sub, abs=0.05)
    # Earth–Moon radial velocity (receding positive) from the same positions
    vr = np.dot(v, x)
    assert b.v_moon[i] == pytest.approx(vr, abs=1.0)
    assert abs(vr) < 80
    # the paper's approximation is reported beside the ephemeris
    assert b.paper_tilt is not None and np.allclose(b.paper_tilt, math.radians(23.4))
    assert any("paper" in line for line in describe(plan))


def test_moon_fold_phase_repeats_on_the_lunar_day():
    plan = plan_campaign(example_spec("moon"))
    ph = np.concatenate([b.fold_phase for b in plan.blocks])
    t = np.concatenate([b.time_s for b in plan.blocks])
    rate = np.polyfit(t, ph, 1)[0]
    assert 2 * math.pi / rate / 3600 == pytest.approx(24.84, abs=0.03)


def test_never_rising_target_is_an_error_before_anything_runs():
    spec = example_spec("ground").model_copy(deep=True)
    spec.observer.telescope = "GBT"  # lat +38.4: Proxima (dec −62.7) never rises above 6°
    with pytest.raises(PlanError, match="never rises"):
        plan_campaign(spec)


def test_no_observable_time_is_an_error():
    spec = CampaignSpec.model_validate({"observer": {"kind": "distant"},
                                        "observation": {"block_duration": 0.01, "time_step": 3600}})
    with pytest.raises(PlanError, match="no observable time"):
        plan_campaign(spec)


def test_blocks_cover_phase_and_bands_hold_the_drift():
    plan = plan_campaign(example_spec("ground"))
    for b in plan.blocks:
        lo = b.freq_start
        hi = lo + plan.n_chan * plan.rest.step
        assert np.all((1 + b.beta) * plan.rest.start + b.beta >= lo - 1e-15)
        assert np.all((1 + b.beta) * plan.rest.end + b.beta <= hi + 1e-15)
    assert plan.coverage().sum() == pytest.approx(1.0)
