"""The job queue: admission, FIFO/priority scheduling onto Dask, cancellation, restart.

* **Admission** (:func:`.admission.admit`): a submitted spec is validated, checked against the
  service policy and the whole campaign's size limits, and planned in a separate process
  within a time budget *before* a job is recorded, so a job that exists has a plan.
  Blocking; called from a worker thread.
* **Scheduling**: a dispatcher thread claims the next queued job (highest ``priority``,
  then oldest) whenever fewer than ``max_jobs`` run, and runs it in a bounded
  ``ThreadPoolExecutor``: :func:`mission.campaign.pipeline.run_campaign` (one Dask task per
  missing block, at most ``batch`` in flight, then stack, map and plots). Nothing here runs on
  the event loop.
* **Cancellation**: first persisted (a ``cancel_requested`` file in the job folder, fsynced,
  before the 200), then, under the same lock the dispatcher claims with, either the queued
  job is cancelled or the running one's cancel event is set and every future it has on the
  scheduler is cancelled (``client.cancel``). A claimed job whose folder holds the file is
  cancelled before it runs, so neither a crash nor a concurrent claim loses a cancel.
* **Restart**: at start, records lost with a deleted ``jobs.sqlite`` are rebuilt from the job
  folders (:meth:`JobQueue.rebuild`: each holds its ``spec.json`` and store); jobs a killed
  service left ``running`` go back to ``queued`` (in their old order) and run again, unless
  a cancel was requested; the runner skips every verified done block, so only missing or
  damaged blocks are resubmitted. A graceful shutdown requeues running jobs too.
* **Failure**: a job that raises is marked ``failed`` with its error; the service goes on.
  If the job store itself refuses the write (disk full, read-only), the final state is kept
  and written again by the dispatcher until the store takes it (``/health`` says
  ``degraded`` meanwhile, naming the job store's error and the unrecorded jobs); new
  submissions get 503 while the store is not writable.

The Dask client is passed in (the app's lifespan builds it); the queue never creates one.
"""
from __future__ import annotations

import logging
import threading
import traceback
import weakref
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from mission.campaign.spec import parse_spec
from workers.cf import running_command, service_job_command

from .admission import admit
from .guards import check_writable, record_new
from .jobs import Job, JobStore, JobStoreError
from .leases import LeaseKeeper, LeaseLost
from .recovery import (
    STORE_NAME,
    cancel_requested,
    done_flags,
    job_store_path,
    persist_cancel,
    rebuild_records,
    recover_at_start,
)
from .security import Rejected

log = logging.getLogger("technomap.service")

