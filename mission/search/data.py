"""Open FBH5 / sigproc filterbank files lazily as one Dask array (issue 29).

Nothing is read here but the headers: ``data`` is a Dask array over the h5py dataset (FBH5,
any HDF5 filter hdf5plugin decodes) or a read-only ``numpy.memmap`` (``.fil``), chunked along
frequency with every spectrum in a chunk, so a search holds one chunk of channels at a time
(a 10⁶-channel × 256-spectrum coarse channel, 1 GB as float32, is never in memory at once).
Several files (split files, nights, a cadence) are stacked in time order; they must share
the channel grid.

Frequencies: channel j is at fch1 + j·foff [MHz] (foff < 0: descending, the usual order).
Times: MJD (UTC) of the start of each spectrum, tstart + i·tsamp/86400.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np


@dataclass
class Observation:
    """Stacked filterbank files: ``data`` (n_spectra, n_chan), Dask, float32, time-ordered."""

    paths: list
    header: dict
    data: object
    mjd: np.ndarray
    fch1_mhz: float
    foff_mhz: float
    tsamp_s: float
    file_of: np.ndarray

    @property
    def n_chan(self) -> int:
        return int(self.data.shape[1])

    @property
    def n_spectra(self) -> int:
        return int(self.data.shape[0])

    def frequency_mhz(self, j):
        return self.fch1_mhz + np.asarray(j, float) * self.foff_mhz

    def lattice(self):
        """(lattice index of each spectrum, lattice length N): t = t₀ + iΔt, gaps left empty."""
        t = (self.mjd - self.mjd.min()) * 86400.0
        idx = np.rint(t / self.tsamp_s).astype(np.int64)
        if np.unique(idx).size != idx.size:
            raise ValueError("files: two spectra fall on the same time step (overlapping files?); "
                             "give each observation once")
        return idx, int(idx.max()) + 1


def _open_one(path, chunk):
    import dask.array as da

    from workers.filterbank import check_header, decode_sigproc_header

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"files: {path} does not exist")
    ext = os.path.splitext(path)[1].lower()
    if ext == ".fil":
        with open(path, "rb") as fh:
            head = fh.read(65536)
        h, hlen = decode_sigproc_header(head)
        h = check_header(h, fmt="fil")
        per = h["nchans"] * h["nifs"] * 4
        n = (os.path.getsize(path) - hlen) // per
        if n < 1 or (os.path.getsize(path) - hlen) % per:
            raise ValueError(f"files: {path} is truncated (not a whole number of spectra)")
        mm = np.memmap(path, dtype="<f4", mode="r", offset=hlen, shape=(n, h["nifs"], h["nchans"]))
        arr = da.from_array(mm, chunks=(n, 1, chunk))[:, 0, :]
        return h, arr
    if ext not in (".h5", ".hdf5", ".fbh5"):
        raise ValueError(f"files: {path}: unknown suffix {ext!r}; give .h5 (FBH5) or .fil (sigproc) files")
    import h5py

    try:
        import hdf5plugin  # noqa: F401 - registers the bitshuffle filter of Breakthrough Listen files
    except ImportError:  # pragma: no cover - a dependency
        pass
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise ValueError(f"files: {path} is not a readable HDF5 file") from None
    if "data" not in f:
        raise ValueError(f"files: {path} has no 'data' dataset (not FBH5)")
    ds = f["data"]
    h = check_header(dict(ds.attrs), ds.shape, fmt="fbh5")
    arr = da.from_array(ds, chunks=(ds.shape[0], 1, chunk), lock=True)[:, 0, :]
    return h, arr


def open_observation(paths, *, chunk: int = 65536) -> Observation:
    """Stack ``paths`` (FBH5 or ``.fil``) in time order, lazily (module notes).

    Raises a one-line ValueError naming the file and field when the channel grids differ.
    """
    import dask.array as da

    if not paths:
        raise ValueError("files: give at least one FBH5 (.h5) or sigproc (.fil) file")
    opened = [(p, *_open_one(p, chunk)) for p in paths]
    opened.sort(key=lambda o: float(o[1]["tstart"]))
    p0, h0, _ = opened[0]
    for p, h, a in opened[1:]:
        for k in ("nchans", "fch1", "foff"):
            if not np.isclose(float(h[k]), float(h0[k]), rtol=0, atol=1e-9 * max(1.0, abs(float(h0[k])))):
                raise ValueError(f"{k}: {p} has {h[k]!r} but {p0} has {h0[k]!r}; files must share the channel grid")
        if not np.isclose(float(h["tsamp"]), float(h0["tsamp"]), rtol=1e-6):
            raise ValueError(f"tsamp: {p} has {h['tsamp']!r} s but {p0} has {h0['tsamp']!r} s; files must share "
                             f"the time step")
    mjd = np.concatenate([float(h["tstart"]) + np.arange(a.shape[0]) * float(h["tsamp"]) / 86400.0
                          for _, h, a in opened])
    file_of = np.concatenate([np.full(a.shape[0], i) for i, (_, _, a) in enumerate(opened)])
    data = da.concatenate([a for _, _, a in opened], axis=0).rechunk({0: -1, 1: chunk})
    return Observation([p for p, _, _ in opened], h0, data, mjd, float(h0["fch1"]), float(h0["foff"]),
                       float(h0["tsamp"]), file_of)
