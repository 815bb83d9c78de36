"""Barycentric radial-velocity correction of a ground site towards a target.

:func:`barycentric_velocity` is the site's velocity toward the target relative to the
solar-system barycentre (Wright & Eastman 2014, Eq. 28, via astropy's
``radial_velocity_correction`` with the builtin ephemeris), with the target's proper motion
applied per sample (:func:`~.targets.propagate_target`). It is the observer term that the
planner divides out of the source's orbital Doppler factors (``workers.orbit``).
:func:`barycentric_light_time` is the light-time (Rømer delay, astropy's geometric
``light_travel_time``) from the site to the barycentre towards the target: BJD_TDB − TDB.
"""

from __future__ import annotations

import numpy as np
from astropy import units as u
from astropy.coordinates import EarthLocation, SkyCoord, solar_system_ephemeris
from astropy.time import Time

from .offline import _check_time, configure_offline
from .targets import propagate_target

__all__ = ["barycentric_velocity", "barycentric_light_time"]


# ---------------------------------------------------------------------------- Doppler
def barycentric_velocity(site: EarthLocation, target: SkyCoord, times: Time) -> np.ndarray:
    """Barycentric radial-velocity correction of a ground site towards a target.

    Parameters
    ----------
    site : astropy.coordinates.EarthLocation
        Telescope location.
    target : astropy.coordinates.SkyCoord
        Scalar target. Proper motion is applied per sample (:func:`propagate_target`); a
        distance, if given, adds parallax. The target's own radial velocity is ignored
        here (it belongs to the source's Doppler terms).
    times : astropy.time.Time
        Sample times, any shape.

    Returns
    -------
    numpy.ndarray
        v_bc in m/s, shape of ``times``.

    Notes
    -----
    ``SkyCoord.radial_velocity_correction(kind="barycentric", obstime=times, location=site)``
    with the builtin ephemeris (Wright & Eastman 2014, Eq. 28: relativistic, with the
    site's gravitational redshift). **Sign (astropy's): v_bc is what you ADD to a
    measured radial velocity to get the barycentric one**; v_bc > 0 when the observer moves
    *towards* the target (the target looks blueshifted). It is an optical-convention
    velocity, v_bc = c·z_bc, and composes multiplicatively:
    1 + z_bary = (1 + z_measured)(1 + z_bc). So, with ``workers.orbit``,
    f_emit = f_obs · doppler_factor(β_K, β_γ) / doppler_factor(v_bc / c), where β_K and
    β_γ are the source's Keplerian and systemic terms (receding positive).

    Magnitudes (facts.md): ±21 km/s over a year and 183 m/s diurnal at SKA-Mid for Proxima.
    """
    configure_offline()
    times = _check_time("times", times)
    coord = propagate_target(target, times)
    with solar_system_ephemeris.set("builtin"):
        v = coord.radial_velocity_correction(kind="barycentric", obstime=times, location=site)
    return np.asarray(np.broadcast_to(v.to_value(u.m / u.s), times.shape), dtype=float)


def barycentric_light_time(site: EarthLocation, target: SkyCoord, times: Time) -> np.ndarray:
    """Light-travel time from the site to the solar-system barycentre towards the target, s.

    BJD_TDB = TDB(site) + this (astropy ``Time.light_travel_time(kind="barycentric")``,
    builtin ephemeris; proper motion applied per sample by :func:`propagate_target`; a
    distance adds the wavefront curvature). Varies by ±499 s over a year and by ±21 ms over
    a day (Earth's radius); for Proxima it spans 709 s over 2027 (2.96° of Earth-twin
    rotation, issue 13). The planner uses it to put the rotation and Keplerian phases at the
    emission time (README Conventions).
    """
    configure_offline()
    times = _check_time("times", times)
    coord = propagate_target(target, times)
    dt = times.light_travel_time(coord, kind="barycentric", location=site, ephemeris="builtin")
    return np.asarray(np.broadcast_to(dt.to_value(u.s), times.shape), dtype=float)
