"""What the service accepts: bearer token, opaque ids, safe paths, size limits, spec policy.

* **Token.** When the settings hold a token (always, if the service binds anything but
  loopback; see :mod:`.settings`), every API route except ``/health``, ``/docs`` and the
  dashboard's static files needs ``Authorization: Bearer <token>``; otherwise 401.
  ``/health`` without the token says only ``ok``/``degraded`` and the version (no job ids,
  no scheduler address).
* **Ids.** Job ids are ``uuid4().hex``; anything else is 404 before any lookup.
* **Paths.** A product name must be one the listing offers (a fixed set of names built by the
  service) and its file must resolve under the data root; anything else is 404. No path
  from a request is ever joined to the filesystem unchecked. Symlinks are never followed:
  every component from the data root down is checked with ``lstat``
  (:func:`regular_file_under`), a served file must be a regular file, and a zarr group the
  netCDF export reads must be a tree of plain directories and regular files
  (:func:`plain_tree_under`), so a link planted inside the root cannot expose the job
  database, another job's files or anything outside.
* **Sizes.** Request bodies above ``max_request_bytes`` get 413 (checked on the declared
  ``Content-Length`` and while streaming). Campaigns above ``max_blocks`` blocks or
  ``max_pixels`` pixels get 413, first from an estimate of the whole campaign before planning
  (so huge specs do not tie up a thread), then from the plan itself; planning has a time
  budget too (:mod:`.admission`).
* **No code.** Specs are JSON validated by :func:`mission.campaign.spec.parse_spec`; nothing is
  unpickled or evaluated. ``transmitters.catalog: csv`` names a file on the *server*, so the
  service refuses it (422).
"""
from __future__ import annotations

import hmac
import math
import os
import re
import stat
import uuid
from pathlib import Path

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.responses import JSONResponse

_JOB_ID = re.compile(r"^[0-9a-f]{32}$")
_bearer = HTTPBearer(auto_error=False, description="the service token (TECHNOMAP_TOKEN)")


class Rejected(Exception):
    """A submission the service will not run: HTTP ``status`` and ``path: message`` lines."""

    def __init__(self, status: int, lines: list[str]):
        self.status, self.lines = status, lines
        super().__init__("; ".join(lines))


# -- token ----------------------------------------------------------------------------------
def require_token(request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(_bearer)) -> None:
    """FastAPI dependency: 401 unless the request carries the configured bearer token."""
    expected = request.app.state.settings.token_value
    if expected is None:
        return
    if credentials is None or credentials.scheme.lower() != "bearer":
        raise HTTPException(401, "missing bearer token (Authorization: Bearer <token>)",
                            headers={"WWW-Authenticate": "Bearer"})
    if not hmac.compare_digest(credentials.credentials.encode(), expected.encode()):
        raise HTTPException(401, "wrong bearer token", headers={"WWW-Authenticate": "Bearer"})


def token_ok(request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(_bearer)) -> bool:
    """FastAPI dependency: would :func:`require_token` accept this request? (never raises)."""
    try:
        require_token(request, credentials)
    except HTTPException:
        return False
    return True



# -- ids and paths ----------------------------------------------------------------------------
def new_job_id() -> str:
    """An opaque, unguessable job id (uuid4, 32 hex digits)."""
    return uuid.uuid4().hex


def check_job_id(job_id: str) -> str:
    if not _JOB_ID.fullmatch(job_id):
        raise HTTPException(404, "no such job")
    return job_id


def job_dir(root: Path, job_id: str) -> Path:
    """``<data>/jobs/<id>`` for a well-formed id (checked again after resolving)."""
    return under_root(root, "jobs", check_job_id(job_id))


def under_root(root: Path, *parts: str) -> Path:
    """``root/parts...`` resolved, or 404 if the result leaves ``root`` (``..``, symlinks, absolute)."""
    root = Path(root).resolve()
    path = root.joinpath(*parts).resolve()
    if not path.is_relative_to(root) or path == root:
        raise HTTPException(404, "no such product")
    return path


def _lstat_walk(root: Path, parts: tuple[str, ...]) -> tuple[Path, os.stat_result]:
    """``root/parts`` reached one component at a time without following any symlink, else 404."""
    cur = Path(root).resolve()
    st = os.lstat(cur)
    for part in parts:
        if part in ("", ".", "..") or "/" in part or "\0" in part or not stat.S_ISDIR(st.st_mode):
            raise HTTPException(404, "no such product")
        cur = cur / part
        try:
            st = os.lstat(cur)
        except OSError:
            raise HTTPException(404, "no such product") from None
        if stat.S_ISLNK(st.st_mode):
            raise HTTPException(404, "no such product")
    return cur, st


def regular_file_under(root: Path, *parts: str) -> Path:
    """``root/parts...`` if it is a regular file reached through no symlink; else 404."""
    path, st = _lstat_walk(root, parts)
    if not stat.S_ISREG(st.st_mode):
        raise HTTPException(404, "no such product")
    return path


def plain_tree_under(root: Path, *parts: str) -> Path:
    """``root/parts...`` if it is a directory whose whole tree holds only directories and
    regular files (no symlink anywhere, none followed on the way down); else 404."""
    path, st = _lstat_walk(root, parts)
    if not stat.S_ISDIR(st.st_mode):
        raise HTTPException(404, "no such product")
    for dirpath, dirnames, filenames in os.walk(path, followlinks=False):
        for name in dirnames + filenames:
            mode = os.lstat(os.path.join(dirpath, name)).st_mode
            if not (stat.S_ISDIR(mode) or stat.S_ISREG(mode)):
                raise HTTPException(404, "no such product")
    return path


