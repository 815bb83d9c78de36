"""Campaign runner: template → one Dask task per block → stack → map.

``run_campaign(plan, store, client)`` never creates a Client (the CLI and the service pass
one in; tests use an in-process or multi-process cluster). It

1. writes the zarr template once (or, for an existing store, checks the spec hash and
   resumes: blocks whose ``done`` flag is set are never recomputed);
2. submits one task per missing block; each task generates its block from a small payload,
   writes its own aligned chunk and sets ``done`` (:func:`block_task`);
3. reduces the Doppler-corrected, phase-folded partial sums of every block (and the
   uncorrected ones, to show the smearing that correction removes) into ``stack`` groups;
4. inverts the stack into the ``map`` group (:func:`mission.campaign_products.invert_store`).
"""
from __future__ import annotations

import json
import math
import operator
import os
import threading
import time
from dataclasses import dataclass

import numpy as np

from workers import campaign_store as cs

from .planner import CampaignPlan


class StoreMismatch(ValueError):
    """An existing store belongs to another campaign (different spec hash)."""


def block_payload(plan: CampaignPlan, b) -> dict:
    """Small, picklable parameters of one block task (no large arrays)."""
    spec = plan.spec
    em = spec.emission
    kw = {"beam_width": math.radians(em.beam_width), "line_sigma": em.line_width}
    if em.model == "horizon":
        kw["profile"] = em.beam_profile
    n = spec.noise
    dof = 2 * n.npol * plan.rest.step * plan.f0_hz * plan.time_step
    return {
        "block": b.index, "seed": spec.seed, "catalog": spec.transmitters.catalog_spec(),
        "min_population": spec.transmitters.min_population, "model": em.model, "model_kwargs": kw,
        "radius": plan.planet.radius, "period": plan.planet.period,
        "t0": b.t0, "time_step": plan.time_step, "n_time": b.n_time, "n_time_max": plan.n_time,
        "freq_start": b.freq_start, "channel_width": plan.rest.step, "n_chan": plan.n_chan,
        "psi": b.psi.tolist(), "tilt": b.tilt.tolist(), "azimuth": b.azimuth.tolist(), "beta": b.beta.tolist(),
        "noise_sigma": b.noise_sigma, "noise_kind": n.statistics, "noise_dof": dof,
    }


def block_task(store: str, payload: dict) -> int:
    """Dask task: compute one block, write its chunk, set ``done``. Idempotent."""
    from workers.blocks import compute_block

    data = compute_block(payload)
    cs.write_block(store, payload["block"], data)
    return payload["block"]


def _pad(rows, n, fill=np.nan):
    out = np.full(n, fill)
    out[: len(rows)] = rows
    return out


