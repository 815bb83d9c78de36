"""Where stores live: local paths, ``file://`` and any fsspec URL (``s3://bucket/prefix/x.zarr``).

Settings (read from the environment of every process that touches a store: the CLI, the
service and each Dask worker; never from a spec or a URL)
    ``TECHNOMAP_S3_ENDPOINT_URL`` or ``AWS_ENDPOINT_URL``       S3 endpoint (default: AWS)
    ``TECHNOMAP_S3_ACCESS_KEY_ID`` or ``AWS_ACCESS_KEY_ID``     access key
    ``TECHNOMAP_S3_SECRET_ACCESS_KEY`` or ``AWS_SECRET_ACCESS_KEY``
    ``TECHNOMAP_S3_REGION`` or ``AWS_REGION`` / ``AWS_DEFAULT_REGION``
The ``TECHNOMAP_S3_*`` names win; the ``AWS_*`` ones are botocore's own (so instance roles
and ``~/.aws`` profiles keep working when nothing is set). :func:`configure` registers the
options with fsspec (``fsspec.config.conf``), so every ``s3://`` string opened by zarr or
xarray in this process uses them.

Write discipline on object storage (no renames exist there)
    * **write-once objects**: block chunks are put with a conditional PUT (``If-None-Match: *``,
      :func:`write_once_class`) when the filesystem supports it (s3fs does); a key that already
      exists is accepted only if it holds the same bytes (a retried deterministic task), else
      :class:`WriteConflict`. Elsewhere the discipline is documented: every key is written by
      exactly one task (one chunk per block or point) or by the client alone (metadata,
      stacks, map, study metrics), and a single PUT is atomic, so no reader sees a torn object.
    * **the commit marker** :data:`COMMIT` (``technomap_commit/zarr.json`` inside the store: an
      empty zarr group whose attributes hold the product and its hash, so zarr readers see a
      valid node and never warn "not recognized as a component of a Zarr hierarchy", as they
      did for the old bare ``technomap_commit.json``) is written last, after the consolidated metadata and the plots; a store without it is not
      complete (:func:`require_committed`, :func:`incomplete_note`). A run that resumes a
      store drops the marker before its first write (:func:`drop_commit`).

:func:`check_storage` is the pre-flight check (write, read and delete a probe object beside
the store) run before any task is submitted; it raises :class:`StorageError` with one line
naming the setting to fix.
"""
from __future__ import annotations

import contextlib
import functools
import io
import json
import os
import uuid

#: the store-level commit marker, inside the store: the metadata document of an empty zarr group
#: (a bare JSON object there made every member listing warn, zarr 3.1: ZarrUserWarning)
COMMIT_GROUP = "technomap_commit"
COMMIT = f"{COMMIT_GROUP}/zarr.json"
#: the marker stores written before it became a zarr group carry (still read, dropped on resume)
LEGACY_COMMIT = "technomap_commit.json"
#: (TECHNOMAP name, AWS name(s), s3fs option) of each setting
SETTINGS = (("TECHNOMAP_S3_ENDPOINT_URL", ("AWS_ENDPOINT_URL",), "endpoint_url"),
            ("TECHNOMAP_S3_ACCESS_KEY_ID", ("AWS_ACCESS_KEY_ID",), "key"),
            ("TECHNOMAP_S3_SECRET_ACCESS_KEY", ("AWS_SECRET_ACCESS_KEY",), "secret"),
            ("TECHNOMAP_S3_REGION", ("AWS_REGION", "AWS_DEFAULT_REGION"), "region"))


class StorageError(ValueError):
    """Bad storage configuration or an unreachable store (one line naming the setting)."""


class StoreIncomplete(ValueError):
    """A store without its commit marker: a run was interrupted or is still running."""


class WriteConflict(RuntimeError):
    """A write-once key already holds different bytes."""


def normalize(url) -> str:
    """``file://`` URLs become plain paths; other URLs and paths stay as given."""
    url = os.fspath(url)
    return url[len("file://"):] if url.startswith("file://") else url


def is_remote(url) -> bool:
    """True for an fsspec URL other than ``file://`` (no renames, no local directory)."""
    return "://" in normalize(url)


