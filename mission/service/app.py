"""``create_app(settings)``: the FastAPI application of the campaign service.

The app holds no global state: the settings, the job store, the Dask client and the queue
are built in the lifespan, kept on ``app.state`` and handed to the routes through
dependencies (``get_settings``, ``get_store``, ``get_queue``, ``get_client``), which tests
may swap with ``app.dependency_overrides``. Routes that touch SQLite, zarr, Dask or the
planner are plain ``def`` functions, so Starlette runs them in its worker threads, never on
the event loop.
"""
from __future__ import annotations

import asyncio
import contextlib
import contextvars
import json
import logging
from pathlib import Path
from typing import Any, Literal

from fastapi import APIRouter, Depends, FastAPI, HTTPException, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles
from starlette.middleware.trustedhost import TrustedHostMiddleware
from pydantic import BaseModel, Field

from . import remote_root
from .admission import off_loop, start_planner
from .body import CAMPAIGN_SCHEMA, spec_body, spec_request_body
from .details import router as details_router
from .docs import install_docs
from .guards import (
    DataRootProbe,
    IdempotencyKey,
    check_data_root,
    check_products,
    offered_file,
    record_or_404,
    refuse_finished,
    retry_after,
)
from .jobs import Job, JobStore, JobStoreError, State
from .queue import STORE_NAME, JobQueue, job_store_path
from .security import (
    BodySizeLimit,
    Rejected,
    SecurityHeaders,
    check_job_id,
    job_dir,
    regular_file_under,
    store_group_under,
    require_token,
    token_ok,
    under_root,
)
from .settings import Settings
from .timeouts import BodyTimeout
from .searches import SearchQueue, router as searches_router
from .studies import StudyQueue, router as studies_router

log = logging.getLogger("technomap.service")
STATIC = Path(__file__).parent / "static"
#: store groups offered as netCDF downloads (when present)
PRODUCT_GROUPS = ("stack", "stack_uncorrected", "map")


# -- dependencies ---------------------------------------------------------------------------------
def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_store(request: Request) -> JobStore:
    return request.app.state.store


def get_queue(request: Request) -> JobQueue:
    return request.app.state.queue


def get_client(request: Request):
    return request.app.state.client


def _job_or_404(store: JobStore, job_id: str) -> Job:
    return record_or_404(store, job_id, "job")


# -- models ---------------------------------------------------------------------------------------
class Product(BaseModel):
    name: str = Field(description="file name to download")
    kind: Literal["netcdf", "png"]
    group: str | None = Field(None, description="store group a netCDF product is converted from")
    url: str = Field(description="download URL (relative to the service)")
    media_type: str


class Health(BaseModel):
    """Liveness for anyone; the details only for a caller the API would accept (the token)."""

    status: Literal["ok", "degraded"]
    version: str
    dask: dict[str, Any] | None = None
    job_store: dict[str, Any] | None = Field(None, description="the job database: ok, unwritable or missing, and why")
    study_store: dict[str, Any] | None = Field(None, description="the study records (studies.sqlite or the shared "
                                                                 "database): ok, unwritable, missing or unreachable")
    search_store: dict[str, Any] | None = Field(None, description="the search records (searches.sqlite or the shared "
                                                                  "database), as study_store")
    data_root: dict[str, Any] | None = Field(None, description="the data root (a local directory or object storage), "
                                                               "probed with a write, read and delete: ok or "
                                                               "unreachable; 'vanished': finished jobs and studies "
                                                               "whose stores were deleted (now failed)")
    jobs: dict[str, int] | None = None
    running: list[str] | None = None
    unrecorded: dict[str, str] | None = Field(None, description="jobs whose final state the job store has not taken yet")


# -- products ---------------------------------------------------------------------------------------
def netcdf_engine() -> str:
    """The downloads' netCDF writer: netCDF4 through h5netcdf (a dependency; see workers.netcdf)."""
    return "h5netcdf"


def _netcdf_safe(ds, provenance: dict | None = None):
    """A copy every netCDF4 reader accepts: complex split into ``_real``/``_imag``, plain attrs."""
    from workers.netcdf import netcdf_dataset

    return netcdf_dataset(ds, provenance)


