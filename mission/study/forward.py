"""Trade-study execution: plan the grid, share noise-free forward products, run every point on Dask.

``run_study(study, store, client)`` never creates a Client (the CLI passes one from
:func:`mission.cluster.dask_client`, tests a multi-process cluster). Every grid point is a
campaign (:meth:`mission.study.StudySpec.point_spec`) and its result equals that campaign's
stacked-and-inverted map; what is shared between points is only what cannot differ.

Forward products (the cache)
    The noise-free signal does not depend on the telescope's SEFD, the EIRP, the distance or
    the noise seed: those set only the noise σ. A point's *forward spec*
    (:func:`forward_spec`) is its campaign with those fields removed (for ground observers the
    telescope stays: its site sets the observing windows). Its SHA-256 is the *forward key*.
    For each key, one Dask task per block synthesises the noise-free block, corrects its
    Doppler drift and folds it on the rotation phase (the campaign's stacking,
    :mod:`workers.stacking`); one reduce task sums the folds into the noise-free stack s,
    builds the response kernel and the noise-free normal equations (H₁, r₁, q₁) and writes
    them to the store's ``forward/<key>`` group (:class:`ForwardProduct`). Points with the
    same key — in this run or a resumed one — read it instead of recomputing.

Per point (one task)
    Block noise is drawn exactly as a campaign block's (``SeedSequence([seed, block])``,
    :func:`workers.blocks.block_noise`), corrected and folded like the signal, and enters
    the cached normal equations linearly (:func:`workers.study_metrics.noisy_normal_equations`);
    the evidence-regularized posterior is solved and scored
    (:func:`workers.study_metrics.point_metrics`) over the modes the geometry constrains (the
    noise-free inversion's constrained set, kept in the forward product). By default
    (``StudySpec.noise_scale = "estimated"``) σ sets the weights and the evidence fits the
    noise scale: at high SNR the band-limited model's truncation error exceeds the radiometer
    noise, and a fit that takes σ as exact then overfits (the map's correlation collapses
    from ≈ 0.95 to ≈ 0 at lmax 8 as the EIRP grows). ``"known"`` reproduces
    ``technomap campaign``'s inversion exactly (tested). Drawing a block's noise costs less than a
    task, so noise is drawn inside the point task; the expensive per-block work (synthesis) is
    one task per block.

Bounded submission
    Points are ordered by forward key and submitted through a sliding window of at most
    ``batch`` points (plus the block and reduce tasks of their forward products), so the
    scheduler holds O(batch) tasks whatever the grid size; forward futures are released as
    soon as the last point needing them has been submitted.

Store (``technomap_product = "study"``), one zarr v3 group
    dims: the swept axes (:meth:`StudySpec.dims`) then ``replicate``;
    ``done``, ``snr_peak``, ``map_snr``, ``mode_correlation``, ``map_correlation``,
    ``peaks_recovered``, ``median_sigma``, ``n_constrained`` (dims + replicate),
    ``noise_sigma`` and ``forward_id`` (written with the template),
    ``<metric>_mean``/``<metric>_std``/``n_done`` over replicates (written at the end),
    optional ``map``/``map_sigma`` (…, map_lat, map_lon), one chunk per point, written by
    the point task (aligned: no two tasks share a chunk), and the ``forward/<key>`` groups.
    Metrics and ``done`` are written only by the client (one writer), metrics first, in
    flushes of a few points, so a resumed run recomputes at most the unflushed points.
"""
from __future__ import annotations

import collections
import dataclasses
import functools
import json
import math
import os
import shutil
import threading
import time
import uuid
from dataclasses import dataclass, field

import numpy as np

from workers.study_metrics import METRICS

from .spec import AXIS_UNITS, StudySpec, axis_label
from ..spec import CampaignSpec

PRODUCT = "study"
#: bump when the forward product's content or layout changes (part of every forward key)
FORWARD_VERSION = 1
PC_M = 3.0856775814913673e16
MOON_DISTANCE_M = 3.844e8
#: per-point variables written by the client (besides ``done``)
POINT_VARS = METRICS + ("n_constrained",)


class StudyCancelled(RuntimeError):
    """The run was cancelled; finished points are flushed and ``done``."""


# --- planning ------------------------------------------------------------------------------------

def forward_spec(spec: CampaignSpec) -> CampaignSpec:
    """The campaign without the fields that only set the noise (module notes).

    Removed: noise (kind ``none``), seed, name, target distance and observer SEFD; for
    non-ground observers also the telescope, and the target name when the orbit is ``none``
    (it would only set the distance). Two campaigns with equal forward specs have identical
    noise-free blocks and stacks.
    """
    d = spec.model_dump(mode="json")
    d["name"], d["seed"], d["noise"] = "forward", 0, {"kind": "none"}
    d["target"]["distance"] = None
    d["observer"]["sefd"] = None
    if d["observer"]["kind"] != "ground":
        d["observer"]["telescope"] = None
        d["observer"]["sun_max_altitude"] = None
        if d["target"]["orbit"] == "none":
            d["target"]["name"] = d["target"]["ra"] = d["target"]["dec"] = None
    return CampaignSpec.model_validate(d)


