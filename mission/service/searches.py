"""Searches in the service: ``POST /searches`` runs ``technomap search`` on files under the data root (issue 29).

* **Body** (:class:`SearchRequest`): the CLI's options as JSON fields (``rotation_period``,
  ``center_frequency``, ``nulls``, ``fap``, ``limit``, ...; quantities as unit strings, checked as
  the CLI checks them (:func:`workers.units.to_value`, positive and finite), so a value the CLI
  refuses is refused here: 422, one ``field: message`` line). ``files`` are paths relative to
  the service's data root, each reached component by component through no symlink to a regular file
  (:func:`.security.regular_file_under`); an absolute path, ``..`` or a symlink leaving the
  root is refused (422 naming ``files.<i>``).
* **Queue and records**: the trade studies' machinery with ``kind = "searches"``
  (:class:`.studies.StudyQueue`, :class:`.study_records.StudyRecords`): ``<data>/searches.sqlite``
  (or the ``searches`` table of the shared Postgres database), ``<data>/searches/<id>/``, the
  ``Idempotency-Key``, durable cancels, record rebuild and requeue at start — the same guards
  (:mod:`.guards`, :mod:`.recovery`). A search counts one "point": ``done_points`` is 1 when its
  result is written.
* **Running**: one search at a time, as a child process ``technomap search ... --format json``
  (the search is CPU-bound numpy on local threads, not Dask-cluster work); cancelling kills
  it. Its stdout, the CLI's JSON document, is ``<data>/searches/<id>/result.json`` and
  ``GET /searches/{id}/result`` returns it unchanged.
* Searches need a local data root (the files are read from it); on object storage
  ``POST /searches`` answers 422.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import subprocess
import sys
import threading
from pathlib import PurePosixPath
from typing import Any

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, field_validator

from .body import NOT_A_MAPPING, spec_body, spec_request_body
from .guards import IdempotencyKey, check_data_root, record_or_404, refuse_finished
from .recovery import _durable_write, cancel_note, cancel_requested, rebuild
from .security import Rejected, regular_file_under
from .studies import StudyQueue, _as_422
from .study_records import StudyJob, StudyRecords

log = logging.getLogger("technomap.service")

RESULT, LOG = "result.json", "search.log"
MAX_FILES = 64


def _quantity(value, unit: str, kind: str, example: str):
    """``value`` if it is a positive finite quantity in ``unit``'s dimension (the CLI's check,
    :class:`mission.cli.params.QuantityType`, on the same parser :func:`workers.units.to_value`)."""
    import math

    from workers.units import to_value

    if value is None:
        return None
    v = to_value(value, unit, what=f"{'an' if kind[0] in 'aeiou' else 'a'} {kind}", example=example)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"must be a positive finite {kind}, got {value!r}")
    return value


def _period_value(value):
    """``value`` if it is a time (``24h``) or a range ``START..END`` with START < END (the CLI's
    ``--rotation-period``)."""
    from workers.units import to_value

    if value is None:
        return None
    parts = str(value).split("..")
    if len(parts) > 2:
        raise ValueError(f"must be a time (24h) or a range START..END (10min..2h), got {value!r}")
    times = [to_value(_quantity(p.strip(), "s", "time", "24h"), "s") for p in parts]
    if len(times) == 2 and not times[0] < times[1]:
        raise ValueError(f"the range must run from the shorter to the longer period, got {value!r}")
    return value


class SearchRequest(BaseModel):
    """``POST /searches``: the options of ``technomap search`` (see ``technomap search --help``)."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field("search", max_length=200, description="a label for the record")
    files: list[str] = Field(min_length=1, max_length=MAX_FILES,
                             description="FBH5 (.h5) or sigproc (.fil) files, paths relative to the data root, "
                                         "time-ordered")
    rotation_period: str | None = Field(None, description="a time (24h, searched within +-5 %) or a range "
                                                          "(10min..2h); default: every period the data allow")
    center_frequency: str | None = Field(None, description="Doppler centre, e.g. '1420.4 MHz'; default: band centre")
    target: str | None = Field(None, max_length=200, description="catalogue target (its distance sets the limit)")
    distance: str | None = Field(None, description="distance, e.g. '1.3 pc', overriding the target's")
    telescope: str | None = Field(None, max_length=200, description="catalogue telescope for the SEFD")
    sefd: str | None = Field(None, description="SEFD, e.g. '10 Jy', overriding the telescope's")
    nulls: int = Field(99, ge=1, le=10000, description="null realisations (per-channel circular time shifts)")
    fap: float = Field(0.01, gt=0, lt=1, description="false-alarm probability of a detection and of the limit")
    limit: bool = Field(True, description="inject at a ladder of EIRP and report the 90 %-detection EIRP")
    eirp: str | None = Field(None, description="EIRP ladder per transmitter LO..HI, e.g. '1e9W..1e12W'")
    trials: int = Field(10, ge=1, le=1000, description="injected populations per EIRP step")
    transmitters: int = Field(1000, ge=1, le=10**7, description="transmitters in the injected population")
    radius: str = Field("6371km", description="radius of the injected population's planet")
    beam_width: str = Field("5deg", description="horizon-beam width of the injected transmitters")
    npol: int = Field(2, ge=1, le=2, description="polarisations summed in the files")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of nulls and injections")
    block: int = Field(4096, ge=256, le=2**22, description="channel pairs per task")
    workers: int = Field(2, ge=1, le=64, description="threads")

    @field_validator("rotation_period")
    @classmethod
    def _period(cls, v):
        return _period_value(v)

    @field_validator("center_frequency", "distance", "radius", "sefd", "beam_width")
    @classmethod
    def _quantities(cls, v, info):
        unit, kind, example = {"center_frequency": ("MHz", "frequency", "1420.4MHz"),
                               "distance": ("pc", "length", "1.3pc"), "radius": ("km", "length", "6371km"),
                               "sefd": ("Jy", "spectral flux density", "10Jy"),
                               "beam_width": ("deg", "angle", "5deg")}[info.field_name]
        return _quantity(v, unit, kind, example)

    def spec_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()).hexdigest()

    def argv(self, paths: list[str]) -> list[str]:
        """The ``technomap search`` arguments of this request (``paths``: the files, confined)."""
        out = ["search", *paths, "--format", "json", "--limit" if self.limit else "--no-limit"]
        options = {"rotation-period": self.rotation_period, "center-frequency": self.center_frequency,
                   "target": self.target, "distance": self.distance, "telescope": self.telescope, "sefd": self.sefd,
                   "nulls": self.nulls, "fap": self.fap, "eirp": self.eirp, "trials": self.trials,
                   "transmitters": self.transmitters, "radius": self.radius, "beam-width": self.beam_width,
                   "npol": self.npol, "seed": self.seed, "block": self.block, "workers": self.workers}
        for opt, val in options.items():
            if val is not None:
                out.append(f"--{opt}={val}")  # one token: a value starting with "-" stays a value
        return out


