"""Noise-free forward products of a trade study: the cache shared by its grid points.

The noise-free signal does not depend on the telescope's SEFD, the EIRP, the distance or
the noise seed: those set only the noise σ. A point's *forward spec*
(:func:`forward_spec`) is its campaign with those fields removed (for ground observers the
telescope stays: its site sets the observing windows). Its SHA-256 is the *forward key*.
For each key, one Dask task per block synthesises the noise-free block, corrects its
Doppler drift and folds it on the rotation phase (the campaign's stacking,
:mod:`workers.stacking`); one reduce task sums the folds into the noise-free stack s,
builds the response kernel and the noise-free normal equations (H₁, r₁, q₁) and writes
them to the store's ``forward/<key>`` group (:class:`ForwardProduct`). Kernel and normal
equations are at the internal degree the campaign's map is fitted at
(``fit_lmax = default_fit_lmax(lmax, times, rest, planet)`` of the same stack grids,
:func:`workers.inversion.regularized.default_fit_lmax`), so a point solves them exactly as
the campaign does (:func:`workers.inversion.regularized.solve_map`). Points with the
same key — in this run or a resumed one — read it instead of recomputing.

Here: the key (:func:`forward_spec`, :func:`forward_key`), what planning keeps of a product
(:class:`Geometry`), the product (:class:`ForwardProduct`), its Dask tasks
(:func:`forward_block_task`, :func:`sum_partials_task`, :func:`forward_task`, submitted by
:mod:`mission.study.run`) and its ``forward/<key>`` group (:func:`write_forward`,
:func:`load_forward`, :func:`complete_forward_keys`).
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from mission.campaign.spec import CampaignSpec
from mission.campaign.stacking import mean_frame_rate

#: bump when the forward product's content or layout changes (part of every forward key)
#: (2: the noise-free quality ceiling, dimension names on every array; 3: CF units and long_name
#: on every array, ``count`` stored as ``row_count``; 4: kernel and normal equations at the
#: campaign's internal degree ``fit_lmax``, not lmax; 5: blocks and kernel with the observer
#: frame's rotation, the Moon's range-rate Doppler; 6: the full-map correlation's ceiling)
FORWARD_VERSION = 6
#: quality metrics whose noise-free value (the ceiling) each forward product keeps
CEILING_METRICS = ("map_correlation", "full_map_correlation", "peaks_recovered")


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
    observing_s: float = 0.0  # total observed time of the forward plan (sum of block samples × step) [s]
    blocks_s: tuple = ()  # observed time of each block [s]


@dataclass
class ForwardProduct:
    """Noise-free stack, response kernel and normal equations shared by grid points.

    Attributes
    ----------
    signal_sum : ndarray, shape (n_phase, n_rest)
        Σ of the Doppler-corrected noise-free rows folded into each phase bin [power units].
    count : ndarray, shape (n_phase,)
        Rows per phase bin n_k, each weighted by its block's relative weight
        (:func:`block_weights`; 1 at one site, so then the number of rows).
    lmax, fit_lmax : int
        Reported degree (the map, the truth, ``modes``) and the internal degree the kernel
        and normal equations are built at (the campaign's, module notes).
    H, rhs, dWd, n_data
        Normal equations (at fit_lmax) of the stack s = signal_sum/count with W₁ = diag(n_k)
        (:func:`workers.study_metrics.noisy_normal_equations`).
    kernel_values : ndarray, complex, shape ((fit_lmax+1)², n_rest)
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
    modes: np.ndarray  # bool, packed (l <= lmax): the modes the geometry constrains (noise-free inversion)
    fit_lmax: int = None  # internal degree of the kernel and normal equations (None: lmax)
    ceiling: dict = dataclasses.field(default_factory=dict)  # noise-free metrics and their diagnosis
    #: eigen-decompositions of H per (degree, prior slope), shared by every point's solve (not
    #: stored: filled by the forward task's noise-free solve and on first use after a load;
    #: :func:`workers.inversion.posterior._whitened_eigen`)
    eigen: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        if self.fit_lmax is None:
            self.fit_lmax = self.lmax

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

        return ResponseKernel(self.fit_lmax, self.kernel_values, FrequencyGrid(*self.rest), self.period, self.tilt,
                              self.azimuth, self.phase0, self.model)

    def normal_equations(self):
        from workers.inversion import NormalEquations

        return NormalEquations(self.fit_lmax, self.H, self.rhs, self.dWd, self.n_data, True, False, self.eigen)


def block_weights(plan) -> np.ndarray:
    """Relative weight of each block's rows, (SEFD₀/SEFD_b)² [1]: a network's block b at a site
    of SEFD_b has noise σ_b = σ₀·SEFD_b/SEFD₀ (σ₀ the first site's, the point's σ,
    :func:`mission.study.plan.point_sigma`), and the campaign stack weights it by 1/σ_b²
    (:func:`mission.campaign.stacking.stack_partial`). 1 for every block of one site."""
    sites = getattr(plan, "sites", None) or []
    if len(sites) < 2:
        return np.ones(len(plan.blocks))
    ref = sites[0].sefd_jy
    return np.array([(ref / sites[b.site].sefd_jy) ** 2 for b in plan.blocks])


def forward_info(plan, geom: Geometry) -> dict:
    """Small parameters of the reduce task of one forward product."""
    phase0 = 0.0  # the fold phase already holds phase_at_start (as in mission.campaign.stacking.stack_inputs)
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
        "frame_rate": mean_frame_rate(plan),  # as the campaign's stack_inputs takes it
        "model": em.model, "model_kwargs": kw, "catalog": spec.transmitters.catalog_spec(),
        "min_population": spec.transmitters.min_population, "mirror": geom.mirror,
        "blocks": {"index": np.array([b.index for b in plan.blocks]), "n_time": np.array([b.n_time for b in plan.blocks]),
                   "freq_start": np.array([b.freq_start for b in plan.blocks]), "beta": pad("beta"),
                   "fold_phase": pad("fold_phase"), "weight": block_weights(plan)},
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
    return fold(rows, np.asarray(payload["fold_phase"], float), payload.get("fold_weight", 1.0), n_phase)


def sum_partials_task(*parts):
    """Dask task: add block partial sums (a node of the tree reduction)."""
    from workers.stacking import add_partials

    return functools.reduce(add_partials, parts)


def forward_task(store: str | None, info: dict, *parts) -> ForwardProduct:
    """Dask task: noise-free stack → kernel → normal equations (at the campaign's fit_lmax);
    persisted when ``store`` is given."""
    from workers.emission import make_model
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.inversion import NormalEquations, response_kernel
    from workers.inversion.regularized import default_fit_lmax, solve_map

    sum_x, count, _ = sum_partials_task(*parts)  # Σ of the rows' relative weights (rows per bin at one site)
    rest = FrequencyGrid(*info["rest"])
    planet = Planet(info["radius"], info["period"], info["tilt"], info["azimuth"], info.get("frame_rate", 0.0))
    model = make_model(info["model"], **info["model_kwargs"])
    times = TimeGrid(0.0, info["period"] / info["n_phase"], info["n_phase"])  # the campaign's stack_inputs grid
    fit_lmax = default_fit_lmax(info["lmax"], times, rest, planet)  # as mission.campaign.mapping.invert_to_store
    kernel = response_kernel(fit_lmax, planet, model, rest, phase0=info["phase0"])
    good = count > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(good[:, None], sum_x / np.where(good, count, 1.0)[:, None], np.nan)
        row_sigma = np.where(good, 1.0 / np.sqrt(np.where(good, count, 1.0)), 1.0)
    ne = NormalEquations(fit_lmax).add_block(s, times, kernel, noise_sigma=row_sigma[:, None], mask=good)
    ne.eigen = {}  # the decompositions of H its noise-free solve makes, kept for every point's solve
    # the modes the geometry constrains: the noise-free inversion (noise scale = truncation error)
    free = dataclasses.replace(ne, noise_known=False)
    free_result = solve_map(free, kernel, info["lmax"])
    modes = free_result.constrained
    ceiling = noise_free_ceiling(free_result, s, count, modes, info)
    fp = ForwardProduct(info["key"], info["lmax"], tuple(info["rest"]), info["n_phase"], info["n_chan"],
                        info["period"], info["tilt"], info["azimuth"], info["phase0"], kernel.model, sum_x, count,
                        ne.H, ne.rhs, ne.dWd, ne.n_data, kernel.values, info["blocks"], info["catalog"],
                        info["min_population"], info["mirror"], modes, fit_lmax, ceiling, ne.eigen)
    if store is not None:
        write_forward(store, fp)
    return fp


@functools.lru_cache(maxsize=4)
def truth_of(catalog: str, min_population: int, lmax: int) -> np.ndarray:
    """Catalogue truth a_lm (packed, complex) of a forward product's transmitters [power units]."""
    from workers.blocks import cached_catalog
    from workers.inversion import truth_alm

    return truth_alm(cached_catalog(catalog, min_population), lmax)


def noise_free_ceiling(free_result, signal, count, modes, info: dict) -> dict:
    """The quality ceiling: the metrics of the noise-free inversion, and what limits them.

    Noise should only lower a map's quality, so the noise-free value of each metric in
    :data:`CEILING_METRICS` is the most any EIRP, SEFD or distance can reach with this
    geometry, coverage and lmax — when the inversion is monotone in SNR. With poor phase
    coverage (a ground site on an Earth twin) it is not: noisy points can beat it, and
    :func:`mission.study.answer.answer` then says the ceiling is no bound. Besides the values it returns the diagnosis a planner needs
    to lift it: ``mirror`` (observer in the equatorial plane: odd l + m unconstrained, a tilt
    lifts it), ``unconstrained_power`` (fraction of the band-limited truth's l ≥ 1 power in
    modes the geometry leaves unconstrained: more phase coverage, i.e. nights or longer
    windows, lifts it) and ``band_limit_error`` (rms misfit of the noise-free model to the
    noise-free stack over the rms stack: structure above lmax; a higher ``inversion.lmax``
    lifts it).
    """
    from workers.harmonics import lm_arrays
    from workers.study_metrics import point_metrics

    lmax = info["lmax"]
    truth = truth_of(info["catalog"], info["min_population"], lmax)
    met = info.get("metrics") or {}
    m = point_metrics(free_result, truth, signal=np.nan_to_num(signal), row_weight=count, sigma=1.0, modes=modes,
                      top_n=met.get("top_n", 10), radius=met.get("radius"), mirror=info["mirror"],
                      significance=met.get("significance", 2.0), n_lat=met.get("grid_lat"))
    l, mm = lm_arrays(lmax)
    w = np.where(mm == 0, 1.0, 2.0) * ((mm >= 0) & (l >= 1))
    power = w * np.abs(truth) ** 2
    lost = float(power[~np.asarray(modes, bool)].sum() / power.sum()) if power.sum() > 0 else float("nan")
    out = {k: float(m[k]) for k in CEILING_METRICS}
    out.update({"mirror": bool(info["mirror"]), "unconstrained_power": lost, "lmax": lmax})
    return out


_FP_ARRAYS = ("signal_sum", "count", "H", "rhs", "kernel_values", "modes")
#: stored names that differ from the attribute (``count`` would hide ``xarray.Dataset.count``)
_STORED = {"count": "row_count"}
_FP_SCALARS = ("key", "lmax", "fit_lmax", "rest", "n_phase", "n_chan", "period", "tilt", "azimuth", "phase0", "model",
               "dWd", "n_data", "catalog", "min_population", "mirror")


def _array_attrs(catalog: str) -> dict:
    """CF ``units``/``long_name`` of the stored arrays (power units: population for the city catalogue).

    The normal equations are those of unit noise per row of one phase bin (σ_k = 1/√n_k power
    units), the kernel maps a_lm [power sr-1] to power, so it is in sr.
    """
    from workers.units import parse_unit, unit_string

    pu = parse_unit("population" if catalog == "cities" else "1")
    sr = parse_unit("sr")
    return {"signal_sum": {"units": unit_string(pu), "long_name": "sum of the Doppler-corrected noise-free rows "
                                                                  "folded into each phase bin"},
            "row_count": {"units": "1", "long_name": "rows per phase bin n_k"},
            "H": {"units": unit_string(sr ** 2 / pu ** 2), "long_name": "normal matrix K^T W K (W = diag(n_k))"},
            "rhs": {"units": unit_string(sr / pu), "long_name": "normal-equation right-hand side K^T W s"},
            "kernel_values": {"units": "sr", "long_name": "response kernel K (a_lm to the stack)"},
            "modes": {"units": "1", "long_name": "1 where the geometry constrains the packed (l, m) mode"},
            "block_index": {"units": "1", "long_name": "block index"},
            "block_n_time": {"units": "1", "long_name": "spectra in the block"},
            "block_freq_start": {"units": "1", "long_name": "first observed channel's fractional offset"},
            "block_beta": {"units": "1", "long_name": "line-of-sight velocity / c (NaN padded)"},
            "block_fold_phase": {"units": "rad", "long_name": "rotation phase of each spectrum (NaN padded)"},
            "block_weight": {"units": "1", "long_name": "relative weight of the block's rows (SEFD_0/SEFD_b)^2"}}


#: the ``kind`` of product a forward group's array digests name (bound to its key)
FORWARD_KIND = "study forward product"


def write_forward(store: str, fp: ForwardProduct) -> None:
    """Write ``forward/<key>`` (idempotent; ``complete`` is set last), every array with the
    checksummed codecs and its digest bound to the key (:func:`workers.campaign_store.record_digests`)."""
    import zarr

    from workers.campaign_store import checksummed, record_digests

    g = zarr.open_group(store, path=f"forward/{fp.key}", mode="w", zarr_format=3)
    # every array has dimension names (one per axis, unique per array) so that the whole store
    # opens with xarray.open_datatree, and CF units and long_name
    attrs = _array_attrs(fp.catalog)
    arrays = [(_STORED.get(n, n), np.asarray(getattr(fp, n))) for n in _FP_ARRAYS]
    arrays += [(f"block_{n}", np.asarray(a)) for n, a in fp.blocks.items()]
    for name, a in arrays:
        arr = g.create_array(name, shape=a.shape, dtype=a.dtype, chunks=a.shape or None, overwrite=True,
                             dimension_names=[f"{name}_{i}" for i in range(a.ndim)],
                             attributes=attrs.get(name, {"units": "1", "long_name": name.replace("_", " ")}),
                             compressors=checksummed(None, None)["compressors"])
        arr[...] = a
    record_digests(g, f"forward/{fp.key}/", fp.key, FORWARD_KIND)
    attrs = {k: (list(v) if isinstance(v, tuple) else v) for k, v in
             ((k, getattr(fp, k)) for k in _FP_SCALARS)}
    attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in attrs.items()}
    g.attrs.update({**attrs, "ceiling": fp.ceiling, "complete": True})