def store_group_under(root: Path, job_id: str, store_name: str, group: str) -> Path:
    """The job's store path, if its root metadata is a regular file and ``group`` a plain tree
    under ``root`` (:func:`regular_file_under`, :func:`plain_tree_under`); else 404. Every route
    that reads a group of a job's store goes through here (downloads, ``/details``)."""
    store = plain_tree_under(root, "jobs", check_job_id(job_id), store_name, group).parent
    regular_file_under(root, "jobs", job_id, store_name, "zarr.json")
    return store


# -- request size -----------------------------------------------------------------------------
class BodySizeLimit:
    """ASGI middleware: 413 for bodies larger than ``max_bytes`` (declared or streamed).

    A body without ``Content-Length`` (chunked) is read here, up to ``max_bytes``, before the
    app sees it: an over-size one gets 413 at once (the app's body parser would turn an error
    raised mid-stream into a 400). The 413 body is the usual ``{"detail": ["path: message"]}``.
    """

    def __init__(self, app, max_bytes: int):
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = None
        for key, value in scope.get("headers", ()):
            if key == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    return await self._reject(scope, receive, send, 400, "<body>: bad Content-Length header")
                if declared > self.max_bytes:
                    return await self._reject(scope, receive, send, 413, self._message())
        if declared is None and scope.get("method") in ("POST", "PUT", "PATCH"):
            body, more = b"", True
            while more:
                msg = await receive()
                if msg["type"] != "http.request":
                    return None  # client went away
                body += msg.get("body", b"")
                more = msg.get("more_body", False)
                if len(body) > self.max_bytes:
                    return await self._reject(scope, receive, send, 413, self._message())
            replayed = False

            async def replay():
                nonlocal replayed
                if not replayed:
                    replayed = True
                    return {"type": "http.request", "body": body, "more_body": False}
                return await receive()

            return await self.app(scope, replay, send)
        seen = 0
        started = False

        async def counting_receive():
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:  # more than declared: refuse
                    raise _TooLarge()
            return msg

        async def tracking_send(msg):
            nonlocal started
            if msg["type"] == "http.response.start":
                started = True
            await send(msg)

        try:
            await self.app(scope, counting_receive, tracking_send)
        except _TooLarge:
            if not started:
                await JSONResponse({"detail": [self._message()]}, 413)(scope, receive, send)

    def _message(self) -> str:
        return f"<body>: request body larger than {self.max_bytes} bytes"

    async def _reject(self, scope, receive, send, status, detail):
        await JSONResponse({"detail": [detail]}, status)(scope, receive, send)


class _TooLarge(Exception):
    pass


#: every page (the dashboard and /docs) loads only its own scripts and styles (the token lives in
#: this origin): no inline script, no CDN
CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
       "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'")


class SecurityHeaders:
    """ASGI middleware: a Content-Security-Policy and no-sniff/no-frame headers on every response."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        csp = CSP

        async def with_headers(msg):
            if msg["type"] == "http.response.start":
                headers = list(msg.get("headers", []))
                headers += [(b"content-security-policy", csp.encode()), (b"x-content-type-options", b"nosniff"),
                            (b"x-frame-options", b"DENY"), (b"referrer-policy", b"no-referrer")]
                msg = {**msg, "headers": headers}
            await send(msg)

        await self.app(scope, receive, with_headers)


# -- spec policy and campaign size ----------------------------------------------------------------
def check_spec_policy(spec) -> None:
    """422 for specs that would make the server read its own files."""
    tx = spec.transmitters
    lines = []
    if tx.catalog == "csv":
        lines.append("transmitters.catalog: 'csv' reads a file on the server and is not accepted by the service; "
                     "use 'cities' or 'ylm'")
    if tx.csv_path is not None:
        lines.append("transmitters.csv_path: server-side paths are not accepted by the service; remove the field")
    if lines:
        raise Rejected(422, lines)


def estimate_size(spec) -> tuple[int, float]:
    """Bounds on the whole campaign's (blocks, pixels) from the spec alone, before any ephemeris work.

    Moon and distant observers have fixed-length blocks, so ``nights x samples x channels``
    is a lower bound (the planner only widens the band). A ground campaign's windows depend
    on the sky; its bound is every night a full 24 hours at the requested resolution,
    ``nights x 24 h / time_step x channels`` per site of a network (the planner allocates the samples of every
    window before it can check the total, so a time step too fine for the campaign is refused
    here). Floats: a tiny ``time_step`` gives ``inf``.
    """
    obs = spec.observation
    kind = spec.observer.kind
    period_s = spec.target.planet.rotation_period * 3600.0 if kind == "distant" else 86164.0905
    step = obs.time_step if obs.time_step is not None else period_s / 1200.0
    if kind == "ground":  # every site of a network observes on its own: its windows are separate blocks
        sites = max(1, len(spec.observer.sites()))
        return obs.nights * sites, sites * obs.nights * (86400.0 / step) * obs.channels
    return obs.nights, obs.nights * math.floor(min(obs.block_duration * 3600.0 / step, 1e300) + 1e-9) * obs.channels


def check_size(blocks: int, pixels: float, settings, estimated: bool) -> None:
    """413 when a campaign exceeds the service's limits."""
    how = "an estimated " if estimated else ""
    if blocks > settings.max_blocks:
        raise Rejected(413, [f"observation.nights: campaign has {how}{blocks} blocks, more than this service's limit "
                             f"of {settings.max_blocks}; split it into smaller campaigns"])
    if not pixels <= settings.max_pixels:  # also catches inf and nan
        raise Rejected(413, [f"observation: campaign has {how}{pixels:.3g} pixels (blocks x samples x channels), more "
                             f"than this service's limit of {settings.max_pixels:,}; reduce nights, channels or "
                             "time resolution"])
