"""Offline astropy set-up for the ephemeris package: bundled IERS tables, no downloads.

Everything in :mod:`mission.campaign.ephemeris` runs without a network: IERS auto-download
is off, the IERS tables (UT1-UTC, polar motion, leap seconds, which the UTC→UT1/TT time-scale
conversions need) are the bundled ones (``astropy-iers-data``), and the solar-system
ephemeris is astropy's ``"builtin"`` one, chosen per call (never globally).
:func:`configure_offline` is the single place that touches astropy's configuration; every
public function of the package calls it first (it is idempotent and cheap).
:func:`_check_time` is the shared guard that inputs are astropy ``Time`` values.

No paper equation lives here; the accuracy notes (IERS table range, extrapolation cost)
come from facts.md.
"""

from __future__ import annotations

from astropy.time import Time
from astropy.utils import iers

__all__ = ["configure_offline"]


# --------------------------------------------------------------------------- offline setup
def configure_offline() -> None:
    """Make astropy's Earth-orientation machinery work offline, without hangs or errors.

    Sets, in ``astropy.utils.iers.conf`` (process-wide, idempotent; the only configuration
    this package ever changes):

    * ``auto_download = False``: use the bundled IERS-A/B and leap-second tables; never
      fetch. Must be in place before the first ``Time`` scale conversion or coordinate
      transform, so every public function of the package calls this first.
    * ``auto_max_age = None``: with downloads off, astropy otherwise *raises* for times past
      the table's predictive range once the bundled table is older than 30 days. With
      ``None`` it extrapolates (UT1-UTC and polar motion held at the last tabulated value).
      The bundled table covers dates to about 2027-12 (facts.md); later dates are degraded
      at the level of ~1 s of UT1 per year or so (≈ 0.004° of rotation phase per second of
      UT1 error) and ~0.3″ of polar motion, negligible for planning.
      :func:`~.moon.moon_view_of_earth` warns when it is extrapolating.
    * ``iers_degraded_accuracy = "warn"``: for IERS-B-only use outside the table, warn
      instead of raising.

    Nothing else is set: the solar-system ephemeris is chosen per call, never globally.

    Returns
    -------
    None
    """
    iers.conf.auto_download = False
    iers.conf.auto_max_age = None
    iers.conf.iers_degraded_accuracy = "warn"


# ----------------------------------------------------------------------- input checks
def _check_time(name: str, times) -> Time:
    if not isinstance(times, Time):
        raise ValueError(f"{name}={times!r} is not an astropy Time: pass astropy.time.Time values")
    return times