def template_dataset(plan: CampaignPlan):
    """The store template (coordinates eager, ``power`` lazy) with units on everything."""
    import dask.array as da
    import xarray as xr

    from workers.products import planet_attrs, software_version

    nb, nt, nc = plan.n_blocks, plan.n_time, plan.n_chan
    per_sample = {}
    for name, units, attr in (("time", "s", "time_s"), ("mjd", "d", "mjd"), ("beta", "1", "beta"),
                              ("v_bary", "m/s", "v_bary"), ("v_orbit", "m/s", "v_orbit"), ("v_moon", "m/s", "v_moon"),
                              ("psi", "rad", "psi"), ("tilt", "rad", "tilt"), ("azimuth", "rad", "azimuth"),
                              ("fold_phase", "rad", "fold_phase")):
        arr = np.stack([_pad(getattr(b, attr), nt) for b in plan.blocks])
        per_sample[name] = (("block", "sample"), arr, {"units": units})
    freq = np.stack([b.freq_start + plan.rest.step * (np.arange(nc) + 0.5) for b in plan.blocks])
    spec = plan.spec
    unit = "population" if spec.transmitters.catalog == "cities" else "1"
    data = {
        "power": (("block", "sample", "channel"), da.full((nb, nt, nc), np.nan, dtype=np.float32, chunks=(1, nt, nc)),
                  {"units": unit, "long_name": "observed power per pixel (carries the orbital drift)"}),
        "done": (("block",), np.zeros(nb, np.int8), {"units": "1", "long_name": "1 when the block is written"}),
        "noise_sigma": (("block",), np.array([b.noise_sigma for b in plan.blocks]), {"units": unit}),
        "start_mjd": (("block",), np.array([b.start_mjd for b in plan.blocks]), {"units": "d"}),
        "freq_start": (("block",), np.array([b.freq_start for b in plan.blocks]), {"units": "1"}),
        "n_valid": (("block",), np.array([b.n_time for b in plan.blocks], np.int64), {"units": "1"}),
        **{k: v for k, v in per_sample.items() if k != "time"},
    }
    coords = {"time": per_sample["time"],
              "frequency": (("block", "channel"), freq, {"units": "1", "long_name": "observed fractional offset"})}
    model_params = plan.model.params()
    attrs = {
        "technomap_product": cs.PRODUCT, "product_version": 1, "software_version": software_version(),
        "spec": json.dumps(spec.model_dump(mode="json")), "spec_hash": plan.spec_hash, "name": spec.name,
        "observer": spec.observer.kind, "source_name": plan.target_name, "telescope": plan.telescope or "",
        "f0_hz": plan.f0_hz, "time_step_s": plan.time_step, "frequency_start": plan.rest.start,
        "channel_width": plan.rest.step, "n_channels": plan.rest.n, "obs_start_mjd": plan.blocks[0].start_mjd,
        "noise_convention": plan.noise_convention, "fold_period_s": plan.fold_period_s,
        **planet_attrs(plan.planet), **model_params,
    }
    for key, val in (("ra_deg", plan.ra_deg), ("dec_deg", plan.dec_deg), ("distance_m", plan.distance_m),
                     ("sefd_jy", plan.sefd_jy), ("eirp_per_unit_w", plan.eirp_per_unit_w)):
        if val is not None:
            attrs[key] = float(val)
    return xr.Dataset(data, coords=coords, attrs=attrs)


def prepare_store(plan: CampaignPlan, store: str) -> np.ndarray:
    """Create the template or check an existing store; return the ``done`` flags."""
    store = cs.normalize_store(os.fspath(store))
    if os.path.exists(store) or ("://" in store and _remote_exists(store)):
        try:
            attrs = cs.store_attrs(store)
        except Exception:  # noqa: BLE001
            raise StoreMismatch(f"store: {store} exists and is not a campaign store; choose another --out") from None
        if attrs.get("technomap_product") != cs.PRODUCT:
            raise StoreMismatch(f"store: {store} exists and is not a campaign store; choose another --out")
        if attrs.get("spec_hash") != plan.spec_hash:
            raise StoreMismatch(f"store: {store} holds campaign {attrs.get('name')!r} with spec hash "
                                f"{str(attrs.get('spec_hash'))[:12]}, not {plan.spec_hash[:12]}; refusing to overwrite "
                                "(choose another --out or delete it)")
        return cs.read_done(store)
    cs.create_template(store, template_dataset(plan), plan.n_time, plan.n_chan)
    return np.zeros(plan.n_blocks, bool)


def _remote_exists(url: str) -> bool:
    import fsspec

    fs, path = fsspec.core.url_to_fs(url)
    return fs.exists(path)


@dataclass
class RunResult:
    store: str
    computed: list
    skipped: list
    seconds: float