def group_netcdf(store: Path, group: str, dest: Path) -> Path:
    """Convert one store group to netCDF at ``dest`` (cached until the group is rewritten)."""
    import xarray as xr

    meta = store / group / "zarr.json"
    if (dest.exists() and not dest.is_symlink() and dest.is_file()
            and dest.stat().st_mtime_ns >= meta.stat().st_mtime_ns):
        return dest  # a planted link is never served: os.replace in write_netcdf4 replaces the link itself
    dest.parent.mkdir(mode=0o700, exist_ok=True)
    if dest.parent.is_symlink() or not dest.parent.is_dir():
        raise OSError(f"{dest.parent} is not a plain directory")
    from workers.netcdf import write_netcdf4

    with xr.open_zarr(store, group=group, consolidated=False) as src:
        ds = src.load()
    write_netcdf4(ds, dest, _provenance(xr.open_zarr(store, consolidated=False).attrs, group))
    return dest


def _provenance(root: dict, group: str) -> dict:
    """The netCDF download's provenance from the store's root attributes: software version, spec, seed."""
    prov = {k: root[k] for k in ("Conventions", "title", "history", "software_version", "spec", "spec_hash")
            if k in root}
    if "spec" in root:
        prov["seed"] = json.loads(root["spec"]).get("seed")
    prov["source_group"] = group
    return prov


def list_products(root, job_id: str) -> list[Product]:
    if isinstance(root, str):  # the data root on object storage
        check_job_id(job_id)
        store = job_store_path(root, job_id)
        return [Product(name=f"{g}.nc", kind="netcdf", group=g, media_type="application/x-netcdf",
                        url=f"/jobs/{job_id}/products/{g}.nc") for g in remote_root.store_groups(store, PRODUCT_GROUPS)
                ] + [Product(name=n, kind="png", media_type="image/png", url=f"/jobs/{job_id}/products/{n}")
                     for n in remote_root.pngs(root, job_id)]
    folder = job_dir(root, job_id)
    store = folder / STORE_NAME
    out = []
    for group in PRODUCT_GROUPS:
        if (store / group / "zarr.json").is_file():
            out.append(Product(name=f"{group}.nc", kind="netcdf", group=group, media_type="application/x-netcdf",
                               url=f"/jobs/{job_id}/products/{group}.nc"))
    for png in sorted(folder.glob("campaign_*.png")):
        if not offered_file(root, "jobs", job_id, png.name):  # only regular files are offered (no planted links)
            continue
        out.append(Product(name=png.name, kind="png", media_type="image/png", url=f"/jobs/{job_id}/products/{png.name}"))
    return out


# -- routes -----------------------------------------------------------------------------------------
public = APIRouter()
api = APIRouter(dependencies=[Depends(require_token)])


@public.get("/health", response_model=Health, response_model_exclude_none=True, tags=["service"])
def health(request: Request, store: JobStore = Depends(get_store), queue: JobQueue = Depends(get_queue),
           authorized: bool = Depends(token_ok)):
    """Liveness (``ok``/``degraded``); with the token also the Dask cluster, the job store and jobs per state.

    ``degraded`` when the scheduler has no workers or is unreachable, the job store is
    unwritable or was deleted, or a job's final state is still waiting for the job store.
    """
    from importlib.metadata import version

    client = request.app.state.client
    try:
        info = client.scheduler_info(n_workers=-1)
        dask = {"scheduler": info.get("address"), "workers": len(info.get("workers", {})), "status": client.status}
        if authorized:  # the Dask dashboard shows task names and worker addresses
            dask["dashboard"] = getattr(client, "dashboard_link", None)
        status = "ok" if dask["workers"] else "degraded"
    except Exception as exc:  # noqa: BLE001
        dask, status = {"status": "unreachable", "error": f"{type(exc).__name__}: {exc}"}, "degraded"
    db = store.health()
    studies = request.app.state.studies.records.health()
    searches = request.app.state.searches.records.health()
    data = request.app.state.data_probe()
    unrecorded = queue.unrecorded()
    if (db["status"] != "ok" or studies["status"] != "ok" or searches["status"] != "ok" or data["status"] != "ok"
            or data["vanished"] or unrecorded):
        status = "degraded"
    if not authorized:
        return Health(status=status, version=version("technomap"))
    try:
        counts = store.counts()
    except Exception:  # noqa: BLE001 - a read may fail too when the file is gone
        counts = None
    return Health(status=status, version=version("technomap"), dask=dask, job_store=db, study_store=studies,
                  search_store=searches, data_root=data, jobs=counts, running=queue.running(), unrecorded=unrecorded)


