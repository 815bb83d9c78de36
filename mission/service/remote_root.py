"""The service's data root on object storage (``TECHNOMAP_DATA=s3://bucket/prefix``, any fsspec URL).

The layout is the local one, as keys under the URL: ``jobs/<id>/spec.json``,
``jobs/<id>/campaign.zarr/...``, ``jobs/<id>/campaign_*.png`` (written by the runner beside
the store, :func:`workers.storage.sibling`) and ``jobs/<id>/cancel_requested``. Nothing the
workers need is on the API's disk: they get the store URL and reach the object store
themselves with their own environment's settings (:mod:`workers.storage`).

* Writes are single PUTs (atomic objects, no renames); a cancel request is one PUT, durable
  once the PUT returns (before the API acknowledges it).
* Downloads stream: a PNG is read from the object store in :data:`CHUNK` pieces
  (:func:`stream`), never whole into memory. A netCDF product is converted from the store's
  group (h5netcdf needs a seekable file, so the conversion writes a temporary local file,
  removed when the response ends), then streamed the same way.
* No symlinks exist on an object store; ids are checked (:func:`.security.check_job_id`)
  and names come from the fixed product list, so no key outside ``jobs/<id>/`` is reachable.
"""
from __future__ import annotations

import time

from workers import storage

#: bytes per read of a streamed download
CHUNK = 1 << 20
PNG_PREFIX = "campaign_"


def job_folder(root: str, job_id: str) -> str:
    return storage.join(root, f"jobs/{job_id}")


def write_text(url: str, text: str) -> None:
    storage.put(url, text.encode())


def remove_folder(url: str) -> None:
    storage.remove(url, recursive=True)


def is_object(url: str) -> bool:
    fs, path = storage.filesystem(url)
    try:
        return fs.isfile(path)
    except (FileNotFoundError, OSError):
        return False


def job_folders(root: str, kind: str = "jobs") -> list[tuple[str, float]]:
    """``(id, spec.json mtime)`` of every folder under ``root/<kind>`` (jobs, studies) that holds a spec."""
    fs, path = storage.filesystem(storage.join(root, kind))
    out = []
    try:
        entries = fs.ls(path, detail=True, refresh=True)
    except FileNotFoundError:
        return []
    for e in entries:
        if e.get("type") != "directory":
            continue
        job_id = e["name"].rstrip("/").rsplit("/", 1)[-1]
        try:
            info = fs.info(f"{e['name'].rstrip('/')}/spec.json")
        except FileNotFoundError:
            continue
        mtime = info.get("LastModified") or info.get("mtime") or info.get("created")
        out.append((job_id, mtime.timestamp() if hasattr(mtime, "timestamp") else float(mtime or time.time())))
    return sorted(out, key=lambda t: t[1])


def read_text(url: str) -> str:
    return storage.read_bytes(url).decode()


def pngs(root: str, job_id: str) -> list[str]:
    """Names of the plots beside a job's store (``campaign_*.png``)."""
    keys = [k for k in _children(job_folder(root, job_id)) if k.startswith(PNG_PREFIX) and k.endswith(".png")]
    return sorted(keys)


def _children(url: str) -> list[str]:
    fs, path = storage.filesystem(url)
    try:
        return [e.rstrip("/").rsplit("/", 1)[-1] for e in fs.ls(path, detail=False, refresh=True)]
    except FileNotFoundError:
        return []


def stream(url: str, chunk: int = CHUNK):
    """The object's bytes in pieces of ``chunk`` (an fsspec file object, read sequentially)."""
    fs, path = storage.filesystem(url)
    f = fs.open(path, "rb", block_size=chunk)

    def pieces():
        with f:
            while data := f.read(chunk):
                yield data

    return pieces()


def size(url: str) -> int | None:
    fs, path = storage.filesystem(url)
    try:
        return int(fs.info(path)["size"])
    except (FileNotFoundError, KeyError, TypeError):
        return None


def store_groups(store: str, groups) -> list[str]:
    """The ``groups`` present in a store on object storage (their ``zarr.json`` exists)."""
    return [g for g in groups if storage.exists(storage.join(store, f"{g}/zarr.json"))]


def group_netcdf_bytes(store: str, group: str, provenance_of) -> bytes:
    """One store group as netCDF4, built in memory (h5netcdf writes to a file object; no local
    temporary file): a product group (stack, map) is megabytes, not the campaign's power cube."""
    import io

    import xarray as xr

    from workers.netcdf import netcdf_dataset

    zs = storage.zarr_store(store, read_only=True)
    with xr.open_zarr(zs, group=group, consolidated=False) as src:
        ds = src.load()
    prov = provenance_of(xr.open_zarr(zs, consolidated=False).attrs, group)
    buf = io.BytesIO()
    import dask

    # the data is in memory already; without this, xarray takes a distributed write lock named
    # after the file object, which the scheduler does not know ("Semaphore or Lock ... not known")
    with dask.config.set(scheduler="synchronous"):
        netcdf_dataset(ds, prov).to_netcdf(buf, engine="h5netcdf", format="NETCDF4")
    return buf.getvalue()
