"""Reading a trade-study store: the dataset, one row per grid point, CSV, and the minimum EIRP.

:func:`summary_rows` aggregates the noise replicates (mean and sample std of each metric of
:mod:`workers.study_metrics`); :func:`min_eirp` gives, per grid coordinate, the smallest EIRP
whose mean quality reaches a threshold (interpolated in log EIRP). ``technomap study report``
prints these and draws its figures from them (:mod:`mission.cli.study`).
"""
from __future__ import annotations

import json

import numpy as np

from workers.study_metrics import METRICS

from .store import PRODUCT

def open_study(store: str):
    """The study store as a loaded xarray Dataset (without the forward groups)."""
    import xarray as xr

    from workers.storage import zarr_store

    ds = xr.open_zarr(zarr_store(store, read_only=True), consolidated=False)
    if ds.attrs.get("technomap_product") != PRODUCT:
        raise ValueError(f"store: {store} is not a study store (technomap_product "
                         f"{ds.attrs.get('technomap_product')!r})")
    return ds.drop_vars([v for v in ("intensity", "intensity_sigma") if v in ds]).load()


def summary_rows(ds) -> list[dict]:
    """One dict per grid point (replicates aggregated): axis labels, mean and std of each metric."""
    dims = json.loads(ds.attrs["dims"])[:-1]
    shape = tuple(ds.sizes[d] for d in dims)
    rows = []
    for idx in np.ndindex(*shape):
        sel = dict(zip(dims, idx))
        row = {}
        for d in dims:
            v = ds[d].values[sel[d]]
            row[d] = v.item() if isinstance(v, np.generic) else v
            if d == "telescope" and "sefd" in ds:
                row["sefd_jy"] = float(ds["sefd"].values[sel[d]])
        row["n_done"] = int(ds["n_done"].values[idx]) if dims else int(ds["n_done"].values)
        row["noise_sigma"] = float(np.nanmean(ds["noise_sigma"].values[idx]))
        for name in METRICS:
            row[f"{name}_mean"] = float(ds[f"{name}_mean"].values[idx])
            row[f"{name}_std"] = float(ds[f"{name}_std"].values[idx])
        rows.append(row)
    return rows


def _spec(ds):
    from .spec import StudySpec

    return StudySpec.model_validate(json.loads(ds.attrs["study"]))


def axis_display(ds, dim: str) -> tuple[str, float]:
    """(unit, factor) of axis ``dim`` as the spec wrote it: printed value = stored value × factor."""
    spec = _spec(ds)
    if dim in ("distance", "eirp_per_person", "eirp_total", "tilt"):
        return spec.axes.display(dim)
    if dim == "nights":
        return ("nights" if spec.base.observer.kind == "ground" else "blocks"), 1.0
    return (ds[dim].attrs.get("units", "1") if dim in ds else "1"), 1.0


def _csv_column(ds, key: str, disp: dict) -> str:
    if key in ("telescope", "target", "emission"):
        return key
    if key in disp:
        return f"{key} [{disp[key][0]}]"
    if key == "sefd_jy":
        return "sefd [Jy]"
    if key == "n_done":
        return "n_done [replicates]"
    name = key.removesuffix("_mean").removesuffix("_std")
    return f"{key} [{ds[name].attrs.get('units', '1') if name in ds else '1'}]"


def write_csv(ds, path) -> int:
    """Write :func:`summary_rows` as CSV, a unit in every header and axis values in the spec's
    units (``distance [lyr]``); return the number of rows."""
    import csv

    rows = summary_rows(ds)
    dims = json.loads(ds.attrs["dims"])[:-1]
    disp = {d: axis_display(ds, d) for d in dims}
    keys = list(rows[0]) if rows else ["n_done"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([_csv_column(ds, k, disp) for k in keys])
        for r in rows:
            # 12 digits: "10 lyr" stored in pc comes back as 10, not 9.999999999999998
            w.writerow([float(f"{r[k] * disp[k][1]:.12g}") if k in disp and isinstance(r[k], float) else r[k]
                        for k in keys])
    return len(rows)


def eirp_axis(ds) -> str | None:
    """The swept EIRP dimension of a study dataset, if any."""
    return next((d for d in ("eirp_per_person", "eirp_total") if d in ds.dims), None)


def min_eirp(ds, metric: str = "map_correlation", threshold: float = 0.9):
    """Minimum EIRP for ``<metric>_mean ≥ threshold`` at every other grid coordinate (NaN: never).

    Returns an xarray DataArray over the non-EIRP, non-replicate dimensions, in W (per unit
    source power or total, as swept), interpolated in log EIRP between grid values.
    """
    import xarray as xr

    from workers.study_metrics import min_value_for_quality

    dim = eirp_axis(ds)
    if dim is None:
        raise ValueError("axes: the study does not sweep eirp_per_person or eirp_total")
    q = ds[f"{metric}_mean"]
    x = ds[dim].values
    out = xr.apply_ufunc(lambda v: min_value_for_quality(x, v, threshold), q, input_core_dims=[[dim]],
                         vectorize=True)
    out.attrs = {"units": "W", "long_name": f"minimum {dim} for {metric} >= {threshold:g}"}
    return out
