"""Coastlines and a land/sea test from a land mask that ships with a package (no network).

Data source
-----------
The ``global-land-mask`` package (T. Karin, https://github.com/toddkarin/global-land-mask,
MIT licence) ships ``globe_combined_mask_compressed.npz``: a boolean *ocean* mask of shape
(21600, 43200) on a 30-arcsecond (1/120°, ≈1 km) grid, derived from the GLOBE digital
elevation model v1.0 (Global Land One-km Base Elevation project, NOAA National Geophysical
Data Center, 1999; public domain) by marking GLOBE's "no data" value (−500, open water) as
ocean. Most lakes count as land. Row 0 is the northern edge (lat 90°), column 0 the
western edge (lon −180°); pixel (i, j) covers lat (90 − (i+1)/120, 90 − i/120],
lon [−180 + j/120, −180 + (j+1)/120).

Cost
----
``from global_land_mask import globe`` decompresses the whole mask into memory
(933 MB of bools, ≈3.7 s). This module never imports ``globe``: it streams the array out of
the ``.npz`` once, 60 rows at a time, and keeps only land *counts* per 0.05° cell
(3600 × 7200 uint8, 26 MB; ≈1 s, done on first use and cached for the process).
Every coarser resolution that is a multiple of 0.05° is summed from those counts.

Coastlines are the 0.5 contour of the land fraction on a ``resolution_deg`` grid (default
0.5°), traced with ``contourpy`` (matplotlib's contouring engine), and cached.
"""
from __future__ import annotations

import functools
import importlib.util
import os
import zipfile

import numpy as np

#: native pixel size of the GLOBE mask [deg] (30 arcsec)
NATIVE_STEP_DEG = 1.0 / 120.0
#: native pixels per side of a base cell; base cells are 6/120 = 0.05° wide
_BASE_BLOCK = 6
#: base resolution [deg]: every supported resolution is an integer multiple of this
BASE_RESOLUTION_DEG = _BASE_BLOCK * NATIVE_STEP_DEG
_MASK_NAME = "globe_combined_mask_compressed.npz"


def mask_path() -> str:
    """Path of the land-mask ``.npz`` shipped with ``global-land-mask`` (not imported)."""
    spec = importlib.util.find_spec("global_land_mask")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("coastlines: the 'global-land-mask' package is required "
                          "(pip install global-land-mask); it ships the land mask data")
    path = os.path.join(list(spec.submodule_search_locations)[0], _MASK_NAME)
    if not os.path.exists(path):
        raise FileNotFoundError(f"coastlines: land mask {path!r} is missing from global-land-mask")
    return path


