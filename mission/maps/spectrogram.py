"""Invert a ``technomap simulate`` spectrogram product into a map product (``technomap invert``)."""
from __future__ import annotations

import math
import os

import numpy as np

from .report import draw_map_products, truth_metrics


def source_provenance(ds, path, out) -> dict:
    """Where a map came from: the source product's path relative to the map's directory, a
    SHA-256 of its ``power`` (little-endian float64, C order), its seed and its attributes."""
    import hashlib
    import json

    rel = os.path.relpath(os.path.abspath(path), os.path.dirname(os.path.abspath(out)))
    digest = hashlib.sha256(np.ascontiguousarray(ds["power"].values, "<f8").tobytes()).hexdigest()
    seed = ds.attrs.get("noise_seed", ds.attrs.get("seed"))
    keep = {k: v for k, v in ds.attrs.items() if k not in ("Conventions", "title", "history")}
    return {"source_product": rel, "source_power_sha256": digest, "seed": seed,
            "source_attrs": json.dumps(keep, default=str)}


def invert_spectrogram_product(path, *, lmax=20, method="regularized", out="map.zarr", plot=None,
                               spectrum_plot=None, n_lat=181, n_lon=360) -> list[str]:
    """Invert a spectrogram product into a map product; return report lines."""
    from workers.inversion import invert
    from workers.map_product import map_dataset
    from workers.products import decode_grids, decode_model, decode_planet, open_product, write_product

    ds = open_product(path, "spectrogram")
    if ds.attrs.get("model") == "observed":
        raise ValueError("model: the product was imported from a file without an emission model; the inversion "
                         "assumes the horizon beam: re-import with a model, or simulate")
    times, freqs = decode_grids(ds)
    planet, model = decode_planet(ds), decode_model(ds)
    power = np.asarray(ds["power"].values, float)
    sigma = ds.attrs.get("noise_sigma")
    kw = {"noise_sigma": sigma} if sigma else {}
    if method == "regularized":
        kw["caps_mean"] = True  # the never-seen ground's mean brightness in the zonal modes' σ (issue 25)
    result = invert(power, times, freqs, planet, model, lmax, method=method, **kw)
    n = int(np.count_nonzero(result.constrained))
    count = "no mode constrained" if n == 0 else f"{n} constrained mode{'s' if n != 1 else ''}"
    lines = [f"{method} inversion, lmax {lmax}: {count}, "
             f"regularization {result.regularization:.4g} ({result.regularization_name})"]
    lines += [f"warning: {w}" for w in (result.info or {}).get("warnings") or []]
    attrs = {**source_provenance(ds, path, out), "tilt_deg": math.degrees(planet.tilt)}
    truth_metrics(result, path, lines, attrs)
    mds = map_dataset(result, n_lat=n_lat, n_lon=n_lon, freqs=freqs, tilt=planet.tilt,
                      power_unit=ds["power"].attrs.get("units", "1"), attrs=attrs)
    write_product(mds, out)
    lines.append(f"wrote {out}")
    draw_map_products(mds, plot, spectrum_plot, lines, f"{method} map, ℓ ≤ {lmax}")
    return lines
