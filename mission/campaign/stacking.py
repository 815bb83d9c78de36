"""The stack stage: Doppler-correct, phase-fold and reduce every block on the workers.

Each block is corrected to the rest frame with its per-sample β and folded on the rotation
phase (:mod:`workers.stacking`); the partial sums are reduced pairwise in a fixed tree
(:func:`tree_reduce`), so stacks are bitwise reproducible. The uncorrected stack is written
beside the corrected one to show the smearing that correction removes.

Every block is verified as it is read (:func:`workers.campaign_store.read_block`); a damaged
block stops the stage with :class:`workers.campaign_store.DamagedBlocks` naming every
damaged block, so no stack is ever written from one.
"""
from __future__ import annotations

import numpy as np

from workers import campaign_store as cs
from workers.storage import zarr_store

from .planner import CampaignPlan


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

    from workers import cf
    from workers.stacking import finish
    from workers.units import parse_unit, unit_string

    store = cs.normalize_store(store)
    if n_phase is None:
        n_phase = max(8, int(round(plan.fold_period_s / plan.time_step)))
    rest_args = (plan.rest.start, plan.rest.step, plan.rest.n)
    # no reference to the leaves is kept here: each is released once merged (worker memory
    # stays flat in the number of blocks)
    try:
        total = tree_reduce(client, [client.submit(stack_partial, store, b.index, n_phase, rest_args, pure=False)
                                     for b in plan.blocks], add_stack_partials)
    except cs.DamagedBlocks:  # name them all, not just the first a worker hit
        damaged = cs.verify_blocks(store, np.ones(plan.n_blocks, bool))
        raise cs.DamagedBlocks(store, damaged or {-1: "damaged while stacking"}) from None
    out = {}
    unit = "population" if plan.spec.transmitters.catalog == "cities" else "1"
    phase = (np.arange(n_phase) + 0.5) * 2 * np.pi / n_phase
    for group in ("stack", "stack_uncorrected"):
        stack, weight, coverage = finish(total[group])
        ds = xr.Dataset(
            {"folded_power": (("phase", "frequency"), stack, {"units": unit, "long_name": "phase-folded stack"}),
             "weight": (("phase",), weight, {"units": unit_string(parse_unit(unit) ** -2),
                                             "long_name": "sum of inverse noise variances"}),
             "coverage": (("phase",), coverage, {"units": "1", "long_name": "rows stacked per phase bin"})},
            coords={"phase": ("phase", phase, {"units": "rad", "long_name": "rotation phase (bin centre)"}),
                    "frequency": ("frequency", plan.rest.centers, {"units": "1", "long_name": "rest-frame fractional offset"})},
            attrs={**cf.global_attrs(f"technomap campaign {plan.spec.name}: phase-folded stack of its "
                                     f"{plan.n_blocks} block spectrograms, "
                                     + ("Doppler corrected to the rest frame" if group == "stack"
                                        else "as observed (no Doppler correction)")),
                   "doppler_corrected": int(group == "stack"), "n_blocks": plan.n_blocks,
                   "fold_period_s": plan.fold_period_s})
        cs.write_group(ds, store, group, plan.spec_hash)
        out[group] = ds
    return out


def mean_frame_rate(plan: CampaignPlan) -> float:
    """The observer frame's mean rotation rate ω_f [rad/s] over every sample (Earth from the
    Moon: the Doppler is the range rate; 0 for distant and ground observers), the one a stack's
    single kernel takes (here and in a trade study's forward product)."""
    return float(np.mean(np.concatenate([b.frame_rate if b.frame_rate is not None else np.zeros(b.n_time)
                                         for b in plan.blocks])))


def stack_inputs(plan: CampaignPlan, store: str, group: str = "stack"):
    """The stack as a one-rotation spectrogram: (power, TimeGrid, FrequencyGrid, planet, σ per row, phase0).

    The stack is folded on ``fold_phase``, which already holds the start phase (the
    prime meridian's rotation angle ψ, ``planet.phase_at_start`` included), so row k of the
    stack is at ψ = Ω t_k exactly and ``phase0`` is 0: adding the start phase again would
    rotate the map by −phase_at_start (issue 13, defect 1).
    """
    import xarray as xr

    from workers.geometry import Planet
    from workers.grids import TimeGrid

    ds = xr.open_zarr(zarr_store(store, read_only=True), group=group, consolidated=False)
    stack = np.asarray(ds["folded_power"].values, float)
    weight = np.asarray(ds.weight.values, float)
    n_phase = stack.shape[0]
    times = TimeGrid(0.0, plan.planet.period / n_phase, n_phase)
    tilt = float(np.mean(np.concatenate([b.tilt for b in plan.blocks])))
    az = float(np.mean(np.concatenate([b.azimuth for b in plan.blocks])))
    planet = Planet(plan.planet.radius, plan.planet.period, tilt, az, mean_frame_rate(plan))
    with np.errstate(divide="ignore"):
        sigma = np.where(weight > 0, 1.0 / np.sqrt(weight), np.inf)
    if plan.noise_convention == "none":
        sigma = np.where(weight > 0, 1.0, np.inf)
    return stack, times, plan.rest, planet, sigma, 0.0