def _setting(name: str, aws: tuple) -> tuple[str | None, str | None]:
    """(value, the variable it came from) of one setting, TECHNOMAP name first."""
    for var in (name, *aws):
        if os.environ.get(var):
            return os.environ[var], var
    return None, None


def endpoint() -> tuple[str | None, str]:
    """(endpoint URL or None for AWS, the setting that names it) for messages."""
    value, var = _setting(*SETTINGS[0][:2])
    return value, var or f"{SETTINGS[0][0]} / {SETTINGS[0][1][0]}"


def storage_options(url: str = "s3://") -> dict:
    """fsspec options for an ``s3://`` URL: the ``TECHNOMAP_S3_*`` settings (botocore reads its
    own ``AWS_*`` variables) and no listings cache; ``{}`` for other URLs."""
    if not normalize(url).startswith(("s3://", "s3a://")):
        return {}
    # no cached listings: other processes (the workers) add keys this one lists later (a study's
    # forward products; measured: a cached empty listing hid them from the ceiling summary)
    opts, client = {"use_listings_cache": False}, {}
    for name, _aws, key in SETTINGS:
        value = os.environ.get(name)
        if not value:
            continue
        if key == "endpoint_url":
            opts["endpoint_url"] = value
        elif key == "region":
            client["region_name"] = value
        else:
            opts[key] = value
    if client:
        opts["client_kwargs"] = client
    return opts


def configure() -> None:
    """Register :func:`storage_options` with fsspec, so plain ``s3://`` strings use them."""
    import fsspec.config

    opts = storage_options("s3://")
    if opts:
        fsspec.config.conf.setdefault("s3", {}).update(opts)


def filesystem(url: str, **extra):
    """``(fs, path)`` for a store URL or path (settings from the environment)."""
    import fsspec

    url = normalize(url)
    configure()
    return fsspec.core.url_to_fs(url, **{**storage_options(url), **extra})


def join(url: str, key: str) -> str:
    return f"{normalize(url).rstrip('/')}/{key}"


def sibling(store: str, suffix: str) -> str:
    """``x.zarr`` → ``x{suffix}`` in the same directory or prefix (PNGs beside a store).

    Local stores give an absolute path; remote ones a URL next to the store, never a
    file in the working directory."""
    store = normalize(store).rstrip("/")
    if is_remote(store):
        head, _, name = store.rpartition("/")
        return f"{head}/{os.path.splitext(name)[0]}{suffix}"
    return os.path.splitext(os.path.abspath(store))[0] + suffix


def exists(url: str) -> bool:
    url = normalize(url)
    if not is_remote(url):
        return os.path.exists(url)
    fs, path = filesystem(url)
    return fs.exists(path)


def list_keys(url: str) -> list[str]:
    """Keys of every object under the prefix ``url``, relative to it (``[]`` if none)."""
    url = normalize(url).rstrip("/")
    if not is_remote(url):
        if not os.path.isdir(url):
            return []
        return sorted(os.path.relpath(os.path.join(d, f), url).replace(os.sep, "/")
                      for d, _, files in os.walk(url) for f in files)
    fs, path = filesystem(url)
    path = path.rstrip("/")
    try:
        return sorted(p[len(path) + 1:] for p in fs.find(path))
    except FileNotFoundError:
        return []


def read_bytes(url: str) -> bytes:
    fs, path = filesystem(url)
    return fs.cat_file(path)


def put(url: str, data: bytes) -> None:
    """Write one object (local files via a temporary sibling and rename; remote: one PUT)."""
    url = normalize(url)
    if not is_remote(url):
        tmp = f"{url}.tmp-{uuid.uuid4().hex[:8]}"
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, url)
        return
    fs, path = filesystem(url)
    fs.pipe_file(path, data)


def _supports_create(fs) -> bool:
    import inspect

    pipe = getattr(fs, "_pipe_file", None)
    return pipe is not None and "mode" in inspect.signature(pipe).parameters and fs.protocol[0] in ("s3", "s3a")


