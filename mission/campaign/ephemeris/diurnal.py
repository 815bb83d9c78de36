"""Earth's rotation in closed form: hour angle, altitude, and the diurnal v_bc and light-time terms.

The fast planning path (issue 13) needs, at every sample, the quantities that vary on
Earth's rotation period. Everything slower (precession, nutation, aberration, proper motion,
the Earth's orbit) is taken from astropy on coarse nodes; what is left is Earth's spin, in
closed form here:

* the apparent direction (α, δ) of a target in CIRS (astropy, on nodes; cubic spline) —
  right ascension from the CIO, so the hour angle is H = ERA + λ − α, with ERA the Earth
  rotation angle (``erfa.era00`` of UT1) and λ the site's east longitude;
* the geometric altitude sin h = sin φ sin δ + cos φ cos δ cos H (φ geodetic), which leaves
  out polar motion (~0.3″), diurnal aberration (≤ 0.3″) and, for the Sun, parallax (8.8″);
  :mod:`.sites` refines window edges against astropy's AltAz, so these only set the guess;
* the site's rotation velocity towards the target, −Ω ρ cos δ sin H (m/s, astropy's v_bc
  sign: positive moving towards the target), and its light-time lead
  (ρ cos δ cos H + z sin δ)/c (s, the sign of astropy's ``light_travel_time``), with ρ and z
  the site's distance from the spin axis and height above the equator (ITRS, m) and
  Ω = dERA/dt = 7.292115e-5 rad/s. Amplitudes at SKA-Mid for Proxima: 183 m/s, 21 ms.
"""
from __future__ import annotations

import erfa
import numpy as np
from astropy import units as u
from astropy.coordinates import CIRS, EarthLocation, SkyCoord
from astropy.time import Time

from .offline import configure_offline
from .targets import propagate_target

__all__ = ["OMEGA_ERA_RAD_S", "site_axis", "earth_rotation_angle", "cirs_direction", "analytic_altitude_deg",
           "rotation_velocity", "rotation_light_time"]

#: rate of the Earth rotation angle (IERS 2010: 2π × 1.00273781191135448 per UT1 day), rad/s
OMEGA_ERA_RAD_S = 2 * np.pi * 1.00273781191135448 / 86400.0
_C = 299_792_458.0


def site_axis(site: EarthLocation) -> tuple[float, float, float, float]:
    """(ρ m, z m, λ rad, φ rad): distance from the spin axis, height above the equator, east
    longitude and geodetic latitude of a site (ITRS/WGS84)."""
    x, y, z = (float(c.to_value(u.m)) for c in site.geocentric)
    return float(np.hypot(x, y)), z, float(np.arctan2(y, x)), float(site.lat.to_value(u.rad))


def earth_rotation_angle(times: Time) -> np.ndarray:
    """Earth rotation angle (rad, IAU 2000, of UT1 from the bundled IERS table), shape of ``times``."""
    configure_offline()
    ut1 = times.ut1
    return np.asarray(erfa.era00(ut1.jd1, ut1.jd2), float)


def cirs_direction(target, times: Time) -> tuple[np.ndarray, np.ndarray]:
    """Apparent geocentric CIRS (α, δ) in radians at ``times``: a SkyCoord (proper motion
    applied, :func:`~.targets.propagate_target`) or a callable ``times -> SkyCoord`` (a body)."""
    configure_offline()
    coord = target(times) if callable(target) else propagate_target(target, times)
    c = SkyCoord(coord).transform_to(CIRS(obstime=times))
    return np.unwrap(np.asarray(c.ra.to_value(u.rad), float)), np.asarray(c.dec.to_value(u.rad), float)


def analytic_altitude_deg(lat_rad: float, dec_rad, hour_angle_rad) -> np.ndarray:
    """Geometric altitude, degrees, from geodetic latitude, declination and hour angle (radians)."""
    s = np.sin(lat_rad) * np.sin(dec_rad) + np.cos(lat_rad) * np.cos(dec_rad) * np.cos(hour_angle_rad)
    return np.degrees(np.arcsin(np.clip(s, -1.0, 1.0)))


def rotation_velocity(rho_m: float, dec_rad, hour_angle_rad) -> np.ndarray:
    """The site's rotation velocity towards the target, m/s (positive approaching): −Ω ρ cos δ sin H."""
    return -OMEGA_ERA_RAD_S * rho_m * np.cos(dec_rad) * np.sin(hour_angle_rad)


def rotation_light_time(rho_m: float, z_m: float, dec_rad, hour_angle_rad) -> np.ndarray:
    """The site's geocentric light-time lead towards the target, s: (ρ cos δ cos H + z sin δ)/c."""
    return (rho_m * np.cos(dec_rad) * np.cos(hour_angle_rad) + z_m * np.sin(dec_rad)) / _C
