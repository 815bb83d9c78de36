"""The job queue: admission, FIFO/priority scheduling onto Dask, cancellation, restart.

* **Admission** (:func:`admit`): a submitted spec is validated by
  :func:`mission.campaign.spec.parse_spec`, checked against the service policy and limits
  (:mod:`.security`) and planned (:func:`mission.campaign.planner.plan_campaign`) *before* a job is
  recorded, so a job that exists has a plan. Blocking; called from a worker thread.
* **Scheduling**: a dispatcher thread claims the next queued job (highest ``priority``,
  then oldest) whenever fewer than ``max_jobs`` run, and runs it in a bounded
  ``ThreadPoolExecutor``: :func:`mission.campaign.pipeline.run_campaign` (one Dask task per
  missing block, at most ``batch`` in flight, then stack, map and plots). Nothing here runs on
  the event loop.
* **Cancellation**: sets the runner's cancel event and cancels every future the job has on
  the scheduler (``client.cancel``), so pending tasks are dropped at once; a queued job is
  cancelled without running.
* **Restart**: at start, jobs a killed service left ``running`` go back to ``queued`` (in
  their old order) and run again; the runner skips every block whose ``done`` flag is set,
  so only missing blocks are resubmitted. A graceful shutdown requeues running jobs too.
* **Failure**: a job that raises is marked ``failed`` with its error; the service goes on.

The Dask client is passed in (the app's lifespan builds it); the queue never creates one.
"""
from __future__ import annotations

import logging
import threading
import traceback
import weakref
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from mission.campaign.spec import SpecError, parse_spec

from .jobs import Job, JobStore
from .security import Rejected, check_size, check_spec_policy, estimate_size, new_job_id

log = logging.getLogger("technomap.service")

STORE_NAME = "campaign.zarr"


def job_store_path(root: Path, job_id: str) -> Path:
    """Where a job's campaign store lives: ``<data>/jobs/<id>/campaign.zarr``."""
    return Path(root) / "jobs" / job_id / STORE_NAME


def admit(data, settings):
    """Validate, police and plan a submitted spec; return ``(spec, plan)`` or raise :class:`Rejected`."""
    from mission.campaign.planner import PlanError, plan_campaign

    if not isinstance(data, dict):
        raise Rejected(422, ["<root>: the spec must be a JSON object"])
    try:
        spec = parse_spec(data, "request")
    except SpecError as exc:
        raise Rejected(422, exc.lines) from None
    except Exception as exc:  # noqa: BLE001 - a validator that raised something odd is still bad input
        raise Rejected(422, [f"<root>: {type(exc).__name__}: {exc}"]) from None
    check_spec_policy(spec)
    blocks, pixels = estimate_size(spec)
    check_size(blocks, pixels, settings, estimated=True)
    try:
        plan = plan_campaign(spec)
    except PlanError as exc:
        raise Rejected(422, [str(exc)]) from None
    except Exception as exc:  # noqa: BLE001
        log.warning("planning failed unexpectedly:\n%s", traceback.format_exc())
        raise Rejected(422, [f"plan: cannot plan this campaign: {type(exc).__name__}: {exc}"]) from None
    check_size(plan.n_blocks, plan.pixels, settings, estimated=False)
    return spec, plan


class TrackingClient:
    """The Dask client as one job's runner sees it: records (weakly) every future it submits.

    :meth:`cancel_all` then drops the job's pending tasks, without touching other jobs'.
    Everything else is delegated to the shared client.
    """

    def __init__(self, client):
        self._client = client
        self._futures = weakref.WeakSet()
        self._lock = threading.Lock()

    def submit(self, *args, **kwargs):
        fut = self._client.submit(*args, **kwargs)
        with self._lock:
            self._futures.add(fut)
        return fut

    def cancel_all(self) -> int:
        with self._lock:
            futs = [f for f in self._futures if not f.done()]
        if futs:
            self._client.cancel(futs)
        return len(futs)

    def __getattr__(self, name):
        return getattr(self._client, name)


