"""Keplerian line-of-sight velocities and Doppler-factor bookkeeping.

Pure numpy kernels: SI floats (seconds, metres per second, kilograms) and radians in, numpy
arrays out. No astropy, no I/O, no global state.

Sign conventions (stated once, used by every function here)
-----------------------------------------------------------
* ``v_r`` is a **radial velocity in the astronomical convention: positive = receding**
  (the source moves away from the observer, the line is redshifted, ``f_obs < f_emit``).
* ``beta = v_r / c`` is the corresponding redshift-like term (optical convention,
  first order in v/c, as in facts.md "Other Doppler terms").
* The project's spectral coordinate (README, "Frequency") is the opposite sign:
  ``u = Δf/f0 = v_los/c`` with **positive = approaching**. So ``u = -v_r / c`` for a
  single term.
* Several independent velocity terms (systemic velocity, Keplerian reflex, the observer's
  barycentric motion, ...) combine multiplicatively, never additively:
  ``f_emit = f_obs · Π_i (1 + β_i)`` (:func:`doppler_factor`). Adding velocities instead
  drops the cross term β₁β₂, which is ~1e-8 for a 30 km/s barycentric term against a
  30 km/s orbit, i.e. ~10 Hz at 1 GHz, far more than a Breakthrough Listen channel.

References
----------
.. [1] Murray, C. D. & Correia, A. C. M. (2010), "Keplerian Orbits and Dynamics of
   Exoplanets", in *Exoplanets*, ed. S. Seager (University of Arizona Press), section on
   radial velocity: v_r = K[cos(ν+ω) + e cos ω] and the semi-amplitude K.
.. [2] Danby, J. M. A. (1988), *Fundamentals of Celestial Mechanics*, ch. 6: the starting
   value E₀ = M + 0.85 e sgn(sin M) for Kepler's equation.
.. [3] Wright, J. T. & Eastman, J. D. (2014), PASP 126, 838, Eq. 11: Doppler factors
   compose multiplicatively.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "C_M_S",
    "G_SI",
    "solve_kepler",
    "true_anomaly",
    "kepler_radial_velocity",
    "k_planet_from_star",
    "k_from_masses",
    "doppler_factor",
    "frequency_emitted",
    "frequency_observed",
]

#: Speed of light in vacuum, m/s (exact, SI).
C_M_S = 299_792_458.0
#: Newtonian constant of gravitation, m^3 kg^-1 s^-2 (CODATA 2018, as scipy.constants.G).
G_SI = 6.674_30e-11

_TWO_PI = 2.0 * np.pi


def _check_eccentricity(e) -> np.ndarray:
    e = np.asarray(e, dtype=float)
    if not np.all(np.isfinite(e)) or np.any((e < 0.0) | (e >= 1.0)):
        raise ValueError(f"e={e!r} is out of range: eccentricity must satisfy 0 <= e < 1")
    return e


def _check_positive(name: str, value, unit: str) -> np.ndarray:
    value = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(value)) or np.any(value <= 0.0):
        raise ValueError(f"{name}={value!r} is out of range: must be finite and > 0 {unit}")
    return value


def solve_kepler(mean_anomaly_rad, e, *, tol: float = 1e-14, max_iter: int = 60) -> np.ndarray:
    """Solve Kepler's equation ``E - e sin E = M`` for the eccentric anomaly.

    Parameters
    ----------
    mean_anomaly_rad : array_like
        Mean anomaly M in radians, any real value, any shape.
    e : float or array_like
        Eccentricity, 0 <= e < 1, broadcastable against ``mean_anomaly_rad``.
    tol : float, optional
        Absolute tolerance on E in radians (default 1e-14).
    max_iter : int, optional
        Maximum number of safeguarded Newton steps (default 60; typically 3-6 are used).

    Returns
    -------
    numpy.ndarray
        Eccentric anomaly E in radians, same shape as the broadcast inputs, on the same
        branch as M (E - M is in [-e, e]).

    Raises
    ------
    ValueError
        If ``e`` is outside [0, 1) or M is not finite.

    Notes
    -----
    Vectorised, safeguarded Newton iteration. M is reduced to m ∈ [0, π] using the symmetry
    E(2π - m) = 2π - E(m); on that half-period the root is bracketed by
    ``m <= E <= min(m + e, π)`` because E - m = e sin E ∈ [0, e]. Each Newton step
    ``ΔE = -(E - e sin E - m) / (1 - e cos E)`` that would leave the bracket is replaced by
    bisection, so the iteration converges for every e < 1, including e → 1 near
    periastron where plain Newton can overshoot. Start value: Danby's
    E₀ = m + 0.85 e [2]_. Cost O(N · iterations).
    """
    e = _check_eccentricity(e)
    M = np.asarray(mean_anomaly_rad, dtype=float)
    if not np.all(np.isfinite(M)):
        raise ValueError("mean_anomaly_rad contains non-finite values: must be finite radians")
    M, e = np.broadcast_arrays(M, e)
    # Range reduction: M = 2π k + r, r ∈ [0, 2π); fold r ∈ (π, 2π) onto m = 2π - r ∈ (0, π).
    k = np.floor(M / _TWO_PI)
    r = M - _TWO_PI * k
    flip = r > np.pi
    m = np.where(flip, _TWO_PI - r, r)

    lo = m.copy()
    hi = np.minimum(m + e, np.pi)
    E = np.clip(m + 0.85 * e, lo, hi)  # Danby start, inside the bracket
    for _ in range(max_iter):
        f = E - e * np.sin(E) - m
        # shrink the bracket with the sign of f (f is increasing in E)
        lo = np.where(f < 0.0, E, lo)
        hi = np.where(f > 0.0, E, hi)
        fp = 1.0 - e * np.cos(E)
        E_new = E - f / fp
        outside = ~((E_new > lo) & (E_new < hi))
        E_new = np.where(outside, 0.5 * (lo + hi), E_new)
        step = np.abs(E_new - E)
        E = E_new
        if np.all(step <= tol):
            break
    E = np.where(flip, _TWO_PI - E, E)
    return E + _TWO_PI * k


def true_anomaly(eccentric_anomaly_rad, e) -> np.ndarray:
    """True anomaly ν from the eccentric anomaly E.

    Parameters
    ----------
    eccentric_anomaly_rad : array_like
        E in radians.
    e : float or array_like
        Eccentricity, 0 <= e < 1.

    Returns
    -------
    numpy.ndarray
        ν in radians, in (-π, π].

    Notes
    -----
    ν = 2 atan2(√(1+e) sin(E/2), √(1-e) cos(E/2)) [1]_, the half-angle form that stays
    accurate as e → 1 (no division by 1 - e cos E).
    """
    e = _check_eccentricity(e)
    E = np.asarray(eccentric_anomaly_rad, dtype=float)
    return 2.0 * np.arctan2(np.sqrt(1.0 + e) * np.sin(0.5 * E), np.sqrt(1.0 - e) * np.cos(0.5 * E))


def kepler_radial_velocity(t_s, period_s, k_ms, e, omega_rad, t_peri_s, gamma_ms=0.0) -> np.ndarray:
    """Line-of-sight velocity of a body on a Keplerian orbit.

    Parameters
    ----------
    t_s : array_like
        Times in seconds, any shape, on the same time axis as ``t_peri_s``.
    period_s : float
        Orbital period P in seconds, > 0.
    k_ms : float
        Radial-velocity semi-amplitude K in m/s, >= 0 (of the body whose velocity you want;
        for a planet use :func:`k_planet_from_star`).
    e : float
        Eccentricity, 0 <= e < 1.
    omega_rad : float
        Argument of periastron ω **of the body whose velocity is returned**, radians. The
        planet's ω is the star's ω + π (they are on opposite sides of the barycentre).
    t_peri_s : float
        Time of periastron passage, seconds.
    gamma_ms : float or array_like, optional
        Systemic velocity γ in m/s (default 0), same sign convention.

    Returns
    -------
    numpy.ndarray
        v_r in m/s, shape of ``t_s``. **Positive = receding** (astronomical convention; the
        body moves away from the observer; README's spectral coordinate is u = -v_r/c).

    Raises
    ------
    ValueError
        If P <= 0, K < 0 or e outside [0, 1).

    Notes
    -----
    v_r = γ + K [cos(ν + ω) + e cos ω] [1]_, with M = 2π (t - t_peri)/P, E from
    :func:`solve_kepler` and ν from :func:`true_anomaly`. The body's coordinate away from
    the observer is z = r sin(ν + ω) sin i and v_r = dz/dt. For e = 0, v_r = γ + K cos(M + ω).
    """
    period_s = _check_positive("period_s", period_s, "s")
    k_ms = np.asarray(k_ms, dtype=float)
    if not np.all(np.isfinite(k_ms)) or np.any(k_ms < 0.0):
        raise ValueError(f"k_ms={k_ms!r} is out of range: semi-amplitude must be finite and >= 0 m/s")
    e = _check_eccentricity(e)
    t = np.asarray(t_s, dtype=float)
    M = _TWO_PI * (t - float(t_peri_s)) / period_s
    nu = true_anomaly(solve_kepler(M, e), e)
    return gamma_ms + k_ms * (np.cos(nu + omega_rad) + e * np.cos(omega_rad))


def second_order_shift(t_s, period_s, k_ms, e, t_peri_s, sin_i: float = 1.0) -> np.ndarray:
    """Fractional frequency shift of a transmitter from its orbital speed and its star's potential.

    δ = −(v²/2 + GM/r)/c² = −(GM/c²)(2/r − 1/(2a)): the transverse (second-order) Doppler
    shift of the planet plus the gravitational redshift in the star's field, for a planet
    much lighter than its star. The relative orbit is rebuilt from the planet's
    line-of-sight semi-amplitude: a = K P √(1−e²)/(2π sin i), GM = (2π/P)² a³, r = a(1 − e cos E).

    Parameters
    ----------
    t_s, period_s, k_ms, e, t_peri_s
        As :func:`kepler_radial_velocity` (times in s, K in m/s).
    sin_i : float
        Orbit inclination's sine (1: edge-on, the smallest orbit K allows).

    Returns
    -------
    ndarray
        δ (dimensionless, negative = redshift), shape of ``t_s``. For K = 47 km/s,
        P = 11.2 d, e = 0.35 it varies by ~1.9e-8 over two days near periastron.
    """
    e = float(e)
    a = k_ms * period_s * math.sqrt(1.0 - e * e) / (_TWO_PI * sin_i)
    gm = (_TWO_PI / period_s) ** 2 * a ** 3
    E = solve_kepler(_TWO_PI * (np.asarray(t_s, float) - t_peri_s) / period_s, e)
    r = a * (1.0 - e * np.cos(E))
    return -(gm / C_M_S ** 2) * (2.0 / r - 0.5 / a)


def k_planet_from_star(k_star_ms, m_star_kg, m_planet_kg) -> np.ndarray:
    """Planet's line-of-sight semi-amplitude from the star's reflex semi-amplitude.

    Parameters
    ----------
    k_star_ms : float or array_like
        Star's reflex semi-amplitude K★ in m/s, >= 0.
    m_star_kg, m_planet_kg : float or array_like
        Masses in any one consistent unit (only the ratio enters), > 0.

    Returns
    -------
    numpy.ndarray
        K_planet = K★ · M★ / M_p in m/s (facts.md: momentum balance about the barycentre,
        M★ v★ = M_p v_p). The planet moves in antiphase: use ω_planet = ω★ + π in
        :func:`kepler_radial_velocity`. If only m sin i is known and is passed as
        ``m_planet_kg``, the result is K★ M★/(m sin i) = K_p / sin i: the planet's full orbital
        speed, i.e. the edge-on (sin i = 1) line-of-sight amplitude.
    """
    k_star_ms = np.asarray(k_star_ms, dtype=float)
    if not np.all(np.isfinite(k_star_ms)) or np.any(k_star_ms < 0.0):
        raise ValueError(f"k_star_ms={k_star_ms!r} is out of range: must be finite and >= 0 m/s")
    m_star = _check_positive("m_star_kg", m_star_kg, "kg")
    m_planet = _check_positive("m_planet_kg", m_planet_kg, "kg")
    return k_star_ms * m_star / m_planet


def k_from_masses(m_planet_kg, m_star_kg, period_s, e=0.0, sin_i=1.0) -> np.ndarray:
    """Star's reflex radial-velocity semi-amplitude from the masses and the period.

    Parameters
    ----------
    m_planet_kg : float or array_like
        Planet mass in kg, > 0.
    m_star_kg : float or array_like
        Stellar mass in kg, > 0.
    period_s : float or array_like
        Orbital period in s, > 0.
    e : float, optional
        Eccentricity, 0 <= e < 1 (default 0).
    sin_i : float, optional
        Sine of the orbital inclination, 0 <= sin i <= 1 (default 1, edge-on).

    Returns
    -------
    numpy.ndarray
        K★ in m/s.

    Notes
    -----
    K★ = (2π G / P)^{1/3} · M_p sin i / (M★ + M_p)^{2/3} / √(1 - e²) [1]_.
    Checks: Earth on the Sun gives 0.0894 m/s, Jupiter 12.5 m/s; Proxima b (m sin i =
    1.17 M⊕, P = 11.184 d, M★ = 0.120 M☉) gives 1.38 m/s (facts.md).
    """
    m_p = _check_positive("m_planet_kg", m_planet_kg, "kg")
    m_s = _check_positive("m_star_kg", m_star_kg, "kg")
    period = _check_positive("period_s", period_s, "s")
    e = _check_eccentricity(e)
    sin_i = np.asarray(sin_i, dtype=float)
    if not np.all(np.isfinite(sin_i)) or np.any((sin_i < 0.0) | (sin_i > 1.0)):
        raise ValueError(f"sin_i={sin_i!r} is out of range: must satisfy 0 <= sin_i <= 1")
    return (_TWO_PI * G_SI / period) ** (1.0 / 3.0) * m_p * sin_i / (m_s + m_p) ** (2.0 / 3.0) / np.sqrt(1.0 - e * e)


def doppler_factor(*betas) -> np.ndarray:
    """Combine velocity terms into one Doppler factor, Π_i (1 + β_i).

    Parameters
    ----------
    *betas : array_like
        Dimensionless terms β_i = v_i / c, each with |β_i| < 1, mutually broadcastable.
        Each follows the receding-positive convention of this module. With no arguments the
        factor is 1.

    Returns
    -------
    numpy.ndarray
        D = Π (1 + β_i), broadcast shape. ``f_emit = f_obs · D``.

    Notes
    -----
    Terms compose multiplicatively (facts.md, "Combine terms as (1 + β₁)(1 + β₂)"; [3]_).
    For the usual chain source → barycentre → observer:

    * source motion about its own barycentre, β_K = v_Kepler / c (receding +);
    * systemic velocity of that barycentre, β_γ = γ / c;
    * the observer's motion: astropy's barycentric correction ``v_bc`` (the amount to
      *add* to a measured RV to get the barycentric one) enters as 1 / (1 + v_bc/c), since
      1 + z_bary = (1 + z_obs)(1 + z_bc). Pass β = -v_bc/c / (1 + v_bc/c) to express it as
      a factor here, or divide by ``doppler_factor(v_bc / c)``.

    So ``f_emit = f_obs · doppler_factor(β_K, β_γ) / doppler_factor(v_bc / c)``.
    """
    out = np.ones(())
    for i, beta in enumerate(betas):
        beta = np.asarray(beta, dtype=float)
        if not np.all(np.isfinite(beta)) or np.any(np.abs(beta) >= 1.0):
            raise ValueError(f"betas[{i}]={beta!r} is out of range: each beta = v/c must satisfy |beta| < 1")
        out = out * (1.0 + beta)
    return out


def frequency_emitted(f_obs, v_r) -> np.ndarray:
    """Rest-frame (emitted) frequency from an observed frequency and a radial velocity.

    Parameters
    ----------
    f_obs : array_like
        Observed frequency in Hz (any consistent unit is carried through).
    v_r : array_like
        Total radial velocity of the source relative to the observer, m/s, **positive =
        receding** (optical convention). For several terms, use
        ``f_obs * doppler_factor(...)`` instead of summing velocities.

    Returns
    -------
    numpy.ndarray
        f_emit = f_obs · (1 + v_r / c) (facts.md). A receding source (v_r > 0) is seen
        redshifted, so f_emit > f_obs.
    """
    v_r = np.asarray(v_r, dtype=float)
    if not np.all(np.isfinite(v_r)) or np.any(np.abs(v_r) >= C_M_S):
        raise ValueError(f"v_r={v_r!r} is out of range: must be finite with |v_r| < c = {C_M_S} m/s")
    return np.asarray(f_obs, dtype=float) * (1.0 + v_r / C_M_S)


def frequency_observed(f_emit, v_r) -> np.ndarray:
    """Observed frequency of a source of rest frequency ``f_emit``; inverse of :func:`frequency_emitted`.

    Parameters
    ----------
    f_emit : array_like
        Emitted (rest-frame) frequency, Hz.
    v_r : array_like
        Radial velocity, m/s, positive = receding.

    Returns
    -------
    numpy.ndarray
        f_obs = f_emit / (1 + v_r / c), so that ``frequency_emitted(frequency_observed(f, v), v) == f``
        to rounding.
    """
    v_r = np.asarray(v_r, dtype=float)
    if not np.all(np.isfinite(v_r)) or np.any(np.abs(v_r) >= C_M_S):
        raise ValueError(f"v_r={v_r!r} is out of range: must be finite with |v_r| < c = {C_M_S} m/s")
    return np.asarray(f_emit, dtype=float) / (1.0 + v_r / C_M_S)
