"""Tests for mission.campaign.ephemeris against astropy computed differently, closed forms and known ranges."""

import numpy as np
import pytest
from astropy import units as u
from astropy.coordinates import (
    GCRS,
    ITRS,
    CartesianRepresentation,
    EarthLocation,
    GeocentricTrueEcliptic,
    SkyCoord,
    get_body,
)
from astropy.time import Time
from astropy.utils import iers
from astropy.utils import data as astropy_data
from astropy.utils.exceptions import AstropyWarning

from mission.campaign import ephemeris as E
from mission.campaign.ephemeris.frame import _wrap_pi

E.configure_offline()

SKA = EarthLocation.from_geodetic(21.41 * u.deg, -30.72 * u.deg, 1050 * u.m)
GBT = EarthLocation.from_geodetic(-79.8398 * u.deg, 38.4331 * u.deg, 824 * u.m)
PROXIMA = SkyCoord(217.42894 * u.deg, -62.67949 * u.deg)
T_DEC26 = Time("2026-12-01T00:00:00", scale="utc")


def _unit(a):
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _moon_gcrs_m(t):
    """Moon geocentric position from astropy's get_body (apparent, GCRS), metres, (N,3)."""
    m = get_body("moon", t, ephemeris="builtin")
    return m.cartesian.xyz.to_value(u.m).T


def _itrs_axis_in_gcrs(t, axis):
    """ITRS unit axis expressed in GCRS axes via astropy's ITRS->GCRS transform."""
    xyz = np.zeros((3, t.size))
    xyz[axis] = 1.0
    c = SkyCoord(CartesianRepresentation(xyz * u.km), frame=ITRS(obstime=t))
    g = c.transform_to(GCRS(obstime=t)).cartesian.xyz.to_value(u.km).T
    return _unit(g)


# ------------------------------------------------------------------------------ offline
def test_configure_offline_sets_flags():
    E.configure_offline()
    assert iers.conf.auto_download is False
    assert iers.conf.auto_max_age is None
    assert iers.conf.iers_degraded_accuracy == "warn"


@pytest.mark.filterwarnings("ignore:ERFA function:erfa.ErfaWarning")
def test_far_future_is_offline_and_warns_not_fails():
    t = Time("2040-03-01") + np.arange(3) * u.day
    with astropy_data.conf.set_temp("allow_internet", False):
        with pytest.warns(AstropyWarning, match="beyond the bundled IERS table"):
            mv = E.moon_view_of_earth(t)
    assert np.all(np.isfinite(mv.theta_rad)) and np.all(np.isfinite(mv.psi_rad))


# -------------------------------------------------------------------------- moon frame
def test_frame_vectors_match_get_body():
    t = T_DEC26 + np.linspace(0, 27, 7) * u.day
    mv = E.moon_view_of_earth(t)
    r = _moon_gcrs_m(t)
    np.testing.assert_allclose(mv.x_hat, _unit(r), atol=2e-5)  # light time / aberration < 2e-5
    dt = 600.0
    rp, rm = _moon_gcrs_m(t + dt * u.s), _moon_gcrs_m(t - dt * u.s)
    z_test = _unit(np.cross(r, rp - rm))
    np.testing.assert_allclose(mv.z_hat, z_test, atol=1e-4)
    np.testing.assert_allclose(mv.y_hat, np.cross(mv.z_hat, mv.x_hat), atol=1e-12)
    # the spin axis: ITRS pole in GCRS (differs from the CIP by polar motion, ~1.5e-6 rad)
    pole = _itrs_axis_in_gcrs(t, 2)
    np.testing.assert_allclose(mv.pole, pole, atol=1e-5)
    theta_test = np.arccos(np.einsum("ij,ij->i", pole, z_test))
    phi_test = np.arctan2(np.einsum("ij,ij->i", pole, np.cross(z_test, _unit(r))), np.einsum("ij,ij->i", pole, _unit(r)))
    np.testing.assert_allclose(mv.theta_rad, theta_test, atol=1e-4)
    np.testing.assert_allclose(_wrap_pi(mv.phi_rad - phi_test), 0, atol=2e-4)
    # the axis components reproduce (sinθcosφ, sinθsinφ, cosθ)
    comp = np.stack([np.einsum("ij,ij->i", mv.pole, a) for a in (mv.x_hat, mv.y_hat, mv.z_hat)], axis=-1)
    st, ct = np.sin(mv.theta_rad), np.cos(mv.theta_rad)
    np.testing.assert_allclose(comp, np.stack([st * np.cos(mv.phi_rad), st * np.sin(mv.phi_rad), ct], -1), atol=1e-12)