def forward_key(fspec: CampaignSpec) -> str:
    """SHA-256 identifying a forward product (forward spec + :data:`FORWARD_VERSION`)."""
    import hashlib

    return hashlib.sha256(f"{FORWARD_VERSION}:{fspec.spec_hash()}".encode()).hexdigest()


@dataclass(frozen=True)
class PointPlan:
    """One grid point: where it is, which forward product it reads, and its noise."""

    flat: int
    index: tuple
    forward_key: str
    sigma: float
    seed: int


@dataclass
class Geometry:
    """What the points sharing one forward product need to know about it (no big arrays)."""

    key: str
    spec: CampaignSpec  # the forward spec
    n_blocks: int
    n_phase: int
    lmax: int
    time_step: float
    channel_width: float
    f0_hz: float
    mirror: bool
    reference_peak: float | None = None


@dataclass
class StudyPlan:
    """The checked grid: every point planned before anything is submitted."""

    study: StudySpec
    study_hash: str
    points: list
    geometries: dict
    _plans: collections.OrderedDict = field(default_factory=collections.OrderedDict, repr=False)

    @property
    def shape(self) -> tuple:
        return self.study.shape

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def forward_keys(self) -> list:
        return list(self.geometries)

    def campaign_plan(self, key: str):
        """The (re-)planned forward campaign of ``key`` (a small LRU: points run in key order)."""
        from ..planner import plan_campaign

        if key not in self._plans:
            self._plans[key] = plan_campaign(self.geometries[key].spec)
            while len(self._plans) > 4:
                self._plans.popitem(last=False)
        return self._plans[key]

    def describe(self) -> list[str]:
        s = self.study
        dims = ", ".join(f"{n} ({len(v)})" for n, v in s.dims())
        lines = [f"study {s.name!r}: {self.n_points} campaigns on a grid {dims}; hash {self.study_hash[:12]}",
                 f"{len(self.geometries)} noise-free forward product(s) shared by the points "
                 f"({self.n_points / max(1, len(self.geometries)):.1f} points each)"]
        for g in self.geometries.values():
            lines.append(f"  forward {g.key[:12]}: {g.n_blocks} blocks, {g.n_phase} phase bins, lmax {g.lmax}, "
                         f"{'mirror-ambiguous' if g.mirror else 'no mirror ambiguity'}")
        sig = np.array([p.sigma for p in self.points])
        lines.append(f"noise sigma per pixel: {sig.min():.3g} .. {sig.max():.3g} (power units)")
        return lines


def _distance_m(spec: CampaignSpec) -> float | None:
    t = spec.target
    if t.distance is not None:
        return t.distance * PC_M
    if t.name is not None:
        from mission.catalogs import get_target

        return float(get_target(t.name).distance.to_value("m"))
    return None


def _sefd_jy(spec: CampaignSpec) -> float:
    tel = spec.observer.telescope
    if isinstance(tel, str):
        from mission.catalogs import get_telescope

        return float(get_telescope(tel).sefd.to_value("Jy"))
    if tel is not None:
        return float(tel.sefd)
    return float(spec.observer.sefd)


def point_sigma(spec: CampaignSpec, geom: Geometry) -> float:
    """Per-pixel noise σ of every block of campaign ``spec`` [power units].

    The planner's conventions (``mission.planner``): target SNR → σ = reference peak / SNR;
    link budget → :func:`workers.linkbudget.pixel_noise_sigma` with the telescope's (or the
    observer's) SEFD, the target distance (Earth–Moon for a Moon observer), the EIRP per
    unit source power, the channel width and the time step.
    """
    n = spec.noise
    if n.kind == "snr":
        return float(geom.reference_peak / n.snr)
    if n.kind != "link_budget":
        raise ValueError(f"noise.kind: a study needs 'link_budget' or 'snr', got {n.kind!r}")
    from workers.blocks import cached_catalog
    from workers.linkbudget import pixel_noise_sigma

    if n.eirp_per_person is not None:
        unit_w = n.eirp_per_person
    else:
        unit_w = n.eirp_total / cached_catalog(spec.transmitters.catalog_spec(),
                                               spec.transmitters.min_population).total_power
    dist = MOON_DISTANCE_M if spec.observer.kind == "moon" else _distance_m(spec)
    return float(pixel_noise_sigma(_sefd_jy(spec), dist, unit_w, geom.channel_width * geom.f0_hz,
                                   geom.time_step, n.npol))


