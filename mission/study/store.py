"""The trade-study store: its zarr layout and template, what is done (resume), and its writes.

Store (``technomap_product = "study"``), one zarr v3 group
    dims: the swept axes (:meth:`StudySpec.dims`) then ``replicate``;
    ``done``, ``snr_peak``, ``map_snr``, ``map_correlation``,
    ``peaks_recovered``, ``median_sigma``, ``n_constrained`` (dims + replicate),
    ``noise_sigma`` and ``forward_id`` (written with the template),
    ``<metric>_mean``/``<metric>_std``/``n_done`` over replicates (written at the end),
    optional ``intensity``/``intensity_sigma`` (…, map_lat, map_lon), one chunk per point, written by
    the point task (aligned: no two tasks share a chunk), and the ``forward/<key>`` groups.
    Metrics and ``done`` are written only by the client (one writer), metrics first, in
    flushes of a few points, so a resumed run recomputes at most the unflushed points.

Integrity (issue 26): every numeric array is stored with the campaign store's checksummed
codecs (zstd frame checksum, then CRC32C: :func:`workers.campaign_store.checksummed`), so a
flipped byte fails to decode, and the root attribute ``content_digests`` holds an
:func:`workers.campaign_store.array_digest` of every array bound to the study hash and the
array's name (``digest_binding`` = :data:`DIGEST_BINDING`), so a chunk copied from another
array or another study decodes but does not verify. The client records them: the template's
at creation, the metrics' and ``done``'s at each flush, all (maps included once every point is
done) at the end of a run; a resumed run drops the maps' until it ends. Each ``forward/<key>``
group records its arrays' digests bound to its key. :func:`verify_study` checks all of it
(``technomap study verify``); :func:`open_study <mission.study.report.open_study>` refuses a
damaged store in one line naming the array; :func:`prepare_study_store` rewrites damaged
arrays on resume (every point is then recomputed: an array digest cannot tell which point
changed) and marks damaged forward products incomplete so they are recomputed.

Object storage (:mod:`workers.storage`): the template is written in place (no rename), each
map chunk by its point's task only, the metric and ``done`` arrays by the client alone (each
flush rewrites those whole-array objects: one writer, one atomic PUT each — single-writer,
not write-once), and the commit marker last, once every point is done and the store is
consolidated (:func:`mission.study.run.run_study`).

:func:`prepare_study_store` creates the template (:func:`study_dataset`) or checks that an
existing store holds the same study and returns its ``done`` flags (resume);
``_flush`` writes finished points, ``_write_maps`` a point's maps, :func:`summarize_store`
the replicate statistics. The ``forward/<key>`` groups are :mod:`mission.study.forward`'s.
"""
from __future__ import annotations

import json

import numpy as np

from workers import cf, storage
from workers.study_metrics import METRICS

from .forward import CEILING_METRICS, FORWARD_KIND, FORWARD_VERSION, forward_ceilings
from .plan import StudyPlan, _sefd_jy
from .spec import AXIS_UNITS, StudySpec, axis_label

PRODUCT = "study"
#: the ``digest_binding`` root attribute of study stores whose arrays carry digests
#: (stores without it were written before digests existed: their content is not checked)
DIGEST_BINDING = "array,study_hash"
#: the ``kind`` of product the digests name (:func:`workers.campaign_store.array_digest`)
DIGEST_KIND = "study"
#: the per-point map variables, written by the point tasks (their digests are recorded last)
MAP_VARS = ("intensity", "intensity_sigma")
#: which quality each correlation is (stored as the ``quality`` attribute of its variables) and
#: the study's default (``default_quality`` of the store; ``technomap study answer --quality``)
QUALITIES = {"full": "full_map_correlation", "constrained": "map_correlation"}
DEFAULT_QUALITY = "full"
#: per-point variables written by the client (besides ``done``)
POINT_VARS = METRICS + ("n_constrained",)
#: CF long_name of each axis coordinate
AXIS_LONG_NAMES = {"telescope": "telescope", "network": "ground network (its sites' telescopes joined by +)",
                   "target": "target planet", "distance": "target distance",
                   "nights": "nights (ground observer) or blocks (moon, distant)",
                   "eirp_per_person": "EIRP per unit source power", "eirp_total": "total EIRP of all transmitters",
                   "tilt": "rotation-axis polar angle", "lmax": "band limit l_max of the inversion",
                   "emission": "emission model", "seed": "noise seed"}