def run_blocks(plan: CampaignPlan, store: str, client, *, on_progress=None, cancel: threading.Event | None = None,
               batch: int = 256) -> RunResult:
    """Submit the missing blocks (in bounded batches) and wait for them."""
    from distributed import as_completed

    t_start = time.perf_counter()
    store = cs.normalize_store(store)
    done = prepare_store(plan, store)
    todo = [b for b in plan.blocks if not done[b.index]]
    skipped = [b.index for b in plan.blocks if done[b.index]]
    total, finished = plan.n_blocks, len(skipped)
    if on_progress:
        on_progress(finished, total)
    computed = []
    for i in range(0, len(todo), batch):
        chunk = todo[i:i + batch]
        futs = [client.submit(block_task, store, block_payload(plan, b), pure=False,
                              key=f"technomap-block-{plan.spec_hash[:16]}-{b.index}-{time.time_ns()}")
                for b in chunk]
        try:
            for fut in as_completed(futs):
                computed.append(fut.result())
                finished += 1
                if on_progress:
                    on_progress(finished, total)
                if cancel is not None and cancel.is_set():
                    raise CampaignCancelled(f"campaign cancelled after {finished}/{total} blocks")
        except BaseException:
            client.cancel(futs)
            raise
    return RunResult(store, sorted(computed), skipped, time.perf_counter() - t_start)


class CampaignCancelled(RuntimeError):
    pass


def stack_partial(store: str, block: int, n_phase: int, rest_args: tuple):
    """Dask task: phase-folded partial sums of one block, Doppler-corrected and uncorrected.

    Both come from a single read of the block. Returns {"stack": (Σwx, Σw, n),
    "stack_uncorrected": (...)}.
    """
    from workers.grids import FrequencyGrid
    from workers.stacking import correct_rows, fold

    rest = FrequencyGrid(*rest_args)
    blk = cs.read_block(store, block)
    w = 1.0 / blk["noise_sigma"] ** 2 if blk["noise_sigma"] > 0 else 1.0
    out = {}
    for group, beta in (("stack", blk["beta"]), ("stack_uncorrected", np.zeros_like(blk["beta"]))):
        rows = correct_rows(blk["power"], blk["freq_start"], rest.step, beta, rest)
        out[group] = fold(rows, blk["fold_phase"], w, n_phase)
    return out


def add_stack_partials(a: dict, b: dict) -> dict:
    """Sum two per-block partial-sum dicts (associative, so a tree reduction is valid)."""
    from workers.stacking import add_partials

    return {k: add_partials(a[k], b[k]) for k in a}


def tree_reduce(client, futures, combine):
    """Reduce ``futures`` pairwise on the cluster in a fixed (block-order) tree.

    The pairing never depends on completion order, so floating-point sums — and every
    product built from them — are bitwise reproducible. Intermediates are released as soon
    as their parent has been computed; only the total reaches the client.
    """
    level = list(futures)
    del futures  # the caller must not hold the leaves either (pass the list inline)
    if not level:
        return None
    depth = 0
    while len(level) > 1:
        depth += 1
        # deeper merges outrank the leaves, so pairs merge as soon as both halves exist and
        # worker memory holds O(workers) partials instead of every finished leaf
        nxt = [client.submit(combine, level[i], level[i + 1], pure=False, priority=depth)
               for i in range(0, len(level) - 1, 2)]
        if len(level) % 2:
            nxt.append(level[-1])
        level = nxt
    return level[0].result()


