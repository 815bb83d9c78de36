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
#: the Moon's orbital period relative to the stars, the sidereal month [s] (27.321662 d)
SIDEREAL_MONTH = 27.321_662 * 86400.0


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

    In a rotating frame (Earth seen from the Moon, :attr:`Planet.frame_rate`) the Doppler
    gains the frame's term: u/(RΩ/c) = −D_s sin χ + D_c cos χ + D₀ (:func:`track`), with
    ``doppler_sin`` = D_s, ``doppler_cos`` = D_c, ``doppler_offset`` = D₀; all three are None
    for a fixed frame (D_s = A, D_c = D₀ = 0). ξ(χ), i.e. visibility, is the same in both.
    """

    amplitude: np.ndarray  # A, dimensionless
    beta: np.ndarray  # β [rad]
    offset: np.ndarray  # C, dimensionless
    doppler_sin: np.ndarray | None = None  # D_s, dimensionless (None: A)
    doppler_cos: np.ndarray | None = None  # D_c, dimensionless (None: 0)
    doppler_offset: np.ndarray | None = None  # D₀, dimensionless (None: 0)

    def doppler(self, chi, b, idx=slice(None)):
        """u at track angle ``chi`` [rad] for sources ``idx`` (broadcast with ``chi``), b = RΩ/c.

        A fixed frame evaluates exactly −bA sin χ (bit-identical to the plain track).
        """
        if self.doppler_sin is None:
            return -(b * self.amplitude[idx]) * np.sin(chi)
        return (-(b * self.doppler_sin[idx]) * np.sin(chi) + (b * self.doppler_cos[idx]) * np.cos(chi)
                + b * self.doppler_offset[idx])

    def doppler_rate_bound(self, idx=slice(None)):
        """(D, γ) with u = −bD sin(χ − γ) + bD₀, so |du/dχ| = bD |cos(χ − γ)| (sub-piece bounds,
        extrema); D = A, γ = 0 for a fixed frame."""
        if self.doppler_sin is None:
            return self.amplitude[idx], 0.0
        ds, dc = self.doppler_sin[idx], self.doppler_cos[idx]
        return np.hypot(ds, dc), np.arctan2(dc, ds)


def track(lat, tilt=0.0, azimuth=0.0, frame_ratio=0.0) -> Track:
    """Track parameters (A, β, C) for latitudes ``lat`` [rad] and axis (θ, φ) [rad].

    Parameters
    ----------
    frame_ratio : float
        ε = ω_f/Ω, the observer frame's rotation rate about its z axis (the lunar orbit
        normal for Earth seen from the Moon, :attr:`Planet.frame_rate`) over the spin rate.
        0 (a fixed frame, a distant observer): the plain track, no Doppler fields.

    Notes
    -----
    Expanding the x row of paper Eq. 1 with ψ = Ω t + δ:
    ξ = cos α (cos θ cos φ cos ψ − sin φ sin ψ) + sin θ cos φ sin α
      = A cos(ψ + β) + C with A = cos α √(cos²θ cos²φ + sin²φ),
      β = atan2(sin φ, cos θ cos φ), C = sin θ cos φ sin α.

    Rotating frame (range rate to first order in R/d; README "Doppler terms"): a surface
    point r̂ moves in the frame with angular velocity w = Ω p̂ − ω_f ẑ, so
    u = (R/c) x̂·(w × r̂) = b [(ε − cos θ) r̂_y + sin θ sin φ r̂_z] (paper Eqs. 2–4 with the
    frame's term; ε = 0 gives Eq. 4, −bA sin χ). r̂_y, r̂_z are linear in (cos χ, sin χ, 1),
    which gives D_s, D_c, D₀. Neglected: terms O((R/d) ξ) ≈ 1e-3 of u (the direction from a
    surface point to the observer differs from x̂ by ≤ R/d).
    """
    lat = np.asarray(lat, float)
    c1 = np.cos(tilt) * np.cos(azimuth)
    c2 = np.sin(azimuth)
    amp = np.cos(lat) * np.hypot(c1, c2)
    beta = np.full_like(lat, np.arctan2(c2, c1))
    offset = np.sin(tilt) * np.cos(azimuth) * np.sin(lat)
    if not frame_ratio:
        return Track(amp, beta, offset)
    M = axis_rotation_matrix(tilt, azimuth)
    cb, sb = np.cos(beta), np.sin(beta)
    ca, sa = np.cos(lat), np.sin(lat)
    q = (frame_ratio - np.cos(tilt), np.sin(tilt) * np.sin(azimuth))  # u/b = q_y r_y + q_z r_z
    # r_k = a_k cos χ + b_k sin χ + c_k (ψ = χ − β in the body frame)
    dc = sum(qk * ca * (M[k, 0] * cb - M[k, 1] * sb) for qk, k in zip(q, (1, 2)))
    bs = sum(qk * ca * (M[k, 0] * sb + M[k, 1] * cb) for qk, k in zip(q, (1, 2)))
    d0 = sum(qk * sa * M[k, 2] for qk, k in zip(q, (1, 2)))
    return Track(amp, beta, offset, -bs, dc, d0)


@dataclass(frozen=True)
class Planet:
    """A rigidly rotating spherical planet and its axis as seen by the observer.

    Attributes are SI floats and radians. ``phase0`` is the rotation angle at t = 0
    (zero by the time-origin convention; campaigns use it for blocks that do not start at
    the origin). ``frame_rate`` ω_f [rad s⁻¹] is the observer frame's rotation rate about its
    z axis (0: a distant observer, a fixed frame; Earth seen from the Moon: the Moon's orbital
    rate |r × v|/|r|², ≈ 2.66e-6): the Doppler then follows the range rate (:func:`track`).
    """

    radius: float = EARTH_RADIUS
    period: float = SIDEREAL_DAY
    tilt: float = 0.0
    azimuth: float = 0.0
    frame_rate: float = 0.0

    def __post_init__(self):
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"radius: must be a positive length in m, got {self.radius!r}")
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"period: must be a positive time in s, got {self.period!r}")
        if not (np.isfinite(self.tilt) and 0.0 <= self.tilt <= np.pi + 1e-12):
            raise ValueError(f"tilt: must be within [0, 180] deg, got {np.degrees(self.tilt)!r} deg")
        if not np.isfinite(self.azimuth):
            raise ValueError(f"azimuth: must be a finite angle, got {self.azimuth!r}")
        if not np.isfinite(self.frame_rate):
            raise ValueError(f"frame_rate: must be a finite rate in rad/s, got {self.frame_rate!r}")

    @property
    def omega(self) -> float:
        """Angular rotation rate Ω [rad s⁻¹]."""
        return 2.0 * np.pi / self.period

    @property
    def doppler_span(self) -> float:
        """B/f0 = R Ω / c (dimensionless)."""
        return doppler_span(self.radius, self.period)

    @property
    def frame_ratio(self) -> float:
        """ε = ω_f/Ω, the frame's rotation rate over the spin rate (0 for a fixed frame)."""
        return self.frame_rate / self.omega

    def track(self, lat) -> Track:
        """:func:`track` of latitudes ``lat`` [rad] at this planet's axis and frame rate."""
        return track(lat, self.tilt, self.azimuth, self.frame_ratio)