def _coords(study: StudySpec) -> dict:
    coords = {}
    for name, values in study.dims():
        if name == "replicate":
            coords["replicate"] = ("replicate", np.arange(len(values)), {"units": "1", "long_name": "noise replicate"})
            coords["seed"] = ("replicate", np.array(values, dtype=np.int64), {"units": "1", "long_name": "noise seed"})
            continue
        labels = [axis_label(name, v) for v in values]
        arr = np.array(labels, dtype=object) if isinstance(labels[0], str) else np.array(labels)
        coords[name] = (name, arr, {"units": AXIS_UNITS[name], "long_name": AXIS_LONG_NAMES[name]})
        if name == "network":
            coords["n_sites"] = ("network", np.array([len(v) for v in values]),
                                 {"units": "1", "long_name": "sites in the network"})
        if name == "telescope":
            sefd = [_sefd_jy(study.base.model_copy(update={"observer": study.base.observer.model_copy(
                update={"telescope": v})})) for v in values]
            coords["sefd"] = ("telescope", np.array(sefd), {"units": "Jy", "long_name": "system equivalent flux density"})
        if name == "target":
            from mission.catalogs import get_target

            coords["target_distance"] = ("target", np.array([get_target(v).distance.to_value("pc") for v in values]),
                                         {"units": "pc", "long_name": "distance of the target"})
    return coords


def _units(study: StudySpec) -> str:
    return "population" if study.base.transmitters.catalog == "cities" else "1"


METRIC_ATTRS = {
    "snr_peak": ("1", "brightest-pixel SNR of the noise-free stack (max S sqrt(n_k)/sigma)"),
    "map_snr": ("1", "(brightest recovered pixel - map mean) / posterior sigma there"),
    "map_correlation": ("1", "area-weighted correlation of the recovered map with the truth over the constrained "
                             "modes, l >= 1 (equal to the mode-space correlation by Parseval); unseen longitudes "
                             "are left out"),
    "full_map_correlation": ("1", "area-weighted correlation of the whole recovered map with the whole truth map, "
                                  "every mode 1 <= l <= lmax: unseen longitudes count"),
    "peaks_recovered": ("1", "fraction of the top-N true population centres with a significant recovered maximum "
                             "within the match radius (mirror allowed for an equatorial observer)"),
    "median_sigma": (None, "area-weighted median of the posterior sigma map"),
    "n_constrained": ("1", "number of constrained packed (l, m) modes"),
}


def _map_grid(n_lat: int):
    lat = np.linspace(-90.0, 90.0, n_lat)
    lon = -180.0 + 360.0 * (np.arange(2 * n_lat) + 0.5) / (2 * n_lat)
    return lat, lon


