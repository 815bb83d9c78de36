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

__all__ = ["barycentric_velocity", "barycentric_light_time", "barycentric_terms_splined", "tdb_minus_tt"]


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


#: node spacing of :func:`barycentric_terms_splined`, s
BARY_NODE_STEP_S = 3 * 3600.0


def barycentric_terms_splined(site: EarthLocation, target: SkyCoord, mjd,
                              node_step_s: float = BARY_NODE_STEP_S) -> tuple[np.ndarray, np.ndarray]:
    """v_bc (m/s) and the barycentric light-time (s) at UTC MJDs ``mjd``, from astropy on coarse nodes.

    Uniform nodes ``node_step_s`` apart cover [min − step, max + step] (≥ 4); each gets
    astropy's :func:`barycentric_velocity` and :func:`barycentric_light_time` and the
    target's CIRS direction. Earth's rotation terms (:mod:`.diurnal`: −Ω ρ cos δ sin H,
    183 m/s, and (ρ cos δ cos H + z sin δ)/c, 21 ms) are subtracted there, the residual (the
    orbital terms plus what the closed form leaves out) and the direction are cubic-splined,
    and the rotation terms are added back at each sample from its own Earth rotation angle
    (UT1), so the spline never has to follow the day.

    Error bound: the residual's fastest part is the diurnal remainder the closed form leaves
    out (polar motion, aberration of the direction: ≲ 0.02 m/s, ≲ 1e-7 s), so with h = 3 h
    the spline error (5/384) h⁴ |f⁗| is ≲ 1e-4 m/s and ≲ 1e-9 s; the monthly and annual
    terms add far less. Tested against per-sample astropy to ≤ 1 mm/s and ≤ 1 ms
    (tests/test_campaign_physics.py); benchmarks/bench_plan.py prints the measured maxima.
    """
    from scipy.interpolate import CubicSpline

    from .diurnal import (cirs_direction, earth_rotation_angle, rotation_light_time, rotation_velocity,
                          site_axis)

    configure_offline()
    mjd = np.asarray(mjd, float)
    rho, z, lon, _ = site_axis(site)
    x = np.arange(-1.0, max(3.0, np.ceil(np.ptp(mjd) * 86400.0 / node_step_s) + 2.0)) * node_step_s
    nodes = Time(mjd.min() + x / 86400.0, format="mjd", scale="utc")
    ra, dec = cirs_direction(target, nodes)
    h = earth_rotation_angle(nodes) + lon - ra
    res_v = barycentric_velocity(site, target, nodes) - rotation_velocity(rho, dec, h)
    res_l = barycentric_light_time(site, target, nodes) - rotation_light_time(rho, z, dec, h)
    r_v, r_l, a, d = CubicSpline(x, np.stack([res_v, res_l, ra, dec], axis=-1))((mjd - mjd.min()) * 86400.0).T
    hs = earth_rotation_angle(Time(mjd, format="mjd", scale="utc")) + lon - a
    return r_v + rotation_velocity(rho, d, hs), r_l + rotation_light_time(rho, z, d, hs)


def tdb_minus_tt(times: Time, node_step_s: float = BARY_NODE_STEP_S) -> np.ndarray:
    """TDB − TT at the geocentre, s (astropy's ``Time.tdb`` without a location, ERFA ``dtdb``),
    on nodes ≤ ``node_step_s`` apart, cubic-splined: it is 1.7 ms annual plus µs terms of
    days, so the spline is good to < 1e-9 s (tested against ``Time.tdb``)."""
    from scipy.interpolate import CubicSpline

    configure_offline()
    tt = times.tt
    x = ((tt.jd1 - tt.jd1.flat[0]) + (tt.jd2 - tt.jd2.flat[0])) * 86400.0
    lo, hi = float(np.min(x)), float(np.max(x))
    k = max(4, int(np.ceil((hi - lo) / node_step_s)) + 1)
    xn = np.linspace(lo, hi, k) if hi > lo else lo + np.arange(4) * node_step_s
    tn = tt.ravel()[0] + xn * u.s
    tdb = tn.tdb  # same instants in TDB: the difference of the two-part Julian dates
    return CubicSpline(xn, ((tdb.jd1 - tn.jd1) + (tdb.jd2 - tn.jd2)) * 86400.0)(x)
