"""Geometry against the paper's equations written out by hand (paper Eqs. 1–4)."""
import numpy as np
import pytest

from workers.geometry import (C_LIGHT, EARTH_RADIUS, SIDEREAL_DAY, Planet, axis_rotation_matrix,
                              doppler_span, fractional_offset, los_coordinate, sub_observer_latitude,
                              surface_position, surface_velocity, track)

rng = np.random.default_rng(0)
LAT = np.arcsin(rng.uniform(-1, 1, 50))
LON = rng.uniform(-np.pi, np.pi, 50)


def paper_eq1(lat, lon, theta, phi):
    """Paper Eq. 1 typed in component by component."""
    ca, sa, cd, sd = np.cos(lat), np.sin(lat), np.cos(lon), np.sin(lon)
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    return np.array([ct * cp * ca * cd - sp * ca * sd + st * cp * sa,
                     ct * sp * ca * cd + cp * ca * sd + st * sp * sa,
                     -st * ca * cd + ct * sa])


def paper_eq4(lat, psi, theta, phi):
    """Paper Eq. 4: v_los / (Ω R)."""
    return -np.cos(lat) * (np.cos(theta) * np.cos(phi) * np.sin(psi) + np.sin(phi) * np.cos(psi))


@pytest.mark.parametrize("theta,phi", [(0, 0), (0.5, 0), (0.3, 1.1), (2.0, -0.7)])
def test_position_matches_paper_eq1(theta, phi):
    for phase in (0.0, 1.3):
        got = surface_position(LAT, LON, phase, theta, phi)
        np.testing.assert_allclose(got, paper_eq1(LAT, LON + phase, theta, phi), atol=1e-14)


@pytest.mark.parametrize("theta,phi", [(0, 0), (0.5, 0.2), (1.2, 2.5)])
def test_velocity_is_time_derivative_and_matches_eq4(theta, phi):
    h = 1e-6
    num = (surface_position(LAT, LON, h, theta, phi) - surface_position(LAT, LON, -h, theta, phi)) / (2 * h)
    np.testing.assert_allclose(surface_velocity(LAT, LON, 0.0, theta, phi), num, atol=1e-8)
    np.testing.assert_allclose(surface_velocity(LAT, LON, 0.0, theta, phi)[0], paper_eq4(LAT, LON, theta, phi), atol=1e-14)


def test_rotation_matrix_is_proper_rotation_and_axis():
    m = axis_rotation_matrix(0.7, 1.9)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(m) == pytest.approx(1.0)
    np.testing.assert_allclose(m @ [0, 0, 1], [np.sin(0.7) * np.cos(1.9), np.sin(0.7) * np.sin(1.9), np.cos(0.7)])


def test_track_reproduces_xi_and_offset():
    theta, phi = 0.6, 0.4
    tr = track(LAT, theta, phi)
    psi = np.linspace(0, 2 * np.pi, 7)[:, None]
    xi = los_coordinate(LAT, LON, psi, theta, phi)
    chi = psi + LON + tr.beta
    np.testing.assert_allclose(xi, tr.amplitude * np.cos(chi) + tr.offset, atol=1e-14)
    b = 1.5e-6
    np.testing.assert_allclose(fractional_offset(LAT, LON, psi, theta, phi, b), -b * tr.amplitude * np.sin(chi), atol=1e-20)


def test_earth_doppler_span_and_sub_observer_latitude():
    b = doppler_span(EARTH_RADIUS, SIDEREAL_DAY)
    assert b == pytest.approx(6.371e6 * 2 * np.pi / 86164.0905 / 299792458.0)
    assert 1.54e-6 < b < 1.56e-6  # ~1.55e-6 (paper: "~1.6e-6", 470 m/s equatorial speed)
    assert b * C_LIGHT == pytest.approx(464.6, abs=0.5)
    # sub-observer point is where the axis makes angle (90° − lat) with the line of sight
    for theta, phi in [(0.5, 0.0), (0.5, 2.0), (1.0, 3.0)]:
        axis = axis_rotation_matrix(theta, phi) @ [0, 0, 1]
        assert sub_observer_latitude(theta, phi) == pytest.approx(np.pi / 2 - np.arccos(axis[0]))


def test_north_pole_points_toward_observer_for_positive_tilt():
    x = surface_position(np.pi / 2, 0.0, 0.0, np.radians(30), 0.0)
    assert x[0] == pytest.approx(0.5)  # sin 30°


@pytest.mark.parametrize("kw,field", [({"radius": -1}, "radius"), ({"period": 0}, "period"),
                                      ({"tilt": 4.0}, "tilt"), ({"azimuth": np.nan}, "azimuth")])
def test_planet_rejects_bad_values(kw, field):
    with pytest.raises(ValueError, match=field):
        Planet(**kw)