def confined_files(root, files: list[str]) -> list[str]:
    """Each of ``files`` as a path under ``root`` reached through no symlink to a regular file;
    else 422 naming ``files.<i>`` (absolute paths, ``..`` and symlinks are refused)."""
    out = []
    for i, name in enumerate(files):
        parts = PurePosixPath(name).parts
        why = ("an absolute path" if name.startswith("/") or os.path.isabs(name)
               else "a path with a '..' component" if ".." in parts else None)
        if why is None:
            try:
                out.append(str(regular_file_under(root, *parts)))
                continue
            except HTTPException:
                why = "not a regular file under the data root reached through no symlink"
        raise Rejected(422, [f"files.{i}: {name!r} is {why}; give a path relative to the data root"])
    return out


class SearchJob(StudyJob):
    """A search's record, with the last progress line of its ``technomap search`` process."""

    last_progress: str | None = Field(None, description="the newest progress line of the running search "
                                                          "(phase, items done/total, time left)")


class SearchRecords(StudyRecords):
    """Search rows: the study records' schema and leases in their own table."""

    table, key_table = "searches", "search_keys"


def _last_line(path) -> str | None:
    lines = path.read_text(errors="replace").strip().splitlines()
    return lines[-1] if lines else None


class _Kill:
    """What :meth:`.studies._Running.interrupt` cancels for a search: its child process."""

    def __init__(self):
        self.proc: subprocess.Popen | None = None

    def cancel_all(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()


class SearchQueue(StudyQueue):
    """Runs recorded searches one at a time, each as a ``technomap search`` child process (module notes)."""

    kind, what = "searches", "search"
    records_type = SearchRecords

    def admit(self, data):
        from mission.campaign.spec import parse_spec

        if self.remote:
            raise Rejected(422, ["files: searches read files from a local data root; this service's data root "
                                 "is on object storage"])
        if not isinstance(data, dict):
            raise Rejected(422, [NOT_A_MAPPING])
        spec = _as_422("<root>", parse_spec, data, "request", model=SearchRequest)
        confined_files(self.root, spec.files)
        return spec, 1, 0

    def rebuild(self) -> list[str]:
        """Lost records from the search folders: a cancel request → ``cancelled``, a result → ``done``,
        otherwise ``queued`` (it runs again)."""

        def restore_one(search_id, folder, data, mtime):
            spec = SearchRequest.model_validate(data)
            state = ("cancelled" if cancel_requested(self.root, search_id, self.kind)
                     else "done" if self.has(search_id, RESULT) else "queued")
            self.records.restore(search_id, spec, state, int(state == "done"), 1, 0, mtime, cancel_note(state))
            return spec.spec_hash()

        return rebuild(self.records, self.root, self.kind, restore_one, min_age=60.0 if self.records.shared else 0.0)

    def _tracker(self):
        return _Kill()

    def _run(self, job: StudyJob, cancel: threading.Event, kill: _Kill) -> None:
        folder = self.folder(job.id)
        token = job.attempts  # fencing, as for studies and jobs

        def final(state: str, error: str | None = None) -> None:
            self.records.finish(job.id, state, error, token=token)

        try:
            spec = SearchRequest.model_validate(self.records.spec(job.id))
            paths = confined_files(self.root, spec.files)  # again: the tree may have changed since admission
            cmd = [sys.executable, "-c", "from mission.cli import main; main()", *spec.argv(paths)]
            with open(folder / LOG, "wb") as err:
                kill.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, cwd=folder)
                if cancel.is_set():
                    kill.cancel_all()
                out, _ = kill.proc.communicate()
            if self._stopping and not cancel_requested(self.root, job.id, self.kind):
                self.records.requeue(job.id)  # a shutdown, not a cancel: it runs again at the next start
            elif cancel.is_set() or cancel_requested(self.root, job.id, self.kind):
                final("cancelled")
            elif kill.proc.returncode != 0:
                final("failed", _last_line(folder / LOG) or f"technomap search exited with {kill.proc.returncode}")
            else:
                json.loads(out)  # one JSON document, or the search failed
                _durable_write(folder, f".{RESULT}.tmp", out.decode())  # fsynced, then renamed: never half a result
                os.replace(folder / f".{RESULT}.tmp", folder / RESULT)
                self.records.progress(job.id, 1, computed=1, resumed=0, token=token)
                final("done")
        except Rejected as exc:
            final("failed", str(exc))
        except Exception as exc:  # noqa: BLE001 - every outcome is recorded; the service goes on
            if self._stopping and not cancel_requested(self.root, job.id, self.kind):
                self.records.requeue(job.id)
            else:
                log.exception("search %s failed", job.id)
                final("failed", f"{type(exc).__name__}: {exc}")