def _geometry(key: str, fspec: CampaignSpec, plan, needs_peak: bool) -> Geometry:
    n_phase = max(8, int(round(plan.fold_period_s / plan.time_step)))
    tilt = float(np.mean(np.concatenate([b.tilt for b in plan.blocks])))
    az = float(np.mean(np.concatenate([b.azimuth for b in plan.blocks])))
    peak = None
    if needs_peak:
        from ..planner import reference_peak

        peak = reference_peak(plan)
    return Geometry(key, fspec, plan.n_blocks, n_phase, fspec.inversion.lmax, plan.time_step, plan.rest.step,
                    plan.f0_hz, abs(math.sin(tilt) * math.cos(az)) < 1e-9, peak)


def plan_study(study: StudySpec) -> StudyPlan:
    """Check and plan every grid point (nothing is submitted).

    Each distinct forward spec is planned once with :func:`mission.planner.plan_campaign`
    (which raises :class:`~mission.planner.PlanError` for a target that never rises, a
    campaign with no observable time, ...); each point then only needs its noise σ. A
    1,000-point study with a few forward products plans in seconds.
    """
    from ..planner import PlanError, plan_campaign

    geoms: dict[str, Geometry] = {}
    by_fspec: dict[str, str] = {}
    points = []
    for flat, idx in study.iter_points():
        spec = study.point_spec(idx)
        fspec = forward_spec(spec)
        fhash = fspec.spec_hash()
        key = by_fspec.get(fhash)
        if key is None:
            key = forward_key(fspec)
            by_fspec[fhash] = key
            if key not in geoms:
                try:
                    plan = plan_campaign(fspec)
                except PlanError as exc:
                    labels = ", ".join(f"{k}={v!r}" for k, v in study.labels(idx).items() if k != "seed")
                    raise PlanError(f"grid point ({labels}): {exc}") from None
                geoms[key] = _geometry(key, fspec, plan, study.base.noise.kind == "snr")
        points.append(PointPlan(flat, idx, key, point_sigma(spec, geoms[key]), spec.seed))
    points.sort(key=lambda p: (p.forward_key, p.flat))  # points sharing a product run together
    return StudyPlan(study, study.spec_hash(), points, geoms)


# --- forward products ------------------------------------------------------------------------------

@dataclass
class ForwardProduct:
    """Noise-free stack, response kernel and normal equations shared by grid points.

    Attributes
    ----------
    signal_sum : ndarray, shape (n_phase, n_rest)
        Σ of the Doppler-corrected noise-free rows folded into each phase bin [power units].
    count : ndarray, shape (n_phase,)
        Rows per phase bin n_k.
    H, rhs, dWd, n_data
        Normal equations of the stack s = signal_sum/count with W₁ = diag(n_k)
        (:func:`workers.study_metrics.noisy_normal_equations`).
    kernel_values : ndarray, complex, shape ((lmax+1)², n_rest)
        :class:`workers.inversion.ResponseKernel` values.
    blocks : dict of ndarray
        Per block: ``index``, ``n_time``, ``freq_start``, and NaN-padded ``beta`` and
        ``fold_phase`` (n_blocks, n_time_max) — what the noise of a block needs.
    """

    key: str
    lmax: int
    rest: tuple  # (start, step, n) of the rest-frame channels
    n_phase: int
    n_chan: int  # observed channels per block
    period: float
    tilt: float
    azimuth: float
    phase0: float
    model: str
    signal_sum: np.ndarray
    count: np.ndarray
    H: np.ndarray
    rhs: np.ndarray
    dWd: float
    n_data: int
    kernel_values: np.ndarray
    blocks: dict
    catalog: str
    min_population: int
    mirror: bool
    modes: np.ndarray  # bool, packed: the modes the geometry constrains (noise-free inversion)

    @property
    def signal(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count[:, None] > 0, self.signal_sum / self.count[:, None], np.nan)

    def times(self):
        from workers.grids import TimeGrid

        return TimeGrid(0.0, self.period / self.n_phase, self.n_phase)

    def kernel(self):
        from workers.grids import FrequencyGrid
        from workers.inversion import ResponseKernel

        return ResponseKernel(self.lmax, self.kernel_values, FrequencyGrid(*self.rest), self.period, self.tilt,
                              self.azimuth, self.phase0, self.model)

    def normal_equations(self):
        from workers.inversion import NormalEquations

        return NormalEquations(self.lmax, self.H, self.rhs, self.dWd, self.n_data, True, False)


