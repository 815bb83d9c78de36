"""World maps in equirectangular (plate carrée) projection: paper Figs. 1 and 7.

Longitude east positive on the horizontal axis (−180° to 180°), latitude on the vertical
axis, one degree the same length on both. Coastlines come from :mod:`.coastlines`
(the land mask shipped with ``global-land-mask``; no download).
"""
from __future__ import annotations

import numpy as np

from ..units import unit_label
from . import _pyplot
from .coastlines import coastline_segments


def add_coastlines(ax, *, resolution_deg=0.5, color="0.15", lw=0.6, zorder=3):
    """Draw coastlines (lon, lat in degrees) on a matplotlib axes; returns the axes."""
    from matplotlib.collections import LineCollection

    ax.add_collection(LineCollection(coastline_segments(resolution_deg), colors=color,
                                     linewidths=lw, zorder=zorder))
    return ax


def _lonlat_axes(ax, title=None):
    ax.set_xlim(-180, 180)
    ax.set_ylim(-90, 90)
    ax.set_aspect("equal")
    ax.set_xticks(np.arange(-180, 181, 60))
    ax.set_yticks(np.arange(-90, 91, 30))
    ax.set_xlabel("longitude [deg, east positive]")
    ax.set_ylabel("latitude [deg]")
    ax.grid(color="0.6", lw=0.4, alpha=0.6)
    if title:
        ax.set_title(title, fontsize=10)


def _edges(centres, lo, hi):
    """Cell edges of sorted cell centres, clipped to [lo, hi]."""
    c = np.asarray(centres, float)
    if c.size == 1:
        return np.array([lo, hi], float)
    mid = 0.5 * (c[1:] + c[:-1])
    e = np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])
    return np.clip(e, lo, hi)


def _grid(lat_deg, lon_deg, values2d, name):
    """Validate a (n_lat, n_lon) map on 1-D centres; sort latitude, wrap lon to [−180, 180)."""
    lat = np.asarray(lat_deg, float).ravel()
    lon = np.asarray(lon_deg, float).ravel()
    v = np.asarray(values2d, float)
    if v.shape != (lat.size, lon.size):
        raise ValueError(f"{name}: expected shape (n_lat, n_lon) = {(lat.size, lon.size)} to match "
                         f"lat_deg and lon_deg, got {v.shape}; transpose a (lon, lat) array")
    if np.any(np.abs(lat) > 90):
        raise ValueError("lat_deg: must be within [-90, 90] deg")
    lon = (lon + 180.0) % 360.0 - 180.0
    jo, io = np.argsort(lon, kind="stable"), np.argsort(lat, kind="stable")
    return lat[io], lon[jo], v[np.ix_(io, jo)]


def _mesh(ax, lat, lon, v, *, cmap, vmin, vmax, units, label, coast_color, norm=None):
    kw = {"norm": norm} if norm is not None else {"vmin": vmin, "vmax": vmax}
    im = ax.pcolormesh(_edges(lon, -180, 180), _edges(lat, -90, 90), v, cmap=cmap,
                       shading="flat", zorder=1, rasterized=True, **kw)
    add_coastlines(ax, color=coast_color, lw=0.7)
    cb = ax.figure.colorbar(im, ax=ax, shrink=0.82, pad=0.02)
    units = unit_label(units) if units else units
    power = _colorbar_power(cb, v)  # the power of ten goes into the label, not an offset text by the title
    units = " ".join(x for x in (power, units) if x)
    cb.set_label(f"{label} [{units}]" if units else label)
    return im


def _colorbar_power(cb, values) -> str:
    """Tick labels of ``cb`` without matplotlib's offset text ("1e8" at the bar's top, where it
    ran into the panel title): values of 10³ and above (or below 10⁻²) are labelled in units
    of 10^k, and the returned "10ᵏ" goes into the colour-bar label ("" when not needed)."""
    from matplotlib.ticker import FuncFormatter, ScalarFormatter

    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    big = float(np.max(np.abs(v))) if v.size else 0.0
    k = int(np.floor(np.log10(big))) if big > 0 else 0
    if -2 <= k < 3:
        fmt = ScalarFormatter(useOffset=False)
        fmt.set_scientific(False)
        cb.ax.yaxis.set_major_formatter(fmt)
        return ""
    cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda t, _: f"{t / 10.0 ** k:.3g}"))
    from .spectrogram import power_of_ten

    return power_of_ten(k)


