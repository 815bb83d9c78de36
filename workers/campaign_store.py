"""The campaign store: a zarr v3 cube of block spectrograms, written by many tasks.

Layout (``technomap_product = "campaign"``)
    ``power(block, sample, channel)``   observed spectra (float32), one chunk per block,
                                        NaN in padding rows of short blocks
    ``done(block)``                     1 once the block's chunk is written (one chunk per
                                        block, so no two tasks share a chunk)
    ``time(block, sample)`` [s], ``mjd(block, sample)`` [d], ``beta``, ``v_bary``,
    ``v_orbit``, ``v_moon`` [m/s], ``psi``, ``tilt``, ``azimuth``, ``fold_phase`` [rad]
    ``frequency(block, channel)``       observed fractional offset of each channel centre
    ``noise_sigma(block)``, ``start_mjd(block)``, ``n_valid(block)``
    groups ``stack``, ``stack_uncorrected``, ``map``, ``truth`` written after the blocks.

Facts this module relies on (measured with zarr 3.1, see facts.md): region writes aligned
to whole chunks from many processes are safe; writes that share a chunk lose data
silently, so :func:`write_block` asserts the alignment; zarr 3 skips writing fill-value
chunks, so chunk existence never means "done" — the ``done`` array does.
"""
from __future__ import annotations

import os
import shutil
import uuid

import numpy as np

PRODUCT = "campaign"


def normalize_store(store) -> str:
    """``file://`` URLs become plain paths (atomic template, local plots); other URLs stay."""
    store = str(store)
    return store[len("file://"):] if store.startswith("file://") else store


def _open(store, path, mode="r"):
    import zarr

    return zarr.open_array(store, path=path, mode=mode, zarr_format=3)


def create_template(path: str, ds, n_time: int, n_chan: int) -> None:
    """Write the template dataset ``ds`` (power as a lazy dask array) once, atomically."""
    path = os.fspath(path).rstrip("/")
    if "://" in path:  # remote fsspec store: no rename; write in place
        ds.to_zarr(path, mode="w-", compute=False, zarr_format=3, consolidated=False,
                   encoding={"power": {"chunks": (1, n_time, n_chan)}, "done": {"chunks": (1,)}})
        return
    parent = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(parent, f".{os.path.basename(path)}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        ds.to_zarr(tmp, mode="w", compute=False, zarr_format=3, consolidated=False,
                   encoding={"power": {"chunks": (1, n_time, n_chan), "fill_value": np.nan},
                             "done": {"chunks": (1,), "fill_value": 0}})
        os.rename(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_block(store: str, block: int, data: np.ndarray) -> None:
    """Write one block's chunk (aligned, idempotent), then mark it done."""
    power = _open(store, "power", "r+")
    if power.chunks[0] != 1 or tuple(power.chunks[1:]) != tuple(power.shape[1:]):
        raise RuntimeError(f"store: power chunks {power.chunks} are not one chunk per block; refusing an "
                           "unaligned region write (it would lose data)")
    if data.shape != tuple(power.shape[1:]):
        raise RuntimeError(f"store: block {block} has shape {data.shape}, expected {power.shape[1:]}")
    power[block] = data
    _open(store, "done", "r+")[block] = 1


def read_done(store: str) -> np.ndarray:
    return np.asarray(_open(store, "done")[:], dtype=bool)


def read_block(store: str, block: int) -> dict:
    """One block's power and per-sample coordinates (valid rows only)."""
    import zarr

    g = zarr.open_group(store, mode="r", zarr_format=3)
    n = int(g["n_valid"][block])
    out = {"power": np.asarray(g["power"][block, :n], float)}
    for name in ("time", "beta", "fold_phase", "psi", "tilt", "azimuth"):
        out[name] = np.asarray(g[name][block, :n], float)
    out["freq_start"] = float(g["freq_start"][block])
    out["noise_sigma"] = float(g["noise_sigma"][block])
    return out


def store_attrs(store: str) -> dict:
    import zarr

    return dict(zarr.open_group(store, mode="r", zarr_format=3).attrs)