def forward_info(plan, geom: Geometry) -> dict:
    """Small parameters of the reduce task of one forward product."""
    b0 = plan.blocks[0]
    phase0 = float(b0.psi[0] - plan.planet.omega * b0.time_s[0]) if plan.spec.observer.kind != "moon" else 0.0
    spec = plan.spec
    nb, nt = plan.n_blocks, plan.n_time
    pad = lambda name: np.stack([np.pad(np.asarray(getattr(b, name), float), (0, nt - b.n_time),  # noqa: E731
                                        constant_values=np.nan) for b in plan.blocks])
    em = spec.emission
    kw = {"beam_width": math.radians(em.beam_width), "line_sigma": em.line_width}
    if em.model == "horizon":
        kw["profile"] = em.beam_profile
    return {
        "key": geom.key, "lmax": geom.lmax, "rest": (plan.rest.start, plan.rest.step, plan.rest.n),
        "n_phase": geom.n_phase, "n_chan": plan.n_chan, "period": plan.planet.period,
        "radius": plan.planet.radius, "tilt": float(np.mean(np.concatenate([b.tilt for b in plan.blocks]))),
        "azimuth": float(np.mean(np.concatenate([b.azimuth for b in plan.blocks]))), "phase0": phase0,
        "model": em.model, "model_kwargs": kw, "catalog": spec.transmitters.catalog_spec(),
        "min_population": spec.transmitters.min_population, "mirror": geom.mirror,
        "blocks": {"index": np.array([b.index for b in plan.blocks]), "n_time": np.array([b.n_time for b in plan.blocks]),
                   "freq_start": np.array([b.freq_start for b in plan.blocks]), "beta": pad("beta"),
                   "fold_phase": pad("fold_phase")},
        "n_blocks": nb,
    }


def forward_block_task(payload: dict, rest: tuple, n_phase: int):
    """Dask task: one block's noise-free, Doppler-corrected, phase-folded partial sums."""
    from workers.blocks import block_signal
    from workers.grids import FrequencyGrid
    from workers.stacking import correct_rows, fold

    grid = FrequencyGrid(*rest)
    n = payload["n_time"]
    sig = block_signal(payload)[:n]
    rows = correct_rows(sig, payload["freq_start"], grid.step, np.asarray(payload["beta"], float), grid)
    return fold(rows, np.asarray(payload["fold_phase"], float), 1.0, n_phase)


def sum_partials_task(*parts):
    """Dask task: add block partial sums (a node of the tree reduction)."""
    from workers.stacking import add_partials

    return functools.reduce(add_partials, parts)


def forward_task(store: str | None, info: dict, *parts) -> ForwardProduct:
    """Dask task: noise-free stack → kernel → normal equations; persisted when ``store`` is given."""
    from workers.emission import make_model
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.inversion import NormalEquations, response_kernel
    from workers.inversion.regularized import result_from_posterior

    sum_x, _, count = sum_partials_task(*parts)
    rest = FrequencyGrid(*info["rest"])
    planet = Planet(info["radius"], info["period"], info["tilt"], info["azimuth"])
    model = make_model(info["model"], **info["model_kwargs"])
    kernel = response_kernel(info["lmax"], planet, model, rest, phase0=info["phase0"])
    times = TimeGrid(0.0, info["period"] / info["n_phase"], info["n_phase"])
    good = count > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(good[:, None], sum_x / np.maximum(count, 1)[:, None], np.nan)
        row_sigma = np.where(good, 1.0 / np.sqrt(np.maximum(count, 1)), 1.0)
    ne = NormalEquations(info["lmax"]).add_block(s, times, kernel, noise_sigma=row_sigma[:, None], mask=good)
    # the modes the geometry constrains: the noise-free inversion (noise scale = truncation error)
    free = dataclasses.replace(ne, noise_known=False)
    modes = result_from_posterior(free.solve("auto"), kernel).constrained
    fp = ForwardProduct(info["key"], info["lmax"], tuple(info["rest"]), info["n_phase"], info["n_chan"],
                        info["period"], info["tilt"], info["azimuth"], info["phase0"], kernel.model, sum_x, count,
                        ne.H, ne.rhs, ne.dWd, ne.n_data, kernel.values, info["blocks"], info["catalog"],
                        info["min_population"], info["mirror"], modes)
    if store is not None:
        write_forward(store, fp)
    return fp


_FP_ARRAYS = ("signal_sum", "count", "H", "rhs", "kernel_values", "modes")
_FP_SCALARS = ("key", "lmax", "rest", "n_phase", "n_chan", "period", "tilt", "azimuth", "phase0", "model",
               "dWd", "n_data", "catalog", "min_population", "mirror")


def write_forward(store: str, fp: ForwardProduct) -> None:
    """Write ``forward/<key>`` (idempotent; ``complete`` is set last)."""
    import zarr

    g = zarr.open_group(store, path=f"forward/{fp.key}", mode="w", zarr_format=3)
    for name in _FP_ARRAYS:
        a = np.asarray(getattr(fp, name))
        g.create_array(name, shape=a.shape, dtype=a.dtype, chunks=a.shape or None, overwrite=True)[...] = a
    for name, a in fp.blocks.items():
        a = np.asarray(a)
        g.create_array(f"block_{name}", shape=a.shape, dtype=a.dtype, chunks=a.shape, overwrite=True)[...] = a
    attrs = {k: (list(v) if isinstance(v, tuple) else v) for k, v in
             ((k, getattr(fp, k)) for k in _FP_SCALARS)}
    attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in attrs.items()}
    g.attrs.update({**attrs, "complete": True})