def is_signed(*maps, tol: float = 0.05) -> bool:
    """True when a map has negative values beyond ``tol`` of its largest |value| (a signed
    quantity, e.g. odd-mode maps, drawn with a diverging colour map centred on 0)."""
    peak = max(float(np.nanmax(np.abs(m))) for m in maps)
    return peak > 0 and min(float(np.nanmin(m)) for m in maps) < -tol * peak


def plot_city_map(lat_deg, lon_deg, population, path, *, title=None, min_population=None,
                  size_per_million=10.0):
    """Cities as points with area ∝ population, over coastlines (paper Fig. 1).

    Parameters
    ----------
    lat_deg, lon_deg : array_like, shape (N,)
        City coordinates [deg, east positive].
    population : array_like, shape (N,)
        Populations (the transmitter powers of the paper's simulation).
    path : str or path-like
        Output image (PNG).
    title : str, optional
        Default: "Cities with population ≥ <min>" and the count.
    min_population : float, optional
        Threshold quoted in the default title (default: the smallest population given).
    size_per_million : float
        Marker area [pt²] per million people; the area is strictly proportional to
        population.

    Returns
    -------
    path
    """
    plt = _pyplot()
    lat = np.asarray(lat_deg, float).ravel()
    lon = (np.asarray(lon_deg, float).ravel() + 180.0) % 360.0 - 180.0
    pop = np.asarray(population, float).ravel()
    if not (lat.size == lon.size == pop.size) or pop.size == 0:
        raise ValueError(f"plot_city_map: lat_deg, lon_deg and population need equal non-zero "
                         f"lengths, got {lat.size}, {lon.size}, {pop.size}")
    if np.any(pop < 0) or not np.all(np.isfinite(pop)):
        raise ValueError("population: must be finite and non-negative")
    order = np.argsort(-pop)  # big cities below small ones
    fig, ax = plt.subplots(figsize=(11, 5.9), dpi=120)
    ax.set_facecolor((0.93, 0.96, 0.99))
    add_coastlines(ax, color="0.35", lw=0.6, zorder=1)
    ax.scatter(lon[order], lat[order], s=size_per_million * pop[order] / 1e6, c="crimson",
               alpha=0.45, linewidths=0.2, edgecolors="darkred", zorder=2)
    _lonlat_axes(ax)
    for ref in (1e5, 1e6, 1e7):
        ax.scatter([], [], s=size_per_million * ref / 1e6, c="crimson", alpha=0.45,
                   edgecolors="darkred", linewidths=0.2, label=f"{ref:,.0f}")
    ax.legend(title="population", loc="lower left", fontsize=8, title_fontsize=8,
              labelspacing=1.2, borderpad=0.9, framealpha=0.9)
    pmin = float(pop.min()) if min_population is None else float(min_population)
    ax.set_title(title or f"Cities with population ≥ {pmin:,.0f} (N = {pop.size:,}); "
                          "marker area ∝ population", fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


SIGMA_NOTE = ("σ includes the prior: in null-space directions (modes the data cannot see) it is "
              "the prior's σ, not a measurement")


def plot_map(lat_deg, lon_deg, values2d, path, *, title, units, sigma=None, cmap="inferno",
             sigma_cmap="viridis", vmin=None, vmax=None, label="intensity",
             coast_color="white", sigma_note=None):
    """A reconstructed (or any) map on a lat–lon grid with coastlines (paper Fig. 7).

    Parameters
    ----------
    lat_deg : array_like, shape (n_lat,)
        Cell-centre latitudes [deg].
    lon_deg : array_like, shape (n_lon,)
        Cell-centre longitudes [deg]; any range (wrapped to [−180, 180)).
    values2d : array_like or xarray.DataArray, shape (n_lat, n_lon)
        Map values, e.g. power per steradian.
    path : str or path-like
        Output image (PNG).
    title : str
        Panel title.
    units : str
        Units of ``values2d`` (colour-bar label).
    sigma : array_like, shape (n_lat, n_lon), optional
        Posterior standard deviation; drawn as a second panel below, same units.
    cmap, sigma_cmap : str
        Colour maps of the map and of its uncertainty.
    vmin, vmax : float, optional
        Colour limits of the map (default: data range).
    label : str
        Quantity name for the colour bar.
    coast_color : str
        Coastline colour (white reads well on dark colour maps).
    sigma_note : str, optional
        Caption under the σ panel (default :data:`SIGMA_NOTE`: σ is prior-dominated in the
        null space, paper Sec. 3).

    Returns
    -------
    path
    """
    plt = _pyplot()
    lat, lon, v = _grid(lat_deg, lon_deg, values2d, "values2d")
    n = 1 if sigma is None else 2
    fig, axes = plt.subplots(n, 1, figsize=(9.6, 4.9 * n), dpi=120, squeeze=False)
    ax = axes[0, 0]
    _mesh(ax, lat, lon, v, cmap=cmap, vmin=vmin, vmax=vmax, units=units, label=label,
          coast_color=coast_color)
    _lonlat_axes(ax, title)
    if sigma is not None:
        _, _, s = _grid(lat_deg, lon_deg, sigma, "sigma")
        ax = axes[1, 0]
        _mesh(ax, lat, lon, s, cmap=sigma_cmap, vmin=0.0 if np.nanmin(s) >= 0 else None,
              vmax=None, units=units, label=f"σ({label})", coast_color=coast_color)
        _lonlat_axes(ax, f"uncertainty (posterior standard deviation) of: {title}")
        ax.text(0.5, -0.16, sigma_note or SIGMA_NOTE, transform=ax.transAxes, ha="center", va="top",
                fontsize=8, wrap=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def map_correlation(a2d, b2d, lat_deg) -> float:
    """Area-weighted (cos latitude) Pearson correlation of two maps on the same grid."""
    a, b = np.asarray(a2d, float), np.asarray(b2d, float)
    w = np.broadcast_to(np.cos(np.radians(np.asarray(lat_deg, float)))[:, None], a.shape)
    ok = np.isfinite(a) & np.isfinite(b)
    w, a, b = w[ok], a[ok], b[ok]
    da, db = a - np.average(a, weights=w), b - np.average(b, weights=w)
    den = np.sqrt(np.sum(w * da * da) * np.sum(w * db * db))
    return float(np.sum(w * da * db) / den) if den > 0 else float("nan")


def plot_map_comparison(truth2d, recovered2d, lat_deg, lon_deg, path, *, units,
                        titles=("truth", "recovered"), cmap="inferno", same_scale=True,
                        label="intensity", suptitle=None, coast_color="white"):
    """Truth and recovered maps side by side, with their area-weighted correlation.

    Parameters
    ----------
    truth2d, recovered2d : array_like, shape (n_lat, n_lon)
        The two maps on the same grid.
    lat_deg, lon_deg : array_like
        Cell-centre latitudes (n_lat,) and longitudes (n_lon,) [deg].
    path : str or path-like
        Output image (PNG).
    units : str
        Units of both maps.
    titles : (str, str)
        Panel titles.
    same_scale : bool
        One colour range for both panels (the union of their ranges).
    cmap : str
        Colour map of unsigned maps; signed maps (:func:`is_signed`) are drawn with the
        diverging ``RdBu_r`` centred on 0 (symmetric limits).
    suptitle : str, optional
        Default: the map-space correlation r (:func:`map_correlation`).

    Returns
    -------
    path
    """
    plt = _pyplot()
    lat, lon, t = _grid(lat_deg, lon_deg, truth2d, "truth2d")
    _, _, r = _grid(lat_deg, lon_deg, recovered2d, "recovered2d")
    lims = (min(np.nanmin(t), np.nanmin(r)), max(np.nanmax(t), np.nanmax(r))) if same_scale else (None, None)
    signed = is_signed(t, r)
    fig, axes = plt.subplots(1, 2, figsize=(16, 4.3), dpi=110)
    for ax, v, ttl in zip(axes, (t, r), titles):
        norm = None
        if signed:
            from matplotlib.colors import CenteredNorm

            half = max(abs(lims[0]), abs(lims[1])) if same_scale else float(np.nanmax(np.abs(v)))
            norm = CenteredNorm(vcenter=0.0, halfrange=half or 1.0)
        _mesh(ax, lat, lon, v, cmap="RdBu_r" if signed else cmap, vmin=lims[0], vmax=lims[1], units=units,
              label=label, coast_color="k" if signed else coast_color, norm=norm)
        _lonlat_axes(ax, ttl)
    fig.suptitle(suptitle or f"area-weighted map correlation r = {map_correlation(t, r, lat):.3f}",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