def test_theta_december_2026():
    mv = E.moon_view_of_earth(T_DEC26 + np.linspace(0, 30, 8) * u.day)
    assert np.degrees(mv.theta_rad).mean() == pytest.approx(27.7, abs=0.3)


def test_theta_range_over_nodal_cycle():
    # 60 samples over one 18.6-yr nodal cycle, inside the IERS table's span
    t = Time("2008-01-01") + np.linspace(0, 18.6 * 365.25, 60) * u.day
    th = np.degrees(E.moon_view_of_earth(t).theta_rad)
    assert th.min() == pytest.approx(18.3, abs=0.5)
    assert th.max() == pytest.approx(28.6, abs=0.5)


def test_rotation_phase_greenwich_and_sub_observer_point():
    t = T_DEC26 + np.linspace(0, 20, 9) * u.day + 3.7 * u.h
    mv = E.moon_view_of_earth(t)
    # Greenwich from astropy's ITRS->GCRS transform equals R(θ,φ)(cosψ, sinψ, 0) (paper Eq. 1)
    g = _itrs_axis_in_gcrs(t, 0)
    g_frame = np.stack([np.einsum("ij,ij->i", g, a) for a in (mv.x_hat, mv.y_hat, mv.z_hat)], axis=-1)
    th, ph, psi = mv.theta_rad, mv.phi_rad, mv.psi_rad
    R_e = np.stack(
        [np.cos(th) * np.cos(ph) * np.cos(psi) - np.sin(ph) * np.sin(psi),
         np.cos(th) * np.sin(ph) * np.cos(psi) + np.cos(ph) * np.sin(psi),
         -np.sin(th) * np.cos(psi)], axis=-1)
    np.testing.assert_allclose(g_frame, R_e, atol=1e-5)
    # sub-Moon longitude from astropy (Moon in ITRS) vs atan2(-sinφ, cosθ cosφ) - ψ
    m_itrs = get_body("moon", t, ephemeris="builtin").transform_to(ITRS(obstime=t))
    lon_test = np.arctan2(m_itrs.cartesian.y.value, m_itrs.cartesian.x.value)
    lon_formula = np.arctan2(-np.sin(ph), np.cos(th) * np.cos(ph)) - psi
    np.testing.assert_allclose(_wrap_pi(lon_formula - lon_test), 0, atol=1e-4)
    np.testing.assert_allclose(_wrap_pi(mv.sub_observer_lon_rad - lon_test), 0, atol=1e-4)


def test_sub_observer_latitude_vs_pole_separation():
    t = T_DEC26 + np.linspace(0, 27.3, 12) * u.day
    mv = E.moon_view_of_earth(t)
    pole = SkyCoord(CartesianRepresentation(_itrs_axis_in_gcrs(t, 2).T * u.one), frame=GCRS(obstime=t))
    moon = get_body("moon", t, ephemeris="builtin")
    sep = SkyCoord(pole.spherical.lon, pole.spherical.lat, frame=GCRS(obstime=t)).separation(
        SkyCoord(moon.ra, moon.dec, frame=GCRS(obstime=t)))
    lat_test = np.pi / 2 - sep.to_value(u.rad)
    np.testing.assert_allclose(np.arcsin(np.sin(mv.theta_rad) * np.cos(mv.phi_rad)), lat_test, atol=5e-5)
    np.testing.assert_allclose(mv.sub_observer_lat_rad, lat_test, atol=5e-5)
    # the Moon's declination swing is ±(23.4 ± 5.1) deg: ~27.7 deg in this month
    assert 26.5 < np.degrees(np.abs(lat_test)).max() < 28.7


