"""Ground-site visibility: target and Sun altitude, culmination limits and observing windows.

:func:`target_altitude` and :func:`sun_altitude` are geometric (no refraction) topocentric
altitudes from astropy's AltAz frame, the Sun from the builtin ephemeris;
:func:`max_altitude_deg` (90° - |lat - dec|) and :func:`never_rises` are the closed-form
culmination checks the planner runs before anything else; :func:`observing_windows` turns
sampled altitude margins into (start, end) intervals per 24-h "night".

Units at this API edge: astropy ``Time``, ``EarthLocation`` and ``SkyCoord`` in; plain
float arrays in degrees out (``_deg`` in argument names).
"""

from __future__ import annotations

import numpy as np
from astropy import units as u
from astropy.coordinates import AltAz, EarthLocation, SkyCoord, get_body
from astropy.time import Time

from .offline import _check_time, configure_offline
from .targets import propagate_target

__all__ = [
    "target_altitude",
    "sun_altitude",
    "observing_windows",
    "max_altitude_deg",
    "never_rises",
]


def target_altitude(site: EarthLocation, target: SkyCoord, times: Time) -> np.ndarray:
    """Geometric altitude of a target above the site's horizon.

    Parameters
    ----------
    site : astropy.coordinates.EarthLocation
        Telescope location.
    target : astropy.coordinates.SkyCoord
        Scalar target (proper motion applied per sample when present, see
        :func:`propagate_target`).
    times : astropy.time.Time
        Sample times, any shape.

    Returns
    -------
    numpy.ndarray
        Altitude in degrees, shape of ``times``. Geometric (no refraction: AltAz with
        pressure 0), topocentric, including aberration and, if the target has a distance,
        parallax.
    """
    configure_offline()
    times = _check_time("times", times)
    coord = propagate_target(target, times)
    frame = AltAz(obstime=times, location=site)
    return np.asarray(coord.transform_to(frame).alt.to_value(u.deg))


def sun_altitude(site: EarthLocation, times: Time) -> np.ndarray:
    """Geometric altitude of the Sun's centre at the site, degrees (builtin ephemeris).

    Parameters
    ----------
    site : astropy.coordinates.EarthLocation
    times : astropy.time.Time
        Any shape.

    Returns
    -------
    numpy.ndarray
        Altitude in degrees, shape of ``times``. Astronomical night: < -18°.
    """
    configure_offline()
    times = _check_time("times", times)
    sun = get_body("sun", times, location=site, ephemeris="builtin")
    return np.asarray(sun.transform_to(AltAz(obstime=times, location=site)).alt.to_value(u.deg))


def max_altitude_deg(site_lat_deg, dec_deg) -> np.ndarray:
    """Altitude of a source at upper culmination: 90° - |lat - dec| (degrees in, degrees out).

    Parameters
    ----------
    site_lat_deg : float or array_like
        Site latitude, degrees, in [-90, 90]. Quantities are converted.
    dec_deg : float or array_like
        Declination, degrees, in [-90, 90]. Quantities are converted.

    Returns
    -------
    numpy.ndarray
        Geometric maximum altitude, degrees (no refraction; the culmination is on the
        meridian, so the formula is exact for a fixed direction).
    """
    lat = np.asarray(u.Quantity(site_lat_deg, u.deg).to_value(u.deg))
    dec = np.asarray(u.Quantity(dec_deg, u.deg).to_value(u.deg))
    if np.any(np.abs(lat) > 90.0) or not np.all(np.isfinite(lat)):
        raise ValueError(f"site_lat_deg={site_lat_deg!r} is out of range: must be in [-90, 90] deg")
    if np.any(np.abs(dec) > 90.0) or not np.all(np.isfinite(dec)):
        raise ValueError(f"dec_deg={dec_deg!r} is out of range: must be in [-90, 90] deg")
    return 90.0 - np.abs(lat - dec)


def never_rises(site_lat_deg, dec_deg, min_elevation_deg) -> np.ndarray | bool:
    """True when a target never reaches ``min_elevation_deg`` at the site.

    Parameters
    ----------
    site_lat_deg, dec_deg : float or array_like
        Degrees (or angle Quantities), each in [-90, 90].
    min_elevation_deg : float or array_like
        Minimum usable elevation, degrees, in [-90, 90].

    Returns
    -------
    bool or numpy.ndarray of bool
        ``max_altitude_deg(lat, dec) < min_elevation_deg``. The planner turns True into a
        one-line error before anything runs, e.g. Barnard's star (dec +4.7°) at a site at
        lat -89° with min elevation 15°: max altitude 3.7°.
    """
    elev = np.asarray(u.Quantity(min_elevation_deg, u.deg).to_value(u.deg))
    if np.any(np.abs(elev) > 90.0) or not np.all(np.isfinite(elev)):
        raise ValueError(f"min_elevation_deg={min_elevation_deg!r} is out of range: must be in [-90, 90] deg")
    out = max_altitude_deg(site_lat_deg, dec_deg) < elev
    return bool(out) if np.ndim(out) == 0 else out