def put_once(url: str, data: bytes) -> None:
    """Write ``data`` at ``url`` unless it exists; an existing object must hold the same bytes."""
    url = normalize(url)
    if not is_remote(url):
        if os.path.exists(url):
            with open(url, "rb") as f:
                same = f.read() == data
            if not same:
                raise WriteConflict(f"store: {url} already exists with other content (write-once)")
            return
        return put(url, data)
    fs, path = filesystem(url)
    try:
        if _supports_create(fs):
            fs.pipe_file(path, data, mode="create")
        elif fs.exists(path):
            raise FileExistsError(path)
        else:
            fs.pipe_file(path, data)
    except FileExistsError:
        if fs.cat_file(path) != data:
            raise WriteConflict(f"store: {url} already exists with other content (write-once)") from None


def put_many(url: str, objects: dict) -> None:
    """Write ``{key: bytes}`` under the prefix ``url`` as write-once objects, concurrently.

    A key that already exists is a :class:`WriteConflict` (someone else's store is there) and
    nothing is deleted; any other failure deletes the keys of this batch again, so no
    half-written prefix is left."""
    fs, path = filesystem(url)
    paths = {f"{path.rstrip('/')}/{k}": v for k, v in objects.items()}
    try:
        fs.pipe(paths, **({"mode": "create"} if _supports_create(fs) else {}))
    except FileExistsError:
        raise WriteConflict(f"store: {url} already holds objects of another writer; choose another --out") from None
    except BaseException:
        with contextlib.suppress(Exception):
            fs.rm(list(paths))
        raise


def remove(url: str, recursive: bool = False) -> None:
    """Delete an object (or a whole prefix); absent is fine."""
    url = normalize(url)
    if not is_remote(url):
        import shutil

        if os.path.isdir(url):
            shutil.rmtree(url, ignore_errors=True) if recursive else None
        elif os.path.exists(url):
            os.remove(url)
        return
    fs, path = filesystem(url)
    with contextlib.suppress(FileNotFoundError):
        fs.rm(path, recursive=recursive)


@contextlib.contextmanager
def output_target(url: str):
    """What to hand a writer such as ``fig.savefig`` for one output object (e.g. a PNG): the
    local path itself, or for a URL an in-memory buffer put as one object when the block exits
    (nothing is written if the writer fails)."""
    if not is_remote(url):
        yield normalize(url)
        return
    buf = io.BytesIO()
    yield buf
    put(url, buf.getvalue())


def zarr_store(url: str, *, read_only: bool = False, write_once: bool = False):
    """What to pass to ``zarr.open_*``: the path itself for local stores, else an
    ``FsspecStore`` (a :class:`WriteOnceStore` when ``write_once``) with the settings."""
    url = normalize(url)
    if not is_remote(url):
        return url
    from zarr.storage import FsspecStore

    fs, path = filesystem(url, asynchronous=True)
    cls = write_once_class() if write_once else FsspecStore
    return cls(fs=fs, path=path, read_only=read_only)


@functools.lru_cache(maxsize=1)
def write_once_class():
    """The :class:`WriteOnceStore` class (built on first use: zarr is imported only then)."""
    from zarr.storage import FsspecStore

    class WriteOnceStore(FsspecStore):
        """An ``FsspecStore`` whose chunk writes are conditional PUTs (metadata is never written by
        the tasks that use it: they open existing arrays)."""

        async def set(self, key, value, byte_range=None):
            if key.endswith("zarr.json") or not _supports_create(self.fs):
                return await super().set(key, value, byte_range)
            if not self._is_open:
                await self._open()
            self._check_writable()
            path = f"{self.path.rstrip('/')}/{key}"
            data = value.to_bytes()
            try:
                await self.fs._pipe_file(path, data, mode="create")
            except FileExistsError:
                if await self.fs._cat_file(path) != data:
                    raise WriteConflict(f"store: {path} already exists with other content (write-once chunk; "
                                        "delete the block's keys before recomputing it)") from None

    return WriteOnceStore


# ---- the commit marker -------------------------------------------------------------------------

def write_commit(store: str, product: str, content_hash: str) -> None:
    """Write the commit marker (last, after consolidated metadata and plots): one object, the
    ``zarr.json`` of an empty group whose attributes are ``{"technomap_commit": 1, "product",
    "hash"}``. Deterministic content, so two runs of one spec write the same bytes. It is not
    in the consolidated metadata (written before it), so consolidated readers never see it."""
    doc = {"zarr_format": 3, "node_type": "group",
           "attributes": {"technomap_commit": 1, "product": product, "hash": content_hash}}
    url = join(store, COMMIT)
    if not is_remote(url):
        os.makedirs(os.path.dirname(url), exist_ok=True)
    put_once(url, (json.dumps(doc, sort_keys=True) + "\n").encode())


