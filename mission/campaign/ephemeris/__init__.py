"""Planner geometry from astropy, fully offline: Earth seen from the Moon, visibility, Doppler.

Everything here runs without a network: IERS auto-download is off, IERS tables are the
bundled ones (``astropy-iers-data``), and the solar-system ephemeris is astropy's
``"builtin"`` one (ERFA ``epv00`` for the Earth, ``moon98`` for the Moon), selected per call
with ``ephemeris="builtin"`` or ``with solar_system_ephemeris.set("builtin")``.
:func:`configure_offline` is the single place that touches astropy's configuration; every
public function calls it first (it is idempotent and cheap).

Units at this API edge: astropy ``Time``, ``EarthLocation`` and ``SkyCoord`` in; plain
float arrays out, with the unit in the field or argument name (``_rad``, ``_deg``,
``_m``, ``_ms``, ``_s``). ``workers/`` kernels take these floats directly.

One job per module (imports run downwards only):

* :mod:`.offline` — :func:`configure_offline` (bundled IERS tables, no downloads) and the
  ``Time`` input check;
* :mod:`.frame` — the paper's Moon-based observer frame (+x Earth→Moon, z lunar orbit
  normal; paper Eqs. 1-4) and Earth's orientation (CIP, ERA, polar motion) in it;
* :mod:`.moon` — :class:`MoonView`: θ, φ, ψ of Earth seen from the Moon, their rates and
  the Earth–Moon velocity, from the ephemeris, interpolated, or the paper's Section 5
  approximation;
* :mod:`.targets` — :func:`propagate_target`: proper motion to the epoch observed;
* :mod:`.diurnal` — Earth's rotation in closed form (hour angle, altitude, the diurnal v_bc
  and light-time terms) around astropy's CIRS directions, for the fast planning path;
* :mod:`.sites` — target and Sun altitude at a ground site, culmination checks and
  observing windows;
* :mod:`.barycentric` — :func:`barycentric_velocity`: the site's velocity toward the
  target (Wright & Eastman 2014, Eq. 28), :func:`barycentric_light_time` (BJD_TDB − TDB),
  and their splined versions for long plans (:func:`barycentric_terms_splined`, :func:`tdb_minus_tt`).
"""

from .barycentric import barycentric_light_time, barycentric_terms_splined, barycentric_velocity, tdb_minus_tt
from .moon import (
    OMEGA_EARTH_RAD_S,
    PAPER_THETA_DEG,
    SIDEREAL_MONTH_S,
    MoonView,
    moon_view_interpolated,
    moon_view_of_earth,
    paper_moon_approximation,
)
from .offline import configure_offline
from .sites import max_altitude_deg, never_rises, observing_windows, sun_altitude, target_altitude
from .targets import propagate_target

__all__ = [
    "SIDEREAL_MONTH_S",
    "OMEGA_EARTH_RAD_S",
    "PAPER_THETA_DEG",
    "MoonView",
    "configure_offline",
    "moon_view_of_earth",
    "moon_view_interpolated",
    "paper_moon_approximation",
    "target_altitude",
    "sun_altitude",
    "observing_windows",
    "max_altitude_deg",
    "never_rises",
    "propagate_target",
    "barycentric_velocity",
    "barycentric_light_time",
    "barycentric_terms_splined",
    "tdb_minus_tt",
]