def complete_forward_keys(store: str) -> set:
    """Keys of the forward products already in ``store``."""
    import zarr

    try:
        g = zarr.open_group(store, mode="r", zarr_format=3)["forward"]
    except (KeyError, FileNotFoundError):
        return set()
    return {name for name, sub in g.groups() if sub.attrs.get("complete")}


@functools.lru_cache(maxsize=8)
def load_forward(store: str, key: str) -> ForwardProduct:
    """Read ``forward/<key>`` (memoised per process: forward products are immutable)."""
    import zarr

    g = zarr.open_group(store, mode="r", zarr_format=3)[f"forward/{key}"]
    a = dict(g.attrs)
    if not a.get("complete"):
        raise RuntimeError(f"store: forward product {key[:12]} in {store} is incomplete; rerun the study")
    kw = {k: a[k] for k in _FP_SCALARS}
    kw["rest"] = tuple(kw["rest"])
    kw.update({k: g[k][...] for k in _FP_ARRAYS})
    kw["blocks"] = {k[len("block_"):]: g[k][...] for k, _ in g.arrays() if k.startswith("block_")}
    return ForwardProduct(**kw)


# --- one grid point --------------------------------------------------------------------------------

@functools.lru_cache(maxsize=4)
def _truth(catalog: str, min_population: int, lmax: int) -> np.ndarray:
    from workers.blocks import cached_catalog
    from workers.inversion import truth_alm

    return truth_alm(cached_catalog(catalog, min_population), lmax)


def stacked_noise(fp: ForwardProduct, sigma: float, seed: int, kind: str = "gaussian", dof=None) -> np.ndarray:
    """Σ of the corrected, folded noise rows per phase bin — each block's noise drawn exactly as
    :func:`workers.blocks.compute_block` draws it (``SeedSequence([seed, block])``)."""
    from workers.blocks import block_noise
    from workers.grids import FrequencyGrid
    from workers.stacking import correct_rows, fold

    rest = FrequencyGrid(*fp.rest)
    b = fp.blocks
    out = np.zeros_like(fp.signal_sum)
    for j in range(len(b["index"])):
        n = int(b["n_time"][j])
        noise = block_noise((n, fp.n_chan), sigma, seed, int(b["index"][j]), kind, dof)
        rows = correct_rows(noise, float(b["freq_start"][j]), rest.step, b["beta"][j, :n], rest)
        out += fold(rows, b["fold_phase"][j, :n], 1.0, fp.n_phase)[0]
    return out


def solve_point(fp: ForwardProduct, sigma: float, seed: int, kind: str = "gaussian", dof=None, *,
                known_noise: bool = False):
    """Posterior of one grid point: (InversionResult, noise-free stack, row counts)."""
    from workers.inversion.regularized import result_from_posterior
    from workers.study_metrics import noisy_normal_equations

    count = fp.count
    good = count > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        noise = np.where(good[:, None], stacked_noise(fp, sigma, seed, kind, dof) / np.maximum(count, 1)[:, None], 0.0)
    signal = fp.signal
    kernel = fp.kernel()
    ne = noisy_normal_equations(fp.normal_equations(), signal, noise, fp.times(), kernel, count, sigma,
                                known=known_noise)
    result = result_from_posterior(ne.solve("auto"), kernel)
    return result, signal, count


def point_task(store: str, p: dict, fwd) -> tuple[int, dict]:
    """Dask task: one grid point's metrics (and, optionally, its maps written to the store)."""
    from workers.study_metrics import point_metrics

    fp = fwd if isinstance(fwd, ForwardProduct) else load_forward(store, fwd)
    result, signal, count = solve_point(fp, p["sigma"], p["seed"], p["kind"], p["dof"],
                                        known_noise=p["noise_scale"] == "known")
    m = point_metrics(result, _truth(fp.catalog, fp.min_population, fp.lmax), signal=signal, row_weight=count,
                      sigma=p["sigma"], modes=fp.modes, top_n=p["top_n"], radius=p["radius"], mirror=fp.mirror,
                      significance=p["significance"], n_lat=p["grid_lat"])
    if p["map_lat"]:
        _write_maps(store, tuple(p["index"]), result, p["map_lat"])
    return p["flat"], m


def _map_grid(n_lat: int):
    lat = np.linspace(-90.0, 90.0, n_lat)
    lon = -180.0 + 360.0 * (np.arange(2 * n_lat) + 0.5) / (2 * n_lat)
    return lat, lon


def _write_maps(store: str, index: tuple, result, n_lat: int) -> None:
    import zarr

    lat, lon = _map_grid(n_lat)
    g = zarr.open_group(store, mode="r+", zarr_format=3)
    for name, values in (("map", result.map(np.radians(lat), np.radians(lon))),
                         ("map_sigma", result.map_sigma(np.radians(lat), np.radians(lon)))):
        arr = g[name]
        if arr.chunks[:len(index)] != (1,) * len(index) or tuple(arr.chunks[len(index):]) != values.shape:
            raise RuntimeError(f"store: {name} chunks {arr.chunks} are not one chunk per grid point; refusing an "
                               "unaligned region write (it would lose data)")
        arr[index] = values.astype(np.float32)


