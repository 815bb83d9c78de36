"""FBH5 (filterbank HDF5) writer and reader, with h5py only (no blimpy dependency).

Layout: file attributes ``CLASS = "FILTERBANK"``, ``VERSION = "1.0"`` (blimpy exits if
either is missing); dataset ``data`` of shape (nsamps, nifs = 1, nchans), float32, channel 0
at ``fch1``; the header fields (:mod:`.header`, :data:`~.header.WRITTEN_FIELDS`) are
attributes of ``data``.

Strings are stored as fixed-length ASCII bytes, because blimpy's H5Reader calls
``.decode('ascii')`` on ``source_name`` and ``rawdatafile``. technomap also writes
``technomap_*`` attributes on the *root* group (f0, the exact grids), which blimpy ignores
and :func:`read_fbh5` returns as ``extra`` so an import of our own export is exact.

Writes are atomic (:func:`~.atomic.atomic_write`). Reads check the header and the data size
*before* returning anything: a truncated file is refused, not half-read.

References
----------
.. [2] UCBerkeleySETI/blimpy: ``blimpy/io/hdf_writer.py`` and ``hdf_reader.py`` (FBH5 layout).
.. [3] Lebofsky et al. 2019, PASP 131, 124505, "The Breakthrough Listen search for
       intelligent life: public data, formats, reduction and archiving".
"""
from __future__ import annotations

import os

import numpy as np

from .atomic import atomic_write
from .header import _INT_FIELDS, _STR_FIELDS, WRITTEN_FIELDS, check_header


def _bitshuffle():
    try:
        import hdf5plugin
    except ImportError:
        raise ValueError("compression: bitshuffle needs the hdf5plugin package; "
                         "`pip install hdf5plugin` or export uncompressed") from None
    try:
        return dict(hdf5plugin.Bitshuffle(nelems=0, cname="lz4"))
    except TypeError:  # hdf5plugin < 4
        return dict(hdf5plugin.Bitshuffle(nelems=0, lz4=True))


def write_fbh5(path, header: dict, data, *, compression: str | None = None,
               extra: dict | None = None) -> str:
    """Write an FBH5 file atomically: root CLASS/VERSION, ``data`` with the header as attrs.

    Parameters
    ----------
    header : dict
        From :func:`make_header` (checked here against ``data``).
    data : ndarray, shape (nsamps, 1, nchans)
        Written as float32.
    compression : {None, "bitshuffle"}
        None (default): contiguous, uncompressed. "bitshuffle": bitshuffle + LZ4 via
        ``hdf5plugin`` (a clear error if it is not installed).
    extra : dict, optional
        Root attributes (``technomap_*``), ignored by blimpy.
    """
    import h5py

    data = np.asarray(data, dtype=np.float32)
    h = check_header(header, data.shape, fmt="fbh5")
    kw = {}
    if compression == "bitshuffle":
        kw = _bitshuffle()
        kw["chunks"] = (min(data.shape[0], 16), 1, data.shape[2])
    elif compression not in (None, "none"):
        raise ValueError(f"compression: must be 'none' or 'bitshuffle', got {compression!r}")

    def write(tmp):
        with h5py.File(tmp, "w") as f:
            f.attrs["CLASS"] = "FILTERBANK"
            f.attrs["VERSION"] = "1.0"
            for k, v in (extra or {}).items():
                f.attrs[k] = v
            ds = f.create_dataset("data", data=data, **kw)
            ds.dims[0].label = "time"
            ds.dims[1].label = "feed_id"
            ds.dims[2].label = "frequency"
            for k in WRITTEN_FIELDS:
                if k not in h:
                    continue
                v = h[k]
                if k in _STR_FIELDS:
                    v = np.bytes_(str(v).encode("ascii", "replace"))
                elif k in _INT_FIELDS:
                    v = np.int32(v)
                else:
                    v = np.float64(v)
                ds.attrs[k] = v

    return atomic_write(path, write)


def read_fbh5(path, notes: list | None = None):
    """Read an FBH5 file → (header dict, data (nsamps, 1, nchans), root ``technomap_*`` attrs).

    The header is checked (:func:`check_header`) against the data shape before the data
    are read; a truncated or corrupt file raises a one-line ValueError. Float data are read
    whatever ``nbits`` says (setigen's default ``.h5`` holds float64 under ``nbits = 32``;
    blimpy reads it the same way), and a line saying so is appended to ``notes``; integer
    data must match ``nbits``. Bitshuffle-compressed files (Breakthrough Listen, setigen,
    fil2h5) decode through ``hdf5plugin``, a dependency.
    """
    import h5py

    try:
        import hdf5plugin  # noqa: F401 - registers the bitshuffle filter
    except ImportError:  # pragma: no cover - hdf5plugin is a dependency
        pass
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"file: {path} does not exist")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"file: {path} is not a readable HDF5 file (truncated or corrupt: "
                         f"{reason})") from None
    with f:
        cls = f.attrs.get("CLASS")
        if isinstance(cls, bytes):
            cls = cls.decode("ascii", "replace")
        if cls != "FILTERBANK":
            raise ValueError(f"CLASS: FBH5 files need the root attribute CLASS = 'FILTERBANK', "
                             f"got {cls!r}")
        if "VERSION" not in f.attrs:
            raise ValueError("VERSION: missing FBH5 root attribute (expected '1.0')")
        if "data" not in f:
            raise ValueError("data: FBH5 file has no 'data' dataset")
        ds = f["data"]
        header = check_header(dict(ds.attrs), ds.shape, fmt="fbh5")
        nbits = ds.dtype.itemsize * 8
        if ds.dtype.kind not in "fiu" or (ds.dtype.kind != "f" and header["nbits"] != nbits):
            raise ValueError(f"nbits: header says {header['nbits']} but data are {ds.dtype}")
        if header["nbits"] != nbits and notes is not None:
            notes.append(f"nbits: header says {header['nbits']} but data are {ds.dtype}; reading the "
                         f"{ds.dtype} values as stored (as blimpy does)")
        try:
            data = ds[()]
        except OSError as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(f"data: cannot read the data of {path} (truncated or corrupt, or "
                             f"a compression filter is missing: `pip install hdf5plugin`; {reason})") from None
        extra = {k: (v.item() if isinstance(v, np.generic) else v)
                 for k, v in f.attrs.items() if k.startswith("technomap_")}
    return header, data, extra
