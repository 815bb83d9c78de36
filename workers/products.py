"""Spectrogram products: a pure coder (arrays ⇄ xarray.Dataset) and the store I/O edge.

Product layout (``technomap_product = "spectrogram"``)
    ``power(time, frequency)``   observed power per pixel (time-bin average, channel
                                 integrated; units of the source powers)
    ``signal(time, frequency)``  noise-free power (only when noise was added)
    ``time``                     bin centres [s] since the phase origin
    ``frequency``                channel centres, fractional offset Δf/f0 (positive =
                                 blueshift), units "1"
    group ``truth``              the transmitters used: ``lat``, ``lon`` [deg], ``power``
    attrs                        every model parameter, the planet, the grids, the catalogue
                                 provenance, the noise convention and the software version.

The coder is pure: ``decode_grids(encode(...))`` returns the grids and parameters that went
in. Only :func:`write_product` and :func:`open_product` touch storage, and writes are atomic:
the store is written under a temporary name beside the target and renamed into place, so a
failure never leaves a half-written product.
"""
from __future__ import annotations

import math
import os
import shutil
import uuid
from importlib.metadata import PackageNotFoundError, version

import numpy as np
import xarray as xr

from . import cf
from .emission import make_model
from .geometry import Planet
from .grids import FrequencyGrid, TimeGrid

PRODUCT_VERSION = 1


def software_version() -> str:
    try:
        return version("technomap")
    except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "unknown"


def _clean_attrs(attrs: dict) -> dict:
    """JSON-safe attrs: drop None/NaN, turn numpy scalars into Python ones."""
    out = {}
    for k, v in attrs.items():
        if v is None:
            continue
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            continue
        if isinstance(v, (list, tuple)):
            v = [x.item() if isinstance(x, np.generic) else x for x in v]
        out[k] = v
    return out


def planet_attrs(planet: Planet) -> dict:
    return {"planet_radius_m": planet.radius, "rotation_period_s": planet.period,
            "tilt_deg": math.degrees(planet.tilt), "azimuth_deg": math.degrees(planet.azimuth),
            "doppler_span": planet.doppler_span}


def spectrogram_dataset(power, times: TimeGrid, freqs: FrequencyGrid, *, planet: Planet, model,
                        power_unit: str = "1", signal=None, noise: dict | None = None,
                        catalog: dict | None = None, extra: dict | None = None) -> xr.Dataset:
    """Encode a spectrogram and its parameters as an xarray Dataset (pure, no I/O).

    Parameters
    ----------
    power : ndarray, shape (times.n, freqs.n)
    signal : ndarray, optional
        Noise-free power, stored as ``signal`` when noise was added.
    noise : dict, optional
        Noise description (convention, sigma, seed, ...), stored as ``noise_*`` attrs.
    catalog : dict, optional
        Catalogue provenance, stored as ``catalog_*`` attrs.
    """
    power = np.asarray(power, float)
    if power.shape != (times.n, freqs.n):
        raise ValueError(f"power: expected shape {(times.n, freqs.n)}, got {power.shape}")
    coords = {
        "time": ("time", times.centers, {"units": "s", "long_name": "time since the phase origin (bin centre)",
                                         "axis": "T", "bin_width": times.step}),
        "frequency": ("frequency", freqs.centers, {"units": "1", "long_name": "fractional frequency offset Δf/f0 (positive = blueshift)",
                                                   "bin_width": freqs.step}),
    }
    pattrs = {"units": power_unit, "long_name": "received power per pixel (time-bin average, channel integrated)"}
    data = {"power": (("time", "frequency"), power, pattrs)}
    if signal is not None:
        data["signal"] = (("time", "frequency"), np.asarray(signal, float),
                          {**pattrs, "long_name": "noise-free power per pixel"})
    attrs = {**cf.global_attrs("technomap spectrogram P(t, df) of a rotating planet's transmitters",
                               history=(extra or {}).get("history")),
             "technomap_product": "spectrogram", "product_version": PRODUCT_VERSION,
             "software": "technomap", "software_version": software_version(),
             "time_start_s": times.start, "time_step_s": times.step, "n_time": times.n,
             "frequency_start": freqs.start, "channel_width": freqs.step, "n_channels": freqs.n,
             **planet_attrs(planet), **model.params()}
    attrs.update({f"catalog_{k}": v for k, v in (catalog or {}).items()})
    attrs.update({f"noise_{k}": v for k, v in (noise or {}).items()})
    attrs.update(extra or {})
    return xr.Dataset(data, coords=coords, attrs=_clean_attrs(attrs))


