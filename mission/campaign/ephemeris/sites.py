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
    analytic: bool = True,
    seconds: bool = False,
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
    analytic : bool, optional
        True (default): the sampled margin is the closed form below. False: astropy's AltAz
        at every sample (the per-sample baseline of ``benchmarks/bench_plan.py``). The
        edges are refined on astropy's altitude either way.
    seconds : bool, optional
        True: return an (n, 2) float array of (start, end) in seconds since ``start``
        (SI seconds of UTC, no Time objects: the planner's fast path).

    Returns
    -------
    list of (Time, Time)
        Chronological (start, end) pairs in UTC. Empty if the target never qualifies.

    Notes
    -----
    **Definition of a night**: window k is [start + k·24 h, start + (k+1)·24 h). Each is
    sampled every ``step_s`` (end point included) with the closed-form altitude of
    :mod:`.diurnal` (hour angle from the Earth rotation angle, CIRS directions from astropy on
    daily nodes, proper motion applied): the margin
    m(t) = min(alt - min_elev, sun_max_alt - sun_alt) is positive inside a window. Each edge
    is guessed by linear interpolation of m and then refined by vectorized Newton steps on
    astropy's own AltAz altitude (:func:`target_altitude`, :func:`sun_altitude`) until the
    step is below ``EDGE_TOLERANCE_S`` = 1 ms; tested against brentq on astropy's altitude
    to ≤ 0.01 s (tests/test_ephemeris.py). An interval that runs across a 24-h boundary is
    split there; a circumpolar target with no Sun limit gives one full-length interval per
    night. Intervals shorter than one step that fall between two samples may be missed.
    Use :func:`never_rises` for the closed-form check upstream.

    Cost: astropy runs only on the daily direction nodes and at the edges (a few vectorized
    calls); the sampled margin is numpy (timings: benchmarks/bench_plan.py).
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
    sky = _AnalyticSky(site, target, start, nights * day, sun_max_alt_deg is not None)
    if analytic:
        m_tgt, m_sun = sky.margins(offsets.ravel(), min_elevation_deg, sun_max_alt_deg)
    else:
        grid = start.utc + offsets.ravel() * u.s
        m_tgt = target_altitude(site, target, grid) - min_elevation_deg
        m_sun = None if sun_max_alt_deg is None else sun_max_alt_deg - sun_altitude(site, grid)
    margin = (m_tgt if m_sun is None else np.minimum(m_tgt, m_sun)).reshape(offsets.shape)

    guesses, is_sun, slots = [], [], []
    per_night: list[tuple[list, list]] = []
    for k in range(nights):
        m, s = margin[k], offsets[k]
        up = m > 0.0
        bounds_s, bounds_e = ([s[0]] if up[0] else []), []
        for i in (np.flatnonzero(np.diff(up.astype(np.int8))) if up.any() else []):
            frac = m[i] / (m[i] - m[i + 1])  # linear zero crossing of the analytic margin: the guess
            j = k * (n_step + 1) + i
            sun = m_sun is not None and abs(m_sun[j] + frac * (m_sun[j + 1] - m_sun[j])) < abs(
                m_tgt[j] + frac * (m_tgt[j + 1] - m_tgt[j]))
            lst = bounds_s if up[i + 1] else bounds_e
            slots.append((lst, len(lst)))
            lst.append(s[i] + frac * (s[i + 1] - s[i]))
            guesses.append(lst[-1])
            is_sun.append(sun)
        if up[-1]:
            bounds_e.append(s[-1])
        per_night.append((bounds_s, bounds_e))
    guesses, is_sun = np.array(guesses, float), np.array(is_sun, bool)
    slopes = np.zeros(guesses.size)  # d(margin)/dt of the active constraint, closed form, deg/s
    if guesses.size:
        (hi_t, hi_s), (lo_t, lo_s) = (sky.margins(guesses + d, min_elevation_deg, sun_max_alt_deg) for d in (0.5, -0.5))
        slopes = hi_t - lo_t if hi_s is None else np.where(is_sun, hi_s - lo_s, hi_t - lo_t)
    refined = _refine_edges(site, target, start, guesses, slopes, is_sun, min_elevation_deg, sun_max_alt_deg)
    for (lst, pos), t in zip(slots, refined):
        lst[pos] = t
    pairs = [(a, b) for bounds_s, bounds_e in per_night for a, b in zip(bounds_s, bounds_e) if b > a]
    if seconds:
        return np.array(pairs, float).reshape(-1, 2)
    if not pairs:
        return []
    edges = start.utc + np.array(pairs).ravel() * u.s  # one Time array, then scalar views
    return [(edges[2 * i], edges[2 * i + 1]) for i in range(len(pairs))]


#: spacing of the astropy nodes of the apparent (CIRS) directions of the target and the Sun, s (aberration,
#: nutation and the Sun's motion are smooth on days: the splined direction is good to << 1″)
_DIRECTION_NODE_S = 86400.0
#: window edges are refined until the last Newton step is below this, s
EDGE_TOLERANCE_S = 1e-3


class _AnalyticSky:
    """Closed-form altitudes (:mod:`.diurnal`) from CIRS directions splined over daily astropy nodes."""

    def __init__(self, site, target, start, span_s, with_sun):
        from scipy.interpolate import CubicSpline

        from .diurnal import cirs_direction, site_axis

        self.start = start.utc
        self.rho, self.z, self.lon, self.lat = site_axis(site)
        x = np.arange(-2, span_s / _DIRECTION_NODE_S + 3) * _DIRECTION_NODE_S
        nodes = self.start + x * u.s
        self.tgt = [CubicSpline(x, a) for a in cirs_direction(target, nodes)]
        self.sun = None
        if with_sun:
            body = lambda t: get_body("sun", t, ephemeris="builtin")  # noqa: E731
            self.sun = [CubicSpline(x, a) for a in cirs_direction(body, nodes)]

    def margins(self, t_s, min_elev, sun_max):
        """(target altitude − min_elev, sun_max − Sun altitude or None), degrees, at seconds since start."""
        from .diurnal import analytic_altitude_deg, earth_rotation_angle

        theta = earth_rotation_angle(self.start + t_s * u.s) + self.lon
        alt = lambda sp: analytic_altitude_deg(self.lat, sp[1](t_s), theta - sp[0](t_s))  # noqa: E731
        return alt(self.tgt) - min_elev, (None if self.sun is None else sun_max - alt(self.sun))


def _refine_edges(site, target, start, t_s, slope, is_sun, min_elev, sun_max, max_iter=6):
    """Newton (secant-slope) steps on astropy's own AltAz margin at the edges only, vectorized.

    The analytic guess is within ~1 s (arcseconds of polar motion, aberration, parallax) and
    the slope is the closed-form one at the guess, so each step shrinks the error by ≳ 1e4:
    two steps reach :data:`EDGE_TOLERANCE_S`.
    """
    t_s = np.asarray(t_s, float).copy()
    for _ in range(max_iter if t_s.size else 0):
        f = np.empty_like(t_s)
        times = start.utc + t_s * u.s
        if (~is_sun).any():
            f[~is_sun] = target_altitude(site, target, times[~is_sun]) - min_elev
        if is_sun.any():
            f[is_sun] = sun_max - sun_altitude(site, times[is_sun])
        step = f / np.where(slope == 0, np.inf, slope)
        t_s -= np.clip(step, -600.0, 600.0)
        if np.max(np.abs(step)) < EDGE_TOLERANCE_S:
            break
    return t_s
