"""Target position at an epoch: proper motion (and parallax distance) applied, velocities dropped.

:func:`propagate_target` is what :mod:`.sites` (altitudes, observing windows) and
:mod:`.barycentric` (Doppler correction) both point at, so a high-proper-motion target
such as Barnard's star (10.4″/yr, facts.md) is where it is on the day observed. Rigorous
space motion by ERFA ``pmsafe`` via ``SkyCoord.apply_space_motion``.
"""

from __future__ import annotations

import warnings

import erfa
from astropy import units as u
from astropy.coordinates import SkyCoord, UnitSphericalRepresentation
from astropy.time import Time

from .offline import _check_time, configure_offline

__all__ = ["propagate_target"]


def propagate_target(target: SkyCoord, epoch: Time) -> SkyCoord:
    """Target position at ``epoch``, applying proper motion if the coordinate carries it.

    Parameters
    ----------
    target : astropy.coordinates.SkyCoord
        Scalar target. If it has proper motions (``pm_ra_cosdec``, ``pm_dec``), its
        ``obstime`` is the catalogue epoch; when ``obstime`` is None, J2000.0 is assumed
        (Gaia DR3 uses J2016.0: set ``obstime`` explicitly for Gaia positions).
    epoch : astropy.time.Time
        Target epoch(s), any shape.

    Returns
    -------
    astropy.coordinates.SkyCoord
        ICRS coordinate with the shape of ``epoch`` when there is proper motion (else the
        target's scalar position, which broadcasts), **without** velocity data and
        without ``obstime``, so downstream transforms do not try to apply space motion
        again. Distance is kept if given. Barnard's star moves 10.4″/yr (facts.md).

    Notes
    -----
    Uses ``SkyCoord.apply_space_motion`` (ERFA ``pmsafe``, rigorous, includes radial
    velocity / perspective acceleration when given). Without a distance ERFA assumes a
    large one; its "distance overridden" warning is silenced here.
    """
    configure_offline()
    epoch = _check_time("epoch", epoch)
    icrs = target.icrs
    diffs = icrs.data.differentials
    has_pm = "s" in diffs
    if has_pm:
        base = target if target.obstime is not None else SkyCoord(icrs, obstime=Time("J2000.0", scale="tt"))
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=erfa.ErfaWarning, message=".*distance overridden.*")
            moved = base.apply_space_motion(new_obstime=epoch).icrs
    else:
        moved = icrs
    sph = moved.spherical
    if isinstance(moved.data, UnitSphericalRepresentation) or sph.distance.unit == u.one:
        return SkyCoord(ra=moved.ra, dec=moved.dec, frame="icrs")
    return SkyCoord(ra=moved.ra, dec=moved.dec, distance=moved.distance, frame="icrs")