# --- the store ---------------------------------------------------------------------------------------

def _coords(study: StudySpec) -> dict:
    coords = {}
    for name, values in study.dims():
        if name == "replicate":
            coords["replicate"] = ("replicate", np.arange(len(values)), {"units": "1"})
            coords["seed"] = ("replicate", np.array(values, dtype=np.int64), {"units": "1", "long_name": "noise seed"})
            continue
        labels = [axis_label(name, v) for v in values]
        arr = np.array(labels, dtype=object) if isinstance(labels[0], str) else np.array(labels)
        coords[name] = (name, arr, {"units": AXIS_UNITS[name]})
        if name == "telescope":
            sefd = [_sefd_jy(study.base.model_copy(update={"observer": study.base.observer.model_copy(
                update={"telescope": v})})) for v in values]
            coords["sefd"] = ("telescope", np.array(sefd), {"units": "Jy", "long_name": "system equivalent flux density"})
        if name == "target":
            from mission.catalogs import get_target

            coords["target_distance"] = ("target", np.array([get_target(v).distance.to_value("pc") for v in values]),
                                         {"units": "pc"})
    return coords


def _units(study: StudySpec) -> str:
    return "population" if study.base.transmitters.catalog == "cities" else "1"


METRIC_ATTRS = {
    "snr_peak": ("1", "brightest-pixel SNR of the noise-free stack (max S sqrt(n_k)/sigma)"),
    "map_snr": ("1", "(brightest recovered pixel - map mean) / posterior sigma there"),
    "mode_correlation": ("1", "mode-space correlation with the catalogue truth over the constrained modes (l >= 1)"),
    "map_correlation": ("1", "area-weighted map correlation with the truth over the constrained modes"),
    "peaks_recovered": ("1", "fraction of the top-N true population centres with a significant recovered maximum "
                             "within the match radius (mirror allowed for an equatorial observer)"),
    "median_sigma": (None, "area-weighted median of the posterior sigma map"),
    "n_constrained": ("1", "number of constrained packed (l, m) modes"),
}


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
    for name in POINT_VARS:
        u, long = METRIC_ATTRS[name]
        data[name] = (dims, np.full(shape, np.nan), {"units": u or f"{unit} sr-1", "long_name": long})
    for name in METRICS:
        u, long = METRIC_ATTRS[name]
        data[f"{name}_mean"] = (dims[:-1], np.full(shape[:-1], np.nan), {"units": u or f"{unit} sr-1",
                                                                         "long_name": f"replicate mean of {name}"})
        data[f"{name}_std"] = (dims[:-1], np.full(shape[:-1], np.nan), {"units": u or f"{unit} sr-1",
                                                                        "long_name": f"replicate sample std of {name}"})
    data["n_done"] = (dims[:-1], np.zeros(shape[:-1], np.int32), {"units": "1", "long_name": "replicates done"})
    coords = _coords(study)
    if study.outputs.maps:
        n_lat = study.outputs.map_lat
        lat, lon = _map_grid(n_lat)
        full = shape + (n_lat, 2 * n_lat)
        chunks = (1,) * len(shape) + (n_lat, 2 * n_lat)
        for name in ("map", "map_sigma"):
            data[name] = (dims + ["map_lat", "map_lon"], da.full(full, np.nan, dtype=np.float32, chunks=chunks),
                          {"units": f"{unit} sr-1"})
        coords["map_lat"] = ("map_lat", lat, {"units": "deg"})
        coords["map_lon"] = ("map_lon", lon, {"units": "deg"})
    attrs = {"technomap_product": PRODUCT, "product_version": 1, "software_version": software_version(),
             "study": json.dumps(study.model_dump(mode="json")), "study_hash": plan.study_hash, "name": study.name,
             "dims": json.dumps(dims), "forward_keys": json.dumps(keys), "forward_version": FORWARD_VERSION,
             "metric_definitions": "see workers.study_metrics"}
    return xr.Dataset(data, coords=coords, attrs=attrs)