def _read_json(url: str) -> dict:
    if is_remote(url):
        return json.loads(read_bytes(url))
    with open(url, "rb") as f:
        return json.loads(f.read())


def commit_info(store: str) -> dict | None:
    """The marker's content (``{"technomap_commit", "product", "hash"}``), or None when the
    store has no (readable) marker. A store committed before the marker became a zarr group
    (:data:`LEGACY_COMMIT`) still counts as committed."""
    try:
        doc = _read_json(join(store, COMMIT))
        attrs = doc.get("attributes") if isinstance(doc, dict) else None
        return dict(attrs) if isinstance(attrs, dict) and attrs.get("technomap_commit") else None
    except (FileNotFoundError, ValueError, OSError):
        pass
    try:
        return _read_json(join(store, LEGACY_COMMIT))
    except (FileNotFoundError, ValueError, OSError):
        return None


def drop_commit(store: str) -> None:
    """Remove the marker (and a legacy one) before a resumed run writes the store again; the
    local group folder goes too, since an empty folder is itself a member zarr warns about."""
    remove(join(store, COMMIT))
    remove(join(store, LEGACY_COMMIT))
    if not is_remote(store):
        with contextlib.suppress(OSError):
            os.rmdir(join(store, COMMIT_GROUP))


def incomplete_note(store: str) -> str | None:
    """One line when ``store`` has no commit marker, else None."""
    if commit_info(store) is not None:
        return None
    return (f"store: {store} is not complete (no commit marker {COMMIT}: its run was interrupted or is still "
            "running); re-run the same spec with --out pointing at it to resume")


def require_committed(store: str) -> None:
    """Raise :class:`StoreIncomplete` (one line) when ``store`` has no commit marker."""
    note = incomplete_note(store)
    if note is not None:
        raise StoreIncomplete(note)


# ---- the pre-flight check ----------------------------------------------------------------------

def _credentials_settings() -> str:
    names = [n for n in ("TECHNOMAP_S3_ACCESS_KEY_ID", "AWS_ACCESS_KEY_ID") if os.environ.get(n)]
    which = names[0] if names else "TECHNOMAP_S3_ACCESS_KEY_ID / AWS_ACCESS_KEY_ID"
    secret = which.replace("ACCESS_KEY_ID", "SECRET_ACCESS_KEY")
    return f"{which} / {secret}"


def _explain(exc: BaseException, url: str, bucket: str) -> str:
    """One line for a failed probe, naming the setting to fix."""
    ep, ep_var = endpoint()
    where = ep or "the default AWS endpoint"
    text = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
    name = type(exc).__name__
    if isinstance(exc, PermissionError) or "AccessDenied" in text or "Forbidden" in text:
        return (f"storage: {url}: access denied at {where} ({text}); check {_credentials_settings()}")
    if isinstance(exc, FileNotFoundError) or "NoSuchBucket" in text:
        return (f"storage: {url}: bucket {bucket!r} does not exist at {where}; create it or fix the --out URL "
                f"(endpoint from {ep_var})")
    if "Connect" in name or "Connect" in text or "Timeout" in name or isinstance(exc, (ConnectionError, OSError)):
        return f"storage: {url}: cannot reach the S3 endpoint {where} ({text}); check {ep_var}"
    return f"storage: {url}: probe failed at {where} ({name}: {text}); check {ep_var} and {_credentials_settings()}"


#: top-level packages of the object-store client stack: their exceptions are storage failures
_CLIENT_PACKAGES = ("botocore", "aiobotocore", "aiohttp", "s3fs", "urllib3")