def complete_forward_keys(store: str) -> set:
    """Keys of the forward products already in ``store``."""
    import zarr

    try:
        g = zarr.open_group(store, mode="r", zarr_format=3, use_consolidated=False)["forward"]
    except (KeyError, FileNotFoundError):
        return set()
    return {name for name, sub in g.groups() if sub.attrs.get("complete")}


@functools.lru_cache(maxsize=8)
def load_forward(store: str, key: str) -> ForwardProduct:
    """Read ``forward/<key>`` (memoised per process: forward products are immutable)."""
    import zarr

    g = zarr.open_group(store, mode="r", zarr_format=3, use_consolidated=False)[f"forward/{key}"]
    a = dict(g.attrs)
    if not a.get("complete"):
        raise RuntimeError(f"store: forward product {key[:12]} in {store} is incomplete; rerun the study")
    kw = {k: a[k] for k in _FP_SCALARS}
    kw["rest"] = tuple(kw["rest"])
    kw.update({k: g[_STORED.get(k, k)][...] for k in _FP_ARRAYS})
    kw["blocks"] = {k[len("block_"):]: g[k][...] for k, _ in g.arrays() if k.startswith("block_")}
    kw["ceiling"] = dict(a.get("ceiling") or {})
    return ForwardProduct(**kw)


def forward_ceilings(store: str) -> dict:
    """Forward key → its noise-free ceiling dict (:func:`noise_free_ceiling`), complete products only."""
    import zarr

    try:
        g = zarr.open_group(store, mode="r", zarr_format=3, use_consolidated=False)["forward"]
    except (KeyError, FileNotFoundError):
        return {}
    return {name: dict(sub.attrs.get("ceiling") or {}) for name, sub in g.groups() if sub.attrs.get("complete")}
