"""Earth seen from the Moon: (θ, φ, ψ), their rates and the Earth–Moon velocity, per time sample.

:func:`moon_view_of_earth` evaluates the paper's Moon-based observer geometry (paper
Eqs. 1-4, in the frame described in :mod:`.frame`) from the builtin ephemeris, with rates
by central differences; :func:`moon_view_interpolated` does the same on coarse nodes with
cubic splines for long, dense grids; :func:`paper_moon_approximation` is the paper's own
simplification (Section 5: θ = 23.4° fixed, φ uniform with the 27.3-day period), to be
shown beside the ephemeris. All three return a :class:`MoonView`.

Units at this API edge: astropy ``Time`` in; plain float arrays out, with the unit in the
field name (``_rad``, ``_m``, ``_ms``, ``_s``). ``workers/`` kernels take these floats
directly.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import erfa
import numpy as np
from astropy import units as u
from astropy.time import Time
from astropy.utils.exceptions import AstropyWarning

from workers.geometry import SIDEREAL_MONTH

from .frame import _TWO_PI, _geometry, _wrap_pi
from .offline import _check_time, configure_offline

__all__ = [
    "SIDEREAL_MONTH_S",
    "OMEGA_EARTH_RAD_S",
    "PAPER_THETA_DEG",
    "MoonView",
    "moon_view_of_earth",
    "moon_view_interpolated",
    "paper_moon_approximation",
]

#: Sidereal month (Moon's orbital period relative to the stars), s: 27.321662 d (one value,
#: :data:`workers.geometry.SIDEREAL_MONTH`).
SIDEREAL_MONTH_S = SIDEREAL_MONTH
#: Earth's mean angular velocity relative to the stars (IERS conventions), rad/s.
#: 2π / OMEGA_EARTH_RAD_S = 23.9345 h.
OMEGA_EARTH_RAD_S = 7.292_115_0e-5
#: The paper's fixed tilt for Moon-based observation (Section 5), degrees.
PAPER_THETA_DEG = 23.4
#: Mean Earth–Moon distance, m (used only by the paper approximation).
_MEAN_EARTH_MOON_M = 384_400e3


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
        is absorbed by φ. This is the Ω of B = RΩ/c (paper Eq. 3); the range rate to the
        Moon also carries the frame's rotation (``frame_rate_rad_s``), 3–4 % of it.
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
    frame_rate_rad_s : numpy.ndarray
        ω_f = |r × v|/|r|², rad/s: the frame's rotation rate about its z axis (the Moon's
        orbital angular rate, ≈ 2.66e-6 ± 13 %), ω_f ẑ = x̂ × dx̂/dt exactly. A surface point
        moves in the frame with angular velocity Ω p̂ − ω_f ẑ, so its range rate to the Moon
        carries −ω_f besides the spin (``workers.geometry.track``; ≈ 3.7 % of the Doppler).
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
    frame_rate_rad_s: np.ndarray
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
        frame_rate_rad_s=shaped(g["frame_rate"][c]),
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
    ψ - Ω⊕ (t - t_node0) (unwrapped), the rates, distance, radial velocity and frame rate; the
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
        frame_rate_rad_s=shaped(spl(nodes.frame_rate_rad_s)),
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
    * distance = 384 400 km, radial velocity = 0 (the paper has neither), θ̇ = 0, frame
      rate 2π/P_sid.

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
        frame_rate_rad_s=np.full(dt.shape, n_moon),
        source="paper",
    )