def test_apparent_period_and_rates():
    # hourly over one sidereal month
    t = T_DEC26 + np.arange(0, E.SIDEREAL_MONTH_S, 3600.0) * u.s
    mv = E.moon_view_of_earth(t)
    lon = np.unwrap(mv.sub_observer_lon_rad)
    mean_rate = (lon[-1] - lon[0]) / (t[-1] - t[0]).to_value(u.s)
    assert mean_rate < 0  # the sub-Moon point moves west
    assert 2 * np.pi / abs(mean_rate) / 3600 == pytest.approx(24.84, abs=0.05)
    # instantaneous values swing with the Moon's orbital rate (±13 % of 1/27.3 d)
    ap = mv.apparent_period_s / 3600
    assert 24.5 < ap.min() < 24.84 < ap.max() < 25.3
    # dψ/dt is the sidereal rate: the frame's rotation lives in φ
    assert np.all(np.abs(mv.spin_period_s / 3600 - 23.9345) < 0.005)
    # φ decreases, once per sidereal month on average
    assert np.all(mv.phi_rate_rad_s < 0)
    phi = np.unwrap(mv.phi_rad)
    assert (phi[-1] - phi[0]) / (2 * np.pi) == pytest.approx(-1.0, abs=0.01)
    pr = mv.phi_rate_rad_s * E.SIDEREAL_MONTH_S / (2 * np.pi)
    assert -1.2 < pr.min() < -1.05 and -0.95 < pr.max() < -0.8  # rate varies by about ±13 %


def test_radial_velocity_range_and_derivative():
    t = T_DEC26 + np.linspace(0, 27.3, 60) * u.day
    mv = E.moon_view_of_earth(t)
    assert np.all(np.abs(mv.radial_velocity_ms) < 80.0)
    assert mv.radial_velocity_ms.max() > 50 and mv.radial_velocity_ms.min() < -50
    # independent: d|r|/dt from astropy get_body distances at t ± 60 s
    ts = t[::12]
    dt = 60.0
    d_p = np.linalg.norm(_moon_gcrs_m(ts + dt * u.s), axis=1)
    d_m = np.linalg.norm(_moon_gcrs_m(ts - dt * u.s), axis=1)
    np.testing.assert_allclose(mv.radial_velocity_ms[::12], (d_p - d_m) / (2 * dt), atol=0.5)
    # get_body gives the Moon at t - |r|/c relative to the Earth at t: the Earth's 30 km/s
    # barycentric motion over the 1.3 s light time shifts that distance by up to ~40 km
    np.testing.assert_allclose(mv.distance_m[::12], np.linalg.norm(_moon_gcrs_m(ts), axis=1), rtol=1.5e-4)
    assert 356e6 < mv.distance_m.min() and mv.distance_m.max() < 407e6


def test_paper_approximation_matches_at_t0_and_has_paper_rates():
    t0 = T_DEC26
    t = t0 + np.arange(0, 27.3 * 24) * u.h
    pa = E.paper_moon_approximation(t, t0)
    eph = E.moon_view_of_earth(t)
    assert pa.source == "paper"
    np.testing.assert_allclose(np.degrees(pa.theta_rad), 23.4)
    assert _wrap_pi(pa.phi_rad[0] - eph.phi_rad[0]) == pytest.approx(0, abs=1e-12)
    assert _wrap_pi(pa.psi_rad[0] - eph.psi_rad[0]) == pytest.approx(0, abs=1e-12)
    assert np.all(np.diff(np.unwrap(pa.phi_rad)) < 0)
    lon = np.unwrap(pa.sub_observer_lon_rad)
    mean_p = 2 * np.pi / abs((lon[-1] - lon[0]) / (t[-1] - t[0]).to_value(u.s)) / 3600
    assert mean_p == pytest.approx(24.84, abs=0.05)
    dlat = np.degrees(np.abs(pa.sub_observer_lat_rad - eph.sub_observer_lat_rad))
    assert 3.0 < dlat.max() < 8.0  # the approximation is off by several degrees


def test_interpolated_view_matches_direct():
    rng = np.random.default_rng(0)
    t = T_DEC26 + np.sort(rng.uniform(0, 3, 40)) * u.day
    mi = E.moon_view_interpolated(t, node_step_s=1800)
    md = E.moon_view_of_earth(t)
    for k in ("theta_rad", "phi_rad", "psi_rad"):
        np.testing.assert_allclose(_wrap_pi(getattr(mi, k) - getattr(md, k)), 0, atol=1e-9)
    np.testing.assert_allclose(mi.radial_velocity_ms, md.radial_velocity_ms, atol=1e-5)
    np.testing.assert_allclose(mi.apparent_period_s, md.apparent_period_s, rtol=1e-7)
    np.testing.assert_allclose(mi.sub_observer_lat_rad, md.sub_observer_lat_rad, atol=3e-6)
    np.testing.assert_allclose(_wrap_pi(mi.sub_observer_lon_rad - md.sub_observer_lon_rad), 0, atol=3e-6)


