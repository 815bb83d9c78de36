"""Trade studies in the service: ``POST /studies``, progress over grid points, answer and plots.

* **Admission** (:func:`admit_study`): the body is validated by the same model as ``technomap
  study`` (:class:`mission.study.StudySpec`, 422 with field paths), the base campaign by the
  same policy as ``POST /campaigns`` (:func:`.security.check_spec_policy`), every night count
  of the grid by the same size limits (:func:`.security.check_size`), the grid by
  :data:`MAX_POINTS`, and every point is planned (:func:`mission.study.plan_study`) before a
  study is recorded, in a separate process killed after ``plan_seconds`` (413), as campaigns
  are (:func:`.admission.plan_within_budget`). Routes sit on the token-protected router of :mod:`.app`, so the token
  rules are the campaigns'.
* **Records** (:mod:`.study_records`): ``<data>/studies.sqlite`` (WAL), or the shared Postgres
  database of ``TECHNOMAP_DATABASE_URL`` (claims, leases and cancels across replicas as for
  jobs), one row per study: state, progress over grid points, attempts.
  The study store is ``<data>/studies/<id>/study.zarr``, its plots beside it (keys under the
  URL when the data root is on object storage, :mod:`.remote_root`).
* **Running**: one study at a time on the shared Dask client (a study already keeps many
  points in flight: :func:`mission.study.run_study`'s bounded window), through a
  :class:`.queue.TrackingClient`, so cancelling drops the study's tasks and no one else's.
* **Cancel and restart**: cancelling sets the run's cancel event and cancels its futures;
  finished points are flushed first. At start, studies a killed service left ``running`` are
  queued again and resume from the store's ``done`` flags and stored forward products.
* **Products**: when a study finishes, ``quality_vs_nights.png`` and ``requirements.png``
  (:mod:`mission.study.plots`); ``GET /studies/{id}/report`` gives the per-point rows and the
  requirements (:func:`mission.study.answer`) as JSON at any time, from the finished points.
"""
from __future__ import annotations

import json
import logging
import threading
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse

from workers.cf import running_command, service_job_command

from . import remote_root
from .admission import plan_within_budget
from .body import NOT_A_MAPPING, STUDY_SCHEMA, spec_body, spec_request_body
from .db import JobStoreError
from .guards import (
    IdempotencyKey,
    check_data_root,
    check_products,
    check_writable,
    offered_file,
    record_new,
    record_or_404,
    refuse_finished,
)
from .leases import LeaseKeeper
from .recovery import cancel_note, cancel_requested, persist_cancel, rebuild, recover_at_start
from .security import Rejected, check_job_id, check_size, check_spec_policy, estimate_size, regular_file_under, under_root
from .study_records import StudyJob, StudyRecords

log = logging.getLogger("technomap.service")

STUDY_STORE = "study.zarr"
#: most grid points a study submitted to the service may have (the CLI allows mission.study.MAX_POINTS)
MAX_POINTS = 5000
#: the plots a finished study offers
PLOTS = ("quality_vs_nights.png", "requirements.png")
FLUSH_EVERY = 4  # points: a cancelled or killed run loses at most this many

def _as_422(where: str, fn, *args, **kwargs):
    """``fn(*args)``, with a spec or plan error (or any error of a validator) turned into a 422."""
    from mission.campaign.planner import PlanError
    from mission.campaign.spec import SpecError

    try:
        return fn(*args, **kwargs)
    except SpecError as exc:
        raise Rejected(422, exc.lines) from None
    except PlanError as exc:
        raise Rejected(422, [str(exc)]) from None
    except Exception as exc:  # noqa: BLE001 - whatever a validator or the planner raised, it is bad input
        log.warning("study %s failed unexpectedly:\n%s", where, traceback.format_exc())
        raise Rejected(422, [f"{where}: {type(exc).__name__}: {exc}"]) from None


def _check_points(n: int | None) -> None:
    if n is not None and n > MAX_POINTS:
        raise Rejected(413, [f"axes: the study has {n} grid points, more than this service's limit of "
                             f"{MAX_POINTS}; sweep fewer values or split it (the CLI runs larger studies)"])


