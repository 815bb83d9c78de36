"""One campaign, start to finish: plan → blocks → stack → map → products.

This is the only place the stages are put in order; the CLI (``technomap campaign run``) and
the service's job queue both call :func:`run_campaign`, so a campaign run either way writes
the same store.

Storage (:mod:`workers.storage`): the store location is checked first (a probe object is
written, read and deleted beside it: :func:`workers.storage.check_storage`), before any
task runs or any store key is written. A resumed store loses its commit marker before the
first write; the marker is written last, after the consolidated metadata and the plots, so
a store with the marker is complete and one without it is a run still to finish.
"""
from __future__ import annotations

import contextlib
import os
import threading
from dataclasses import dataclass, field

from workers import storage
from workers.campaign_store import PRODUCT, normalize_store
from workers.cf import consolidate, unconsolidate

from .blocks import CampaignCancelled, RunResult, run_blocks
from .mapping import invert_to_store
from .planner import CampaignPlan
from .plots import write_plots
from .stacking import stack_store
from .store import check_owner

PHASES = ("blocks", "stack", "map", "plots")


@dataclass
class CampaignRun:
    """What :func:`run_campaign` did: the block stage's result and the report lines."""

    blocks: RunResult
    lines: list[str] = field(default_factory=list)


def begin_writing(plan: CampaignPlan, store: str) -> None:
    """Before the first write: the storage probe, the owner check (a store of another campaign
    is refused untouched), then the commit marker and consolidated metadata are dropped."""
    storage.check_storage(store)
    check_owner(plan, store)
    if storage.exists(store):
        storage.drop_commit(store)
        unconsolidate(store)  # the store is written again; consolidated once more at the end


def finish_products(plan: CampaignPlan, store: str, plots: bool = True, client=None,
                    map_plot: bool | None = None, commit: bool = True) -> list[str]:
    """The map and plot stages on a stacked store; report lines.

    ``plots`` draws the stack PNGs, ``map_plot`` (default: ``plots``) the map PNG; ``commit``
    writes the commit marker at the end (:func:`run_campaign` writes it itself, after its plots).

    ``client`` lets a campaign whose geometry varies (Moon) reduce per-block normal
    equations on the workers; without one the stack is inverted.
    """
    store = normalize_store(store)
    if commit:
        begin_writing(plan, store)  # the map group is rewritten: stale consolidated metadata would hide it
    lines = invert_to_store(plan, store, client, plot=plots if map_plot is None else map_plot)
    consolidate(store)  # once, after the last write (facts.md)
    if plots:
        lines += write_plots(plan, store)
    where = store if "://" in store else os.path.abspath(store)
    lines.append(f"products: {where} (groups: stack, stack_uncorrected, map)")
    if commit:
        storage.write_commit(store, PRODUCT, plan.spec_hash)
    return lines


def run_campaign(plan: CampaignPlan, store: str, client, *, plots: bool = True, on_phase=None,
                 on_progress=None, cancel: threading.Event | None = None, batch: int = 256,
                 products_lock=None) -> CampaignRun:
    """Run every stage of ``plan`` into ``store`` on ``client``; resume where a store exists.

    ``on_phase(name)`` is called as each of :data:`PHASES` starts, ``on_progress(done, total)``
    after each block. Setting ``cancel`` stops the run with :class:`CampaignCancelled` at the
    next block or between stages. ``products_lock`` (a context manager, e.g. a lock around
    matplotlib in a threaded service) is held through the map and plot stages.
    """
    def enter(name):
        if cancel is not None and cancel.is_set():
            raise CampaignCancelled(f"campaign cancelled before its {name} stage")
        if on_phase:
            on_phase(name)

    store = normalize_store(store)
    begin_writing(plan, store)  # before any task: a bad location fails here, in one line
    enter("blocks")
    res = run_blocks(plan, store, client, on_progress=on_progress, cancel=cancel, batch=batch)
    enter("stack")
    stack_store(plan, store, client)
    with products_lock if products_lock is not None else contextlib.nullcontext():
        enter("map")
        lines = finish_products(plan, store, plots=False, client=client, map_plot=plots, commit=False)
        if plots:
            enter("plots")
            lines[-1:-1] = write_plots(plan, store)
    if cancel is not None and cancel.is_set():
        raise CampaignCancelled("campaign cancelled after its products were written")
    storage.write_commit(store, PRODUCT, plan.spec_hash)  # last: the store is complete
    return CampaignRun(res, lines)
