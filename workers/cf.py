"""CF basics shared by every product writer (CF-1.10, the parts xarray and cf_xarray use).

* global ``Conventions``, ``title`` and ``history`` (one line per writer: UTC time and the
  command line, or for a service job the equivalent command and the job's id, newest last,
  as CF section 2.6.2 asks);
* ``lat``/``lon`` in ``degrees_north``/``degrees_east`` with ``standard_name`` and ``axis``
  (CF section 4.1), so ``cf_xarray`` finds the axes (``ds.cf["X"]``);
* a ``long_name`` on every variable (the coders set them; :func:`missing_long_names` lists
  any that lack one, and the product-convention test calls it);
* consolidated metadata written once, at the end (zarr v3 has no consolidated metadata in
  its spec; facts.md: consolidate only once, at the end), and dropped before any later write
  so that it never goes stale.
"""
from __future__ import annotations

import contextlib
import contextvars
import datetime as _dt
import os
import shlex
import sys
import warnings

CONVENTIONS = "CF-1.10"

LAT = {"units": "degrees_north", "standard_name": "latitude", "long_name": "latitude", "axis": "Y"}
LON = {"units": "degrees_east", "standard_name": "longitude", "long_name": "longitude (east positive)",
       "axis": "X"}


#: the command line of the running ``technomap`` command (set by the CLI group, scoped), or
#: the text that stands for it (a service job: the equivalent command and the job's id)
_COMMAND: contextvars.ContextVar[list[str] | str | None] = contextvars.ContextVar("technomap_command", default=None)


@contextlib.contextmanager
def running_command(argv: list[str] | str):
    """Within this context :func:`command_line` reports ``argv`` (the CLI sets it per call).

    A string is reported as it is: the service runs each job under the command that would
    make the same product, not under its own ``technomap serve`` command line.
    """
    token = _COMMAND.set(argv if isinstance(argv, str) else list(argv))
    try:
        yield
    finally:
        _COMMAND.reset(token)


def command_line(argv: list[str] | None = None) -> str:
    """The command that is running, as a shell line (``technomap simulate --out s.zarr``)."""
    if argv is None and isinstance(_COMMAND.get(), str):
        return _COMMAND.get()
    argv = list(argv if argv is not None else (_COMMAND.get() or sys.argv))
    if not argv:
        return "python"
    prog = os.path.basename(argv[0])
    if prog in ("technomap", "__main__.py", "-c") or prog.endswith("cli"):
        prog = "technomap"
    return shlex.join([prog, *argv[1:]])


def service_job_command(command: str, job_id: str, spec_attr: str, out: str) -> str:
    """What a service job's ``history`` names: the CLI command that makes the same product.

    ``service_job_command("campaign run", id, "spec", "campaign.zarr")`` →
    ``technomap campaign run spec.json --out campaign.zarr (service job <id>; spec.json is the
    root attribute spec)``.
    """
    return (f"technomap {command} spec.json --out {out} (service job {job_id}; "
            f"spec.json is the root attribute {spec_attr})")


def history_line(argv: list[str] | None = None) -> str:
    """One CF ``history`` entry: ``2026-12-15T15:30:00Z: technomap simulate ...``."""
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    return f"{now}: {command_line(argv)}"


def global_attrs(title: str, history: str | None = None) -> dict:
    """``Conventions``, ``title`` and ``history`` for a product's root attributes."""
    return {"Conventions": CONVENTIONS, "title": title, "history": history or history_line()}


def missing_long_names(ds) -> list[str]:
    """Names of the variables and coordinates of ``ds`` that have no ``long_name``."""
    return [str(k) for k in list(ds.data_vars) + list(ds.coords) if not ds[k].attrs.get("long_name")]


def consolidate(store) -> None:
    """Write zarr v3 consolidated metadata for the whole store (call once, after the last write)."""
    import zarr

    with warnings.catch_warnings():  # zarr: "Consolidated metadata is currently not part of the v3 spec"
        warnings.simplefilter("ignore", UserWarning)
        zarr.consolidate_metadata(store, zarr_format=3)


def unconsolidate(store) -> None:
    """Drop the consolidated metadata of ``store`` (if any) before modifying it.

    Readers use consolidated metadata in place of the real one, so a group or attribute
    written after consolidation would be invisible to them (measured: a group added after
    ``consolidate_metadata`` is missing from ``open_datatree``). Rewriting the root
    attributes with ``use_consolidated=False`` removes it.
    """
    import zarr

    try:
        g = zarr.open_group(store, mode="r+", use_consolidated=False, zarr_format=3)
    except Exception:  # noqa: BLE001 - absent or not a zarr group: nothing to drop; the store check reports it
        return
    g.update_attributes({})  # rewrites zarr.json from the non-consolidated view
