"""The campaign store: a zarr v3 cube of block spectrograms, written by many tasks.

Layout (``technomap_product = "campaign"``)
    ``power(block, sample, channel)``   observed spectra (float32), one chunk per block,
                                        NaN in padding rows of short blocks
    ``done(block)``                     1 once the block's chunk is written (one chunk per
                                        block, so no two tasks share a chunk)
    ``digest(block)``                   64-bit BLAKE2b digest of the block's float32 chunk
                                        content, bound to the block index and the spec hash
                                        (``digest_binding``), written before ``done``
                                        (:func:`block_digest`)
    ``time(block, sample)`` [s], ``mjd(block, sample)`` [d], ``beta``, ``v_bary``,
    ``v_orbit``, ``v_moon`` [m/s], ``psi``, ``tilt``, ``azimuth``, ``fold_phase`` [rad],
    ``frame_rate`` [rad/s] (the observer frame's rotation rate, the Moon's orbital rate)
    ``frequency(block, channel)``       observed fractional offset of each channel centre
    ``noise_sigma(block)``, ``start_mjd(block)``, ``n_valid(block)``
    groups ``stack``, ``stack_uncorrected``, ``map`` written after the blocks, each with
    checksummed chunks and a digest of every array (:func:`write_group`, :func:`verify_groups`).

Facts this module relies on (measured with zarr 3.1, see facts.md): region writes aligned
to whole chunks from many processes are safe; writes that share a chunk lose data
silently, so :func:`write_block` asserts the alignment; zarr 3 skips writing fill-value
chunks, so chunk existence never means "done" — the ``done`` array does.

Object storage (``s3://``, :mod:`workers.storage`): the template is written in place (no
rename; removed again if its write fails), each block's ``power``, ``digest`` and ``done``
chunks are write-once objects written by that block's task only, and the store is complete
only once its commit marker exists (written by the pipeline, last).

Integrity: every chunk is stored with a CRC32C checksum (zarr's ``crc32c`` codec, after
zstd with its own frame checksum), so a flipped or truncated chunk fails to decode instead of
reading back as other numbers; a deleted chunk reads back as NaN fill and a chunk copied from
another block decodes cleanly, so each block's content digest is recorded beside ``done`` and
:func:`verify_blocks` / :func:`read_block` compare it. ``done`` alone never vouches for a block.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import uuid

import numpy as np

from . import storage

PRODUCT = "campaign"


class DamagedBlocks(ValueError):
    """Done blocks whose chunk is unreadable or whose content differs from its recorded digest."""

    def __init__(self, store: str, reasons: dict):
        self.store, self.reasons = str(store), {int(k): str(v) for k, v in reasons.items()}
        self.blocks = sorted(self.reasons)
        first = self.blocks[0] if self.blocks else None
        detail = f" (block {first}: {self.reasons[first]})" if first is not None else ""
        super().__init__(f"store: {len(self.blocks)} damaged block(s) in {self.store}: {block_ranges(self.blocks)}"
                         f"{detail}; re-run the campaign to recompute them")

    def __reduce__(self):  # picklable across Dask workers with its fields
        return (type(self), (self.store, self.reasons))


def block_ranges(blocks) -> str:
    """``[1, 2, 3, 7]`` → ``"1-3, 7"`` (short, for one-line messages)."""
    out, blocks = [], sorted(blocks)
    i = 0
    while i < len(blocks):
        j = i
        while j + 1 < len(blocks) and blocks[j + 1] == blocks[j] + 1:
            j += 1
        out.append(str(blocks[i]) if i == j else f"{blocks[i]}-{blocks[j]}")
        i = j + 1
    return ", ".join(out)


#: the ``digest_binding`` root attribute of stores whose block digests bind the block index and
#: the campaign's spec hash (stores without it carry content-only digests, still verified so)
DIGEST_BINDING = "block,spec_hash"
#: the product groups written after the blocks; each records a digest of every array
PRODUCT_GROUPS = ("stack", "stack_uncorrected", "map")


def block_digest(data: np.ndarray, block: int | None = None, spec_hash: str | None = None) -> int:
    """64-bit BLAKE2b digest of a block's content as stored (little-endian float32 bytes),
    bound to the block's index and the campaign's spec hash when they are given.

    Bound, a chunk and its digest copied together from another block (or another campaign's
    store) no longer verify (issue 26: they passed verify and resume). Never 0, so the
    ``digest`` array's fill value always means "no digest recorded".
    """
    h = hashlib.blake2b(digest_size=8)
    if spec_hash is not None:
        h.update(f"technomap block {int(block)} of campaign {spec_hash}\n".encode())
    h.update(np.ascontiguousarray(data, dtype="<f4").tobytes())
    return int.from_bytes(h.digest(), "little") or 1


def _binding(store) -> tuple[bool, str | None]:
    """(digests are bound, the store's spec hash) from the root attributes."""
    attrs = store_attrs(store)
    return attrs.get("digest_binding") == DIGEST_BINDING, attrs.get("spec_hash")


def array_digest(values, name: str, spec_hash: str | None, kind: str = "campaign") -> str:
    """BLAKE2b-128 (hex) of one product array as stored: its path, dtype, shape and bytes
    (strings joined), bound to the spec hash of the ``kind`` of product (a campaign's, a
    study's), so an array copied from another array or another store does not verify."""
    arr = np.asarray(values)
    h = hashlib.blake2b(digest_size=16)
    h.update(f"technomap {name} of {kind} {spec_hash} {arr.dtype.str} {arr.shape}\n".encode())
    if arr.dtype.kind in "OUS":
        h.update("\0".join(map(str, arr.ravel())).encode())
    else:
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def write_group(ds, store: str, group: str, spec_hash: str | None) -> None:
    """Write a product group (``stack``, ``stack_uncorrected``, ``map``) with checksummed
    chunks (zstd frame checksum, then CRC32C, as the blocks), then record in its attributes
    ``content_digests``: an :func:`array_digest` of every array as read back. A flipped byte
    fails to decode; a deleted, replaced or copied chunk decodes but fails its digest
    (:func:`verify_groups`). Before (issue 26) these groups had no check at all."""
    import zarr

    ds.to_zarr(storage.zarr_store(store), group=group, mode="w", zarr_format=3, consolidated=False,
               encoding=checksummed_encoding(ds))
    g = zarr.open_group(storage.zarr_store(store), path=group, mode="r+", zarr_format=3, use_consolidated=False)
    record_digests(g, f"{group}/", spec_hash)


def checksummed_encoding(ds, encoding: dict | None = None) -> dict:
    """``encoding`` (``{variable: {...}}`` for ``to_zarr``) with the blocks' checksummed
    compressors (:func:`checksummed`, one definition) on every numeric variable of ``ds``."""
    out = {name: dict(v) for name, v in (encoding or {}).items()}
    for name in ds.variables:
        if ds[name].dtype.kind not in "OUS":
            out.setdefault(name, {})["compressors"] = checksummed(None, None)["compressors"]
    return out


def record_digests(g, prefix: str, spec_hash: str | None, kind: str = "campaign", names=None,
                   drop=(), values: dict | None = None) -> dict:
    """Record the :func:`array_digest` (named ``prefix + name``) of the arrays ``names``
    (default: all) of the zarr group ``g`` in its ``content_digests`` attribute, keeping the other
    recorded digests except those in ``drop``. Each array is read back, unless it is numeric and
    ``values`` holds what was just written to it (cast to the array's dtype, as stored: one
    read fewer per array on object storage). Returns the recorded digests."""
    arrays = dict(g.arrays()) if names is None else {n: g[n] for n in names}  # (no listing when named)
    values = values or {}
    digests = {k: v for k, v in dict(g.attrs.get("content_digests") or {}).items() if k not in drop}
    for name in sorted(arrays if names is None else names):
        arr = arrays[name]
        data = (np.asarray(values[name], arr.dtype) if name in values and arr.dtype.kind in "biuf"
                else arr[...])
        digests[name] = array_digest(data, f"{prefix}{name}", spec_hash, kind)
    g.update_attributes({"content_digests": digests})
    return digests


def verify_arrays(g, prefix: str, spec_hash: str | None, kind: str = "campaign", first_only: bool = False,
                  skip=()) -> tuple[dict, list]:
    """(``{name: reason}`` of every array of the zarr group ``g`` that does not decode, is
    missing, or differs from its digest in ``content_digests``; the names with no digest
    recorded, whose decoding is all that was checked). Arrays in ``skip`` are not read."""
    want = dict(g.attrs.get("content_digests") or {})
    arrays = {k: v for k, v in g.arrays() if k not in skip}
    bad, unchecked = {}, []
    for name in sorted(set(want) - set(arrays) - set(skip)):
        bad[name] = f"array {prefix}{name} is missing"
        if first_only:
            return bad, unchecked
    for name, arr in sorted(arrays.items()):
        try:
            values = arr[...]
        except Exception as exc:  # noqa: BLE001 - checksum/zstd errors: a damaged chunk
            bad[name] = f"unreadable chunk in {prefix}{name} ({type(exc).__name__})"
        else:
            if name not in want:  # written before digests existed (or not yet recorded)
                unchecked.append(name)
                continue
            if array_digest(values, f"{prefix}{name}", spec_hash, kind) != want[name]:
                bad[name] = (f"{prefix}{name} differs from its recorded digest (missing, replaced or altered "
                             "chunk)")
        if bad and first_only:
            break
    return bad, unchecked


def has_group(store: str, group: str) -> bool:
    """True when ``group`` has been written in ``store``."""
    return storage.exists(storage.join(store, f"{group}/zarr.json"))


def group_has_digests(store: str, group: str) -> bool:
    """True when ``group`` records its arrays' digests (written by :func:`write_group`); older
    groups can only be checked for decoding, which the verify report says."""
    import zarr

    g = zarr.open_group(storage.zarr_store(store, read_only=True), path=group, mode="r", zarr_format=3,
                        use_consolidated=False)
    return bool(g.attrs.get("content_digests"))


def verify_groups(store: str) -> dict:
    """``{group: reason}`` for every product group that is present and does not verify: an
    array that does not decode, is missing, or differs from its recorded digest. Groups not
    yet written are not reported (``campaign status`` tells how far a run got)."""
    import zarr

    root = zarr.open_group(storage.zarr_store(store, read_only=True), mode="r", zarr_format=3,
                           use_consolidated=False)
    spec_hash = root.attrs.get("spec_hash")
    bad = {}
    for group in PRODUCT_GROUPS:
        try:
            g = root[group]
        except KeyError:
            continue
        except Exception as exc:  # noqa: BLE001 - unreadable group metadata
            bad[group] = f"unreadable group metadata ({type(exc).__name__})"
            continue
        want = dict(g.attrs.get("content_digests") or {})
        reasons, unchecked = verify_arrays(g, f"{group}/", spec_hash, first_only=True)
        if reasons:
            bad[group] = next(iter(reasons.values()))
        elif want and unchecked:  # an array the writer never recorded: planted
            bad[group] = (f"{group}/{unchecked[0]} differs from its recorded digest (missing, replaced or altered "
                          "chunk)")
    return bad


def checksummed(fill_value, chunks) -> dict:
    """zarr v3 encoding with checksummed chunks: zstd (frame checksum on), then CRC32C."""
    from zarr.codecs import Crc32cCodec, ZstdCodec

    return {"chunks": chunks, "fill_value": fill_value,
            "compressors": (ZstdCodec(level=3, checksum=True), Crc32cCodec())}


def normalize_store(store) -> str:
    """``file://`` URLs become plain paths (atomic template, local plots); other URLs stay."""
    return storage.normalize(store)


def _open(store, path, mode="r", write_once=False):
    import zarr

    return zarr.open_array(storage.zarr_store(store, read_only=mode == "r", write_once=write_once), path=path,
                           mode=mode, zarr_format=3)


def create_template(path: str, ds, n_time: int, n_chan: int) -> None:
    """Write the template dataset ``ds`` (power as a lazy dask array) once, atomically."""
    path = os.fspath(path).rstrip("/")
    encoding = {"power": checksummed(np.nan, (1, n_time, n_chan)), "done": checksummed(0, (1,)),
                "digest": checksummed(0, (1,))}
    write_template(ds, path, encoding)


def write_template(ds, path: str, encoding: dict) -> None:
    """Write the (lazy) template ``ds`` once, so no half-written store is left.

    Local: into a temporary sibling renamed into place. Remote (no renames on object
    storage): encoded in memory, then put as write-once objects in one concurrent batch
    (:func:`workers.storage.put_many`: a failed batch deletes what it wrote). Either way the store has no commit
    marker until its run finishes (:func:`workers.storage.write_commit`).
    """
    path = storage.normalize(path).rstrip("/")
    if storage.is_remote(path):
        from zarr.storage import MemoryStore

        objects = {}  # the template is encoded in memory, then put as write-once objects in one batch
        ds.to_zarr(MemoryStore(store_dict=objects), mode="w-", compute=False, zarr_format=3, consolidated=False,
                   encoding=encoding)
        storage.put_many(path, {key: buf.to_bytes() for key, buf in objects.items()})
        return
    parent = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(parent, f".{os.path.basename(path)}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        ds.to_zarr(tmp, mode="w", compute=False, zarr_format=3, consolidated=False, encoding=encoding)
        os.rename(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_block(store: str, block: int, data: np.ndarray) -> None:
    """Write one block's chunk (aligned, idempotent), then mark it done.

    On object storage every key is written once (:func:`workers.storage.write_once_class`:
    conditional PUTs; a retried task's identical bytes are accepted, other bytes are a
    :class:`workers.storage.WriteConflict`)."""
    power = _open(store, "power", "r+", write_once=True)
    if power.chunks[0] != 1 or tuple(power.chunks[1:]) != tuple(power.shape[1:]):
        raise RuntimeError(f"store: power chunks {power.chunks} are not one chunk per block; refusing an "
                           "unaligned region write (it would lose data)")
    if data.shape != tuple(power.shape[1:]):
        raise RuntimeError(f"store: block {block} has shape {data.shape}, expected {power.shape[1:]}")
    data = np.asarray(data, dtype=np.float32)
    bound, spec_hash = _binding(store)
    power[block] = data
    digest = block_digest(data, block, spec_hash) if bound else block_digest(data)
    _open(store, "digest", "r+", write_once=True)[block] = np.uint64(digest)  # before done
    _open(store, "done", "r+", write_once=True)[block] = 1  # last: a kill before this leaves the block undone


def written_blocks(store: str) -> set:
    """Blocks that have any chunk (power, digest or done) in the store (one listing per array)."""
    out = set()
    for name in ("done", "digest", "power"):
        for key in storage.list_keys(storage.join(store, f"{name}/c")):
            head = key.split("/", 1)[0]
            if head.isdigit():
                out.add(int(head))
    return out


def discard_blocks(store: str, blocks) -> None:
    """Delete the chunks of ``blocks`` (``done`` first, then digest and power), so damaged blocks
    can be recomputed under the write-once rule."""
    for name in ("done", "digest", "power"):
        arr = _open(store, name)
        for b in blocks:
            key = arr.metadata.encode_chunk_key((int(b),) + (0,) * (arr.ndim - 1))
            storage.remove(storage.join(store, f"{name}/{key}"))


def read_done(store: str) -> np.ndarray:
    """The ``done`` flags; a flag whose chunk cannot be decoded counts as not done."""
    arr = _open(store, "done")
    try:
        return np.asarray(arr[:], dtype=bool)
    except Exception:  # noqa: BLE001 - a damaged flag chunk: read the others one by one
        out = np.zeros(arr.shape[0], bool)
        for b in range(arr.shape[0]):
            try:
                out[b] = bool(arr[b])
            except Exception:  # noqa: BLE001
                pass
        return out


def _check_block(power, digests, block: int, binding: tuple = (False, None)):
    """(the block's full chunk, None) if it decodes and matches its digest, else (None, reason).
    ``binding`` is :func:`_binding` of the store."""
    try:
        data = np.asarray(power[block])
    except Exception as exc:  # noqa: BLE001 - checksum/zstd errors: the chunk is damaged
        return None, f"unreadable chunk ({type(exc).__name__}: {str(exc).splitlines()[0][:80]})"
    if digests is None:  # a store written before digests existed: readability is all we can check
        return data, None
    try:
        want = int(digests[block])
    except Exception as exc:  # noqa: BLE001
        return None, f"unreadable digest ({type(exc).__name__})"
    if want == 0:
        return None, "no digest recorded"
    bound, spec_hash = binding
    if (block_digest(data, block, spec_hash) if bound else block_digest(data)) != want:
        return None, "content differs from its recorded digest (missing, replaced or altered chunk)"
    return data, None


def _digests(store):
    try:
        return _open(store, "digest")
    except Exception:  # noqa: BLE001 - a product_version 1 store has no digests
        return None


def verify_blocks(store: str, done: np.ndarray | None = None) -> dict:
    """``{block: reason}`` for every done block whose chunk is unreadable or fails its digest."""
    done = read_done(store) if done is None else done
    power, digests, binding = _open(store, "power"), _digests(store), _binding(store)
    bad = {}
    for b in np.flatnonzero(done):
        _, reason = _check_block(power, digests, int(b), binding)
        if reason is not None:
            bad[int(b)] = reason
    return bad


def read_block(store: str, block: int) -> dict:
    """One block's power and per-sample coordinates (valid rows only), verified.

    Raises :class:`DamagedBlocks` if the chunk does not decode or differs from its digest.
    """
    import zarr

    g = zarr.open_group(storage.zarr_store(store, read_only=True), mode="r", zarr_format=3)
    n = int(g["n_valid"][block])
    bound = (g.attrs.get("digest_binding") == DIGEST_BINDING, g.attrs.get("spec_hash"))
    data, reason = _check_block(g["power"], _digests(store), block, bound)
    if reason is not None:
        raise DamagedBlocks(store, {block: reason})
    out = {"power": np.asarray(data[:n], float)}
    for name in ("time", "beta", "fold_phase", "psi", "tilt", "azimuth"):
        out[name] = np.asarray(g[name][block, :n], float)
    # ω_f [rad/s]; stores written before it existed had a fixed-frame Doppler model: 0
    out["frame_rate"] = np.asarray(g["frame_rate"][block, :n], float) if "frame_rate" in g else np.zeros(n)
    out["freq_start"] = float(g["freq_start"][block])
    out["noise_sigma"] = float(g["noise_sigma"][block])
    return out


def block_table(store: str) -> dict:
    """Per-block layout of a store, without reading any ``power`` chunk (for selections).

    Keys (arrays over blocks): ``n_valid``, ``start_mjd`` [d, UTC, the block's first bin edge],
    ``time_start`` [s since the campaign start, the first bin edge], ``freq_start``
    (observed fractional offset of the first channel edge), ``noise_sigma``; and
    ``time_step`` [s], ``n_channels`` (per block) and the power's ``units`` as scalars.
    """
    import zarr

    g = zarr.open_group(storage.zarr_store(store, read_only=True), mode="r", zarr_format=3)
    step = float(g.attrs["time_step_s"])
    return {"n_valid": np.asarray(g["n_valid"][:], np.int64), "start_mjd": np.asarray(g["start_mjd"][:], float),
            "time_start": np.asarray(g["time"][:, 0], float) - 0.5 * step,
            "freq_start": np.asarray(g["freq_start"][:], float),
            "noise_sigma": np.asarray(g["noise_sigma"][:], float),
            "time_step": step, "n_channels": int(g["power"].shape[2]), "units": str(g["power"].attrs.get("units", ""))}


def has_variable(store: str, name: str) -> bool:
    """True when the store has the array ``name`` (e.g. ``frame_rate``, absent from older stores)."""
    import zarr

    return name in zarr.open_group(storage.zarr_store(store, read_only=True), mode="r", zarr_format=3)


def store_attrs(store: str) -> dict:
    import zarr

    return dict(zarr.open_group(storage.zarr_store(store, read_only=True), mode="r", zarr_format=3).attrs)
