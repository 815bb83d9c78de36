"""Reading a trade-study store: the dataset, one row per grid point, CSV, and the minimum EIRP.

:func:`summary_rows` aggregates the noise replicates (mean and sample std of each metric of
:mod:`workers.study_metrics`); :func:`min_eirp` gives, per grid coordinate, the smallest EIRP
whose mean quality reaches a threshold (interpolated in log EIRP). ``technomap study report``
prints these and draws its figures from them (:mod:`mission.cli.study`).
"""
from __future__ import annotations

import json

import numpy as np

from workers import storage
from workers.study_metrics import METRICS

from .store import PRODUCT

def open_study(store: str):
    """The study store as a loaded xarray Dataset (without the forward groups), verified:
    :class:`mission.study.store.DamagedStudy` (one line naming the array) if any array does not
    decode or differs from its recorded digest."""
    import xarray as xr

    from workers.storage import zarr_store

    from .store import check_study

    ds = xr.open_zarr(zarr_store(store, read_only=True), consolidated=False)
    if ds.attrs.get("technomap_product") != PRODUCT:
        raise ValueError(f"store: {store} is not a study store (technomap_product "
                         f"{ds.attrs.get('technomap_product')!r})")
    check_study(store)  # never an answer from damaged data (issue 26)
    ds = ds.drop_vars([v for v in ("intensity", "intensity_sigma") if v in ds]).load()
    if storage.commit_info(store) is None:
        # an interrupted run (killed before its summary) leaves the replicate statistics as the
        # template wrote them (n = 0): recompute them from ``done`` and the per-replicate metrics
        from .store import summary_arrays

        for name, values in summary_arrays(store).items():
            if name in ds:  # (a store written before a metric existed has no variable for it)
                ds[name] = (ds[name].dims, np.asarray(values, ds[name].dtype), ds[name].attrs)
    return ds


def fmt_value(v: float, unit: str = "") -> str:
    """A value with its unit, 4 significant digits (``10 lyr``, ``3000 W``, ``4.62 nights``)."""
    if v is None or not np.isfinite(v):
        return "nan"
    txt = f"{v:.4g}"
    return f"{txt} {unit}".strip() if unit not in ("", "1") else txt


def point_label(ds, dim: str, i: int) -> str:
    """``dim=value`` of grid index ``i`` along ``dim``, the value in the spec's unit."""
    v = ds[dim].values[i]
    v = v.item() if hasattr(v, "item") else v
    unit, factor = axis_display(ds, dim)
    return f"{dim}={fmt_value(v * factor, unit)}" if isinstance(v, (int, float)) else f"{dim}={v}"


#: most unfinished grid points :func:`missing_summary` names one by one
MAX_NAMED = 4


def missing_summary(ds) -> dict | None:
    """What an unfinished study lacks (None when every campaign is done), JSON-ready.

    ``campaigns_missing`` of ``campaigns``; ``points_incomplete`` grid points (replicates
    aggregated) lack at least one replicate; ``not_run``: the axis values no campaign of which
    has run (``{"nights": ["nights=1 blocks", …]}``); ``points``: every other incomplete point
    with its replicates done; ``text``: all of it in one line.
    """
    done = np.asarray(ds["done"].values, bool)
    if done.all():
        return None
    dims = json.loads(ds.attrs["dims"])[:-1]
    n_rep = done.shape[-1]
    per = done.sum(axis=-1)
    incomplete = per < n_rep
    not_run, covered = {}, np.zeros(per.shape, bool)
    if dims and not (per == 0).all():
        for ax, d in enumerate(dims):
            others = tuple(k for k in range(per.ndim) if k != ax)
            empty = np.flatnonzero(np.all(per == 0, axis=others)) if others else np.flatnonzero(per == 0)
            if empty.size:
                not_run[d] = [point_label(ds, d, int(i)) for i in empty]
                covered |= np.isin(np.indices(per.shape)[ax], empty)
    rest = [idx for idx in zip(*np.nonzero(incomplete & ~covered))]
    points = [{"point": ", ".join(point_label(ds, d, int(i)) for d, i in zip(dims, idx)),
               "replicates_done": int(per[idx])} for idx in rest]
    n_miss, n_pts = int(done.size - done.sum()), int(incomplete.sum())
    parts = []
    if not dims or (per == 0).all():
        parts.append("nothing has run yet")
    parts += [", ".join(v) + " not run at all" for v in not_run.values()]
    named = [f"{p['point']} ({p['replicates_done']}/{n_rep} replicates)" for p in points[:MAX_NAMED]]
    if len(points) > MAX_NAMED:
        named.append(f"{len(points) - MAX_NAMED} more points")
    if named:
        parts.append(("also " if not_run else "") + "; ".join(named))
    text = (f"missing: {n_miss} of {done.size} campaigns ({n_pts} of {per.size} grid points incomplete): "
            + "; ".join(parts) + ". The table, requirements and plots show finished replicates only; re-run the "
            "same spec with --out pointing at the store to finish it")
    return {"campaigns_missing": n_miss, "campaigns": int(done.size), "points_incomplete": n_pts,
            "points": int(per.size), "not_run": not_run, "incomplete_points": points, "text": text}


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
            if f"{name}_mean" not in ds:  # a store written before the metric existed
                continue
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
