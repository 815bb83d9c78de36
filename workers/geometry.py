"""Rotating-planet geometry: positions, velocities and line-of-sight Doppler offsets.

Conventions (paper Section 2, Eqs. 1–4):

* planet-centred Cartesian frame; the observer lies far along **+x**;
* the rotation axis has polar angle θ (``tilt``) and azimuth φ (``azimuth``):
  axis = (sin θ cos φ, sin θ sin φ, cos θ);
* a transmitter at latitude α, longitude δ (radians, east positive) has rotation phase
  ψ = Ω t + δ; t = 0 is when the prime meridian is the sub-observer meridian (for θ = φ = 0);
* the fractional frequency offset is u = Δf/f0 = v_los/c, positive for an approaching
  (blueshifted) source.

All functions take floats in SI units and radians and broadcast over numpy arrays.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: speed of light in vacuum [m s^-1] (exact, SI)
C_LIGHT = 299_792_458.0
#: Earth's mean radius [m] (IUGG mean radius R1, 6371.0088 km; the paper uses 6371 km)
EARTH_RADIUS = 6_371_000.0
#: Earth's sidereal rotation period [s] (IERS: 86164.0905 s)
SIDEREAL_DAY = 86_164.0905


def axis_rotation_matrix(tilt, azimuth):
    """Rotation matrix taking body-frame vectors r′ (axis along z) to the observer frame.

    Parameters
    ----------
    tilt, azimuth : float
        Polar angle θ and azimuth φ of the rotation axis [rad].

    Returns
    -------
    ndarray, shape (3, 3)
        M = R_z(φ) R_y(θ), so that r₀ = M r′ reproduces paper Eq. 1 exactly.
    """
    ct, st, cp, sp = np.cos(tilt), np.sin(tilt), np.cos(azimuth), np.sin(azimuth)
    return np.array([[ct * cp, -sp, st * cp], [ct * sp, cp, st * sp], [-st, 0.0, ct]])


def surface_position(lat, lon, phase, tilt=0.0, azimuth=0.0):
    """Unit position vector r/R of a surface point at rotation phase ``phase`` (paper Eq. 1).

    Parameters
    ----------
    lat, lon : array_like
        Latitude α and longitude δ [rad].
    phase : array_like
        Rotation angle Ω t [rad]; the point's phase is ψ = Ω t + δ.
    tilt, azimuth : float
        Axis orientation θ, φ [rad].

    Returns
    -------
    ndarray, shape (3, ...)
        (x, y, z)/R in the observer frame.
    """
    lat, psi = np.broadcast_arrays(np.asarray(lat, float), np.asarray(phase, float) + lon)
    body = np.stack([np.cos(lat) * np.cos(psi), np.cos(lat) * np.sin(psi), np.sin(lat)])
    return np.tensordot(axis_rotation_matrix(tilt, azimuth), body, axes=1)


def surface_velocity(lat, lon, phase, tilt=0.0, azimuth=0.0):
    """Velocity v/(Ω R) of a surface point (paper Eq. 2), dimensionless, shape (3, ...)."""
    lat, psi = np.broadcast_arrays(np.asarray(lat, float), np.asarray(phase, float) + lon)
    body = np.stack([-np.cos(lat) * np.sin(psi), np.cos(lat) * np.cos(psi), np.zeros_like(lat)])
    return np.tensordot(axis_rotation_matrix(tilt, azimuth), body, axes=1)


def los_coordinate(lat, lon, phase, tilt=0.0, azimuth=0.0):
    """ξ = x/R, the line-of-sight coordinate in planet radii (x component of paper Eq. 1).

    For an infinitely distant observer, ξ ≥ 0 means the observer is above the transmitter's
    local horizon, at elevation asin ξ; at a finite distance use :func:`elevation_sine`.
    """
    return surface_position(lat, lon, phase, tilt, azimuth)[0]


def elevation_sine(xi, distance_ratio):
    """Sine of the observer's elevation seen from a transmitter, for an observer at finite distance.

    Parameters
    ----------
    xi : array_like
        ξ = x/R of the transmitter (:func:`los_coordinate`), the observer along +x.
    distance_ratio : float
        ρ = R/D, planet radius over the centre-to-observer distance (0: infinitely far;
        1/60.3 for Earth seen from the Moon).

    Returns
    -------
    ndarray
        sin e = (ξ − ρ)/√(1 − 2ρξ + ρ²), dimensionless.

    Notes
    -----
    The observer sits at D x̂; from the transmitter at R r̂ the observer's direction is
    (D x̂ − R r̂)/|D x̂ − R r̂|, and sin e is its component along the local vertical r̂:
    (D ξ − R)/√(D² − 2DRξ + R²). The map is increasing in ξ and takes [−1, 1] onto itself;
    the horizon (e = 0) lies at ξ = ρ, so for the Moon every elevation is lower than asin ξ
    by about 0.95° (topocentric parallax). For ρ → 0 it is the README's sin e = ξ.
    """
    xi = np.asarray(xi, float)
    return (xi - distance_ratio) / np.sqrt(1.0 - 2.0 * distance_ratio * xi + distance_ratio ** 2)


def los_for_elevation(sine, distance_ratio):
    """Inverse of :func:`elevation_sine`: the ξ at which the observer is at elevation asin(``sine``).

    ξ = sin(e + asin(ρ cos e)) with e = asin(sine): the geocentric angle between the
    transmitter and the observer is the zenith distance minus the parallax asin(ρ cos e).
    """
    e = np.arcsin(np.clip(np.asarray(sine, float), -1.0, 1.0))
    return np.sin(e + np.arcsin(distance_ratio * np.cos(e)))


def fractional_offset(lat, lon, phase, tilt, azimuth, doppler_span):
    """Fractional frequency offset u = v_los/c (paper Eqs. 3–4).

    Parameters
    ----------
    doppler_span : float
        B/f0 = R Ω / c, the largest possible offset (dimensionless).

    Returns
    -------
    ndarray
        u, positive for approaching (blueshifted) sources.
    """
    return doppler_span * surface_velocity(lat, lon, phase, tilt, azimuth)[0]


def doppler_span(radius, period):
    """B/f0 = R Ω / c for radius [m] and sidereal period [s] (paper Appendix A)."""
    return radius * (2.0 * np.pi / period) / C_LIGHT


def sub_observer_latitude(tilt, azimuth):
    """Latitude of the sub-observer point, asin(sin θ cos φ) [rad]."""
    return np.arcsin(np.sin(tilt) * np.cos(azimuth))


def geometry_segments(tilt, azimuth, phase_offset, distance_ratio, tol: float = 1e-4) -> list:
    """Runs of samples over which the viewing geometry may be held fixed, within ``tol``.

    Parameters
    ----------
    tilt, azimuth, phase_offset, distance_ratio : ndarray, shape (n,)
        θ, φ [rad], ψ − Ω t [rad] (the part of the rotation angle a fixed planet cannot
        follow) and ρ = R/D per sample.
    tol : float
        Largest spread [rad] of each of the four within a run (ρ counts as an angle: the
        horizon moves by Δρ rad of elevation).

    Returns
    -------
    list of (slice, tuple)
        Consecutive runs covering 0..n, each with the middle of its range of (θ, φ, ψ − Ω t,
        ρ), the values to hold it at. Held there, every angle
        is within tol/2 of its sample value, so a surface point is within 2·tol of its true
        direction: with tol = 1e-4 rad, a beam entry is off by at most 2.7 s of Earth's
        rotation (0.02 of a 144-s bin). Samples whose own step exceeds ``tol`` (Earth from
        the Moon: φ moves 3.8e-4 rad per 144 s) get a run each: per-sample geometry.
    """
    cols = np.stack([np.asarray(a, float) for a in (tilt, azimuth, phase_offset, distance_ratio)])
    n = cols.shape[1]
    out, i = [], 0
    while i < n:
        lo = hi = cols[:, i]
        j = i + 1
        while j < n:
            lo2, hi2 = np.minimum(lo, cols[:, j]), np.maximum(hi, cols[:, j])
            if np.any(hi2 - lo2 > tol):
                break
            lo, hi, j = lo2, hi2, j + 1
        out.append((slice(i, j), tuple(float(v) for v in 0.5 * (lo + hi))))
        i = j
    return out


def rotation_phase(t, period, phase0=0.0):
    """Rotation angle Ω t + ψ₀ [rad] at times ``t`` [s] for a sidereal ``period`` [s]."""
    return 2.0 * np.pi * np.asarray(t, float) / period + phase0


@dataclass(frozen=True)
class Track:
    """Analytic track of surface points in (ξ, u) as the planet turns.

    For every point, ξ(χ) = A cos χ + C and u(χ)/(R Ω/c) = −A sin χ, where
    χ = Ω t + δ + β. ``A`` ≥ 0, ``beta`` and ``C`` depend on latitude and axis only
    (derived from paper Eqs. 1 and 4: dξ/dψ = v_los / (Ω R)).
    """

    amplitude: np.ndarray  # A, dimensionless
    beta: np.ndarray  # β [rad]
    offset: np.ndarray  # C, dimensionless


def track(lat, tilt=0.0, azimuth=0.0) -> Track:
    """Track parameters (A, β, C) for latitudes ``lat`` [rad] and axis (θ, φ) [rad].

    Notes
    -----
    Expanding the x row of paper Eq. 1 with ψ = Ω t + δ:
    ξ = cos α (cos θ cos φ cos ψ − sin φ sin ψ) + sin θ cos φ sin α
      = A cos(ψ + β) + C with A = cos α √(cos²θ cos²φ + sin²φ),
      β = atan2(sin φ, cos θ cos φ), C = sin θ cos φ sin α.
    """
    lat = np.asarray(lat, float)
    c1 = np.cos(tilt) * np.cos(azimuth)
    c2 = np.sin(azimuth)
    amp = np.cos(lat) * np.hypot(c1, c2)
    beta = np.full_like(lat, np.arctan2(c2, c1))
    offset = np.sin(tilt) * np.cos(azimuth) * np.sin(lat)
    return Track(amp, beta, offset)


@dataclass(frozen=True)
class Planet:
    """A rigidly rotating spherical planet and its axis as seen by the observer.

    Attributes are SI floats and radians. ``phase0`` is the rotation angle at t = 0
    (zero by the time-origin convention; campaigns use it for blocks that do not start at
    the origin).
    """

    radius: float = EARTH_RADIUS
    period: float = SIDEREAL_DAY
    tilt: float = 0.0
    azimuth: float = 0.0

    def __post_init__(self):
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"radius: must be a positive length in m, got {self.radius!r}")
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"period: must be a positive time in s, got {self.period!r}")
        if not (np.isfinite(self.tilt) and 0.0 <= self.tilt <= np.pi + 1e-12):
            raise ValueError(f"tilt: must be within [0, 180] deg, got {np.degrees(self.tilt)!r} deg")
        if not np.isfinite(self.azimuth):
            raise ValueError(f"azimuth: must be a finite angle, got {self.azimuth!r}")

    @property
    def omega(self) -> float:
        """Angular rotation rate Ω [rad s⁻¹]."""
        return 2.0 * np.pi / self.period

    @property
    def doppler_span(self) -> float:
        """B/f0 = R Ω / c (dimensionless)."""
        return doppler_span(self.radius, self.period)