def truth_dataset(tx) -> xr.Dataset:
    """The transmitters used (for injection–recovery): lat, lon [deg], power."""
    no_axis = {k: v for k, v in cf.LAT.items() if k != "axis"}
    data = {"lat": ("source", np.degrees(tx.lat), {**no_axis, "long_name": "transmitter latitude"}),
            "lon": ("source", np.degrees(tx.lon), {**{k: v for k, v in cf.LON.items() if k != "axis"},
                                                   "long_name": "transmitter longitude (east positive)"}),
            "power": ("source", np.asarray(tx.power, float), {"units": tx.power_unit,
                                                              "long_name": "transmitter source power"})}
    if tx.names is not None:
        data["name"] = ("source", np.asarray(tx.names, dtype=object), {"units": "1", "long_name": "transmitter name"})
    attrs = _clean_attrs({f"catalog_{k}": v for k, v in tx.provenance.items()})
    if tx.grid is not None:
        attrs.update({"grid_n_lat": tx.grid.n_lat, "grid_n_lon": tx.grid.n_lon})
    attrs.update(cf.global_attrs("technomap truth: the transmitters of the simulation"))
    return xr.Dataset(data, coords={"source": ("source", np.arange(len(tx.lat)),
                                               {"units": "1", "long_name": "transmitter index"})}, attrs=attrs)


def decode_grids(ds: xr.Dataset):
    """(TimeGrid, FrequencyGrid) of a spectrogram product (inverse of the encoding)."""
    a = ds.attrs
    return (TimeGrid(float(a["time_start_s"]), float(a["time_step_s"]), int(a["n_time"])),
            FrequencyGrid(float(a["frequency_start"]), float(a["channel_width"]), int(a["n_channels"])))


def decode_planet(ds: xr.Dataset) -> Planet:
    a = ds.attrs
    return Planet(float(a["planet_radius_m"]), float(a["rotation_period_s"]),
                  math.radians(float(a["tilt_deg"])), math.radians(float(a["azimuth_deg"])))


def decode_model(ds: xr.Dataset):
    a = ds.attrs
    name = a["model"]
    kw = {"beam_width": math.radians(float(a["beam_width_deg"])), "line_sigma": float(a.get("line_sigma", 0.0))}
    if name == "horizon":
        kw["profile"] = a.get("beam_profile", "box")
    if name == "gaussian":
        kw["beam_sigma"] = float(a["beam_sigma"])
    return make_model(name, **kw)


# --------------------------------------------------------------------------- store I/O edge

def _replace_dir(tmp: str, path: str):
    """Atomically move the finished store ``tmp`` to ``path`` (replacing an old one)."""
    if os.path.exists(path):
        trash = f"{path}.old-{uuid.uuid4().hex[:8]}"
        os.rename(path, trash)
        os.rename(tmp, path)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.rename(tmp, path)


def write_product(ds: xr.Dataset, path, groups: dict | None = None) -> str:
    """Write ``ds`` (and named sub-group datasets) as a zarr v3 store, atomically.

    Returns the final path. On any error the temporary store is removed and nothing is left
    at ``path`` (or the previous product stays intact). The metadata is consolidated once,
    after the last group, so ``xr.open_zarr``/``open_datatree`` open it without a warning.
    """
    path = os.fspath(path).rstrip("/")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise ValueError(f"out: directory {parent} does not exist")
    tmp = os.path.join(parent, f".{os.path.basename(path)}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        ds.to_zarr(tmp, mode="w", zarr_format=3, consolidated=False)
        for name, gds in (groups or {}).items():
            gds.to_zarr(tmp, group=name, mode="a", zarr_format=3, consolidated=False)
        cf.consolidate(tmp)
        _replace_dir(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def open_product(path, kind: str = "spectrogram", group: str | None = None) -> xr.Dataset:
    """Open a technomap product and check it is of the expected ``kind``.

    Raises a one-line ValueError for a missing store or a store that is not such a product.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ValueError(f"store: {path} does not exist")
    try:
        ds = xr.open_zarr(path, group=group, consolidated=False)
    except Exception as exc:  # noqa: BLE001 - any failure to open means "not a product"
        raise ValueError(f"store: {path} is not a zarr store ({type(exc).__name__})") from None
    got = ds.attrs.get("technomap_product")
    if got != kind:
        raise ValueError(f"store: {path} is not a technomap {kind} product "
                         f"(technomap_product = {got!r})")
    return ds
