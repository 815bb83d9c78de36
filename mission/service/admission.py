"""Admission of a submitted campaign: validate, police, bound its size, plan it within a time budget.

* :func:`check_campaign` is cheap: the spec is parsed by :func:`mission.campaign.spec.parse_spec`,
  policed (:func:`.security.check_spec_policy`) and its *whole* size is bounded
  (:func:`.security.estimate_size`: every night, before any ephemeris work); over-size is 413.
* :func:`plan_within_budget` runs :func:`mission.campaign.planner.plan_campaign` in a separate
  process (forked from a forkserver that has the planner imported and warmed up by
  :mod:`.planner_warm`, so a plan starts in milliseconds; half the cores' worth of planners
  at once, the others wait before their budget starts) and kills it at the deadline, ``plan_seconds`` of the settings
  (``TECHNOMAP_PLAN_SECONDS``). Over budget is **413** (the campaign is too large for this
  service to plan), with one ``observation.nights: ...`` line; the planner's own refusals are 422.
  The request thread waits, the event loop never does, and no planning outlives its budget.
* :func:`admit` is both, then the plan's size against the limits again. Trade studies
  (``POST /studies``) are planned the same way (``what="study"``, :func:`.studies.admit_study`).

Only the plan's size and hash come back (:class:`PlanSize`): the job runner plans again when
the job starts.
"""
from __future__ import annotations

import logging
import multiprocessing
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

from mission.campaign.spec import SpecError, parse_spec

from .body import NOT_A_MAPPING
from .security import Rejected, check_size, check_spec_policy, estimate_size

