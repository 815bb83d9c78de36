"""Planning speed, issue 13: the fast paths agree with astropy evaluated directly.

* window edges from the closed-form search + Newton refinement vs brentq on astropy's own
  AltAz altitude (computed here, not with the project's functions), ≤ 0.01 s;
* TDB − TT splined vs ``Time.tdb``, and the plan's BJD_TDB at 0.5-s samples vs astropy.
The timings are in benchmarks/bench_plan.py, not here.
"""
from __future__ import annotations

import astropy.units as u
import numpy as np
import pytest
from astropy.coordinates import AltAz, EarthLocation, SkyCoord, get_body, solar_system_ephemeris
from astropy.time import Time
from scipy.optimize import brentq

from mission.campaign.ephemeris import configure_offline, observing_windows, tdb_minus_tt

SITE = EarthLocation.from_geodetic(21.4111 * u.deg, -30.7211 * u.deg, 1050 * u.m)  # SKA1-Mid (catalogue)
STAR = SkyCoord(217.42894 * u.deg, -62.67949 * u.deg, pm_ra_cosdec=-3781.741 * u.mas / u.yr,
                pm_dec=769.465 * u.mas / u.yr, obstime=Time("J2000.0", scale="tdb"))  # Proxima
START = Time("2027-03-01T00:00:00", scale="utc")


def _alt_star(t_s):
    t = START + t_s * u.s
    c = STAR.apply_space_motion(new_obstime=t)
    return SkyCoord(c.ra, c.dec).transform_to(AltAz(obstime=t, location=SITE)).alt.deg


def _alt_sun(t_s):
    t = START + t_s * u.s
    with solar_system_ephemeris.set("builtin"):
        return get_body("sun", t, location=SITE).transform_to(AltAz(obstime=t, location=SITE)).alt.deg


def _reference_edge(f, level, guess_s):
    return brentq(lambda t: f(t) - level, guess_s - 120.0, guess_s + 120.0, xtol=1e-4)


def _inner_edges(wins):
    return [t for a, b in wins for t in (a, b) if 1.0 < t % 86400.0 < 86399.0]


@pytest.mark.parametrize("sun", [None, -18.0])
def test_window_edges_match_brentq_on_astropy_altaz(sun):
    """Edges within 0.01 s of brentq on astropy's AltAz (old 5-min linear interpolation: 0.13-0.44 s off, a Sun edge 24.8 s)."""
    configure_offline()
    wins = observing_windows(SITE, STAR, START, 3, 15.0, sun_max_alt_deg=sun, seconds=True)
    edges = _inner_edges(wins)
    assert len(edges) >= 4
    for t in edges:
        star_margin = abs(_alt_star(t) - 15.0)
        sun_margin = abs(_alt_sun(t) - sun) if sun is not None else np.inf
        if star_margin <= sun_margin:
            ref = _reference_edge(_alt_star, 15.0, t)
        else:
            ref = _reference_edge(_alt_sun, sun, t)
        assert abs(t - ref) <= 0.01, (t, ref)


def test_window_seconds_and_times_agree_and_analytic_matches_sampled_astropy():
    wins = observing_windows(SITE, STAR, START, 2, 15.0, seconds=True)
    times = observing_windows(SITE, STAR, START, 2, 15.0)
    base = observing_windows(SITE, STAR, START, 2, 15.0, seconds=True, analytic=False)
    assert len(times) == len(wins) == len(base)
    np.testing.assert_allclose([[(a - START).sec, (b - START).sec] for a, b in times], wins, atol=1e-4)
    np.testing.assert_allclose(wins, base, atol=1e-3)


def test_tdb_minus_tt_spline_matches_astropy_time_tdb():
    t = START + np.linspace(0, 200, 5001) * u.day
    tdb = t.tdb
    ref = ((tdb.jd1 - t.tt.jd1) + (tdb.jd2 - t.tt.jd2)) * 86400.0
    assert np.ptp(ref) > 1e-4  # the annual 1.7-ms term is there
    np.testing.assert_allclose(tdb_minus_tt(t), ref, atol=1e-9)