@functools.lru_cache(maxsize=1)
def _base_land_counts() -> np.ndarray:
    """Land pixels per 0.05° cell, shape (3600, 7200), uint8 in [0, 36], north row first.

    Streams ``mask.npy`` out of the zip archive so the 933 MB boolean array is never held
    in memory at once.
    """
    k = _BASE_BLOCK
    with zipfile.ZipFile(mask_path()) as zf, zf.open("mask.npy") as fh:
        version = np.lib.format.read_magic(fh)
        read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                       else np.lib.format.read_array_header_2_0)
        shape, fortran, dtype = read_header(fh)
        if fortran or dtype != np.dtype(bool) or len(shape) != 2 or shape[0] % k or shape[1] % k:
            raise ValueError(f"coastlines: unexpected land-mask layout shape={shape!r}, "
                             f"dtype={dtype!r}, fortran_order={fortran!r}")
        ny, nx = shape
        rows = 10 * k  # 2.6 MB per read
        counts = np.empty((ny // k, nx // k), np.uint8)
        for i0 in range(0, ny, rows):
            nr = min(rows, ny - i0)
            buf = fh.read(nx * nr)
            if len(buf) != nx * nr:
                raise ValueError(f"coastlines: land mask {mask_path()!r} is truncated")
            ocean = np.frombuffer(buf, np.uint8).reshape(nr // k, k, nx)
            # sum k rows, then k columns, as strided uint8 adds (≤ 36, no overflow): ~4x
            # faster than a multi-axis .sum over the 4-d view
            acc = ocean[:, 0].copy()
            for r in range(1, k):
                acc += ocean[:, r]
            acc = acc.reshape(nr // k, nx // k, k)
            col = acc[..., 0].copy()
            for r in range(1, k):
                col += acc[..., r]
            counts[i0 // k:(i0 + nr) // k] = k * k - col
    counts.setflags(write=False)
    return counts


def _check_resolution(resolution_deg) -> int:
    """Number of base cells per side for ``resolution_deg``; raises if not a multiple of 0.05°."""
    ratio = float(resolution_deg) / BASE_RESOLUTION_DEG
    n = int(round(ratio))
    if not (n >= 1 and abs(ratio - n) < 1e-6 and 3600 % n == 0):
        raise ValueError(f"resolution_deg: must be a multiple of {BASE_RESOLUTION_DEG:g}° that "
                         f"divides 180° (e.g. 0.1, 0.25, 0.5, 1), got {resolution_deg!r}")
    return n


@functools.lru_cache(maxsize=8)
def _land_counts(n: int) -> np.ndarray:
    """Land pixels per (n·0.05°)² cell, south row first (a read-only view for n = 1)."""
    counts = _base_land_counts()
    if n == 1:
        return counts[::-1]
    ny, nx = counts.shape
    out = counts.reshape(ny // n, n, nx // n, n).sum(axis=(1, 3), dtype=np.uint32)[::-1].copy()
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=4)
def _land_fraction(n: int):
    counts = _land_counts(n)
    frac = counts / float((n * _BASE_BLOCK) ** 2)
    step = n * BASE_RESOLUTION_DEG
    lat = -90.0 + step * (np.arange(frac.shape[0]) + 0.5)
    lon = -180.0 + step * (np.arange(frac.shape[1]) + 0.5)
    for a in (lat, lon, frac):
        a.setflags(write=False)
    return lat, lon, frac


def land_fraction(resolution_deg=0.5):
    """Fraction of each ``resolution_deg`` cell that is land.

    Parameters
    ----------
    resolution_deg : float
        Cell size [deg]; a multiple of 0.05° that divides 180° (0.05, 0.1, 0.25, 0.5, 1, …).

    Returns
    -------
    lat_deg : ndarray, shape (n_lat,)
        Cell-centre latitudes, ascending (south first) [deg].
    lon_deg : ndarray, shape (n_lon,)
        Cell-centre longitudes in (−180, 180), ascending [deg].
    fraction : ndarray, shape (n_lat, n_lon)
        Land fraction in [0, 1] (an unweighted pixel count; GLOBE pixels are equal-angle).
        Read-only (cached).
    """
    return _land_fraction(_check_resolution(resolution_deg))


def is_land(lat, lon, resolution_deg=BASE_RESOLUTION_DEG):
    """Whether points are on land: the containing cell is at least half land.

    Parameters
    ----------
    lat, lon : array_like
        Latitude in [−90, 90] and longitude [deg] (any longitude; wrapped to [−180, 180)).
    resolution_deg : float
        Cell size of the land-fraction grid [deg]; default 0.05° (≈5.6 km). At 1/120° this
        would equal ``global_land_mask.globe.is_land`` but cost its 933 MB array.

    Returns
    -------
    bool or ndarray of bool
        Same shape as the broadcast inputs.
    """
    lat, lon = np.broadcast_arrays(np.asarray(lat, float), np.asarray(lon, float))
    if not (np.all(np.isfinite(lat)) and np.all(np.isfinite(lon))):
        raise ValueError("is_land: lat and lon must be finite")
    if np.any(np.abs(lat) > 90):
        raise ValueError(f"is_land: lat must be within [-90, 90] deg, got max |lat| "
                         f"{np.max(np.abs(lat))!r}")
    n = _check_resolution(resolution_deg)
    counts = _land_counts(n)  # integer counts: no float copy of the fine grid
    step = 180.0 / counts.shape[0]
    i = np.clip(np.floor((lat + 90.0) / step).astype(int), 0, counts.shape[0] - 1)
    j = np.floor((np.mod(lon + 180.0, 360.0)) / step).astype(int) % counts.shape[1]
    out = 2 * counts[i, j].astype(np.int64) >= (n * _BASE_BLOCK) ** 2
    return bool(out) if out.ndim == 0 else out


@functools.lru_cache(maxsize=8)
def _coastlines(n: int, min_vertices: int):
    import contourpy

    lat, lon, frac = _land_fraction(n)
    step = lon[1] - lon[0]
    # wrap one column on each side so coastlines crossing the antimeridian are continuous
    lon_p = np.concatenate([[lon[0] - step], lon, [lon[-1] + step]])
    frac_p = np.concatenate([frac[:, -1:], frac, frac[:, :1]], axis=1)
    gen = contourpy.contour_generator(lon_p, lat, frac_p, line_type=contourpy.LineType.Separate)
    lines = []
    for seg in gen.lines(0.5):
        seg = np.asarray(seg, float)
        if len(seg) < max(2, min_vertices):
            continue
        seg.setflags(write=False)
        lines.append(seg)
    return tuple(lines)


def coastline_segments(resolution_deg=0.5, min_vertices=2):
    """Coastline polylines: the 0.5 contour of the land fraction (cached per resolution).

    Parameters
    ----------
    resolution_deg : float
        Land-fraction cell size [deg] (see :func:`land_fraction`); 0.25°–0.5° suits
        whole-Earth figures. The first call in a process costs ≈1 s (mask streaming).
    min_vertices : int
        Drop polylines with fewer vertices (tiny islands); 2 keeps everything.

    Returns
    -------
    list of ndarray, each shape (n_i, 2)
        Columns (lon_deg, lat_deg); ``lon, lat = seg.T``. Longitudes run up to half a cell
        beyond ±180° where a coastline crosses the antimeridian (the wrapped copy is also
        present on the other side), so clip the axes at ±180°. Arrays are read-only.
    """
    return list(_coastlines(_check_resolution(resolution_deg), int(min_vertices)))
