"""The block stage: one Dask task per missing block, each writing its own chunk.

:func:`run_blocks` never creates a Client (the CLI and the service pass one in). Each task
generates its block from a small payload (:func:`block_payload`; seeds are
``SeedSequence([seed, block])`` in :mod:`workers.blocks`), writes its aligned chunk and sets
``done`` (:func:`block_task`), so a block retried on another worker writes identical bytes and
a resumed campaign never recomputes a done block — unless it fails verification (checksum or
content digest, :func:`mission.campaign.store.prepare_store`), in which case it is recomputed.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

from workers import campaign_store as cs

from .planner import CampaignPlan
from .store import prepare_store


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
        "distance": b.distance_m.tolist(), "frame_rate": b.frame_rate.tolist(),
        "noise_sigma": b.noise_sigma, "noise_kind": n.statistics, "noise_dof": dof,
        **({"spread": b.spread.tolist()} if b.spread is not None else {}),
    }


def block_task(store: str, payload: dict) -> int:
    """Dask task: compute one block, write its chunk, set ``done``. Idempotent."""
    from workers.blocks import compute_block

    data = compute_block(payload)
    cs.write_block(store, payload["block"], data)
    return payload["block"]


@dataclass
class RunResult:
    store: str
    computed: list
    skipped: list
    seconds: float
    damaged: dict = field(default_factory=dict)  # done blocks that failed verification, recomputed


def run_blocks(plan: CampaignPlan, store: str, client, *, on_progress=None, cancel: threading.Event | None = None,
               batch: int = 256) -> RunResult:
    """Submit the missing blocks (in bounded batches) and wait for them."""
    from distributed import as_completed

    t_start = time.perf_counter()
    store = cs.normalize_store(store)
    done, damaged = prepare_store(plan, store)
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
    return RunResult(store, sorted(computed), skipped, time.perf_counter() - t_start, damaged)


class CampaignCancelled(RuntimeError):
    pass