def study_dataset(plan: StudyPlan):
    """The store template: coordinates, per-point noise, NaN metrics, lazy maps (units on all)."""
    import dask.array as da
    import xarray as xr

    from workers.products import software_version

    study = plan.study
    dims = [n for n, _ in study.dims()]
    shape = study.shape
    unit = _units(study)
    sigma = np.full(shape, np.nan)
    fid = np.full(shape, -1, np.int32)
    keys = plan.forward_keys
    kid = {k: i for i, k in enumerate(keys)}
    for p in plan.points:
        sigma[p.index] = p.sigma
        fid[p.index] = kid[p.forward_key]
    data = {"done": (dims, np.zeros(shape, np.int8), {"units": "1", "long_name": "1 when the point's metrics are written"}),
            "noise_sigma": (dims, sigma, {"units": unit, "long_name": "per-pixel noise sigma of every block"}),
            "forward_id": (dims, fid, {"units": "1", "long_name": "index into attrs forward_keys"})}
    quality = {metric: {"quality": q} for q, metric in QUALITIES.items()}
    for name in POINT_VARS:
        u, long = METRIC_ATTRS[name]
        data[name] = (dims, np.full(shape, np.nan), {"units": u or f"{unit} sr-1", "long_name": long,
                                                      **quality.get(name, {})})
    for name in METRICS:
        u, long = METRIC_ATTRS[name]
        data[f"{name}_mean"] = (dims[:-1], np.full(shape[:-1], np.nan), {"units": u or f"{unit} sr-1",
                                                                         "long_name": f"replicate mean of {name}",
                                                                         **quality.get(name, {})})
        data[f"{name}_std"] = (dims[:-1], np.full(shape[:-1], np.nan), {"units": u or f"{unit} sr-1",
                                                                        "long_name": f"replicate sample std of {name}",
                                                                        **quality.get(name, {})})
    data["n_done"] = (dims[:-1], np.zeros(shape[:-1], np.int32), {"units": "1", "long_name": "replicates done"})
    hours = np.full(shape[:-1], np.nan)
    for p in plan.points:
        hours[p.index[:-1]] = plan.geometries[p.forward_key].observing_s / 3600.0
    data["observing_time"] = (dims[:-1], hours, {"units": "h", "long_name": "time on target of the whole campaign "
                                                                             "(sum of the planned windows)"})
    for name in CEILING_METRICS:
        data[f"{name}_ceiling"] = (dims[:-1], np.full(shape[:-1], np.nan), {
            "units": "1", "long_name": f"noise-free {name}: the most any EIRP, SEFD or distance reaches here"})
    coords = _coords(study)
    if study.outputs.maps:
        n_lat = study.outputs.map_lat
        lat, lon = _map_grid(n_lat)
        full = shape + (n_lat, 2 * n_lat)
        chunks = (1,) * len(shape) + (n_lat, 2 * n_lat)
        for name, long in (("intensity", "recovered transmitter intensity map"),
                           ("intensity_sigma", "1-sigma uncertainty of the recovered intensity map")):
            data[name] = (dims + ["map_lat", "map_lon"], da.full(full, np.nan, dtype=np.float32, chunks=chunks),
                          {"units": f"{unit} sr-1", "long_name": long})
        coords["map_lat"] = ("map_lat", lat, dict(cf.LAT))
        coords["map_lon"] = ("map_lon", lon, dict(cf.LON))
    attrs = {**cf.global_attrs(f"technomap trade study {study.name}: campaign quality over a grid of "
                               f"{', '.join(dims[:-1]) or 'one point'}"),
             "technomap_product": PRODUCT, "product_version": 1, "software_version": software_version(),
             "study": json.dumps(study.model_dump(mode="json")), "study_hash": plan.study_hash,
             "digest_binding": DIGEST_BINDING, "name": study.name,
             "dims": json.dumps(dims), "forward_keys": json.dumps(keys), "forward_version": FORWARD_VERSION,
             "metric_definitions": "see workers.study_metrics",
             "default_quality": QUALITIES[DEFAULT_QUALITY],
             "qualities": json.dumps(QUALITIES)}
    return xr.Dataset(data, coords=coords, attrs=attrs)


def prepare_study_store(plan: StudyPlan, store: str) -> tuple[np.ndarray, dict]:
    """Create the template or check an existing store; return the ``done`` flags (grid shape)
    and ``{path: reason}`` of the damaged arrays a resume rewrites (:func:`_repair`)."""
    import zarr

    from mission.campaign.store import StoreMismatch, _remote_exists

    store = storage.normalize(store)
    if _remote_exists(store):
        try:
            attrs = dict(zarr.open_group(storage.zarr_store(store, read_only=True), mode="r", zarr_format=3).attrs)
        except Exception:  # noqa: BLE001
            attrs = {}
        if attrs.get("technomap_product") != PRODUCT:
            raise StoreMismatch(f"store: {store} exists and is not a study store; choose another --out")
        if attrs.get("study_hash") != plan.study_hash:
            raise StoreMismatch(f"store: {store} holds study {attrs.get('name')!r} with hash "
                                f"{str(attrs.get('study_hash'))[:12]}, not {plan.study_hash[:12]}; refusing to "
                                "overwrite (choose another --out or delete it)")
        if "full_map_correlation" not in zarr.open_group(storage.zarr_store(store, read_only=True), mode="r",
                                                         zarr_format=3):
            raise StoreMismatch(f"store: {store} was written before the full-map quality (issue 28) and cannot be "
                                "resumed; choose another --out (study report/answer still read it)")
        storage.drop_commit(store)  # written again from here on; committed once more when every point is done
        return _repair(plan, store)
    ds = study_dataset(plan)
    enc = {name: {"chunks": ds[name].shape} for name in ds.data_vars if name not in MAP_VARS}
    for name in MAP_VARS:
        if name in ds:
            enc[name] = {"chunks": ds[name].data.chunksize, "fill_value": np.nan}
    from workers.campaign_store import checksummed_encoding, write_template

    write_template(ds, store, checksummed_encoding(ds, enc))
    zarr.open_group(store, path="forward", mode="a", zarr_format=3)
    record_study_digests(store, [n for n in ds.variables if n not in MAP_VARS], maps=False,
                         values={n: ds[n].values for n in ds.variables if n not in MAP_VARS})
    return np.zeros(plan.shape, bool), {}