log = logging.getLogger("technomap.service")
_PRELOAD = ["mission.service.admission", "mission.service.planner_warm", "mission.study"]
#: planner processes at once: submissions wait their turn (outside their budget) rather than
#: share the cores and all run out of time together
_planners = threading.BoundedSemaphore(max(1, (os.cpu_count() or 2) // 2))
#: the small lane: a spec whose estimate is at most SMALL_BLOCKS blocks and SMALL_PIXELS pixels is
#: planned here, so a queue of slow (large) specs in the lane above never delays it (issue 26:
#: six slow-planning specs delayed a normal POST by 60 s). Its estimate bounds what planning it
#: can cost (blocks x samples), so a spec in this lane cannot hold it long.
_small_planners = threading.BoundedSemaphore(2)
SMALL_BLOCKS, SMALL_PIXELS = 32, 50_000_000
#: the threads admission waits in (not asyncio's default executor: its min(32, cores + 4)
#: threads, 6 on two cores, were all taken by six slow submissions and the next request waited)
_waiting = ThreadPoolExecutor(max_workers=64, thread_name_prefix="technomap-admit")


async def off_loop(fn, *args):
    """``fn(*args)`` in an admission thread (the event loop goes on; the context is kept)."""
    import asyncio
    import contextvars
    import functools

    ctx = contextvars.copy_context()
    return await asyncio.get_running_loop().run_in_executor(_waiting, functools.partial(ctx.run, fn, *args))
_ctx_lock = threading.Lock()
_ctx = None


@dataclass(frozen=True)
class PlanSize:
    """What admission keeps of a plan."""

    spec_hash: str
    n_blocks: int
    pixels: int


def _context():
    """The forkserver context, its server preloaded with the planner (started once)."""
    global _ctx
    with _ctx_lock:
        if _ctx is None:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(_PRELOAD)
            _ctx = ctx
        return _ctx


def start_planner() -> None:
    """Start the planners' forkserver now (the service's start-up), not at the first request, and
    wait until it has warmed up (a first planner process forked from it has run)."""
    proc = _context().Process(target=_noop, daemon=True, name="technomap-plan-warmup")
    proc.start()
    proc.join(120)


def _noop() -> None:
    pass


def check_campaign(data, settings):
    """The parsed, policed spec whose estimated size fits the limits, or :class:`Rejected`."""
    if not isinstance(data, dict):
        raise Rejected(422, [NOT_A_MAPPING])
    try:
        spec = parse_spec(data, "request")
    except SpecError as exc:
        raise Rejected(422, exc.lines) from None
    except Exception as exc:  # noqa: BLE001 - a validator that raised something odd is still bad input
        raise Rejected(422, [f"<root>: {type(exc).__name__}: {exc}"]) from None
    check_spec_policy(spec)
    check_size(*estimate_size(spec), settings, estimated=True)
    return spec


@dataclass(frozen=True)
class StudyPlanSize:
    """What admission keeps of a study's plan: its points and each shared geometry's block count."""

    n_points: int
    geometry_blocks: tuple[int, ...]


def _campaign_size(data: dict) -> PlanSize:
    from mission.campaign.planner import plan_campaign

    plan = plan_campaign(parse_spec(data, "request"))
    return PlanSize(plan.spec_hash, plan.n_blocks, plan.pixels)


def study_size(data: dict) -> StudyPlanSize:
    from mission.study import StudySpec, plan_study

    plan = plan_study(parse_spec(data, "request", model=StudySpec))
    return StudyPlanSize(plan.n_points, tuple(g.n_blocks for g in plan.geometries.values()))


_SIZERS = {"campaign": _campaign_size, "study": study_size}


def _plan_child(data: dict, conn, what: str = "campaign") -> None:
    """In the planner process: plan and send back ``("ok", size)`` or ``("error", line)``."""
    from mission.campaign.planner import PlanError

    try:
        conn.send(("ok", _SIZERS[what](data)))
    except PlanError as exc:
        conn.send(("error", str(exc)))
    except Exception as exc:  # noqa: BLE001 - reported as a one-line 422, never a traceback
        conn.send(("error", f"plan: cannot plan this campaign: {type(exc).__name__}: {str(exc).splitlines()[0][:200]}"))
    finally:
        conn.close()


#: the 413 line when planning runs out of budget, per kind of spec
_OVER_BUDGET = {
    "campaign": "observation.nights: planning this campaign takes longer than this service's budget of {s:g} s "
                "(TECHNOMAP_PLAN_SECONDS); reduce nights or the time resolution (time_step), or plan and run it "
                "with `technomap campaign run`",
    "study": "axes: planning this study takes longer than this service's budget of {s:g} s (TECHNOMAP_PLAN_SECONDS); "
             "sweep fewer night counts or a coarser time_step, or run it with `technomap study run`",
}


def _run_planner(spec, seconds: float, what: str = "campaign"):
    """``(kind, value)`` from :func:`_plan_child`; the process is killed at ``seconds`` (413)."""
    ctx = _context()
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_plan_child, args=(spec.model_dump(mode="json"), send, what), daemon=True,
                       name="technomap-plan")
    t0 = time.monotonic()
    proc.start()
    send.close()
    try:
        if not recv.poll(seconds):
            raise Rejected(413, [_OVER_BUDGET[what].format(s=seconds)])
        try:
            kind, value = recv.recv()
        except EOFError:
            raise Rejected(422, [f"plan: the planner process ended without a plan (exit code {proc.exitcode})"]) from None
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join(5)
        recv.close()
        log.debug("planning took %.2f s", time.monotonic() - t0)
    return kind, value


def plan_within_budget(spec, seconds: float, what: str = "campaign", small: bool = False):
    """Plan ``spec`` (a campaign, or ``what="study"``) in a separate process; kill it and raise
    413 after ``seconds``. A :class:`PlanSize` or :class:`StudyPlanSize`. ``small``: in the
    small lane (module notes)."""
    with _small_planners if small else _planners:
        kind, value = _run_planner(spec, seconds, what)
    if kind != "ok":
        raise Rejected(422, [value])
    return value


def admit(data, settings) -> tuple:
    """Validate, police, bound and plan a submitted spec; ``(spec, PlanSize)`` or :class:`Rejected`."""
    spec = check_campaign(data, settings)
    blocks, pixels = estimate_size(spec)
    plan = plan_within_budget(spec, settings.plan_seconds, small=blocks <= SMALL_BLOCKS and pixels <= SMALL_PIXELS)
    check_size(plan.n_blocks, plan.pixels, settings, estimated=False)
    return spec, plan