class JobQueue:
    """Runs recorded jobs on Dask, at most ``max_jobs`` at a time.

    Parameters
    ----------
    store : JobStore
        The job records.
    root : Path
        The data root; job stores live at :func:`job_store_path`.
    client : distributed.Client
        Shared by all jobs (each job submits through a :class:`TrackingClient`).
    settings : Settings
        ``max_jobs``, ``max_queued``, ``batch`` and the size limits.
    """

    def __init__(self, store: JobStore, root: Path, client, settings):
        self.store, self.root, self.client, self.settings = store, Path(root), client, settings
        self._cond = threading.Condition()
        self._running: dict[str, tuple[threading.Event, TrackingClient]] = {}
        self._stopping = False
        self._pool = ThreadPoolExecutor(max_workers=settings.max_jobs, thread_name_prefix="technomap-job")
        self._plot_lock = threading.Lock()  # matplotlib's pyplot is not thread-safe
        self._dispatcher = threading.Thread(target=self._dispatch, name="technomap-dispatch", daemon=True)

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> list[str]:
        """Reconcile jobs left running by a killed service, then start dispatching; return their ids."""
        resumed = self.store.reconcile()
        if resumed:
            log.info("resuming %d job(s) left running: %s", len(resumed), ", ".join(resumed))
        self._dispatcher.start()
        return resumed

    def stop(self, timeout: float = 30.0) -> None:
        """Stop dispatching; interrupt running jobs and put them back in the queue."""
        with self._cond:
            self._stopping = True
            running = list(self._running.values())
            self._cond.notify_all()
        for event, tracker in running:
            event.set()
            try:
                tracker.cancel_all()
            except Exception:  # noqa: BLE001 - the scheduler may already be gone
                pass
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._dispatcher.join(timeout)

    # -- requests -------------------------------------------------------------------------------
    def submit(self, data, priority: int = 0) -> Job:
        """Admit a spec (see :func:`admit`) and queue it; raise :class:`Rejected` (422/413/429)."""
        spec, plan = admit(data, self.settings)
        if self.store.counts()["queued"] >= self.settings.max_queued:
            raise Rejected(429, [f"queue: {self.settings.max_queued} jobs are already waiting; retry later"])
        job_id = new_job_id()
        folder = job_store_path(self.root, job_id).parent
        folder.mkdir(parents=True)
        from mission.campaign.spec import dump_spec

        (folder / "spec.json").write_text(dump_spec(spec, "json"))
        job = self.store.add(job_id, spec.name, spec.model_dump(mode="json"), plan.spec_hash, plan.pixels,
                             plan.n_blocks, priority)
        with self._cond:
            self._cond.notify_all()
        return job

    def cancel(self, job_id: str) -> Job | None:
        """Cancel a queued or running job (no-op for a finished one); return the record."""
        with self._cond:
            entry = self._running.get(job_id)
            if entry is not None:
                entry[0].set()
        if entry is not None:
            self.store.set_phase(job_id, "cancelling")
            entry[1].cancel_all()
        else:
            self.store.cancel_queued(job_id)
        return self.store.get(job_id)

    def running(self) -> list[str]:
        with self._cond:
            return list(self._running)

    # -- workers --------------------------------------------------------------------------------
    def _dispatch(self) -> None:
        while True:
            with self._cond:
                while not self._stopping and len(self._running) >= self.settings.max_jobs:
                    self._cond.wait()
                if self._stopping:
                    return
                job = self.store.claim()
                if job is None:
                    self._cond.wait(timeout=2.0)
                    continue
                event, tracker = threading.Event(), TrackingClient(self.client)
                self._running[job.id] = (event, tracker)
            try:
                self._pool.submit(self._run, job, event, tracker)
            except RuntimeError:  # pool shut down between the claim and here
                self.store.requeue(job.id)
                with self._cond:
                    self._running.pop(job.id, None)
                return

    def _run(self, job: Job, cancel: threading.Event, client: TrackingClient) -> None:
        from mission.campaign.pipeline import run_campaign
        from mission.campaign.planner import plan_campaign

        store = str(job_store_path(self.root, job.id))
        base = job.computed_blocks
        first: dict[str, int] = {}

        def progress(done: int, total: int) -> None:
            if "resumed" not in first:
                first["resumed"] = done
                self.store.progress(job.id, done, total, computed=base, resumed=done)
            else:
                self.store.progress(job.id, done, total, computed=base + done - first["resumed"])

        last = {"phase": "starting"}

        def phase(name: str) -> None:  # the job record keeps one "products" phase for map + plots
            last["phase"] = "products" if name in ("map", "plots") else name
            self.store.set_phase(job.id, last["phase"])

        try:
            plan = plan_campaign(parse_spec(self.store.spec(job.id), f"job {job.id}"))
            run_campaign(plan, store, client, on_phase=phase, on_progress=progress, cancel=cancel,
                         batch=self.settings.batch, products_lock=self._plot_lock)
            self.store.finish(job.id, "done")
        except BaseException as exc:  # noqa: BLE001 - every outcome is recorded; the service goes on
            if self._stopping:
                self.store.requeue(job.id)
            elif cancel.is_set():  # say where it stopped: a products-phase cancel leaves some products
                self.store.finish(job.id, "cancelled", f"cancelled during its {last['phase']} phase")
            else:
                log.error("job %s failed:\n%s", job.id, traceback.format_exc())
                self.store.finish(job.id, "failed", f"{type(exc).__name__}: {exc}")
        finally:
            with self._cond:
                self._running.pop(job.id, None)
                self._cond.notify_all()