def test_shapes_scalar_and_2d():
    mv = E.moon_view_of_earth(T_DEC26)
    assert np.shape(mv.theta_rad) == () and mv.x_hat.shape == (3,)
    mv2 = E.moon_view_of_earth(T_DEC26 + np.arange(6).reshape(2, 3) * u.h)
    assert mv2.psi_rad.shape == (2, 3) and mv2.pole.shape == (2, 3, 3)


# ------------------------------------------------------------------ ground visibility
def test_never_rises_closed_form_vs_sampled_altitude():
    t = Time("2026-12-13") + np.linspace(0, 1, 145) * u.day
    # Proxima at GBT: 90 - |38.43 + 62.68| = -11.1 deg
    alt = E.target_altitude(GBT, PROXIMA, t)
    assert alt.max() == pytest.approx(float(E.max_altitude_deg(38.4331, -62.67949)), abs=0.3)
    assert E.never_rises(38.4331, -62.67949, 6.0)
    assert E.observing_windows(GBT, PROXIMA, Time("2026-12-13"), 2, 6.0) == []
    # Proxima at SKA-Mid culminates at 58.0 deg
    alt = E.target_altitude(SKA, PROXIMA, t)
    assert alt.max() == pytest.approx(float(E.max_altitude_deg(-30.72, -62.67949)), abs=0.3)
    assert not E.never_rises(-30.72 * u.deg, -62.67949 * u.deg, 15 * u.deg)
    np.testing.assert_array_equal(E.never_rises([0, 0], [89, 10], 15), [True, False])


def test_observing_windows_closed_form_duration_and_edges():
    start = Time("2026-12-13T00:00:00")
    nights, h_min = 3, 15.0
    wins = E.observing_windows(SKA, PROXIMA, start, nights, h_min, step_s=600)
    # time above h_min per sidereal day: 2 H0 with cos H0 = (sin h - sin lat sin dec)/(cos lat cos dec)
    lat, dec = np.radians(-30.72), np.radians(-62.67949)
    cos_h0 = (np.sin(np.radians(h_min)) - np.sin(lat) * np.sin(dec)) / (np.cos(lat) * np.cos(dec))
    up_h = 2 * np.arccos(cos_h0) / (2 * np.pi) * 23.9345
    total = sum((b - a).to_value(u.h) for a, b in wins)
    # 3 solar days hold 3 * 24/23.9345 sidereal days
    assert total == pytest.approx(up_h * nights * 24 / 23.9345, abs=0.25)
    inner = [a for a, _ in wins if (a - start).to_value(u.s) % 86400 > 1] + [
        b for _, b in wins if (b - start).to_value(u.s) % 86400 > 1]
    alt = E.target_altitude(SKA, PROXIMA, Time(inner))
    np.testing.assert_allclose(alt, h_min, atol=0.05)  # edges placed by interpolation
    for a, b in wins:
        assert b > a
    # with astronomical night required, windows shrink and the Sun is low inside them
    dark = E.observing_windows(SKA, PROXIMA, start, nights, h_min, sun_max_alt_deg=-18.0, step_s=600)
    assert 0 < sum((b - a).to_value(u.h) for a, b in dark) < total
    mids = Time([a + (b - a) / 2 for a, b in dark])
    assert np.all(E.sun_altitude(SKA, mids) < -18.0)


