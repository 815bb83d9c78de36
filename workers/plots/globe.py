"""Earth seen by the distant observer, with visibility segments (paper Figs. 2 and 4 left).

Geometry is that of :mod:`workers.geometry`: observer far along +x, rotation axis
(sin θ cos φ, sin θ sin φ, cos θ). The figure is the orthographic view from the observer:
a surface point's observer-frame (y, z) is plotted with +y to the right and +z up, so the
planet turns eastward from left to right on the visible disk, sources *rise* over the left
(western) limb blueshifted and *set* behind the right (eastern) limb redshifted.

A horizontally beamed transmitter (vertical beam width γ) is visible iff
0 ≤ ξ ≤ sin γ (ξ = x/R, the observer's elevation being asin ξ), i.e. within a strip
along the limb; its width in longitude on a parallel of latitude α grows like
sin γ / cos α (tilt 0), so higher latitudes have longer arcs and dwell times.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import axis_rotation_matrix, los_coordinate, surface_position, surface_velocity
from . import _pyplot
from .coastlines import coastline_segments, land_fraction


def sub_observer_phase(central_meridian_deg, tilt_deg=0.0, azimuth_deg=0.0) -> float:
    """Rotation angle Ω t [rad] at which ``central_meridian_deg`` faces the observer.

    Notes
    -----
    The sub-observer direction +x has body-frame rotation phase ψ₀ = atan2(−sin φ,
    cos θ cos φ) (first row of :func:`workers.geometry.axis_rotation_matrix`). With
    ψ = Ω t + δ, the central meridian δ_c is sub-observer when Ω t = ψ₀ − δ_c; for
    θ = φ = 0 this is Ω t = −δ_c (the time-origin convention of the README).
    """
    tilt, az = np.radians(tilt_deg), np.radians(azimuth_deg)
    psi0 = np.arctan2(-np.sin(az), np.cos(tilt) * np.cos(az))
    return float(psi0 - np.radians(central_meridian_deg))


@dataclass(frozen=True)
class VisibilityArc:
    """One contiguous arc of a parallel where a horizon-beamed transmitter is visible.

    Attributes
    ----------
    lat_deg : float
        Latitude of the parallel [deg].
    lon_deg : ndarray, shape (n,)
        Longitudes along the arc, increasing eastward and unwrapped (may leave
        [−180, 180)); the first and last are the interpolated arc ends [deg].
    xi : ndarray, shape (n,)
        ξ = x/R at those points, within [0, sin γ].
    side : str
        ``"rising"`` (western limb, approaching, blueshift), ``"setting"`` (eastern limb,
        receding, redshift) or ``"both"`` when one arc spans both limbs (near a pole).
    """

    lat_deg: float
    lon_deg: np.ndarray
    xi: np.ndarray
    side: str

    @property
    def span_deg(self) -> float:
        """Length of the arc in longitude [deg] (∝ dwell time: Ω × time in the beam)."""
        return float(self.lon_deg[-1] - self.lon_deg[0])

    @property
    def length_rad(self) -> float:
        """Great-circle-free arc length along the parallel in planet radii (span × cos α)."""
        return float(np.radians(self.span_deg) * np.cos(np.radians(self.lat_deg)))


def _edge(xi_of_lon, lon_in, lon_out, sin_gamma, n_iter=40):
    """Arc end between an inside and an outside sample, by bisection on ξ(lon).

    Returns (lon, ξ) of the innermost bracket end, which satisfies 0 ≤ ξ ≤ sin γ and is
    within |lon_out − lon_in| / 2**n_iter of the crossing (1e-13° for 0.1° steps).
    """
    for _ in range(n_iter):
        mid = 0.5 * (lon_in + lon_out)
        x = xi_of_lon(mid)
        if 0.0 <= x <= sin_gamma:
            lon_in = mid
        else:
            lon_out = mid
    return lon_in, xi_of_lon(lon_in)


def visibility_segments(central_meridian_deg, beam_width_deg, tilt_deg=0.0, lat_step_deg=10.0, *,
                        azimuth_deg=0.0, lon_step_deg=0.1):
    """Arcs of each parallel where a horizontally beamed transmitter is visible.

    Parameters
    ----------
    central_meridian_deg : float
        Sub-observer (central) meridian [deg, east positive]; fixes the rotation phase
        through :func:`sub_observer_phase`.
    beam_width_deg : float
        Vertical beam width γ [deg], in (0, 90]. Paper Fig. 2 uses 20° for clarity; the
        simulations 2.9°.
    tilt_deg, azimuth_deg : float
        Axis orientation θ, φ [deg] (θ = 30°, φ = 0: north pole tilted toward the observer).
    lat_step_deg : float
        Spacing of the parallels; latitudes −90 + k·step strictly between the poles [deg].
    lon_step_deg : float
        Sampling step along each parallel [deg]; arc ends are refined by bisection on ξ
        to ~1e-13°.

    Returns
    -------
    list of VisibilityArc
        Sorted by latitude, then longitude. A parallel may give 0, 1 or 2 arcs.

    Notes
    -----
    ξ comes from :func:`workers.geometry.los_coordinate` (x row of paper Eq. 1) and the
    visibility condition is 0 ≤ ξ ≤ sin γ (paper Section 2, horizon beam).
    """
    if not (0.0 < float(beam_width_deg) <= 90.0):
        raise ValueError(f"beam_width_deg: must be within (0, 90] deg, got {beam_width_deg!r}")
    if not (0.0 < float(lat_step_deg) < 90.0):
        raise ValueError(f"lat_step_deg: must be within (0, 90) deg, got {lat_step_deg!r}")
    if not (0.0 < float(lon_step_deg) <= 5.0):
        raise ValueError(f"lon_step_deg: must be within (0, 5] deg, got {lon_step_deg!r}")
    sin_g = float(np.sin(np.radians(beam_width_deg)))
    tilt, az = np.radians(tilt_deg), np.radians(azimuth_deg)
    phase = sub_observer_phase(central_meridian_deg, tilt_deg, azimuth_deg)
    n = int(round(360.0 / lon_step_deg))
    lon = central_meridian_deg - 180.0 + 360.0 * np.arange(n) / n
    lats = np.arange(-90.0 + lat_step_deg, 90.0 - 1e-9, lat_step_deg)
    arcs = []
    for lat in lats:
        xi = los_coordinate(np.radians(lat), np.radians(lon), phase, tilt, az)
        inside = (xi >= 0.0) & (xi <= sin_g)
        if not inside.any():
            continue
        if inside.all():  # the whole parallel is in the strip
            arcs.append(VisibilityArc(float(lat), np.append(lon, lon[0] + 360.0),
                                      np.append(xi, xi[0]), "both"))
            continue
        # roll so the circle starts outside; then runs of `inside` never wrap
        k0 = int(np.argmin(inside))
        lo, x, ins = np.roll(lon, -k0), np.roll(xi, -k0), np.roll(inside, -k0)
        lo = lo + 360.0 * (np.cumsum(np.r_[0, np.diff(lo) < 0]))  # unwrap
        d = np.diff(ins.astype(int))
        starts, stops = np.flatnonzero(d == 1) + 1, np.flatnonzero(d == -1) + 1
        if ins[-1]:
            stops = np.append(stops, n)
        def xi_of_lon(lon_deg, lat=lat):
            return float(los_coordinate(np.radians(lat), np.radians(lon_deg), phase, tilt, az))

        for a, b in zip(starts, stops):  # inside samples a..b-1, a-1 and b (mod n) outside
            lon_a, xi_a = _edge(xi_of_lon, lo[a], lo[a - 1], sin_g)
            lb = lo[b] if b < n else lo[0] + 360.0
            lon_b, xi_b = _edge(xi_of_lon, lo[b - 1], lb, sin_g)
            seg_lon = np.concatenate([[lon_a], lo[a:b], [lon_b]])
            seg_xi = np.concatenate([[xi_a], x[a:b], [xi_b]])
            v = surface_velocity(np.radians(lat), np.radians(seg_lon), phase, tilt, az)[0]
            side = "rising" if np.all(v >= 0) else "setting" if np.all(v <= 0) else "both"
            arcs.append(VisibilityArc(float(lat), seg_lon, seg_xi, side))
    arcs.sort(key=lambda a: (a.lat_deg, a.lon_deg[0]))
    return arcs


def project(lat_deg, lon_deg, central_meridian_deg=0.0, tilt_deg=0.0, azimuth_deg=0.0):
    """Orthographic view from the observer: (y, z) in planet radii, NaN on the far side.

    Parameters
    ----------
    lat_deg, lon_deg : array_like
        Surface points [deg].
    central_meridian_deg, tilt_deg, azimuth_deg : float
        View: sub-observer meridian and axis orientation [deg].

    Returns
    -------
    y, z : ndarray
        Observer-frame coordinates (+y right, +z up as seen by the observer); NaN where
        x < 0 (hidden behind the planet; points within 1e-9 of the limb are kept).
    """
    phase = sub_observer_phase(central_meridian_deg, tilt_deg, azimuth_deg)
    x, y, z = surface_position(np.radians(lat_deg), np.radians(lon_deg), phase,
                               np.radians(tilt_deg), np.radians(azimuth_deg))
    hidden = x < -1e-9  # arc ends interpolated onto the limb keep ξ ≈ 0 within rounding
    return np.where(hidden, np.nan, y), np.where(hidden, np.nan, z)


def _land_image(central_meridian_deg, tilt_deg, azimuth_deg, n_pix=360, resolution_deg=0.25):
    """RGBA orthographic raster of land/sea on the visible disk (transparent outside)."""
    s = (np.arange(n_pix) + 0.5) / n_pix * 2.0 - 1.0
    y, z = np.meshgrid(s, s[::-1])  # row 0 at the top (z = +1)
    r2 = y * y + z * z
    on = r2 < 1.0
    x = np.sqrt(np.clip(1.0 - r2, 0.0, None))
    m = axis_rotation_matrix(np.radians(tilt_deg), np.radians(azimuth_deg))
    body = np.tensordot(m.T, np.stack([x, y, z]), axes=1)  # r' = Mᵀ r
    phase = sub_observer_phase(central_meridian_deg, tilt_deg, azimuth_deg)
    lat = np.degrees(np.arcsin(np.clip(body[2], -1, 1)))
    lon = np.degrees(np.arctan2(body[1], body[0]) - phase)
    _, _, frac = land_fraction(resolution_deg)
    step = 180.0 / frac.shape[0]
    i = np.clip(((lat + 90.0) / step).astype(int), 0, frac.shape[0] - 1)
    j = (np.floor(np.mod(lon + 180.0, 360.0) / step).astype(int)) % frac.shape[1]
    land = frac[i, j] >= 0.5
    img = np.zeros(y.shape + (4,))
    img[...] = (0.86, 0.92, 0.97, 1.0)  # sea
    img[land] = (0.93, 0.90, 0.80, 1.0)  # land
    img[~on] = (1, 1, 1, 0)
    return img


def _lon_label(lon_deg) -> str:
    lon = (float(lon_deg) + 180.0) % 360.0 - 180.0
    if abs(lon) < 1e-9 or abs(abs(lon) - 180.0) < 1e-9:
        return f"{abs(lon):g}°"
    return f"{abs(lon):g}° {'E' if lon > 0 else 'W'}"


def _draw_globe(ax, central_meridian_deg, beam_width_deg, tilt_deg, azimuth_deg, lat_step_deg,
                coast_resolution_deg):
    cm = central_meridian_deg
    view = dict(central_meridian_deg=cm, tilt_deg=tilt_deg, azimuth_deg=azimuth_deg)
    ax.imshow(_land_image(cm, tilt_deg, azimuth_deg), extent=(-1, 1, -1, 1), origin="upper",
              interpolation="nearest", zorder=0)
    # graticule: parallels at the segment latitudes, meridians every 30°
    grid_lon = np.linspace(-180.0, 180.0, 721)
    for lat in np.arange(-90.0 + lat_step_deg, 90.0 - 1e-9, lat_step_deg):
        ax.plot(*project(lat, grid_lon, **view), color="0.55", lw=0.5 if lat else 0.9, zorder=2)
    grid_lat = np.linspace(-90.0, 90.0, 361)
    for lon in np.arange(-180.0, 180.0, 30.0):
        central = abs(((lon - cm + 180.0) % 360.0) - 180.0) < 1e-9
        ax.plot(*project(grid_lat, lon, **view), color="0.35" if central else "0.55",
                lw=1.0 if central else 0.5, ls="--" if central else "-", zorder=2)
    for seg in coastline_segments(coast_resolution_deg):
        ax.plot(*project(seg[:, 1], seg[:, 0], **view), color="0.2", lw=0.6, zorder=3)
    for arc in visibility_segments(cm, beam_width_deg, tilt_deg, lat_step_deg,
                                   azimuth_deg=azimuth_deg):
        ax.plot(*project(arc.lat_deg, arc.lon_deg, **view), color="red", lw=3.2,
                solid_capstyle="butt", zorder=4)
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(t), np.sin(t), color="k", lw=1.2, zorder=5)
    # north pole marker
    py, pz = project(90.0, 0.0, **view)
    if np.isfinite(py):
        ax.plot(py, pz, marker="^", color="navy", ms=5, zorder=6)
        ax.annotate("N", (py, pz), xytext=(4, 3), textcoords="offset points", color="navy",
                    fontsize=8, zorder=6)
    ax.annotate("", xy=(0.35, -1.13), xytext=(-0.35, -1.13),
                arrowprops=dict(arrowstyle="->", color="0.25", lw=1.0), annotation_clip=False)
    ax.text(0.0, -1.19, "rotation (eastward)", ha="center", va="top", fontsize=7.5, color="0.25")
    ax.text(-1.04, 0.0, "rising\n(blueshift)", ha="right", va="center", fontsize=7.5, color="0.25")
    ax.text(1.04, 0.0, "setting\n(redshift)", ha="left", va="center", fontsize=7.5, color="0.25")
    ax.set_xlim(-1.45, 1.45)
    ax.set_ylim(-1.32, 1.12)
    ax.set_aspect("equal")
    ax.set_axis_off()


def plot_visibility_globe(path, central_meridians=(0.0, -30.0, -60.0), beam_width_deg=20.0,
                          tilt_deg=0.0, *, azimuth_deg=0.0, lat_step_deg=10.0,
                          coast_resolution_deg=0.5, title=None):
    """Visibility segments on the rotating Earth (paper Fig. 2; Fig. 4 left for a tilt).

    One panel per central meridian, labelled (A), (B), …: the disk as seen by the observer
    (orthographic, +y right, +z up), land shaded, coastlines, a latitude–longitude grid
    (parallels every ``lat_step_deg``, meridians every 30°, the central meridian dashed)
    and thick red arcs where a horizontally beamed transmitter would be visible
    (:func:`visibility_segments`).

    Parameters
    ----------
    path : str or path-like
        Output image (PNG).
    central_meridians : sequence of float
        Sub-observer meridians [deg, east positive]; paper Fig. 2 uses 0°, 30° W, 60° W.
    beam_width_deg : float
        Schematic vertical beam width γ [deg] (paper: 20° for clarity).
    tilt_deg, azimuth_deg : float
        Axis orientation θ, φ [deg]; paper Fig. 4 (left) is θ = 30°, φ = 0, one panel.
    lat_step_deg : float
        Spacing of the parallels that carry visibility arcs [deg].
    coast_resolution_deg : float
        Resolution of the land fraction contoured into coastlines [deg].
    title : str, optional
        Figure title; a default states γ and the tilt.

    Returns
    -------
    path
    """
    plt = _pyplot()
    cms = [float(c) for c in np.atleast_1d(central_meridians)]
    if not cms:
        raise ValueError("central_meridians: give at least one meridian")
    single = len(cms) == 1
    fig, axes = plt.subplots(1, len(cms), figsize=(5.0, 4.9) if single else (4.2 * len(cms), 4.1),
                             dpi=130, squeeze=False)
    for k, (ax, cm) in enumerate(zip(axes[0], cms)):
        _draw_globe(ax, cm, beam_width_deg, tilt_deg, azimuth_deg, lat_step_deg,
                    coast_resolution_deg)
        label = f"({chr(65 + k)}) " if len(cms) > 1 else ""
        ax.set_title(f"{label}central meridian {_lon_label(cm)}", fontsize=10)
    if title is None:
        tilt_txt = ("axis perpendicular to the line of sight" if tilt_deg == 0 else
                    f"axis tilted {tilt_deg:g}° toward the observer" if azimuth_deg == 0 else
                    f"axis tilt θ = {tilt_deg:g}°, φ = {azimuth_deg:g}°")
        title = (f"Visibility segments (red) of horizontally beamed transmitters, "
                 f"γ = {beam_width_deg:g}°, {tilt_txt}")
        if single:
            title = title.replace(" of horizontally beamed transmitters,", ",\n")
    fig.suptitle(title, fontsize=10.5)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.83 if single else 0.86,
                        wspace=0.02)
    fig.savefig(path)
    plt.close(fig)
    return path
