"""The paper's Moon-based observer frame and Earth's orientation in it (raw vectors, no rates).

Paper frame for the Moon-based observer (README "Frame"; paper Eqs. 1-4; facts.md
"Earth seen from the Moon"):

* origin at Earth's centre; **+x = Earth→Moon unit vector** (the observer, at the Moon's
  centre, lies far along +x);
* **z = instantaneous orbit normal of the Moon about the Earth**, (r × v)/|r × v| with r, v
  the geocentric position and velocity of the Moon (osculating, so it carries the
  short-period wobble of the lunar orbit, not only the 18.6-yr nodal precession);
* y = z × x.

Earth's spin axis (the Celestial Intermediate Pole, CIP, from the IAU 2006/2000A
precession-nutation model, ``erfa.c2i06a``) has components (sinθ cosφ, sinθ sinφ, cosθ) in
that frame. The CIP differs from the ITRS pole by polar motion (~0.3″) and from the GCRS z
axis by precession-nutation (≈ 9′ in 2026, growing ≈ 20″/yr), so the GCRS z axis is *not*
used.

Contents: :func:`_earth_orientation` (GCRS→ITRS rotation and CIP from ERFA and the bundled
IERS table), :func:`_moon_geocentric` (Moon position and velocity from the builtin
ephemeris), :func:`_geometry` (θ, φ, ψ of paper Eq. 1, sub-Moon point, distance, radial
velocity and the frame's rotation rate |r × v|/|r|² for a flat ``Time`` array) and the small vector helpers they and
:mod:`.moon` share. Rates and the public :class:`~.moon.MoonView` are in :mod:`.moon`.
"""

from __future__ import annotations

import warnings

import erfa
import numpy as np
from astropy import units as u
from astropy.coordinates import get_body_barycentric_posvel, solar_system_ephemeris
from astropy.time import Time
from astropy.utils import iers

__all__: list[str] = []  # private helpers only, used by .moon

_TWO_PI = 2.0 * np.pi


# ------------------------------------------------------------------------------ helpers
def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _wrap_pi(a):
    return (np.asarray(a) + np.pi) % _TWO_PI - np.pi


# ---------------------------------------------------------------------------- geometry
def _earth_orientation(t: Time) -> tuple[np.ndarray, np.ndarray, bool]:
    """GCRS→ITRS rotation matrices and the CIP, for a flat Time array.

    Returns (rc2t (N,3,3), cip (N,3) in GCRS axes, extrapolated flag). Uses IAU 2006/2000A
    (``erfa.c2i06a``), the Earth rotation angle from UT1 (``erfa.era00``) and polar motion
    from the bundled IERS table (``erfa.pom00``), i.e. the same chain as astropy's
    CIRS→ITRS transform.
    """
    tt = t.tt
    table = iers.earth_orientation_table.get()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=erfa.ErfaWarning, message=".*dubious year.*")
        ut1 = t.ut1
        xp, yp, status = table.pm_xy(t.jd1, t.jd2, return_status=True)
    extrapolated = bool(np.any(np.asarray(status) == iers.TIME_BEYOND_IERS_RANGE))
    rc2i = erfa.c2i06a(tt.jd1, tt.jd2)
    era = erfa.era00(ut1.jd1, ut1.jd2)
    rpom = erfa.pom00(xp.to_value(u.rad), yp.to_value(u.rad), erfa.sp00(tt.jd1, tt.jd2))
    rc2t = erfa.c2tcio(rc2i, era, rpom)
    # v_cirs = rc2i @ v_gcrs, so the CIRS z axis (the CIP) in GCRS axes is rc2i's third row.
    return rc2t, rc2i[:, 2, :], extrapolated


def _moon_geocentric(t: Time) -> tuple[np.ndarray, np.ndarray]:
    """Geometric geocentric position (m) and velocity (m/s) of the Moon, ICRS/GCRS axes, (N,3)."""
    with solar_system_ephemeris.set("builtin"):
        pm, vm = get_body_barycentric_posvel("moon", t)
        pe, ve = get_body_barycentric_posvel("earth", t)
    r = (pm - pe).xyz.to_value(u.m).T
    v = (vm - ve).xyz.to_value(u.m / u.s).T
    return np.atleast_2d(r), np.atleast_2d(v)


def _geometry(t: Time) -> dict:
    """All instantaneous (non-derivative) quantities for a flat Time array."""
    r, v = _moon_geocentric(t)
    rc2t, pole, extrapolated = _earth_orientation(t)
    dist = np.linalg.norm(r, axis=-1)
    x = r / dist[:, None]
    z = _unit(np.cross(r, v))
    y = np.cross(z, x)
    pc = np.stack([_dot(pole, x), _dot(pole, y), _dot(pole, z)], axis=-1)
    theta = np.arccos(np.clip(pc[:, 2], -1.0, 1.0))
    phi = np.arctan2(pc[:, 1], pc[:, 0])
    # Greenwich on the equator: ITRS x axis in GCRS axes is rc2t's first row.
    g = rc2t[:, 0, :]
    gc = np.stack([_dot(g, x), _dot(g, y), _dot(g, z)], axis=-1)
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    e1 = np.stack([ct * cp, ct * sp, -st], axis=-1)  # first column of R(θ, φ), paper Eq. 1
    e2 = np.stack([-sp, cp, np.zeros_like(sp)], axis=-1)  # second column
    psi = np.arctan2(_dot(gc, e2), _dot(gc, e1)) % _TWO_PI
    # sub-observer (sub-Moon) point: the Earth→Moon direction in ITRS
    m_itrs = np.einsum("nij,nj->ni", rc2t, x)
    sub_lat = np.arcsin(np.clip(m_itrs[:, 2], -1.0, 1.0))
    sub_lon = np.arctan2(m_itrs[:, 1], m_itrs[:, 0])
    return dict(
        theta=theta, phi=phi, psi=psi, sub_lat=sub_lat, sub_lon=sub_lon, dist=dist,
        vrad=_dot(v, x), frame_rate=np.linalg.norm(np.cross(r, v), axis=-1) / dist**2,
        x=x, y=y, z=z, pole=pole, extrapolated=extrapolated,
    )