def storage_failure(exc: BaseException, url: str) -> str | None:
    """One line (:func:`_explain`, naming the setting) when ``exc``, or an exception in its chain,
    comes from the object-store client (botocore, aiohttp, s3fs ...: the S3 server went away or
    refused mid-run); None for any other exception, which is not a storage failure."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if type(exc).__module__.split(".")[0] in _CLIENT_PACKAGES:
            bucket = url.partition("://")[2].split("/", 1)[0] if "://" in url else ""
            return _explain(exc, url, bucket)
        exc = exc.__cause__ or exc.__context__
    return None


def _remote_url(url: str) -> tuple[str, str]:
    """(protocol, bucket) of a remote URL, after the checks that need no request."""
    protocol, _, rest = url.partition("://")
    if "@" in rest.split("/", 1)[0]:
        raise StorageError(f"storage: {protocol}://…@…: credentials must not be in the URL; set "
                           f"{_credentials_settings()} in the environment")
    try:
        import fsspec

        fsspec.get_filesystem_class(protocol)
    except (ImportError, ValueError) as exc:
        raise StorageError(f"storage: {url}: no filesystem for {protocol}:// ({str(exc).splitlines()[0][:120]}); "
                           "install s3fs for s3:// (pip install technomap[s3])") from None
    return protocol, rest.split("/", 1)[0]


def _fail_fast_fs(url: str, protocol: str):
    """``(fs, path)`` that tries once with short timeouts (the run itself keeps s3fs's retries)."""
    extra = {"skip_instance_cache": True}
    if protocol in ("s3", "s3a"):
        extra["config_kwargs"] = {"connect_timeout": 5, "read_timeout": 10, "retries": {"max_attempts": 1}}
    fs, path = filesystem(url, **extra)
    if hasattr(fs, "retries"):
        fs.retries = 1  # s3fs's own retry loop (class default 5, with backoff)
    return fs, path


def check_storage(url: str) -> None:
    """Pre-flight check of a store location: write, read back and delete a probe object beside
    the store (never inside it), so a bad endpoint, a missing bucket or denied credentials fail
    here in one line (:class:`StorageError`), before any task runs and before any store key is
    written. Local paths: the nearest existing parent directory must be writable."""
    url = normalize(url).rstrip("/")
    if not url:
        raise StorageError("storage: --out is empty; give a path or an fsspec URL (s3://bucket/prefix/x.zarr)")
    if not is_remote(url):
        parent = os.path.dirname(os.path.abspath(url))
        while not os.path.exists(parent):  # missing directories are created by the first write
            parent = os.path.dirname(parent)
        if not os.path.isdir(parent):
            raise StorageError(f"storage: {url}: {parent} is a file, not a directory; choose another --out")
        if not os.access(parent, os.W_OK):
            raise StorageError(f"storage: {url}: directory {parent} is not writable; choose another --out")
        return
    protocol, bucket = _remote_url(url)
    probe_key = f".technomap-probe-{uuid.uuid4().hex}"
    probe = f"{url.rsplit('/', 1)[0] if '/' in url.partition('://')[2] else url}/{probe_key}"
    try:
        fs, path = _fail_fast_fs(probe, protocol)
        payload = f"technomap storage probe {probe_key}\n".encode()
        fs.pipe_file(path, payload)
        try:
            if fs.cat_file(path) != payload:
                raise StorageError(f"storage: {url}: the probe object read back different bytes; check "
                                   f"{endpoint()[1]}")
        finally:
            fs.rm(path)
    except StorageError:
        raise
    except Exception as exc:  # noqa: BLE001 - botocore/aiohttp/fsspec errors: one line naming the setting
        raise StorageError(_explain(exc, url, bucket)) from None


def check_readable(url: str) -> bool:
    """Whether a store (its root ``zarr.json``) exists at ``url``, for readers: no probe is
    written (read-only credentials suffice); a bad configuration is a :class:`StorageError`."""
    url = normalize(url).rstrip("/")
    if not is_remote(url):
        return os.path.exists(os.path.join(url, "zarr.json"))
    protocol, bucket = _remote_url(url)
    try:
        fs, path = _fail_fast_fs(join(url, "zarr.json"), protocol)
        return bool(fs.exists(path)) if protocol not in ("s3", "s3a") else _s3_head(fs, path)
    except StorageError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise StorageError(_explain(exc, url, bucket)) from None


def _s3_head(fs, path: str) -> bool:
    """HEAD one object; unlike ``fs.exists`` a missing bucket or denied key is an error, not False."""
    try:
        fs.info(path)
        return True
    except FileNotFoundError:
        bucket = path.split("/", 1)[0]
        fs.ls(bucket)  # raises if the bucket itself is missing or the listing denied
        return False


configure()