# -- routes (registered on the token-protected router by app.py) --------------------------------------
router = APIRouter(tags=["searches"])


def get_searches(request: Request) -> SearchQueue:
    return request.app.state.searches


@router.post("/searches", response_model=StudyJob, status_code=201,
             responses={422: {"description": "invalid request or a file outside the data root: one 'field: message' "
                                             "line per error"},
                        503: {"description": "the search records are unreachable; retry after Retry-After"}},
             openapi_extra=spec_request_body(SearchRequest.model_json_schema(), "the options of technomap search, "
                                             "JSON or YAML"))
def submit_search(request: Request, body: Any = Depends(spec_body), idempotency_key: IdempotencyKey = None,
                  q: SearchQueue = Depends(get_searches)):
    """Queue ``technomap search`` on files under the data root (JSON body: :class:`SearchRequest`);
    return the record (poll ``/searches/{id}``)."""
    check_data_root(request.app.state.data_probe)
    job = q.submit(body, idempotency_key)
    if job.existing:
        return JSONResponse(job.model_dump(mode="json"), status_code=200)
    return job


@router.get("/searches", response_model=list[StudyJob])
def list_searches(limit: int = Query(100, ge=1, le=1000), offset: int = Query(0, ge=0, le=10**9),
                  q: SearchQueue = Depends(get_searches)):
    """Searches, newest first."""
    return q.records.list(limit, offset)


@router.get("/searches/{search_id}", response_model=SearchJob, responses={404: {"description": "no such search"}})
def get_search(search_id: str, q: SearchQueue = Depends(get_searches)):
    """State and progress: ``done_points`` is 1 of 1 once the result is written, ``last_progress``
    the search process's newest progress line (``[1/1] search 12/40 blocks (30%), about 20 s left``),
    ``error`` the reason a search failed."""
    rec = record_or_404(q.records, search_id, "search")
    line = _last_line(regular_file_under(q.root, q.kind, search_id, LOG)) if q.has(search_id, LOG) else None
    return SearchJob(**rec.model_dump(), last_progress=line)


@router.post("/searches/{search_id}/cancel", response_model=StudyJob,
             responses={404: {"description": "no such search"}, 409: {"description": "the search already finished"}})
def cancel_search(search_id: str, q: SearchQueue = Depends(get_searches)):
    """Cancel a queued or running search (a running one's process is killed)."""
    refuse_finished(record_or_404(q.records, search_id, "search"), "search")
    return q.cancel(search_id)


@router.get("/searches/{search_id}/result", responses={404: {"description": "no such search"},
                                                       409: {"description": "the search has not finished"}})
def search_result(search_id: str, q: SearchQueue = Depends(get_searches)) -> dict[str, Any]:
    """The search's JSON document, the same as ``technomap search --format json`` prints."""
    job = record_or_404(q.records, search_id, "search")
    if job.state != "done" or not q.has(search_id, RESULT):
        raise HTTPException(409, f"search {job.state}{': ' + job.error if job.error else ''}; no result")
    return json.loads(regular_file_under(q.root, q.kind, search_id, RESULT).read_text())