@public.get("/", include_in_schema=False)
def dashboard():
    return FileResponse(STATIC / "index.html", media_type="text/html")


@api.post("/campaigns", response_model=Job, status_code=201, tags=["jobs"],
          responses={413: {"description": "campaign or request too large, or planning it takes longer than "
                                          "the service's budget (TECHNOMAP_PLAN_SECONDS)"},
                     422: {"description": "invalid spec: one 'field.path: message' per error"},
                     429: {"description": "queue full"}},
          openapi_extra=spec_request_body(CAMPAIGN_SCHEMA, "a campaign spec (the CampaignSpec schema), JSON or YAML"))
async def submit_campaign(request: Request, spec: Any = Depends(spec_body),
                          priority: int = Query(0, ge=-100, le=100, description="higher runs first; FIFO within a priority"),
                          idempotency_key: IdempotencyKey = None,
                          queue: JobQueue = Depends(get_queue)):
    """Validate, plan and queue a campaign (a JSON or YAML body); return the job (poll ``/jobs/{id}``).

    Planning runs in a worker thread (in its own process, within the time budget); a client
    that went away meanwhile gets no job.
    """
    await off_loop(check_data_root, request.app.state.data_probe)  # admission threads: .admission.off_loop
    checked, plan = await off_loop(queue.admit, spec)
    if await request.is_disconnected():
        log.info("campaign %r: the client disconnected while it was planned; no job queued", checked.name)
        return JSONResponse({"detail": ["<request>: the client disconnected before the job was queued"]},
                            status_code=499)
    job = await off_loop(queue.enqueue, checked, plan, priority, idempotency_key)
    if job.existing:
        return JSONResponse(job.model_dump(mode="json"), status_code=200)
    return job


@api.get("/campaigns/example", tags=["jobs"])
def example_campaign(observer: Literal["ground", "network", "moon", "distant", "moon_reflection"] = "distant"
                     ) -> dict[str, Any]:
    """A small valid spec (the same as ``technomap campaign example --format json``)."""
    from mission.campaign.spec import dump_spec, example_spec

    return json.loads(dump_spec(example_spec(observer), "json"))


@api.get("/jobs", response_model=list[Job], tags=["jobs"])
def list_jobs(state: State | None = None, limit: int = Query(100, ge=1, le=1000), offset: int = Query(0, ge=0, le=10**9),
              store: JobStore = Depends(get_store)):
    """Jobs, newest first."""
    return store.list(state, limit, offset)


@api.get("/jobs/{job_id}", response_model=Job, tags=["jobs"], responses={404: {"description": "no such job"}})
def get_job(job_id: str, settings: Settings = Depends(get_settings), store: JobStore = Depends(get_store)):
    """State, progress (blocks done/total), timings and error text of one job (a ``done`` job
    whose store vanished from the data root is recorded ``failed``, saying so)."""
    return _finished_job(settings, store, job_id)


def _finished_job(settings: Settings, store: JobStore, job_id: str) -> Job:
    return check_products(store, _job_or_404(store, job_id), job_store_path(settings.data_root, job_id))


def _vanished(app) -> list[str]:
    """:class:`.guards.DataRootProbe`'s sweep: the newest 100 done jobs and studies whose stores vanished."""
    root, out = app.state.settings.data_root, []
    for job in app.state.store.list("done", limit=100):
        if check_products(app.state.store, job, job_store_path(root, job.id)).state != "done":
            out.append(job.id)
    q = app.state.studies
    for study in q.records.list(limit=100):
        if study.state == "done" and check_products(q.records, study, q.store(study.id)).state != "done":
            out.append(study.id)
    return out


@api.post("/jobs/{job_id}/cancel", response_model=Job, tags=["jobs"],
          responses={404: {"description": "no such job"}, 409: {"description": "the job already finished"}})
def cancel_job(job_id: str, store: JobStore = Depends(get_store), queue: JobQueue = Depends(get_queue)):
    """Cancel a queued or running job: its pending Dask tasks are dropped and it ends ``cancelled``."""
    refuse_finished(_job_or_404(store, job_id), "job")
    return queue.cancel(job_id)  # persisted before this returns: a crash right after does not lose it


