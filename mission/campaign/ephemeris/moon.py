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
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import erfa
import numpy as np
from astropy import units as u
from astropy.coordinates import (
    AltAz,
    EarthLocation,
    SkyCoord,
    UnitSphericalRepresentation,
    get_body,
    get_body_barycentric_posvel,
    solar_system_ephemeris,
)
from astropy.time import Time
from astropy.utils import iers
from astropy.utils.exceptions import AstropyWarning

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
]

#: Sidereal month (Moon's orbital period relative to the stars), s: 27.321662 d.
SIDEREAL_MONTH_S = 27.321_662 * 86400.0
#: Earth's mean angular velocity relative to the stars (IERS conventions), rad/s.
#: 2π / OMEGA_EARTH_RAD_S = 23.9345 h.
OMEGA_EARTH_RAD_S = 7.292_115_0e-5
#: The paper's fixed tilt for Moon-based observation (Section 5), degrees.
PAPER_THETA_DEG = 23.4
#: Mean Earth–Moon distance, m (used only by the paper approximation).
_MEAN_EARTH_MOON_M = 384_400e3

_TWO_PI = 2.0 * np.pi


# --------------------------------------------------------------------------- offline setup
def configure_offline() -> None:
    """Make astropy's Earth-orientation machinery work offline, without hangs or errors.

    Sets, in ``astropy.utils.iers.conf`` (process-wide, idempotent; the only configuration
    this module ever changes):

    * ``auto_download = False``: use the bundled IERS-A/B and leap-second tables; never
      fetch. Must be in place before the first ``Time`` scale conversion or coordinate
      transform, so every public function here calls this first.
    * ``auto_max_age = None``: with downloads off, astropy otherwise *raises* for times past
      the table's predictive range once the bundled table is older than 30 days. With
      ``None`` it extrapolates (UT1-UTC and polar motion held at the last tabulated value).
      The bundled table covers dates to about 2027-12 (facts.md); later dates are degraded
      at the level of ~1 s of UT1 per year or so (≈ 0.004° of rotation phase per second of
      UT1 error) and ~0.3″ of polar motion, negligible for planning.
      :func:`moon_view_of_earth` warns when it is extrapolating.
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


# ------------------------------------------------------------------------------ helpers
def _check_time(name: str, times) -> Time:
    if not isinstance(times, Time):
        raise ValueError(f"{name}={times!r} is not an astropy Time: pass astropy.time.Time values")
    return times


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _wrap_pi(a):
    return (np.asarray(a) + np.pi) % _TWO_PI - np.pi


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
        vrad=_dot(v, x), x=x, y=y, z=z, pole=pole, extrapolated=extrapolated,
    )


# ------------------------------------------------------------------------- Moon geometry
@dataclass(frozen=True)
class MoonView:
    """Earth as seen from the Moon, per time sample, in the paper's (θ, φ, ψ) frame.

    All arrays have the shape of ``times``. Angles in radians, rates in rad/s.

    Attributes
    ----------
    times : astropy.time.Time
        The sample times.
    theta_rad, phi_rad : numpy.ndarray
        Axis tilt θ ∈ [0, π] and azimuth φ ∈ (-π, π]: the spin axis (CIP) is
        (sinθ cosφ, sinθ sinφ, cosθ) in the frame (+x Earth→Moon, z lunar orbit normal).
    psi_rad : numpy.ndarray
        Rotation phase ψ ∈ [0, 2π): Greenwich on the equator (lat 0, lon 0) is at
        R(θ, φ)·(cos ψ, sin ψ, 0), R = Rz(φ)·Ry(θ) the paper's Eq. 1 matrix. A surface
        point at east longitude λ has phase ψ + λ, so ψ is the paper's Ωt.
    theta_rate_rad_s, phi_rate_rad_s, psi_rate_rad_s : numpy.ndarray
        dθ/dt, dφ/dt, dψ/dt (central differences, see :func:`moon_view_of_earth`).
        dψ/dt is Earth's *sidereal* rate to ~1e-4 (2π/ψ̇ ≈ 23.93 h): the frame's rotation
        is absorbed by φ. This is the Ω that sets the Doppler scale B = RΩ/c (paper Eq. 3).
    sub_observer_lat_rad, sub_observer_lon_rad : numpy.ndarray
        Geodetic-sphere latitude and east longitude of the sub-Moon point (Moon direction
        in ITRS). Latitude = asin(sinθ cosφ); longitude = atan2(-sinφ, cosθ cosφ) - ψ.
    apparent_period_s : numpy.ndarray
        2π / |d(sub_observer_lon)/dt|: the period with which the same meridian faces the
        Moon again, ≈ 24.84 h on average (the lunar day), varying by ≈ ±1 % through the
        month because the Moon's orbital rate varies. The spectrogram's pattern repeats
        on this period, not on 2π/ψ̇.
    distance_m : numpy.ndarray
        Earth-centre to Moon-centre distance, m.
    radial_velocity_ms : numpy.ndarray
        d|r|/dt, m/s, positive = receding (Moon moving away), within about ±74 m/s.
    source : str
        ``"ephemeris"`` or ``"paper"`` (:func:`paper_moon_approximation`).
    x_hat, y_hat, z_hat, pole : numpy.ndarray or None
        Frame axes and the CIP as unit vectors in GCRS (≡ ICRS) axes, shape
        ``times.shape + (3,)``; None for the paper approximation.
    """

    times: Time
    theta_rad: np.ndarray
    phi_rad: np.ndarray
    psi_rad: np.ndarray
    theta_rate_rad_s: np.ndarray
    phi_rate_rad_s: np.ndarray
    psi_rate_rad_s: np.ndarray
    sub_observer_lat_rad: np.ndarray
    sub_observer_lon_rad: np.ndarray
    apparent_period_s: np.ndarray
    distance_m: np.ndarray
    radial_velocity_ms: np.ndarray
    source: str = "ephemeris"
    x_hat: np.ndarray | None = field(default=None, repr=False)
    y_hat: np.ndarray | None = field(default=None, repr=False)
    z_hat: np.ndarray | None = field(default=None, repr=False)
    pole: np.ndarray | None = field(default=None, repr=False)

    @property
    def spin_period_s(self) -> np.ndarray:
        """2π / (dψ/dt), s: ≈ 23.93 h (sidereal day)."""
        return _TWO_PI / self.psi_rate_rad_s

    @property
    def beta_radial(self) -> np.ndarray:
        """Earth–Moon radial velocity over c (receding positive), for ``workers.orbit.doppler_factor``."""
        return self.radial_velocity_ms / 299_792_458.0


def moon_view_of_earth(times: Time, *, rate_step_s: float = 60.0) -> MoonView:
    """Earth's spin-axis orientation and rotation phase as seen from the Moon, from the ephemeris.

    Parameters
    ----------
    times : astropy.time.Time
        Sample times, any shape (scalar allowed). Any scale; converted internally.
    rate_step_s : float, optional
        Half-width of the central difference used for the rates, seconds, in (0, 3600]
        (default 60 s; truncation error ~ (Δ²/6)·d³/dt³, < 1e-9 relative for ψ).

    Returns
    -------
    MoonView
        Per-sample θ, φ, ψ, their rates, sub-observer point, apparent period, Earth–Moon
        distance and radial velocity, and the frame vectors (see :class:`MoonView`).

    Warns
    -----
    AstropyWarning
        If some times are beyond the bundled IERS table (UT1 and polar motion extrapolated).

    Notes
    -----
    Geometry (facts.md "Earth seen from the Moon"; paper Eqs. 1-4): r, v = geometric
    geocentric position and velocity of the Moon from the builtin ephemeris (no light
    time, 1.3 s, and no aberration: both shift directions by < 1″); x = r/|r|,
    z = r × v / |r × v|, y = z × x. The pole is the CIP of IAU 2006/2000A; ψ uses the full
    GCRS→ITRS rotation (ERA from UT1 and polar motion). The observer is the Moon's centre;
    a site on the lunar surface sees Earth from a direction up to 0.26° (R_moon / |r|)
    away, not modelled here.

    Cost: one ephemeris + precession-nutation evaluation per sample at t - Δ, t, t + Δ,
    ≈ 0.3-0.5 ms per sample after the first call (which loads the IERS table, ~0.6 s).
    For long, dense grids use :func:`moon_view_interpolated`.
    """
    configure_offline()
    times = _check_time("times", times)
    if not (np.isfinite(rate_step_s) and 0.0 < rate_step_s <= 3600.0):
        raise ValueError(f"rate_step_s={rate_step_s!r} is out of range: must be in (0, 3600] s")
    shape = times.shape
    flat = times.ravel() if shape else times.reshape((1,))
    n = flat.size
    offsets = np.concatenate([np.zeros(n), -rate_step_s * np.ones(n), rate_step_s * np.ones(n)])
    with warnings.catch_warnings():
        # ERFA flags leap-second-table "dubious years" past the bundled tables; the single
        # AstropyWarning below says the same once, with its consequence.
        warnings.filterwarnings("ignore", category=erfa.ErfaWarning, message=".*dubious year.*")
        stacked = flat[np.tile(np.arange(n), 3)] + offsets * u.s
        g = _geometry(stacked)
    if g["extrapolated"]:
        warnings.warn(
            "moon_view_of_earth: some times are beyond the bundled IERS table; UT1-UTC and "
            "polar motion are extrapolated (rotation phase degraded at the ~0.01 deg level)",
            AstropyWarning,
            stacklevel=2,
        )
    c, lo, hi = slice(0, n), slice(n, 2 * n), slice(2 * n, 3 * n)

    def rate(key: str, wrap: bool) -> np.ndarray:
        d = g[key][hi] - g[key][lo]
        return (_wrap_pi(d) if wrap else d) / (2.0 * rate_step_s)

    lon_rate = rate("sub_lon", True)

    def shaped(a):
        return a.reshape(shape + a.shape[1:])

    return MoonView(
        times=times,
        theta_rad=shaped(g["theta"][c]),
        phi_rad=shaped(g["phi"][c]),
        psi_rad=shaped(g["psi"][c]),
        theta_rate_rad_s=shaped(rate("theta", False)),
        phi_rate_rad_s=shaped(rate("phi", True)),
        psi_rate_rad_s=shaped(rate("psi", True)),
        sub_observer_lat_rad=shaped(g["sub_lat"][c]),
        sub_observer_lon_rad=shaped(g["sub_lon"][c]),
        apparent_period_s=shaped(_TWO_PI / np.abs(lon_rate)),
        distance_m=shaped(g["dist"][c]),
        radial_velocity_ms=shaped(g["vrad"][c]),
        source="ephemeris",
        x_hat=shaped(g["x"][c]),
        y_hat=shaped(g["y"][c]),
        z_hat=shaped(g["z"][c]),
        pole=shaped(g["pole"][c]),
    )


def moon_view_interpolated(times: Time, *, node_step_s: float = 1800.0) -> MoonView:
    """:func:`moon_view_of_earth` evaluated on coarse nodes and interpolated with cubic splines.

    Parameters
    ----------
    times : astropy.time.Time
        Sample times, any shape, any order.
    node_step_s : float, optional
        Node spacing, seconds, in [60, 21600] (default 1800 s = 30 min). Nodes cover
        [min(times) - 2 step, max(times) + 2 step].

    Returns
    -------
    MoonView
        Same fields as :func:`moon_view_of_earth`; the frame vectors are None.

    Notes
    -----
    Splines (``scipy.interpolate.CubicSpline``) run through θ, unwrapped φ, the slow residual
    ψ - Ω⊕ (t - t_node0) (unwrapped), the rates, distance and radial velocity; the
    sub-observer latitude and longitude are recomputed from the interpolated (θ, φ, ψ)
    with asin(sinθ cosφ) and atan2(-sinφ, cosθ cosφ) - ψ, which hold exactly at the nodes.
    Measured against direct evaluation at random times over 30 days with 30-min nodes
    (tests/test_ephemeris.py): |Δθ|, |Δφ|, |Δψ| < 1e-10 rad, |Δv_r| < 1e-6 m/s, relative
    apparent-period error < 1e-8. The sub-observer point differs from the direct (ITRS)
    one by ≤ 2e-6 rad (0.4″): that is polar motion, which the (θ, φ, ψ) formulas built on
    the CIP leave out. Cost is that of len(nodes) direct samples.
    """
    from scipy.interpolate import CubicSpline

    configure_offline()
    times = _check_time("times", times)
    if not (np.isfinite(node_step_s) and 60.0 <= node_step_s <= 21600.0):
        raise ValueError(f"node_step_s={node_step_s!r} is out of range: must be in [60, 21600] s")
    flat = times.ravel() if times.shape else times.reshape((1,))
    t0 = flat.min() - 2 * node_step_s * u.s
    span = ((flat.max() - t0).to_value(u.s)) + 2 * node_step_s
    nodes_s = np.arange(0.0, span + node_step_s, node_step_s)
    nodes = moon_view_of_earth(t0 + nodes_s * u.s)
    ts = (flat - t0).to_value(u.s)

    def spl(a):
        return CubicSpline(nodes_s, a)(ts)

    theta = spl(nodes.theta_rad)
    phi = _wrap_pi(spl(np.unwrap(nodes.phi_rad)))
    psi_res = np.unwrap(nodes.psi_rad - OMEGA_EARTH_RAD_S * nodes_s)
    psi = (spl(psi_res) + OMEGA_EARTH_RAD_S * ts) % _TWO_PI
    lon_rate = _TWO_PI / nodes.apparent_period_s  # magnitude; smooth
    ct, cp, sp = np.cos(theta), np.cos(phi), np.sin(phi)
    shape = times.shape

    def shaped(a):
        return np.asarray(a).reshape(shape)

    return MoonView(
        times=times,
        theta_rad=shaped(theta),
        phi_rad=shaped(phi),
        psi_rad=shaped(psi),
        theta_rate_rad_s=shaped(spl(nodes.theta_rate_rad_s)),
        phi_rate_rad_s=shaped(spl(nodes.phi_rate_rad_s)),
        psi_rate_rad_s=shaped(spl(nodes.psi_rate_rad_s)),
        sub_observer_lat_rad=shaped(np.arcsin(np.clip(np.sin(theta) * cp, -1, 1))),
        sub_observer_lon_rad=shaped(_wrap_pi(np.arctan2(-sp, ct * cp) - psi)),
        apparent_period_s=shaped(_TWO_PI / spl(lon_rate)),
        distance_m=shaped(spl(nodes.distance_m)),
        radial_velocity_ms=shaped(spl(nodes.radial_velocity_ms)),
        source="ephemeris",
    )


def paper_moon_approximation(times: Time, t0: Time) -> MoonView:
    """The paper's Moon-based geometry: θ = 23.4° fixed, φ uniform with the 27.3-day period.

    Parameters
    ----------
    times : astropy.time.Time
        Sample times, any shape.
    t0 : astropy.time.Time
        Scalar anchor time at which φ and ψ are matched to the ephemeris.

    Returns
    -------
    MoonView
        ``source="paper"``; frame vectors are None.

    Notes
    -----
    Paper Section 5 (last paragraphs): "θ = 23.4° remains fixed, φ varies at a constant rate
    with a period of 27.3 days". Choices made here, so it can be shown beside
    :func:`moon_view_of_earth`:

    * φ(t) = φ_eph(t0) - 2π (t - t0) / P_sid, P_sid = 27.321662 d. The sign is *negative*:
      the frame turns with the Moon (counter-clockwise about z), so the fixed spin axis
      turns clockwise in it (the ephemeris's dφ/dt is negative, varying by ±13 %).
    * ψ(t) = ψ_eph(t0) + Ω⊕ (t - t0), Ω⊕ = OMEGA_EARTH_RAD_S. For a frame turning uniformly
      about a fixed z with the axis fixed in inertial space, the basis R(θ, φ(t)) turns with
      the frame, so ψ advances exactly at the sidereal rate.
    * Sub-observer latitude asin(sinθ cosφ), longitude atan2(-sinφ, cosθ cosφ) - ψ. Its
      mean apparent period is 2π/(Ω⊕ - 2π/P_sid) = 24.84 h.
    * distance = 384 400 km, radial velocity = 0 (the paper has neither), θ̇ = 0.

    The approximation is off from the ephemeris by up to ≈ 5° in θ and ≈ 4.6°-5.6° in
    sub-observer latitude (facts.md), and its φ drifts away over days because the real
    rate is not uniform.
    """
    configure_offline()
    times = _check_time("times", times)
    t0 = _check_time("t0", t0)
    if t0.shape != ():
        raise ValueError(f"t0 has shape {t0.shape}: must be a scalar Time")
    anchor = moon_view_of_earth(t0)
    dt = np.asarray((times - t0).to_value(u.s), dtype=float)
    n_moon = _TWO_PI / SIDEREAL_MONTH_S
    theta = np.full(dt.shape, np.radians(PAPER_THETA_DEG))
    phi = _wrap_pi(float(anchor.phi_rad) - n_moon * dt)
    psi = (float(anchor.psi_rad) + OMEGA_EARTH_RAD_S * dt) % _TWO_PI
    ct, cp, sp = np.cos(theta), np.cos(phi), np.sin(phi)
    # d/dt atan2(-sinφ, cosθ cosφ) = -φ̇ cosθ / (cos²θ cos²φ + sin²φ)
    beta_rate = n_moon * ct / (ct**2 * cp**2 + sp**2)
    lon_rate = beta_rate - OMEGA_EARTH_RAD_S
    return MoonView(
        times=times,
        theta_rad=theta,
        phi_rad=phi,
        psi_rad=psi,
        theta_rate_rad_s=np.zeros(dt.shape),
        phi_rate_rad_s=np.full(dt.shape, -n_moon),
        psi_rate_rad_s=np.full(dt.shape, OMEGA_EARTH_RAD_S),
        sub_observer_lat_rad=np.arcsin(np.sin(theta) * cp),
        sub_observer_lon_rad=_wrap_pi(np.arctan2(-sp, ct * cp) - psi),
        apparent_period_s=_TWO_PI / np.abs(lon_rate),
        distance_m=np.full(dt.shape, _MEAN_EARTH_MOON_M),
        radial_velocity_ms=np.zeros(dt.shape),
        source="paper",
    )


# ------------------------------------------------------------------- ground visibility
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
