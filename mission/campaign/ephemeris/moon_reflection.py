"""Earth's leakage reflected by the Moon into a ground telescope: the receiving leg and the lunar spread.

The transmitting leg (each transmitter → the Moon) is the Moon observer's geometry
(:mod:`.moon`, with parallax); this module adds, per sample of receiving time t:

* the reflection time t_r = t − d₂/c (light from the Moon to the telescope, ≈ 1.28 s);
* d₂ = |r_M − r_R| and its rate v₂ = d|r_M − r_R|/dt (receding positive) at t_r: the
  *receiving leg*, common to every transmitter, corrected like an orbital drift;
* the Moon's elevation at the telescope (geodetic normal, no refraction);
* the RMS lunar Doppler spread σ_ṙ [m/s] from the Moon's apparent rotation seen from both
  ends (``workers.moon_bounce``): g = dû_T/dt + dû_R/dt + (û_T + û_R) × ω_s, with the
  transmitting end at Earth's centre (the power-weighted mean of the limb transmitters'
  directions; a single transmitter's own g differs by up to R⊕Ω⊕/d₁ ≈ 1.2e-6 rad/s),
  the receiver at its site and ω_s the Moon's spin from the IAU rotation model
  (Archinal et al. 2011, Celest. Mech. Dyn. Astr. 109, 101, Table 2, with its E1–E13 terms).

Positions: geometric GCRS (builtin ephemeris, as :mod:`.frame`), the site from astropy
``EarthLocation.get_gcrs_posvel``. Rates by central differences of ``rate_step_s``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from astropy import units as u
from astropy.time import Time

from workers.moon_bounce import spread_rms

from .frame import _earth_orientation, _moon_geocentric
from .offline import _check_time, configure_offline

__all__ = ["ReflectionGeometry", "reflection_geometry", "moon_spin_matrix", "moon_elevation_deg"]

_C = 299_792_458.0


@dataclass(frozen=True)
class ReflectionGeometry:
    """Per sample of receiving time (arrays of the times' shape; SI units in the field names).

    ``reflect_delay_s`` = d₂/c; ``d1_m`` Earth centre–Moon distance at t_r; ``d2_m`` Moon–telescope
    distance; ``v2_ms`` d(d₂)/dt (receding positive); ``elevation_deg`` the Moon's elevation at the
    telescope at t; ``spread_rms_ms`` σ_ṙ of the two-leg range rate over the reflecting disk;
    ``g_perp``, ``g_par`` [1/s] the apparent-rotation gradient across and along the line of sight.
    """

    reflect_delay_s: np.ndarray
    d1_m: np.ndarray
    d2_m: np.ndarray
    v2_ms: np.ndarray
    elevation_deg: np.ndarray
    spread_rms_ms: np.ndarray
    g_perp: np.ndarray
    g_par: np.ndarray


def moon_spin_matrix(t: Time) -> np.ndarray:
    """(N, 3, 3) rotation taking Moon body-fixed vectors to ICRF, IAU model (Archinal et al. 2011 Table 2).

    M = Rz(α₀ + 90°) · Rx(90° − δ₀) · Rz(W), with α₀, δ₀, W of the Moon and their E1–E13 terms,
    d = days since J2000 TDB, T = Julian centuries.
    """
    tdb = t.tdb
    d = np.atleast_1d((tdb.jd1 - 2451545.0) + tdb.jd2)
    T = d / 36525.0
    r = np.radians
    E = [r(a + b * d) for a, b in ((125.045, -0.0529921), (250.089, -0.1059842), (260.008, 13.0120009),
                                   (176.625, 13.3407154), (357.529, 0.9856003), (311.589, 26.4057084),
                                   (134.963, 13.0649930), (276.617, 0.3287146), (34.226, 1.7484877),
                                   (15.134, -0.1589763), (119.743, 0.0036096), (239.961, 0.1643573),
                                   (25.053, 12.9590088))]
    s = [np.sin(e) for e in E]
    c = [np.cos(e) for e in E]
    alpha = (269.9949 + 0.0031 * T - 3.8787 * s[0] - 0.1204 * s[1] + 0.0700 * s[2] - 0.0172 * s[3]
             + 0.0072 * s[5] - 0.0052 * s[9] + 0.0043 * s[12])
    delta = (66.5392 + 0.0130 * T + 1.5419 * c[0] + 0.0239 * c[1] - 0.0278 * c[2] + 0.0068 * c[3]
             - 0.0029 * c[5] + 0.0009 * c[6] + 0.0008 * c[9] - 0.0009 * c[12])
    w = (38.3213 + 13.17635815 * d - 1.4e-12 * d * d + 3.5610 * s[0] + 0.1208 * s[1] - 0.0642 * s[2]
         + 0.0158 * s[3] + 0.0252 * s[4] - 0.0066 * s[5] - 0.0047 * s[6] - 0.0046 * s[7] + 0.0028 * s[8]
         + 0.0052 * s[9] + 0.0040 * s[10] + 0.0019 * s[11] - 0.0044 * s[12])

    def rz(a):
        ca, sa = np.cos(a), np.sin(a)
        z, o = np.zeros_like(a), np.ones_like(a)
        return np.stack([np.stack([ca, -sa, z], -1), np.stack([sa, ca, z], -1), np.stack([z, z, o], -1)], -2)

    def rx(a):
        ca, sa = np.cos(a), np.sin(a)
        z, o = np.zeros_like(a), np.ones_like(a)
        return np.stack([np.stack([o, z, z], -1), np.stack([z, ca, -sa], -1), np.stack([z, sa, ca], -1)], -2)

    return rz(r(alpha + 90.0)) @ rx(r(90.0 - delta)) @ rz(r(w))


def _site_gcrs(location, t: Time):
    pos, vel = location.get_gcrs_posvel(t)
    return np.atleast_2d(pos.xyz.to_value(u.m).T), np.atleast_2d(vel.xyz.to_value(u.m / u.s).T)


def moon_elevation_deg(location, t: Time) -> np.ndarray:
    """Elevation of the Moon's centre at ``location`` [deg], geodetic normal, topocentric, no refraction."""
    configure_offline()
    flat = t.ravel() if t.shape else t.reshape((1,))
    rm, _ = _moon_geocentric(flat)
    rs, _ = _site_gcrs(location, flat)
    rc2t, _, _ = _earth_orientation(flat)
    lat, lon = location.lat.to_value(u.rad), location.lon.to_value(u.rad)
    up_itrs = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    up = np.einsum("nji,j->ni", rc2t, up_itrs)  # ITRS → GCRS: the transpose of rc2t
    topo = rm - rs
    el = np.degrees(np.arcsin(np.clip(np.sum(topo * up, -1) / np.linalg.norm(topo, axis=-1), -1, 1)))
    return el.reshape(t.shape)


def reflection_geometry(location, times: Time, *, rate_step_s: float = 5.0) -> ReflectionGeometry:
    """The receiving leg, the Moon's elevation and the lunar Doppler spread per receiving time.

    Parameters
    ----------
    location : astropy.coordinates.EarthLocation
        The receiving telescope.
    times : astropy.time.Time
        Receiving times (any shape).
    rate_step_s : float
        Half-width of the central differences, s, in (0, 600].

    Notes
    -----
    The reflection time t_r = t − d₂/c is found by one fixed-point step from d₂(t) (error
    ≤ |v₂| · 1.3 s / c ≈ 4e-6 s). Costs a few ephemeris evaluations per sample (≈ 1 ms).
    """
    configure_offline()
    times = _check_time("times", times)
    if not (np.isfinite(rate_step_s) and 0.0 < rate_step_s <= 600.0):
        raise ValueError(f"rate_step_s={rate_step_s!r} is out of range: must be in (0, 600] s")
    shape = times.shape
    flat = times.ravel() if shape else times.reshape((1,))
    n = flat.size
    rm0, _ = _moon_geocentric(flat)
    rs0, _ = _site_gcrs(location, flat)
    delay = np.linalg.norm(rm0 - rs0, axis=-1) / _C
    tr = flat - delay * u.s  # reflection times
    h = rate_step_s
    stacked = tr[np.tile(np.arange(n), 3)] + np.concatenate([np.zeros(n), -h * np.ones(n), h * np.ones(n)]) * u.s
    rm, vm = _moon_geocentric(stacked)
    # the receiver at the receiving times (t = t_r + d₂/c) for leg 2's geometry
    rs, vs = _site_gcrs(location, stacked + np.tile(delay, 3) * u.s)
    c, lo, hi = slice(0, n), slice(n, 2 * n), slice(2 * n, 3 * n)
    d2 = np.linalg.norm(rm - rs, axis=-1)
    d1 = np.linalg.norm(rm, axis=-1)
    v2 = (d2[hi] - d2[lo]) / (2 * h)
    u_t = rm / d1[:, None]  # transmitter (Earth's centre) → Moon
    u_r = (rm - rs) / d2[:, None]  # receiver → Moon
    du_t = (u_t[hi] - u_t[lo]) / (2 * h)
    du_r = (u_r[hi] - u_r[lo]) / (2 * h)
    spin = moon_spin_matrix(stacked)
    wdot = (spin[hi] - spin[lo]) / (2 * h) @ np.transpose(spin[c], (0, 2, 1))  # skew(ω_s)
    omega = np.stack([wdot[:, 2, 1], wdot[:, 0, 2], wdot[:, 1, 0]], -1)
    g = du_t + du_r + np.cross(u_t[c] + u_r[c], omega)
    e = -(u_t[c] + u_r[c])
    e /= np.linalg.norm(e, axis=-1)[:, None]  # Moon → Earth bisector
    g_par = np.sum(g * e, -1)
    g_perp = np.linalg.norm(g - g_par[:, None] * e, axis=-1)
    el = moon_elevation_deg(location, flat)

    def shaped(a):
        return np.asarray(a).reshape(shape)

    return ReflectionGeometry(
        reflect_delay_s=shaped(delay), d1_m=shaped(d1[c]), d2_m=shaped(d2[c]), v2_ms=shaped(v2),
        elevation_deg=shaped(el), spread_rms_ms=shaped(spread_rms(g_perp, g_par)),
        g_perp=shaped(g_perp), g_par=shaped(g_par))