__all__ = ["STORE_NAME", "JobQueue", "job_store_path"]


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
        self.store, self.client, self.settings = store, client, settings
        self.root = root if isinstance(root, str) else Path(root)  # a URL: the data root on object storage
        self._cond = threading.Condition()
        self._running: dict[str, tuple[threading.Event, TrackingClient]] = {}
        self._stopping = False
        self._unrecorded: dict[str, tuple] = {}  # final states the store refused
        self._pool = ThreadPoolExecutor(max_workers=settings.max_jobs, thread_name_prefix="technomap-job")
        self._plot_lock = threading.Lock()  # matplotlib's pyplot is not thread-safe
        self._dispatcher = threading.Thread(target=self._dispatch, name="technomap-dispatch", daemon=True)
        self._leases = LeaseKeeper(store, self._cancelled_elsewhere, "jobs")

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> list[str]:
        """Rebuild lost records, reconcile jobs left running by a killed service, start dispatching.

        Returns the ids of the jobs that will resume.
        """
        resumed = recover_at_start(self.store, self.root, "jobs", self.rebuild)
        self._dispatcher.start()
        if self.store.shared:
            self._leases.start()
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
        self._leases.stop(timeout)

    def rebuild(self) -> list[str]:
        """Re-create the records the database lost from the job folders (see :mod:`.recovery`).

        With several replicas, a folder younger than a minute may be another replica's
        submission between its folder and its record: it is left alone.
        """
        return rebuild_records(self.store, self.root, min_age=60.0 if self.store.shared else 0.0)

    def _cancel_requested(self, job_id: str) -> bool:
        return cancel_requested(self.root, job_id)

    def _persist_cancel(self, job_id: str) -> None:
        persist_cancel(self.root, job_id)

    def _check_store_writable(self) -> None:
        check_writable(self.store, "job store")

    # -- requests -------------------------------------------------------------------------------
    def admit(self, data):
        """``(spec, plan size)`` of an admissible spec; raise :class:`Rejected` (422/413/503).

        503 while the job store is not writable; planning within the time budget.
        """
        self._check_store_writable()
        return admit(data, self.settings)

    def enqueue(self, spec, plan, priority: int = 0, key: str | None = None) -> Job:
        """Record and queue a spec :meth:`admit` took; raise :class:`Rejected` (429/503/507).

        Nothing is left behind by a refused submission: a job folder whose spec or record
        cannot be written (disk full: 507; job store unwritable: 503) is removed. A retried
        request with the same ``key`` (the ``Idempotency-Key`` header) gets the first job back
        instead of a duplicate (``job.existing`` is then True), also when the first went to
        another replica (the key and the job are recorded in one transaction); the same key
        with another spec is 422.
        """
        return self._record_new(spec, plan, priority, key)

    def _record_new(self, spec, plan, priority: int, key: str | None = None) -> Job:
        if self.store.counts()["queued"] >= self.settings.max_queued:
            raise Rejected(429, [f"queue: {self.settings.max_queued} jobs are already waiting; retry later"])
        from mission.campaign.spec import dump_spec

        job = record_new(self.root, "jobs", dump_spec(spec, "json"),
                         lambda job_id: self.store.add(job_id, spec.name, spec.model_dump(mode="json"), plan.spec_hash,
                                                       plan.pixels, plan.n_blocks, priority, key=key),
                         self.store, plan.spec_hash, key, "campaign")
        with self._cond:
            self._cond.notify_all()
        return job

    def cancel(self, job_id: str) -> Job | None:
        """Cancel a queued or running job (no-op for a finished one); return the record.

        The request is persisted first, and the running/queued decision is taken under the
        dispatcher's lock, so a job claimed at the same moment still sees it.
        """
        job = self.store.get(job_id)
        if job is None or job.state in ("done", "failed", "cancelled"):
            return job
        try:
            self._persist_cancel(job_id)
        except OSError as exc:
            raise Rejected(503, [f"cancel: cannot record the cancel request ({exc}); retry"]) from None
        with self._cond:
            entry = self._running.get(job_id)
            if entry is not None:
                entry[0].set()
            elif self.store.shared:  # queued: cancelled now; running on another replica: its owner stops it
                self.store.request_cancel(job_id)
            else:
                self.store.cancel_queued(job_id)
        if entry is not None:
            self._interrupt(job_id, entry)
        return self.store.get(job_id)

    def _interrupt(self, job_id: str, entry) -> None:
        entry[0].set()
        with _logged(f"job {job_id}: recording the cancelling phase"):
            self.store.set_phase(job_id, "cancelling")
        entry[1].cancel_all()

    def unrecorded(self) -> dict[str, str]:
        """Jobs whose final state the job store has not yet accepted (``{id: state}``)."""
        with self._cond:
            return {k: v[0] for k, v in self._unrecorded.items()}

    def _record_final(self, job_id: str, state: str, error: str | None = None, progress: dict | None = None,
                      token: int | None = None) -> None:
        """Record a run's final state under its claim ``token`` (fencing: a run whose claim was taken
        over records nothing); kept and retried while the job store refuses it."""
        try:
            self.store.finish(job_id, state, error, progress, token=token)
        except LeaseLost as exc:
            log.warning("job %s: not recording %s: %s", job_id, state, exc)
        except JobStoreError as exc:
            log.error("job %s ended %s but the job store refused the record (%s); retrying", job_id, state, exc)
            with self._cond:
                self._unrecorded[job_id] = (state, error, progress, token)

    def _flush_unrecorded(self) -> None:
        with self._cond:
            pending = dict(self._unrecorded)
        for job_id, (state, error, progress, token) in pending.items():
            try:
                self.store.finish(job_id, state, error, progress, token=token)
            except LeaseLost as exc:
                log.warning("job %s: dropping its unrecorded %s: %s", job_id, state, exc)
            except JobStoreError:
                return
            log.info("job %s: final state %s recorded after the job store recovered", job_id, state)
            with self._cond:
                self._unrecorded.pop(job_id, None)

    def running(self) -> list[str]:
        with self._cond:
            return list(self._running)

    # -- workers --------------------------------------------------------------------------------
    def _cancelled_elsewhere(self, job_id: str) -> None:
        """The lease keeper found a cancel another replica recorded for a job running here."""
        with self._cond:
            entry = self._running.get(job_id)
        if entry is not None and not entry[0].is_set():
            log.info("job %s: cancel requested through another replica", job_id)
            self._interrupt(job_id, entry)

    def _dispatch(self) -> None:
        while True:
            if self._unrecorded:
                self._flush_unrecorded()
            with self._cond:
                while not self._stopping and len(self._running) >= self.settings.max_jobs:
                    self._cond.wait(timeout=2.0)
                    if self._unrecorded:
                        break
                if self._stopping:
                    return
                if len(self._running) >= self.settings.max_jobs:
                    continue
                try:
                    job = self.store.claim()
                except JobStoreError as exc:
                    log.error("dispatcher: %s", exc)
                    job = None
                if job is None:
                    self._cond.wait(timeout=2.0)
                    continue
                if self._cancel_requested(job.id):  # cancelled while it was being claimed
                    self._record_final(job.id, "cancelled", token=job.attempts)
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
        # computed_blocks: blocks whose done flag this service's runs set. Each attempt adds its
        # done flags at the end minus those at its start; a killed attempt's end is this start's
        # raw count (tasks it left running may still have set flags after the last record)
        base = job.computed_blocks + max(0, done_flags(store) - job.done_blocks)
        first: dict[str, int] = {}
        last: dict[str, int] = {}  # the latest progress, written again with the final state
        token, lost = job.attempts, threading.Event()  # fencing: every write carries this run's claim

        def fenced_out() -> None:  # the claim was taken over (lease ran out): stop, record nothing
            if not lost.is_set():
                log.warning("job %s: its claim (attempt %d) was taken over after the lease ran out; stopping this run",
                            job.id, token)
            lost.set()
            cancel.set()
            client.cancel_all()

        def progress(done: int, total: int) -> None:  # a refused progress write does not stop the job
            if "resumed" not in first:
                first["resumed"] = done
            last.update(done_blocks=done, total_blocks=total, computed_blocks=base + done - first["resumed"],
                        resumed_blocks=first["resumed"])
            with _logged(f"job {job.id}: recording progress", fenced_out):  # done and computed in one write
                self.store.progress(job.id, done, total, computed=last["computed_blocks"], resumed=first["resumed"],
                                    token=token)

        where = {"phase": "starting"}  # the phase a cancel stopped (a products-phase cancel leaves some products)

        def phase(name: str) -> None:  # the job record keeps one "products" phase for map + plots
            where["phase"] = "products" if name in ("map", "plots") else name
            with _logged(f"job {job.id}: recording phase {name}", fenced_out):
                self.store.set_phase(job.id, where["phase"], token=token)

        try:
            plan = plan_campaign(parse_spec(self.store.spec(job.id), f"job {job.id}"))
            # the products' history names the job's command, not this server's (workers.cf)
            with running_command(service_job_command("campaign run", job.id, "spec", STORE_NAME)):
                run_campaign(plan, store, client, on_phase=phase, on_progress=progress, cancel=cancel,
                             batch=self.settings.batch, products_lock=self._plot_lock)
            if lost.is_set():
                pass  # another claim runs and records this job
            elif self._cancel_requested(job.id):  # acknowledged after the last stage: its products exist, but it was cancelled
                self._record_final(job.id, "cancelled", f"cancelled during its {where['phase']} phase", progress=last,
                                   token=token)
            else:
                self._record_final(job.id, "done", progress=last, token=token)
        except BaseException as exc:  # noqa: BLE001 - every outcome is recorded; the service goes on
            if lost.is_set():
                log.info("job %s: the run whose claim was taken over stopped (%s)", job.id, type(exc).__name__)
            elif self._stopping and not self._cancel_requested(job.id):
                with _logged(f"job {job.id}: requeueing"):
                    self.store.requeue(job.id)
            elif cancel.is_set() or self._cancel_requested(job.id):
                self._record_final(job.id, "cancelled", f"cancelled during its {where['phase']} phase", progress=last,
                                   token=token)
            else:
                log.error("job %s failed:\n%s", job.id, traceback.format_exc())
                reason = str(exc).splitlines()[0] if str(exc) else ""
                self._record_final(job.id, "failed", f"{type(exc).__name__}: {reason}", progress=last, token=token)
        finally:
            with self._cond:
                self._running.pop(job.id, None)
                self._cond.notify_all()


class _logged:
    """Context manager: a :class:`JobStoreError` is logged, not raised (progress bookkeeping);
    a :class:`.leases.LeaseLost` (fencing) calls ``on_lost`` first, which stops the run."""

    def __init__(self, what: str, on_lost=None):
        self.what, self.on_lost = what, on_lost

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is not None and issubclass(kind, LeaseLost) and self.on_lost is not None:
            self.on_lost()
            return True
        if kind is not None and issubclass(kind, JobStoreError):
            log.error("%s: %s", self.what, exc)
            return True
        return False