def observing_windows(
    site: EarthLocation,
    target: SkyCoord,
    start: Time,
    nights: int,
    min_elevation_deg: float,
    sun_max_alt_deg: float | None = None,
    step_s: float = 300.0,
) -> list[tuple[Time, Time]]:
    """Intervals when the target is above ``min_elevation_deg`` (and, optionally, the Sun is low).

    Parameters
    ----------
    site : astropy.coordinates.EarthLocation
        Telescope location.
    target : astropy.coordinates.SkyCoord
        Scalar target; proper motion applied if present.
    start : astropy.time.Time
        Scalar start of the first "night".
    nights : int
        Number of consecutive 24-h windows, in [1, 3660].
    min_elevation_deg : float
        Minimum target elevation, degrees, in [-90, 90).
    sun_max_alt_deg : float or None, optional
        If given, also require the Sun's altitude below this, degrees, in [-90, 90]
        (-18 for astronomical night). None (default): radio, daytime allowed.
    step_s : float, optional
        Sampling step, seconds, in [10, 3600] (default 300).

    Returns
    -------
    list of (Time, Time)
        Chronological (start, end) pairs in UTC. Empty if the target never qualifies.

    Notes
    -----
    **Definition of a night**: window k is [start + k·24 h, start + (k+1)·24 h). Each is
    sampled every ``step_s`` (end point included); the margin
    m(t) = min(alt - min_elev, sun_max_alt - sun_alt) is positive inside a window, and each
    edge is placed by linear interpolation of m between the bracketing samples, so edges are
    accurate to seconds even with 5-min sampling (altitude is smooth). An interval that runs
    across a 24-h boundary is split there; a circumpolar target with no Sun limit gives one
    full-length interval per night. Intervals shorter than one step that fall between two
    samples may be missed. Use :func:`never_rises` for the closed-form check upstream.

    Cost: one AltAz transform (and one Sun position, if requested) per sample; about
    0.1 s per 10^4 samples after warm-up.
    """
    configure_offline()
    start = _check_time("start", start)
    if start.shape != ():
        raise ValueError(f"start has shape {start.shape}: must be a scalar Time")
    if not isinstance(nights, (int, np.integer)) or not 1 <= nights <= 3660:
        raise ValueError(f"nights={nights!r} is out of range: must be an integer in [1, 3660]")
    if not (np.isfinite(min_elevation_deg) and -90.0 <= min_elevation_deg < 90.0):
        raise ValueError(f"min_elevation_deg={min_elevation_deg!r} is out of range: must be in [-90, 90) deg")
    if sun_max_alt_deg is not None and not (np.isfinite(sun_max_alt_deg) and -90.0 <= sun_max_alt_deg <= 90.0):
        raise ValueError(f"sun_max_alt_deg={sun_max_alt_deg!r} is out of range: must be None or in [-90, 90] deg")
    if not (np.isfinite(step_s) and 10.0 <= step_s <= 3600.0):
        raise ValueError(f"step_s={step_s!r} is out of range: must be in [10, 3600] s")

    day = 86400.0
    n_step = int(np.ceil(day / step_s))
    local = np.minimum(np.arange(n_step + 1) * step_s, day)  # 0 .. 86400 inclusive
    offsets = (np.arange(nights)[:, None] * day + local[None, :])  # (nights, n_step+1)
    times = start.utc + offsets.ravel() * u.s
    margin = target_altitude(site, target, times) - min_elevation_deg
    if sun_max_alt_deg is not None:
        margin = np.minimum(margin, sun_max_alt_deg - sun_altitude(site, times))
    margin = margin.reshape(offsets.shape)

    windows: list[tuple[Time, Time]] = []
    for k in range(nights):
        m, s = margin[k], offsets[k]
        up = m > 0.0
        if not up.any():
            continue
        edges = np.flatnonzero(np.diff(up.astype(np.int8)))  # state changes between i and i+1
        bounds_s, bounds_e = ([s[0]] if up[0] else []), []
        for i in edges:
            frac = m[i] / (m[i] - m[i + 1])  # linear zero crossing of the margin
            tc = s[i] + frac * (s[i + 1] - s[i])
            (bounds_s if up[i + 1] else bounds_e).append(tc)
        if up[-1]:
            bounds_e.append(s[-1])
        for a, b in zip(bounds_s, bounds_e):
            if b > a:
                windows.append((start.utc + a * u.s, start.utc + b * u.s))
    return windows