def test_proper_motion_propagation():
    barnard = SkyCoord(269.45208 * u.deg, 4.69336 * u.deg, pm_ra_cosdec=-801.551 * u.mas / u.yr,
                       pm_dec=10362.394 * u.mas / u.yr, obstime=Time("J2000"))
    epoch = Time("J2026.0")
    moved = E.propagate_target(barnard, epoch)
    ddec = (moved.dec - barnard.dec).to_value(u.arcsec)
    assert ddec == pytest.approx(10.362394 * 26, rel=1e-3)
    assert not moved.data.differentials and moved.obstime is None
    # no pm -> unchanged; and the obstime-less pm case assumes J2000
    assert E.propagate_target(PROXIMA, epoch).separation(PROXIMA).to_value(u.arcsec) < 1e-9
    no_epoch = SkyCoord(269.45208 * u.deg, 4.69336 * u.deg, pm_ra_cosdec=-801.551 * u.mas / u.yr,
                        pm_dec=10362.394 * u.mas / u.yr)
    assert E.propagate_target(no_epoch, epoch).separation(moved).to_value(u.arcsec) < 1e-6


# ------------------------------------------------------------------------ barycentric
def test_barycentric_correction_annual_range_and_sign():
    t = Time("2026-01-01") + np.linspace(0, 365.25, 49) * u.day
    v = E.barycentric_velocity(SKA, PROXIMA, t)
    assert v.shape == t.shape
    assert np.all(np.abs(v) < 30e3)
    # closed form: orbital speed 29.78 km/s times cos(ecliptic latitude), plus ≲0.5 km/s of
    # eccentricity and diurnal terms
    beta = PROXIMA.transform_to(GeocentricTrueEcliptic(obstime=t[0])).lat
    amp = 29.78e3 * np.cos(beta)
    assert 0.5 * (v.max() - v.min()) == pytest.approx(amp.to_value(u.one), abs=600)
    # sign: v_bc = +(observer velocity).(unit vector to target): positive when approaching
    from astropy.coordinates import get_body_barycentric_posvel
    _, ve = get_body_barycentric_posvel("earth", t)
    n = PROXIMA.cartesian.xyz.value
    v_geo = (ve.xyz.to_value(u.m / u.s).T @ n)
    np.testing.assert_allclose(v, v_geo, atol=600)


def test_barycentric_correction_diurnal_term():
    t = Time("2026-06-01") + np.linspace(0, 1, 49) * u.day
    v = E.barycentric_velocity(SKA, PROXIMA, t)
    # least-squares: slow annual part (quadratic) + a sinusoid at the sidereal rate
    ts = (t - t[0]).to_value(u.s)
    w = E.OMEGA_EARTH_RAD_S
    A = np.stack([np.ones_like(ts), ts, ts**2, np.cos(w * ts), np.sin(w * ts)], axis=1)
    coef, *_ = np.linalg.lstsq(A, v, rcond=None)
    fitted_amp = np.hypot(coef[3], coef[4])
    # closed form: Ω⊕ ρ cos(dec), ρ = distance of the site from the rotation axis
    x, y, _ = SKA.geocentric
    rho = np.hypot(x, y).to_value(u.m)
    amp = E.OMEGA_EARTH_RAD_S * rho * np.cos(np.radians(-62.67949))
    assert amp == pytest.approx(183, abs=3)  # facts.md: 183 m/s at SKA-Mid for Proxima
    assert fitted_amp == pytest.approx(amp, abs=2)
    assert np.abs(v - A @ coef).max() < 1.0  # nothing else at the m/s level within a day


# ------------------------------------------------------------------------- bad input
def test_bad_inputs_name_the_field():
    with pytest.raises(ValueError, match="times="):
        E.moon_view_of_earth("2026-12-01")
    with pytest.raises(ValueError, match="rate_step_s"):
        E.moon_view_of_earth(T_DEC26, rate_step_s=0)
    with pytest.raises(ValueError, match="nights"):
        E.observing_windows(SKA, PROXIMA, T_DEC26, 0, 15.0)
    with pytest.raises(ValueError, match="min_elevation_deg"):
        E.observing_windows(SKA, PROXIMA, T_DEC26, 1, 95.0)
    with pytest.raises(ValueError, match="sun_max_alt_deg"):
        E.observing_windows(SKA, PROXIMA, T_DEC26, 1, 15.0, sun_max_alt_deg=100.0)
    with pytest.raises(ValueError, match="step_s"):
        E.observing_windows(SKA, PROXIMA, T_DEC26, 1, 15.0, step_s=1.0)
    with pytest.raises(ValueError, match="site_lat_deg"):
        E.never_rises(120.0, 0.0, 10.0)
    with pytest.raises(ValueError, match="t0"):
        E.paper_moon_approximation(T_DEC26, T_DEC26 + [0, 1] * u.day)
