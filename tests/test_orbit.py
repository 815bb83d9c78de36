"""Tests for workers.orbit against closed forms, brute-force roots and an ODE integration."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from workers import orbit

DAY = 86400.0
M_SUN = 1.988409870698051e30  # kg, IAU 2015 nominal GM_sun / G (astropy.constants.M_sun)
M_EARTH = 5.972167867791379e24  # kg (astropy.constants.M_earth)
M_JUP = 1.8981245973360505e27  # kg (astropy.constants.M_jup)


@pytest.mark.parametrize("e", [0.0, 0.1, 0.5, 0.9, 0.99, 0.999999])
def test_solve_kepler_matches_brentq(e):
    rng = np.random.default_rng(0)
    M = rng.uniform(-20.0, 20.0, 200)
    E = orbit.solve_kepler(M, e)
    # brute force: bracket E in [M - 1, M + 1] (|E - M| <= e < 1)
    ref = np.array([brentq(lambda x, m=m: x - e * np.sin(x) - m, m - 1.0, m + 1.0, xtol=1e-15) for m in M])
    np.testing.assert_allclose(E, ref, atol=1e-12, rtol=0)
    np.testing.assert_allclose(E - e * np.sin(E), M, atol=1e-12, rtol=0)


def test_solve_kepler_shapes_and_edges():
    assert orbit.solve_kepler(np.zeros((3, 4)), 0.3).shape == (3, 4)
    np.testing.assert_allclose(orbit.solve_kepler([0.0, np.pi, 2 * np.pi], 0.7), [0.0, np.pi, 2 * np.pi], atol=1e-14)
    with pytest.raises(ValueError, match="e="):
        orbit.solve_kepler(1.0, 1.0)
    with pytest.raises(ValueError, match="e="):
        orbit.solve_kepler(1.0, -0.1)


def test_circular_orbit_closed_form():
    P, K, w, tp, gamma = 3.3 * DAY, 47e3, 0.4, 1234.0, -22.2e3
    t = np.linspace(-5 * P, 5 * P, 1001)
    v = orbit.kepler_radial_velocity(t, P, K, 0.0, w, tp, gamma)
    np.testing.assert_allclose(v, gamma + K * np.cos(2 * np.pi * (t - tp) / P + w), atol=1e-8)


@pytest.mark.parametrize("e,omega", [(0.3, 1.1), (0.8, -2.0)])
def test_eccentric_orbit_vs_ode_integration(e, omega):
    """Integrate the two-body problem in the orbital plane and project: v_r = d/dt[r sin(ν+ω) sin i]."""
    P = 10.0 * DAY
    m_tot = 0.12 * M_SUN
    mu = orbit.G_SI * m_tot
    a = (mu * P**2 / (4 * np.pi**2)) ** (1 / 3)
    sin_i = 0.8
    # start at periastron on +X (orbital plane), velocity along +Y
    rp = a * (1 - e)
    vp = np.sqrt(mu * (1 + e) / (a * (1 - e)))

    def rhs(_t, s):
        x, y, vx, vy = s
        r3 = (x * x + y * y) ** 1.5
        return [vx, vy, -mu * x / r3, -mu * y / r3]

    t = np.linspace(0.0, 1.3 * P, 67)
    sol = solve_ivp(rhs, (0, t[-1]), [rp, 0.0, 0.0, vp], t_eval=t, rtol=1e-11, atol=[1e-10 * a, 1e-10 * a, 1e-10 * vp, 1e-10 * vp], method="DOP853")
    x, y, vx, vy = sol.y
    # line of sight away from observer: z = r sin(ν + ω) sin i, with ν measured from +X
    vz = (vx * np.sin(omega) + vy * np.cos(omega)) * sin_i
    # semi-amplitude of the relative orbit (what z above describes)
    K = 2 * np.pi * a * sin_i / (P * np.sqrt(1 - e * e))
    v = orbit.kepler_radial_velocity(t, P, K, e, omega, 0.0)
    np.testing.assert_allclose(v, vz, atol=1e-6 * K)


def test_k_from_masses_known_values():
    yr = 365.25636 * DAY
    assert orbit.k_from_masses(M_EARTH, M_SUN, yr) == pytest.approx(0.0894, abs=0.0005)
    assert orbit.k_from_masses(M_JUP, M_SUN, 4332.59 * DAY, e=0.0489) == pytest.approx(12.5, abs=0.1)
    # facts.md: Proxima b, m sin i = 1.17 M_earth, P = 11.18427 d, M* = 0.120 M_sun -> 1.38 m/s
    k = orbit.k_from_masses(1.17 * M_EARTH, 0.120 * M_SUN, 11.18427 * DAY)
    assert k == pytest.approx(1.38, abs=0.01)
    # the planet's own line-of-sight speed ~ 47 km/s for Proxima b (facts.md)
    kp = orbit.k_planet_from_star(k, 0.120 * M_SUN, 1.17 * M_EARTH)
    assert kp == pytest.approx(47e3, rel=0.03)
    # e and sin i scalings
    assert orbit.k_from_masses(M_EARTH, M_SUN, yr, e=0.6, sin_i=0.5) == pytest.approx(
        orbit.k_from_masses(M_EARTH, M_SUN, yr) * 0.5 / 0.8
    )


def test_k_planet_momentum_balance():
    # circular orbit: M* v* = Mp vp with v from the relative orbit split by mass
    m_s, m_p, P = 0.5 * M_SUN, 10 * M_EARTH, 20 * DAY
    ks = orbit.k_from_masses(m_p, m_s, P)
    a = (orbit.G_SI * (m_s + m_p) * P**2 / (4 * np.pi**2)) ** (1 / 3)
    v_rel = 2 * np.pi * a / P
    assert ks + orbit.k_planet_from_star(ks, m_s, m_p) == pytest.approx(v_rel, rel=1e-12)


def test_doppler_factor_and_frequency_conventions():
    b1, b2 = 1e-4, -3e-5
    assert orbit.doppler_factor() == 1.0
    assert orbit.doppler_factor(b1, b2) == pytest.approx((1 + b1) * (1 + b2), rel=1e-15)
    np.testing.assert_allclose(orbit.doppler_factor([b1, b2], b2), [(1 + b1) * (1 + b2), (1 + b2) ** 2])
    # receding source: observed below rest frequency, emitted above observed
    f0 = 1.42e9
    f_obs = orbit.frequency_observed(f0, 30e3)
    assert f_obs < f0
    assert orbit.frequency_emitted(f_obs, 30e3) == pytest.approx(f0, rel=1e-15)
    assert orbit.frequency_emitted(1e9, orbit.C_M_S * 1e-6) == pytest.approx(1e9 + 1e3, rel=1e-15)
    with pytest.raises(ValueError, match="betas\\[1\\]"):
        orbit.doppler_factor(0.1, 1.0)
    with pytest.raises(ValueError, match="v_r="):
        orbit.frequency_emitted(1e9, 3e8)


def test_bad_inputs_name_the_field():
    with pytest.raises(ValueError, match="period_s"):
        orbit.kepler_radial_velocity(0.0, 0.0, 1.0, 0.1, 0.0, 0.0)
    with pytest.raises(ValueError, match="k_ms"):
        orbit.kepler_radial_velocity(0.0, 1.0, -1.0, 0.1, 0.0, 0.0)
    with pytest.raises(ValueError, match="sin_i"):
        orbit.k_from_masses(1.0, 1.0, 1.0, sin_i=1.5)
    with pytest.raises(ValueError, match="m_planet_kg"):
        orbit.k_planet_from_star(1.0, 1.0, 0.0)