def stack_store(plan: CampaignPlan, store: str, client, n_phase: int | None = None) -> dict:
    """Reduce the corrected and uncorrected stacks across blocks on Dask; write the groups."""
    import xarray as xr

    from workers.stacking import finish

    store = cs.normalize_store(store)
    if n_phase is None:
        n_phase = max(8, int(round(plan.fold_period_s / plan.time_step)))
    rest_args = (plan.rest.start, plan.rest.step, plan.rest.n)
    # no reference to the leaves is kept here: each is released once merged (worker memory
    # stays flat in the number of blocks)
    total = tree_reduce(client, [client.submit(stack_partial, store, b.index, n_phase, rest_args, pure=False)
                                 for b in plan.blocks], add_stack_partials)
    out = {}
    unit = "population" if plan.spec.transmitters.catalog == "cities" else "1"
    phase = (np.arange(n_phase) + 0.5) * 2 * np.pi / n_phase
    for group in ("stack", "stack_uncorrected"):
        stack, weight, coverage = finish(total[group])
        ds = xr.Dataset(
            {"stack": (("phase", "frequency"), stack, {"units": unit, "long_name": "phase-folded stack"}),
             "weight": (("phase",), weight, {"units": f"({unit})^-2", "long_name": "sum of inverse noise variances"}),
             "coverage": (("phase",), coverage, {"units": "1", "long_name": "rows stacked per phase bin"})},
            coords={"phase": ("phase", phase, {"units": "rad"}),
                    "frequency": ("frequency", plan.rest.centers, {"units": "1", "long_name": "rest-frame fractional offset"})},
            attrs={"doppler_corrected": int(group == "stack"), "n_blocks": plan.n_blocks,
                   "fold_period_s": plan.fold_period_s})
        ds.to_zarr(store, group=group, mode="w", zarr_format=3, consolidated=False)
        out[group] = ds
    return out


def store_status(store: str) -> tuple[int, int]:
    """(blocks done, blocks total) of a campaign store."""
    attrs = cs.store_attrs(store)
    if attrs.get("technomap_product") != cs.PRODUCT:
        raise ValueError(f"store: {store} is not a campaign store")
    done = cs.read_done(store)
    return int(done.sum()), int(done.size)


def normal_equations_partial(store: str, block: int, lmax: int, rest_args: tuple, model_spec: tuple,
                             planet_args: tuple, segment_s: float, noise_known: bool):
    """Dask task: the normal equations AᵀWA, AᵀWd of one Doppler-corrected block.

    The block is cut into segments of at most ``segment_s`` with their own axis (θ, φ) and
    rotation phase, so a geometry that changes through the campaign (Earth seen from the
    Moon) is modelled sample by sample rather than averaged into a stack.
    """
    from workers.emission import make_model
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.inversion import NormalEquations, response_kernel
    from workers.stacking import correct_rows

    rest = FrequencyGrid(*rest_args)
    model = make_model(model_spec[0], **model_spec[1])
    radius, period = planet_args
    omega = 2 * math.pi / period
    blk = cs.read_block(store, block)
    rows = correct_rows(blk["power"], blk["freq_start"], rest.step, blk["beta"], rest)
    t = blk["time"]
    step = float(t[1] - t[0]) if t.size > 1 else period / 1200
    n_seg = max(1, int(segment_s // step))
    ne = NormalEquations(lmax)
    for i in range(0, t.size, n_seg):
        sl = slice(i, min(t.size, i + n_seg))
        mid = (sl.start + sl.stop - 1) // 2
        planet = Planet(radius, period, float(blk["tilt"][mid]), float(blk["azimuth"][mid]))
        phase0 = float(blk["psi"][mid] - omega * t[mid])
        kernel = response_kernel(lmax, planet, model, rest, phase0=phase0)
        times = TimeGrid(float(t[sl.start] - step / 2), step, sl.stop - sl.start)
        sigma = blk["noise_sigma"] if noise_known else None
        ne.add_block(rows[sl], times, kernel, noise_sigma=sigma)
    return ne


def reduce_normal_equations(plan: CampaignPlan, store: str, client, segment_s: float = 3 * 3600.0):
    """Sum the per-block normal equations on Dask (pairwise on the workers)."""
    spec = plan.spec
    em = spec.emission
    kw = {"beam_width": math.radians(em.beam_width), "line_sigma": em.line_width}
    if em.model == "horizon":
        kw["profile"] = em.beam_profile
    rest_args = (plan.rest.start, plan.rest.step, plan.rest.n)
    known = plan.noise_convention != "none"
    futs = [client.submit(normal_equations_partial, store, b.index, spec.inversion.lmax, rest_args, (em.model, kw),
                          (plan.planet.radius, plan.planet.period), segment_s, known, pure=False)
            for b in plan.blocks]
    return tree_reduce(client, futs, operator.add)