def prepare_study_store(plan: StudyPlan, store: str) -> np.ndarray:
    """Create the template or check an existing store; return the ``done`` flags (grid shape)."""
    import zarr

    from ..runner import StoreMismatch, _remote_exists

    store = os.fspath(store)
    if os.path.exists(store) or ("://" in store and _remote_exists(store)):
        try:
            attrs = dict(zarr.open_group(store, mode="r", zarr_format=3).attrs)
        except Exception:  # noqa: BLE001
            attrs = {}
        if attrs.get("technomap_product") != PRODUCT:
            raise StoreMismatch(f"store: {store} exists and is not a study store; choose another --out")
        if attrs.get("study_hash") != plan.study_hash:
            raise StoreMismatch(f"store: {store} holds study {attrs.get('name')!r} with hash "
                                f"{str(attrs.get('study_hash'))[:12]}, not {plan.study_hash[:12]}; refusing to "
                                "overwrite (choose another --out or delete it)")
        return np.asarray(zarr.open_array(store, path="done", mode="r")[...], bool)
    ds = study_dataset(plan)
    enc = {name: {"chunks": ds[name].shape} for name in ds.data_vars if name not in ("map", "map_sigma")}
    for name in ("map", "map_sigma"):
        if name in ds:
            enc[name] = {"chunks": ds[name].data.chunksize, "fill_value": np.nan}
    if "://" in store:
        ds.to_zarr(store, mode="w-", compute=False, zarr_format=3, consolidated=False, encoding=enc)
    else:
        parent = os.path.dirname(os.path.abspath(store.rstrip("/")))
        tmp = os.path.join(parent, f".{os.path.basename(store.rstrip('/'))}.tmp-{uuid.uuid4().hex[:8]}")
        try:
            ds.to_zarr(tmp, mode="w", compute=False, zarr_format=3, consolidated=False, encoding=enc)
            os.rename(tmp, store)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    zarr.open_group(store, path="forward", mode="a", zarr_format=3)
    return np.zeros(plan.shape, bool)


def _flush(store: str, results: list) -> None:
    """Write buffered (index, metrics) results: metrics first, then ``done`` (single writer)."""
    import zarr

    if not results:
        return
    g = zarr.open_group(store, mode="r+", zarr_format=3)
    for name in POINT_VARS:
        arr = g[name]
        a = arr[...]
        for idx, m in results:
            a[idx] = m[name]
        arr[...] = a
    done = g["done"]
    a = done[...]
    for idx, _ in results:
        a[idx] = 1
    done[...] = a


def summarize_store(store: str) -> None:
    """Write the replicate means, spreads and counts of every metric (done points only)."""
    import zarr

    from workers.study_metrics import replicate_stats

    g = zarr.open_group(store, mode="r+", zarr_format=3)
    done = np.asarray(g["done"][...], bool)
    n = None
    for name in METRICS:
        v = np.where(done, g[name][...], np.nan)
        mean, std, n = replicate_stats(v, axis=-1)
        g[f"{name}_mean"][...] = mean
        g[f"{name}_std"][...] = std
    g["n_done"][...] = np.asarray(n, np.int32)


# --- running -------------------------------------------------------------------------------------------

@dataclass
class StudyRunResult:
    """What a run did: points computed/skipped (flat indices) and the forward-product accounting.

    ``forward_computed``: forward products computed in this run; ``forward_blocks``: block
    synthesis tasks submitted; ``forward_loaded``: points served by a product already in the
    store; ``forward_shared``: points served by a product computed earlier in this run.
    """

    store: str
    computed: list
    skipped: list
    forward_computed: int
    forward_blocks: int
    forward_loaded: int
    forward_shared: int
    seconds: float

    @property
    def campaigns_per_minute(self) -> float:
        return 60.0 * len(self.computed) / self.seconds if self.seconds > 0 else float("nan")


def _point_payload(plan: StudyPlan, p: PointPlan) -> dict:
    s = plan.study
    g = plan.geometries[p.forward_key]
    n = s.base.noise
    return {"flat": p.flat, "index": list(p.index), "sigma": p.sigma, "seed": p.seed, "kind": n.statistics,
            "dof": 2 * n.npol * g.channel_width * g.f0_hz * g.time_step,
            "top_n": s.metrics.top_n,
            "radius": math.radians(s.metrics.match_radius) if s.metrics.match_radius is not None else None,
            "significance": s.metrics.peak_significance, "grid_lat": s.metrics.grid_lat,
            "noise_scale": s.noise_scale,
            "map_lat": s.outputs.map_lat if s.outputs.maps else 0}


def _submit_forward(client, plan: StudyPlan, key: str, store: str | None, token: str, fan_in: int = 8):
    """Submit one forward product: a task per block, a tree of sums, the reduce. Returns (future, n_blocks)."""
    from ..runner import block_payload

    cplan = plan.campaign_plan(key)
    geom = plan.geometries[key]
    info = forward_info(cplan, geom)
    rest = info["rest"]
    parts = []
    for b in cplan.blocks:
        payload = block_payload(cplan, b)
        payload["fold_phase"] = b.fold_phase.tolist()
        parts.append(client.submit(forward_block_task, payload, rest, geom.n_phase, pure=False,
                                   key=f"study-block-{key[:12]}-{b.index}-{token}"))
    level = 0
    while len(parts) > fan_in:
        parts = [client.submit(sum_partials_task, *parts[i:i + fan_in], pure=False,
                               key=f"study-sum-{key[:12]}-{level}-{i}-{token}") for i in range(0, len(parts), fan_in)]
        level += 1
    fut = client.submit(forward_task, store, info, *parts, pure=False, key=f"study-forward-{key[:12]}-{token}")
    return fut, len(cplan.blocks)