@api.get("/jobs/{job_id}/products", response_model=list[Product], tags=["products"],
         responses={404: {"description": "no such job"}})
def get_products(job_id: str, settings: Settings = Depends(get_settings), store: JobStore = Depends(get_store)):
    """Products written so far: store groups as netCDF (converted on demand) and the plots as PNG."""
    _finished_job(settings, store, job_id)
    return list_products(settings.data_root, job_id)


@api.get("/jobs/{job_id}/products/{name}", tags=["products"],
         responses={200: {"content": {"application/x-netcdf": {}, "image/png": {}}},
                    404: {"description": "no such job or product"}, 409: {"description": "product being written"}})
def download_product(job_id: str, name: str, settings: Settings = Depends(get_settings),
                     store: JobStore = Depends(get_store)):
    """Download one product listed by ``/jobs/{id}/products`` (any other name is 404)."""
    _finished_job(settings, store, job_id)
    root = settings.data_root
    offered = {p.name: p for p in list_products(root, job_id)}
    product = offered.get(name)
    if product is None:
        raise HTTPException(404, "no such product")
    if isinstance(root, str):
        return _remote_download(root, job_id, product)
    if product.kind == "png":
        return FileResponse(regular_file_under(root, "jobs", job_id, name), media_type=product.media_type)
    store_path = store_group_under(root, job_id, STORE_NAME, product.group)
    dest = under_root(root, "jobs", job_id, "products", name)
    try:
        group_netcdf(store_path, product.group, dest)
    except (OSError, ValueError, KeyError) as exc:
        raise HTTPException(409, f"product {name} is being written; retry ({type(exc).__name__})") from None
    return FileResponse(regular_file_under(root, "jobs", job_id, "products", name), media_type=product.media_type,
                        filename=f"{job_id}_{name}")


def _remote_download(root: str, job_id: str, product: Product):
    """A product from the object store, streamed (PNG: read in 1 MiB pieces; netCDF: built in memory)."""
    headers = {"content-disposition": f'attachment; filename="{job_id}_{product.name}"'}
    if product.kind == "png":
        url = f"{remote_root.job_folder(root, job_id)}/{product.name}"
        n = remote_root.size(url)
        if n is not None:
            headers["content-length"] = str(n)
        return StreamingResponse(remote_root.stream(url), media_type=product.media_type, headers=headers)
    try:
        data = remote_root.group_netcdf_bytes(job_store_path(root, job_id), product.group, _provenance)
    except (OSError, ValueError, KeyError) as exc:
        raise HTTPException(409, f"product {product.name} is being written; retry ({type(exc).__name__})") from None
    return Response(data, media_type=product.media_type, headers=headers)


@api.get("/telescopes", tags=["catalogs"])
def list_telescopes() -> list[dict[str, Any]]:
    """The telescope catalogue (every value with its source)."""
    from mission.catalogs import telescopes

    return [t.to_dict() for t in telescopes()]


@api.get("/targets", tags=["catalogs"])
def list_targets() -> list[dict[str, Any]]:
    """The target catalogue (every value with its source)."""
    from mission.catalogs import targets

    return [t.to_dict() for t in targets()]