def admit_study(data, settings):
    """Validate, police, size-check and plan a submitted study; return ``(spec, plan)`` or raise :class:`Rejected`."""
    from mission.campaign.spec import parse_spec
    from mission.study import StudySpec
    from mission.study.spec import raw_grid_points

    if not isinstance(data, dict):
        raise Rejected(422, [NOT_A_MAPPING])
    _check_points(raw_grid_points(data))  # before any value is validated: size limits first
    spec = _as_422("<root>", parse_spec, data, "request", model=StudySpec)
    check_spec_policy(spec.base)
    _check_points(spec.n_points)
    obs = spec.base.observation
    for nights in sorted(set(spec.axes.nights or [obs.nights])):  # the campaigns' limits, at every night count
        point = spec.base.model_copy(update={"observation": obs.model_copy(update={"nights": nights})})
        check_size(*estimate_size(point), settings, estimated=True)
    plan = plan_within_budget(spec, settings.plan_seconds, "study")  # killable, like campaigns (.admission)
    for n_blocks in plan.geometry_blocks:
        check_size(n_blocks, 0, settings, estimated=False)
    return spec, plan


@dataclass
class _Running:
    """A running study's cancel event and the client that tracks its futures."""

    cancel: threading.Event
    client: Any

    def interrupt(self) -> None:
        self.cancel.set()
        self.client.cancel_all()