class DamagedStudy(ValueError):
    """A study store whose arrays do not decode or differ from their recorded digests."""

    def __init__(self, store: str, reasons: dict):
        self.store, self.reasons = str(store), dict(reasons)
        names = sorted(self.reasons)
        super().__init__(f"store: {self.store} is damaged: {len(names)} array(s) do not verify, first "
                         f"{self.reasons[names[0]]}; `technomap study verify` lists them, `study run` recomputes them")


def _root(store: str, write: bool = False):
    import zarr

    return zarr.open_group(storage.zarr_store(store, read_only=not write), mode="r+" if write else "r",
                           zarr_format=3, use_consolidated=False)


def record_study_digests(store: str, names=None, maps: bool = True, values: dict | None = None) -> None:
    """Record the digests of the root arrays ``names`` (default: all; those absent are skipped),
    from ``values`` where it holds what was just written (:func:`workers.campaign_store.record_digests`).
    Without ``maps`` the maps' digests are dropped instead, as while point tasks may still write
    them. Client only."""
    from workers.campaign_store import record_digests

    g = _root(store, write=True)
    if g.attrs.get("digest_binding") != DIGEST_BINDING:
        return  # a store written before digests existed stays unchecked (never half-recorded)
    names = [n for n, _ in g.arrays()] if names is None else [n for n in names if n in g]
    names = [n for n in names if maps or n not in MAP_VARS]
    record_digests(g, "", g.attrs.get("study_hash"), DIGEST_KIND, names, drop=() if maps else MAP_VARS,
                   values=values)


def verify_study(store: str) -> tuple[dict, list]:
    """(``{path: reason}`` of every array of the study store — root arrays and ``forward/<key>``
    arrays — that does not decode, is missing, or differs from its recorded digest; the paths
    whose content could not be checked: no digest recorded, as in stores written before digests
    existed or maps of an interrupted run, whose chunks were only decoded)."""
    from workers.campaign_store import verify_arrays

    root = _root(store)
    study_hash = root.attrs.get("study_hash")
    bad, unchecked = verify_arrays(root, "", study_hash, DIGEST_KIND, skip=("forward",))
    if root.attrs.get("digest_binding") == DIGEST_BINDING:  # every array but the maps must have a digest
        for name in [n for n in unchecked if n not in MAP_VARS]:
            bad[name] = f"{name} has no recorded digest (an array the writer never recorded)"
        unchecked = [n for n in unchecked if n in MAP_VARS]
    try:
        forward = dict(root["forward"].groups())
    except KeyError:
        forward = {}
    for key, sub in sorted(forward.items()):
        if not sub.attrs.get("complete"):
            continue
        fbad, func = verify_arrays(sub, f"forward/{key}/", key, FORWARD_KIND)
        if func and root.attrs.get("digest_binding") == DIGEST_BINDING:  # written since digests exist
            fbad.update({n: f"forward/{key}/{n} has no recorded digest" for n in func})
            func = []
        bad.update({f"forward/{key}/{n}": r for n, r in fbad.items()})
        unchecked += [f"forward/{key}/{n}" for n in func]
    return bad, unchecked


def check_study(store: str) -> None:
    """Raise :class:`DamagedStudy` (one line naming the first array) unless every array verifies."""
    bad, _ = verify_study(store)
    if bad:
        raise DamagedStudy(store, bad)