# -- the app ------------------------------------------------------------------------------------------
@contextlib.asynccontextmanager
async def lifespan(app: FastAPI):
    """Open the job store, connect to Dask (off the event loop), start the queue; undo on exit."""
    from mission.cluster import dask_client

    settings: Settings = app.state.settings
    root = settings.data_root
    if settings.data_remote:  # object storage: refuse to start on a bad endpoint, bucket or credentials
        from workers.storage import check_storage

        await asyncio.to_thread(check_storage, f"{root}/jobs/probe")
    else:
        root.mkdir(mode=0o700, parents=True, exist_ok=True)
        (root / "jobs").mkdir(mode=0o700, exist_ok=True)
    store = JobStore(settings.job_database, replica=settings.replica_name, lease=settings.lease_seconds)
    stack = contextlib.ExitStack()
    # the client's context manager sets a context variable: enter and exit it in one Context
    ctx = contextvars.copy_context()

    def in_ctx(fn, *args):
        return asyncio.get_running_loop().run_in_executor(None, ctx.run, fn, *args)

    try:
        client = await in_ctx(stack.enter_context, dask_client(settings.scheduler, settings.n_workers,
                                                                 tls=settings.tls))
        queue = JobQueue(store, root, client, settings)
        app.state.store, app.state.client, app.state.queue = store, client, queue
        app.state.studies = StudyQueue(root, client, settings)  # trade studies: mission/service/studies.py
        app.state.searches = SearchQueue(root, client, settings)  # technomap search: mission/service/searches.py
        app.state.data_probe = DataRootProbe(root, lambda: _vanished(app))
        await asyncio.to_thread(start_planner)  # the planners' forkserver (mission/service/admission.py)
        await asyncio.to_thread(queue.start)
        await asyncio.to_thread(app.state.studies.start)
        await asyncio.to_thread(app.state.searches.start)
        log.info("technomap service: data %s, dask %s", root, client.scheduler.address)
        logging.getLogger("uvicorn.error").info("dask dashboard: %s", client.dashboard_link)
        yield
        await asyncio.to_thread(app.state.searches.stop)
        await asyncio.to_thread(app.state.studies.stop)
        await asyncio.to_thread(queue.stop)
    finally:
        await in_ctx(stack.close)
        store.close()


def _rejected(request: Request, exc: Rejected):
    return JSONResponse({"detail": exc.lines}, status_code=exc.status, headers=retry_after(exc.status))


def _store_unavailable(request: Request, exc: JobStoreError):
    """503 with the reason while the job records cannot be read or written (the SQLite file
    deleted or replaced, PostgreSQL down): a client should retry, not report a server bug.
    Before (issue 26) GET /jobs, /jobs/{id}, the products and cancel answered 500."""
    log.warning("%s", exc)
    return JSONResponse({"detail": [f"{exc}; retry later"]}, status_code=503, headers=retry_after(503))


def _invalid_request(request: Request, exc: RequestValidationError):
    """FastAPI's own 422s in the spec's format: one ``where.field: message`` line per error."""
    lines = []
    for err in exc.errors():
        loc = [str(p) for p in err.get("loc", ())]
        if loc[:1] == ["body"]:
            loc = loc[1:]
        lines.append(f"{'.'.join(loc) or '<root>'}: {err.get('msg', 'invalid')}")
    return JSONResponse({"detail": lines}, status_code=422)


def _openapi(app: FastAPI):
    """The OpenAPI document, with the CampaignSpec JSON Schema in its components (the body of the
    campaign routes, :data:`.body.CAMPAIGN_SCHEMA`)."""
    if app.openapi_schema:
        return app.openapi_schema
    from mission.campaign.spec import CampaignSpec

    doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
    spec_schema = CampaignSpec.model_json_schema(ref_template="#/components/schemas/{model}")
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    for name, sub in spec_schema.pop("$defs", {}).items():
        schemas.setdefault(name, sub)
    schemas["CampaignSpec"] = spec_schema
    app.openapi_schema = doc
    return doc


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the service for ``settings`` (default: from the environment)."""
    from importlib.metadata import version

    settings = settings or Settings()
    app = FastAPI(title="technomap campaign service", version=version("technomap"), lifespan=lifespan,
                  docs_url=None, redoc_url=None,  # /docs from packaged assets (mission/service/docs.py)
                  description="Submit rotational-Doppler-cartography campaigns, follow their jobs, download "
                              "products. Send `Authorization: Bearer <token>` when the service has a token.")
    app.state.settings = settings
    app.add_middleware(BodyTimeout, seconds=settings.body_seconds)  # slow bodies: 408 (mission/service/timeouts.py)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_request_bytes)
    app.add_middleware(SecurityHeaders)
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=settings.trusted_hosts)  # outermost: DNS rebinding
    app.add_exception_handler(Rejected, _rejected)
    app.add_exception_handler(JobStoreError, _store_unavailable)
    app.add_exception_handler(RequestValidationError, _invalid_request)
    app.include_router(public)
    app.include_router(api)
    app.include_router(studies_router, dependencies=[Depends(require_token)])
    app.include_router(searches_router, dependencies=[Depends(require_token)])
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    install_docs(app)
    app.include_router(details_router)
    app.openapi = lambda: _openapi(app)
    return app