def run_study(study, store: str, client, *, batch: int = 64, cache: bool = True, on_progress=None,
              cancel: threading.Event | None = None, flush_every: int = 64,
              flush_seconds: float = 5.0) -> StudyRunResult:
    """Run every missing grid point of ``study`` (a :class:`StudySpec` or :class:`StudyPlan`).

    Parameters
    ----------
    study : StudySpec or StudyPlan
    store : str
        Study zarr store (created, or resumed when it holds the same study).
    client : distributed.Client
        Never created here.
    batch : int
        Most grid points in flight at once (module notes, "Bounded submission").
    cache : bool
        Share and persist forward products (default). False recomputes every point's forward
        product from its blocks, as independent campaigns would (for benchmarks).
    on_progress : callable(done, total), optional
    cancel : threading.Event, optional
        Set to stop: finished points are flushed, the rest cancelled; raises
        :class:`StudyCancelled`.
    flush_every, flush_seconds : int, float
        The client writes finished points when this many are buffered or this many seconds
        have passed (a resumed run recomputes at most the unflushed ones).
    """
    from distributed import as_completed

    if batch < 1:
        raise ValueError(f"batch: must be >= 1 points in flight, got {batch!r}")
    t_start = time.perf_counter()
    plan = study if isinstance(study, StudyPlan) else plan_study(study)
    store = os.fspath(store)
    done = prepare_study_store(plan, store)
    todo = [p for p in plan.points if not done[p.index]]
    skipped = sorted(p.flat for p in plan.points if done[p.index])
    total, finished = plan.n_points, len(skipped)
    if on_progress:
        on_progress(finished, total)
    available = complete_forward_keys(store) if cache else set()
    remaining = collections.Counter(p.forward_key for p in todo)
    token = uuid.uuid4().hex[:8]
    fwd_futs: dict = {}
    counts = {"computed": 0, "blocks": 0, "loaded": 0, "shared": 0}
    computed, buffer = [], []
    ac = as_completed(with_results=True)
    in_flight: dict = {}
    queue = iter(todo)

    def submit(p: PointPlan):
        key = p.forward_key
        if not cache:
            fwd, nb = _submit_forward(client, plan, key, None, f"{token}-{p.flat}")
            counts["computed"] += 1
            counts["blocks"] += nb
        elif key in available:
            fwd = key
            counts["loaded"] += 1
        elif key in fwd_futs:
            fwd = fwd_futs[key]
            counts["shared"] += 1
        else:
            fwd, nb = _submit_forward(client, plan, key, store, token)
            fwd_futs[key] = fwd
            counts["computed"] += 1
            counts["blocks"] += nb
        fut = client.submit(point_task, store, _point_payload(plan, p), fwd, pure=False,
                            key=f"study-point-{plan.study_hash[:12]}-{p.flat}-{token}")
        remaining[key] -= 1
        if remaining[key] == 0:
            fwd_futs.pop(key, None)  # the point futures keep it alive as long as they need it
        in_flight[fut.key] = (p, fut)
        ac.add(fut)

    def fill():
        while len(in_flight) < batch:
            p = next(queue, None)
            if p is None:
                return
            submit(p)

    try:
        fill()
        last_flush = time.monotonic()
        for fut, (flat, metrics) in ac:
            p, _ = in_flight.pop(fut.key)
            buffer.append((p.index, metrics))
            computed.append(flat)
            finished += 1
            fill()  # keep the window full before any client-side work
            if len(buffer) >= flush_every or time.monotonic() - last_flush > flush_seconds:
                _flush(store, buffer)
                buffer, last_flush = [], time.monotonic()
            if on_progress:
                on_progress(finished, total)
            if cancel is not None and cancel.is_set():
                raise StudyCancelled(f"study cancelled after {finished}/{total} points")
    except BaseException:
        client.cancel([f for _, f in in_flight.values()])
        raise
    finally:
        _flush(store, buffer)
        fwd_futs.clear()  # drop every future now (the closures above form a reference cycle)
        in_flight.clear()
        ac.clear()
        summarize_store(store)
    return StudyRunResult(store, sorted(computed), skipped, counts["computed"], counts["blocks"], counts["loaded"],
                          counts["shared"], time.perf_counter() - t_start)


# --- reading results ----------------------------------------------------------------------------------

def open_study(store: str):
    """The study store as a loaded xarray Dataset (without the forward groups)."""
    import xarray as xr

    ds = xr.open_zarr(store, consolidated=False)
    if ds.attrs.get("technomap_product") != PRODUCT:
        raise ValueError(f"store: {store} is not a study store (technomap_product "
                         f"{ds.attrs.get('technomap_product')!r})")
    return ds.drop_vars([v for v in ("map", "map_sigma") if v in ds]).load()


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


def write_csv(ds, path) -> int:
    """Write :func:`summary_rows` as CSV; return the number of rows."""
    import csv

    rows = summary_rows(ds)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["n_done"])
        w.writeheader()
        w.writerows(rows)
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