class StudyQueue:
    """Runs recorded studies one at a time on the shared Dask client (module notes). ``kind``:
    the folder under the data root and the records' file (:class:`.searches.SearchQueue` is a
    second kind on the same machinery)."""

    kind, what = "studies", "study"
    records_type = StudyRecords

    def __init__(self, root: Path, client, settings):
        self.client, self.settings = client, settings
        self.remote = isinstance(root, str)  # the data root on object storage: folders are keys under the URL
        self.root = root if self.remote else Path(root)
        if not self.remote:
            (self.root / self.kind).mkdir(parents=True, exist_ok=True)
        db = (settings.database_url.get_secret_value() if settings.database_url
              else settings.records_dir / f"{self.kind}.sqlite")
        self.records = self.records_type(db, replica=settings.replica_name, lease=settings.lease_seconds)
        self._leases = LeaseKeeper(self.records, self._cancelled_elsewhere, self.kind)
        self._cond = threading.Condition()
        self._running: dict[str, _Running] = {}
        self._stopping = False
        self._thread = threading.Thread(target=self._loop, name="technomap-studies", daemon=True)

    def folder(self, study_id: str):
        """``<data>/studies/<id>``: a contained local path, or a URL on object storage."""
        if self.remote:
            return f"{self.root}/{self.kind}/{check_job_id(study_id)}"
        return under_root(self.root, self.kind, check_job_id(study_id))

    def store(self, study_id: str) -> str:
        return f"{self.folder(study_id)}/{STUDY_STORE}"

    def has(self, study_id: str, name: str) -> bool:
        """Whether the study folder holds ``name`` (a plot) as a regular file reached through no
        symlink, or an object (the job routes' rule, :func:`.guards.offered_file`)."""
        return offered_file(self.root, self.kind, check_job_id(study_id), name)

    def start(self) -> list[str]:
        """Rebuild lost records from the study folders, honour cancels acknowledged before a
        crash, queue again the studies a killed service left running (they resume), then start;
        return the ids that resume."""
        resumed = recover_at_start(self.records, self.root, self.kind, self.rebuild)
        self._thread.start()
        if self.records.shared:
            self._leases.start()
        return resumed

    def stop(self, timeout: float = 30.0) -> None:
        """Stop: interrupt the running study (it goes back to the queue and resumes at the next start)."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
            runs = dict(self._running)
        for study_id, run in runs.items():  # interrupted, not cancelled: no cancel request is persisted
            try:
                run.interrupt()
            except Exception:  # noqa: BLE001 - the scheduler may already be gone
                log.warning("study %s: could not cancel its tasks at shutdown", study_id)
        self._thread.join(timeout)
        self._leases.stop()
        self.records.close()

    def rebuild(self) -> list[str]:
        """Re-create the records a deleted ``studies.sqlite`` lost, from the study folders (the
        job queue's rule, :func:`.recovery.rebuild`): a cancel request → ``cancelled``, a
        committed store → ``done``, otherwise ``queued`` (it resumes from the done flags)."""
        from mission.campaign.spec import parse_spec
        from mission.study import StudySpec

        from workers import storage

        from .admission import study_size

        def restore_one(study_id, folder, data, mtime):
            spec = parse_spec(data, f"study {study_id}", model=StudySpec)
            plan = study_size(data)  # as admission sized it: points and each geometry's blocks
            store = f"{folder}/{STUDY_STORE}"
            done = 0
            if storage.exists(storage.join(store, "zarr.json")):
                import numpy as np
                import zarr

                g = zarr.open_group(storage.zarr_store(store, read_only=True), mode="r", zarr_format=3)
                done = int(np.asarray(g["done"][...], bool).sum())
            state = ("cancelled" if cancel_requested(self.root, study_id, self.kind)
                     else "done" if done == plan.n_points and storage.commit_info(store) else "queued")
            self.records.restore(study_id, spec, state, done, plan.n_points, len(plan.geometry_blocks), mtime,
                                 cancel_note(state))
            return spec.spec_hash()

        return rebuild(self.records, self.root, self.kind, restore_one, min_age=60.0 if self.records.shared else 0.0)

    def admit(self, data):
        """``(spec, total points, forward products)`` of an admitted study (:func:`admit_study`)."""
        spec, plan = admit_study(data, self.settings)
        return spec, plan.n_points, len(plan.geometry_blocks)

    def submit(self, data, key: str | None = None) -> StudyJob:
        """Admit, then record a study (the job queue's :func:`.guards.record_new`: folder first, the
        ``Idempotency-Key`` in the record's transaction, nothing left on a refusal)."""
        check_writable(self.records, f"{self.what} records")
        spec, total, n_forward = self.admit(data)
        text = json.dumps(spec.model_dump(mode="json"), indent=1)
        job = record_new(self.root, self.kind, text,
                         lambda study_id: self.records.add(study_id, spec, total, n_forward, key=key),
                         self.records, spec.spec_hash(), key, self.what)
        self._wake()
        return job

    def _wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def cancel(self, study_id: str) -> StudyJob | None:
        """Cancel a queued or running study; return it. As for jobs (:meth:`.queue.JobQueue.cancel`)
        the request is persisted in the study folder first (:func:`.recovery.persist_cancel`), so a
        crash right after the 200 does not lose it; then the running one gets its event and its
        Dask tasks are cancelled, a queued one is cancelled under the claim lock."""
        job = self.records.get(study_id)
        if job is None or job.state in ("done", "failed", "cancelled"):
            return job
        try:
            persist_cancel(self.root, study_id, self.kind)
        except OSError as exc:
            raise Rejected(503, [f"cancel: cannot record the cancel request ({exc}); retry"]) from None
        with self._cond:
            run = self._running.get(study_id)
            if run is None:
                if self.records.shared:  # queued: cancelled now; running on another replica: its owner stops it
                    self.records.request_cancel(study_id)
                else:
                    self.records.cancel_queued(study_id)
        if run is not None:
            run.interrupt()
        return self.records.get(study_id)

    def _cancelled_elsewhere(self, study_id: str) -> None:
        run = self._running.get(study_id)
        if run is not None and not run.cancel.is_set():
            log.info("study %s: cancel requested through another replica", study_id)
            run.interrupt()

    def _tracker(self):
        """What a cancel stops for one run (:class:`_Running`): the client that tracks its futures."""
        from .queue import TrackingClient

        return TrackingClient(self.client)

    def _loop(self) -> None:
        while True:
            with self._cond:
                if self._stopping:
                    return
                try:
                    job = self.records.claim()
                except JobStoreError as exc:  # the records deleted or unreachable: keep polling
                    log.error("studies: %s", exc)
                    job = None
                if job is None:
                    self._cond.wait(timeout=2.0)
                    continue
                if cancel_requested(self.root, job.id, self.kind):  # cancelled while it was being claimed
                    self.records.finish(job.id, "cancelled")
                    continue
                run = _Running(threading.Event(), self._tracker())
                self._running[job.id] = run
            try:
                self._run(job, run.cancel, run.client)
            except JobStoreError as exc:  # its final state could not be recorded: rebuilt or reconciled at start
                log.error("study %s: the study records refused its final state: %s", job.id, exc)
            finally:
                with self._cond:
                    self._running.pop(job.id, None)

    def _run(self, job: StudyJob, cancel: threading.Event, client) -> None:
        from mission.study import StudyCancelled, StudySpec, answer, open_study, run_study
        from mission.study.plots import plot_quality_vs_nights, plot_requirements

        from .queue import _logged

        folder, store = str(self.folder(job.id)), self.store(job.id)
        base, first = job.computed_points, {}
        token, lost = job.attempts, threading.Event()  # fencing, as for jobs (.queue.JobQueue._run)

        def fenced_out() -> None:
            log.warning("study %s: its claim (attempt %d) was taken over after the lease ran out; stopping", job.id, token)
            lost.set()
            cancel.set()
            client.cancel_all()

        def progress(done: int, total: int) -> None:  # a refused progress write does not stop the study
            with _logged(f"study {job.id}: recording progress", fenced_out):
                if "resumed" not in first:
                    first["resumed"] = done
                    self.records.progress(job.id, done, computed=base, resumed=done, token=token)
                else:
                    self.records.progress(job.id, done, computed=base + done - first["resumed"], token=token)

        def final(state: str, error: str | None = None) -> None:
            if not lost.is_set():
                with _logged(f"study {job.id}: recording {state}", fenced_out):
                    self.records.finish(job.id, state, error, token=token)

        try:
            spec = StudySpec.model_validate(self.records.spec(job.id))
            # the store's history names the study's command, not this server's (workers.cf)
            with running_command(service_job_command("study run", job.id, "study", STUDY_STORE)):
                run_study(spec, store, client, cancel=cancel, on_progress=progress, batch=self.settings.batch,
                          flush_every=FLUSH_EVERY, flush_seconds=2.0)
            ds = open_study(store)
            if "nights" in ds.dims:
                plot_quality_vs_nights(ds, f"{folder}/{PLOTS[0]}", "full_map_correlation", 0.9)  # the honest default
                ans = answer(ds, "full_map_correlation", 0.9, store)
                if ans["eirp_axis"]:
                    plot_requirements(ans, f"{folder}/{PLOTS[1]}")
            final("cancelled" if cancel_requested(self.root, job.id, self.kind) else "done")
        except BaseException as exc:  # noqa: BLE001 - every outcome is recorded; the service goes on
            if self._stopping and not cancel_requested(self.root, job.id, self.kind):
                self.records.requeue(job.id)
            elif cancel.is_set() or isinstance(exc, StudyCancelled) or cancel_requested(self.root, job.id, self.kind):
                final("cancelled")
            else:
                log.error("study %s failed:\n%s", job.id, traceback.format_exc())
                final("failed", f"{type(exc).__name__}: {exc}")


# -- routes (registered on the token-protected router by app.py) --------------------------------------
router = APIRouter(tags=["studies"])


def get_studies(request: Request) -> StudyQueue:
    return request.app.state.studies


def _study_or_404(q: StudyQueue, study_id: str) -> StudyJob:
    return record_or_404(q.records, study_id, "study")


@router.post("/studies", response_model=StudyJob, status_code=201,
             responses={413: {"description": "study or request too large"},
                        422: {"description": "invalid spec: one 'field.path: message' per error"},
                        503: {"description": "the study records are unreachable; retry after Retry-After"}},
             openapi_extra=spec_request_body(STUDY_SCHEMA, "a study spec (see `technomap study example`), JSON or YAML"))
def submit_study(request: Request, spec: Any = Depends(spec_body), idempotency_key: IdempotencyKey = None,
                 q: StudyQueue = Depends(get_studies)):
    """Validate, plan and queue a trade study (a JSON or YAML body); return it (poll ``/studies/{id}``)."""
    check_data_root(request.app.state.data_probe)
    job = q.submit(spec, idempotency_key)
    if job.existing:
        return JSONResponse(job.model_dump(mode="json"), status_code=200)
    return job


@router.post("/studies/validate",
             responses={413: {"description": "study too large"},
                        422: {"description": "invalid spec: one 'field.path: message' per error"}},
             openapi_extra=spec_request_body(STUDY_SCHEMA, "a study spec, JSON or YAML"))
def validate_study(spec: Any = Depends(spec_body), q: StudyQueue = Depends(get_studies)) -> dict[str, Any]:
    """Check a study spec exactly as ``POST /studies`` would, without queueing it; return the spec
    as JSON with defaults filled in and its grid size."""
    checked, plan = admit_study(spec, q.settings)
    return {"valid": True, "name": checked.name, "points": plan.n_points, "geometries": len(plan.geometry_blocks),
            "spec": checked.model_dump(mode="json")}


@router.get("/studies/example")
def example_study_spec(observer: Literal["distant", "ground"] = "distant") -> dict[str, Any]:
    """A small valid study spec (the same as ``technomap study example --format json``)."""
    from mission.campaign.spec import dump_spec
    from mission.study import example_study

    return json.loads(dump_spec(example_study(observer), "json"))


@router.get("/studies", response_model=list[StudyJob])
def list_studies(limit: int = Query(100, ge=1, le=1000), offset: int = Query(0, ge=0, le=10**9),
                 q: StudyQueue = Depends(get_studies)):
    """Studies, newest first."""
    return q.records.list(limit, offset)


@router.get("/studies/{study_id}", response_model=StudyJob, responses={404: {"description": "no such study"}})
def get_study(study_id: str, q: StudyQueue = Depends(get_studies)):
    """State and progress over grid points (done / total, computed here, resumed at the last start);
    a ``done`` study whose store vanished from the data root is recorded ``failed``, saying so."""
    return check_products(q.records, _study_or_404(q, study_id), q.store(study_id))


@router.post("/studies/{study_id}/cancel", response_model=StudyJob,
             responses={404: {"description": "no such study"}, 409: {"description": "the study already finished"}})
def cancel_study(study_id: str, q: StudyQueue = Depends(get_studies)):
    """Cancel a queued or running study: finished points stay in the store, pending tasks are dropped."""
    refuse_finished(_study_or_404(q, study_id), "study")
    return q.cancel(study_id)


@router.get("/studies/{study_id}/report", responses={404: {"description": "no such study"},
                                                     409: {"description": "no point finished yet, or the store is damaged "
                                                                          "(the line names the array)"}})
def study_report(study_id: str, metric: Literal["full_map_correlation", "map_correlation",
                                                "peaks_recovered"] = "full_map_correlation",
                 threshold: float = Query(0.9, ge=-1, le=1), q: StudyQueue = Depends(get_studies)) -> dict[str, Any]:
    """Per-point rows (replicate mean ± std, axis values in the spec's units), each column's unit
    (``units``), and the requirements (``technomap study answer --format json``)."""
    from mission.study import answer, open_study
    from workers import storage

    job = _study_or_404(q, study_id)
    store = q.store(study_id)
    if job.done_points == 0 or not storage.exists(storage.join(store, "zarr.json")):
        raise HTTPException(409, "no grid point has finished yet; retry")
    from mission.study.store import DamagedStudy

    try:
        ds = open_study(store)
    except DamagedStudy as exc:  # never a report from damaged data; the line names the array
        raise HTTPException(409, str(exc)) from None

    rows, units = report_rows(ds)
    return {"study": job.model_dump(), "rows": rows, "units": units,
            "requirements": answer(ds, metric, threshold, store)}


def report_rows(ds) -> tuple[list[dict], dict]:
    """The per-point rows of a study (:func:`mission.study.summary_rows`) as the CSV report writes
    them: axis values in the units the spec used (``distance`` in lyr for ``"10 lyr"``), non-finite
    values as null; and ``{column: unit}`` ("1" dimensionless, null for labels such as telescope)."""
    import math

    from mission.study import summary_rows
    from mission.study.report import _csv_column, axis_display

    dims = json.loads(ds.attrs["dims"])[:-1]
    disp = {d: axis_display(ds, d) for d in dims}

    def shown(k, v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if k in disp and isinstance(v, float):
            return float(f"{v * disp[k][1]:.12g}")  # as write_csv: "10 lyr" stored in pc reads back as 10
        return v

    rows = [{k: shown(k, v) for k, v in r.items()} for r in summary_rows(ds)]
    units = {}
    for k in (rows[0] if rows else {}):
        _, bracket, unit = _csv_column(ds, k, disp).partition(" [")
        units[k] = unit.removesuffix("]") if bracket else None
    return rows, units


@router.get("/studies/{study_id}/products", responses={404: {"description": "no such study"}})
def study_products(study_id: str, q: StudyQueue = Depends(get_studies)) -> list[dict[str, str]]:
    """The plots written so far (PNG)."""
    check_products(q.records, _study_or_404(q, study_id), q.store(study_id))
    return [{"name": n, "kind": "png", "media_type": "image/png", "url": f"/studies/{study_id}/products/{n}"}
            for n in PLOTS if q.has(study_id, n)]


@router.get("/studies/{study_id}/products/{name}", responses={200: {"content": {"image/png": {}}},
                                                              404: {"description": "no such study or product"}})
def study_product(study_id: str, name: str, q: StudyQueue = Depends(get_studies)):
    """Download one plot listed by ``/studies/{id}/products`` (any other name is 404)."""
    _study_or_404(q, study_id)
    if name not in PLOTS or not q.has(study_id, name):
        raise HTTPException(404, "no such product")
    if q.remote:  # streamed from the object store
        return StreamingResponse(remote_root.stream(f"{q.folder(study_id)}/{name}"), media_type="image/png")
    return FileResponse(regular_file_under(q.root, "studies", study_id, name), media_type="image/png")
