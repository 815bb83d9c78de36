"""Trade-study execution: run every missing grid point on Dask through a bounded submission window.

``run_study(study, store, client)`` never creates a Client (the CLI passes one from
:func:`mission.cluster.dask_client`, tests a multi-process cluster). Every grid point is a
campaign (:meth:`mission.study.StudySpec.point_spec`) and its result equals that campaign's
stacked-and-inverted map; what is shared between points is only what cannot differ: the
noise-free forward products (:mod:`mission.study.forward`), computed once per key. Each
point is one task (:func:`mission.study.point.point_task`); the client alone writes metrics
and ``done`` to the store (:mod:`mission.study.store`).

Bounded submission
    Points are ordered by forward key and submitted through a sliding window of at most
    ``batch`` points (plus the block and reduce tasks of their forward products), so the
    scheduler holds O(batch) tasks whatever the grid size; forward futures are released as
    soon as the last point needing them has been submitted.
"""
from __future__ import annotations

import collections
import math
import os
import threading
import time
import uuid
from dataclasses import dataclass, field

from workers import storage
from workers.cf import consolidate, unconsolidate

from .forward import complete_forward_keys, forward_block_task, forward_info, forward_task, sum_partials_task
from .plan import PointPlan, StudyPlan, plan_study
from .point import point_task
from .store import MAP_VARS, PRODUCT, _flush, prepare_study_store, record_study_digests, summarize_store

class StudyCancelled(RuntimeError):
    """The run was cancelled; finished points are flushed and ``done``."""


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
    #: ``{path: reason}`` of the damaged arrays this resume found and recomputed
    repaired: dict = field(default_factory=dict)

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


def _forward_inputs(plan: StudyPlan, key: str):
    """(reduce-task info, [(block index, block payload)]) of one forward product."""
    from mission.campaign.blocks import block_payload

    cplan = plan.campaign_plan(key)
    info = forward_info(cplan, plan.geometries[key])
    m = plan.study.metrics
    info["metrics"] = {"top_n": m.top_n, "significance": m.peak_significance, "grid_lat": m.grid_lat,
                       "radius": math.radians(m.match_radius) if m.match_radius is not None else None}
    payloads = []
    for b, w in zip(cplan.blocks, info["blocks"]["weight"]):
        payload = block_payload(cplan, b)
        payload["fold_phase"] = b.fold_phase.tolist()
        payload["fold_weight"] = float(w)
        payloads.append((b.index, payload))
    return info, payloads


def compute_forward(plan: StudyPlan, key: str, store: str | None = None):
    """One forward product computed in this process (the tasks of :func:`_submit_forward`, in
    sequence; benchmarks and tests)."""
    info, payloads = _forward_inputs(plan, key)
    n_phase = plan.geometries[key].n_phase
    return forward_task(store, info, *(forward_block_task(p, info["rest"], n_phase) for _, p in payloads))


def _submit_forward(client, plan: StudyPlan, key: str, store: str | None, token: str, fan_in: int = 8):
    """Submit one forward product: a task per block, a tree of sums, the reduce. Returns (future, n_blocks)."""
    info, payloads = _forward_inputs(plan, key)
    rest, n_phase = info["rest"], plan.geometries[key].n_phase
    parts = [client.submit(forward_block_task, payload, rest, n_phase, pure=False,
                           key=f"study-block-{key[:12]}-{index}-{token}") for index, payload in payloads]
    level = 0
    while len(parts) > fan_in:
        parts = [client.submit(sum_partials_task, *parts[i:i + fan_in], pure=False,
                               key=f"study-sum-{key[:12]}-{level}-{i}-{token}") for i in range(0, len(parts), fan_in)]
        level += 1
    fut = client.submit(forward_task, store, info, *parts, pure=False, key=f"study-forward-{key[:12]}-{token}")
    return fut, len(payloads)


#: phases of a run, in order (``on_phase`` is called as each starts)
PHASES = ("campaigns", "summary")


def run_study(study, store: str, client, *, batch: int = 64, cache: bool = True, on_progress=None, on_phase=None,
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
        ``done`` counts the points whose metrics are in the store (flushed), so a reader of the
        count never sees a point that a crash of this process would lose; called as it changes.
    on_phase : callable(name), optional
        Called as each of :data:`PHASES` starts: the grid points, then the replicate summary
        (also after a cancel or failure, since finished points are always summarised).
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
    store = storage.normalize(os.fspath(store))
    storage.check_storage(store)  # before any task or key: a bad location fails here, in one line
    if on_phase:
        on_phase("campaigns")
    done, repaired = prepare_study_store(plan, store)  # damaged arrays are rewritten, their points redone
    unconsolidate(store)  # a resumed store is written again; consolidated once more at the end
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
            if len(buffer) >= flush_every or time.monotonic() - last_flush > flush_seconds or finished == total:
                _flush(store, buffer)
                buffer, last_flush = [], time.monotonic()
                if on_progress:
                    on_progress(finished, total)  # every finished point is now stored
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
        if on_phase:
            on_phase("summary")
        summary = summarize_store(store)
        # the summary's digests, and the maps' only once every point is done (a cancelled task may
        # still write one); the metrics' and done's were recorded at each flush, the template's at creation
        record_study_digests(store, [*summary, *MAP_VARS], maps=finished == total, values=summary)
        consolidate(store)  # once, after the last write by this run (a cancelled store opens cleanly too)
    if finished == total:
        storage.write_commit(store, PRODUCT, plan.study_hash)  # last: every point done, metadata consolidated
    return StudyRunResult(store, sorted(computed), skipped, counts["computed"], counts["blocks"], counts["loaded"],
                          counts["shared"], time.perf_counter() - t_start, repaired)