def _repair(plan: StudyPlan, store: str) -> tuple[np.ndarray, dict]:
    """Resume check: rewrite every damaged root array from the plan's template (the point
    metrics, ``done`` and maps reset, so every point is recomputed: an array digest cannot tell
    which point changed; the summary is rewritten at the end anyway), mark damaged forward
    products incomplete (recomputed), drop the maps' digests (written by the point tasks from
    here on). Returns (the ``done`` flags, ``{path: reason}`` of what was damaged)."""
    import zarr

    bad, _ = verify_study(store)
    g = _root(store, write=True)
    root_bad = [n for n in bad if not n.startswith("forward/")]
    for key in {n.split("/")[1] for n in bad if n.startswith("forward/")}:
        g[f"forward/{key}"].update_attributes({"complete": False})
    if root_bad:
        ds = study_dataset(plan)
        names = set(root_bad)
        if names & {"done", *POINT_VARS, *MAP_VARS}:  # a point array: every point again
            names |= {"done", *POINT_VARS, *MAP_VARS} & set(dict(g.arrays()))
        for name in sorted(names):
            values = ds[name].values if name in ds.variables else None
            g[name][...] = values if values is not None else np.zeros(g[name].shape, g[name].dtype)
        record_study_digests(store, maps=False)
    elif g.attrs.get("digest_binding") == DIGEST_BINDING:
        record_study_digests(store, names=[], maps=False)
    done = np.asarray(zarr.open_array(storage.zarr_store(store, read_only=True), path="done", mode="r")[...], bool)
    return done, bad


def _flush(store: str, results: list) -> None:
    """Write buffered (index, metrics) results: metrics first, then ``done`` (single writer)."""
    import zarr

    if not results:
        return
    g = zarr.open_group(store, mode="r+", zarr_format=3)
    written = {}
    for name in POINT_VARS:
        arr = g[name]
        a = arr[...]
        for idx, m in results:
            a[idx] = m[name]
        arr[...] = written[name] = a
    done = g["done"]
    a = done[...]
    for idx, _ in results:
        a[idx] = 1
    done[...] = written["done"] = a
    record_study_digests(store, list(written), values=written)


def _write_maps(store: str, index: tuple, result, n_lat: int) -> None:
    import zarr

    lat, lon = _map_grid(n_lat)
    g = zarr.open_group(store, mode="r+", zarr_format=3)
    for name, values in (("intensity", result.map(np.radians(lat), np.radians(lon))),
                         ("intensity_sigma", result.map_sigma(np.radians(lat), np.radians(lon)))):
        arr = g[name]
        if arr.chunks[:len(index)] != (1,) * len(index) or tuple(arr.chunks[len(index):]) != values.shape:
            raise RuntimeError(f"store: {name} chunks {arr.chunks} are not one chunk per grid point; refusing an "
                               "unaligned region write (it would lose data)")
        arr[index] = values.astype(np.float32)


def summary_arrays(store: str, group=None) -> dict:
    """The replicate means, spreads and counts of every metric and the noise-free ceilings,
    computed from ``done`` and the per-replicate metrics (done points only) — what
    :func:`summarize_store` writes, and what a report of an interrupted store (whose run never
    reached its summary) computes in memory."""
    import zarr

    from workers.study_metrics import replicate_stats

    g = group if group is not None else zarr.open_group(storage.zarr_store(store, read_only=True), mode="r",
                                                        zarr_format=3)
    done = np.asarray(g["done"][...], bool)
    out, n = {}, None
    for name in METRICS:
        if name not in g:  # a store written before the metric existed
            continue
        v = np.where(done, g[name][...], np.nan)
        out[f"{name}_mean"], out[f"{name}_std"], n = replicate_stats(v, axis=-1)
    out["n_done"] = np.asarray(n, np.int32)
    ceilings = forward_ceilings(store)
    keys = json.loads(g.attrs["forward_keys"])
    fid = np.asarray(g["forward_id"][...])[..., 0]
    for name in CEILING_METRICS:
        vals = np.array([ceilings.get(k, {}).get(name, np.nan) for k in keys] + [np.nan])
        out[f"{name}_ceiling"] = vals[np.where(fid >= 0, fid, len(keys))]
    return out


def summarize_store(store: str) -> dict:
    """Write :func:`summary_arrays` into the store; return them."""
    import zarr

    g = zarr.open_group(store, mode="r+", zarr_format=3)
    out = summary_arrays(store, g)
    for name, values in out.items():
        g[name][...] = values
    return out