def test_fine_time_step_plan_keeps_bjd_tdb_and_light_time():
    """0.5-s samples (the admission case is 0.1 s): BJD_TDB and v_bc per sample against astropy directly."""
    from mission.campaign.planner import plan_campaign
    from mission.campaign.spec import CampaignSpec

    spec = CampaignSpec.model_validate({
        "target": {"ra": 217.42894, "dec": -62.67949, "pm_ra_cosdec": -3781.741, "pm_dec": 769.465,
                   "orbit": "none"},
        "observer": {"kind": "ground", "telescope": "SKA1-Mid"},
        "observation": {"start": "2027-09-20T00:00:00", "nights": 1, "time_step": 0.5, "channels": 16}})
    plan = plan_campaign(spec)
    mjd = np.concatenate([b.mjd for b in plan.blocks])
    pick = np.linspace(0, mjd.size - 1, 40).astype(int)
    t = Time(mjd[pick], format="mjd", scale="utc")
    c = STAR.apply_space_motion(new_obstime=t)
    where = SkyCoord(c.ra, c.dec)
    tau = t.light_travel_time(where, "barycentric", location=SITE, ephemeris="builtin").to_value("s")
    with solar_system_ephemeris.set("builtin"):
        v = where.radial_velocity_correction("barycentric", obstime=t, location=SITE).to_value("m/s")
    bjd = (t.tdb + tau * u.s).mjd
    assert np.max(np.abs(np.concatenate([b.bjd_tdb for b in plan.blocks])[pick] - bjd)) * 86400 <= 1e-6
    assert np.max(np.abs(np.concatenate([b.light_time_s for b in plan.blocks])[pick] - tau)) <= 1e-3
    assert np.max(np.abs(np.concatenate([b.v_bary for b in plan.blocks])[pick] - v)) <= 1e-3


def test_year_long_plan_smooth_terms_match_per_sample_astropy():
    """365 nights (the benchmark's length), 3000 random samples: v_bc ≤ 1 mm/s, light-time ≤ 1 ms of astropy.

    Measured 0.061 mm/s and 4e-8 s (dec −5°); splining v_bc on the same 3-h nodes without
    the closed-form rotation terms would be off by ≈ (5/384) h⁴ (183 m/s) Ω⁴ ≈ 0.9 m/s.
    """
    from mission.campaign.planner import plan_campaign
    from mission.campaign.spec import CampaignSpec

    dec = -5.0
    spec = CampaignSpec.model_validate({
        "target": {"ra": 217.42894, "dec": dec, "pm_ra_cosdec": -3781.741, "pm_dec": 769.465, "orbit": "none"},
        "observer": {"kind": "ground", "telescope": "SKA1-Mid"},
        "observation": {"start": "2027-06-01T00:00:00", "nights": 365, "time_step": 144.0, "channels": 16}})
    plan = plan_campaign(spec)
    mjd = np.concatenate([b.mjd for b in plan.blocks])
    pick = np.random.default_rng(1).choice(mjd.size, 3000, replace=False)
    t = Time(mjd[pick], format="mjd", scale="utc")
    star = SkyCoord(217.42894 * u.deg, dec * u.deg, pm_ra_cosdec=STAR.pm_ra_cosdec, pm_dec=STAR.pm_dec,
                    obstime=STAR.obstime)
    c = star.apply_space_motion(new_obstime=t)
    where = SkyCoord(c.ra, c.dec)
    with solar_system_ephemeris.set("builtin"):
        v = where.radial_velocity_correction("barycentric", obstime=t, location=SITE).to_value("m/s")
    tau = t.light_travel_time(where, "barycentric", location=SITE, ephemeris="builtin").to_value("s")
    cat = lambda k: np.concatenate([getattr(b, k) for b in plan.blocks])[pick]  # noqa: E731
    assert np.max(np.abs(cat("v_bary") - v)) <= 1e-3
    assert np.max(np.abs(cat("light_time_s") - tau)) <= 1e-3
