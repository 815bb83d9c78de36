"""sigproc ``.fil`` file writer and reader: header bytes (:mod:`.sigproc`) plus raw float32 samples.

A ``.fil`` file is the sigproc header followed by the raw little-endian samples,
time-major, (nsamps, nifs, nchans). Writes are atomic (:func:`~.atomic.atomic_write`);
reads check the header (:func:`~.header.check_header`) and that the data are a whole number
of spectra *before* returning anything: a truncated file is refused, not half-read.

References
----------
.. [1] D. Lorimer, *SIGPROC* user guide (sigproc.sourceforge.net).
.. [2] UCBerkeleySETI/blimpy: ``blimpy/io/sigproc.py``.
"""
from __future__ import annotations

import os

import numpy as np

from .atomic import atomic_write
from .header import check_header
from .sigproc import decode_sigproc_header, encode_sigproc_header


def write_fil(path, header: dict, data) -> str:
    """Write a sigproc ``.fil`` file atomically (header: standard keywords only; float32 data)."""
    data = np.asarray(data, dtype="<f4")
    h = check_header(header, data.shape, fmt="fil")
    head = encode_sigproc_header(h)

    def write(tmp):
        with open(tmp, "wb") as fh:
            fh.write(head)
            fh.write(np.ascontiguousarray(data).tobytes())

    return atomic_write(path, write)


def read_fil(path):
    """Read a sigproc ``.fil`` file → (header dict, data (nsamps, 1, nchans) float32).

    The data size must be a whole number of spectra (nchans · nifs · nbits/8 bytes each)
    and agree with ``nsamples`` when the header gives it; otherwise the file is refused.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"file: {path} does not exist")
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(min(size, 65536))
        header, hlen = decode_sigproc_header(head)
        h = check_header(header, fmt="fil")
        per = h["nchans"] * h["nifs"] * (h["nbits"] // 8)
        nbytes = size - hlen
        if nbytes % per:
            raise ValueError(f"data: {nbytes} data bytes are not a whole number of spectra "
                             f"({per} bytes each); the file is truncated")
        nsamps = nbytes // per
        if nsamps == 0:
            raise ValueError("nsamps: the file holds no spectra")
        if "nsamples" in h and h["nsamples"] not in (0, nsamps):
            raise ValueError(f"nsamples: header says {h['nsamples']} but the file holds "
                             f"{nsamps} spectra; the file is truncated")
        fh.seek(hlen)
        data = np.frombuffer(fh.read(nbytes), dtype="<f4")
    if data.size != nsamps * h["nchans"]:
        raise ValueError("data: short read; the file changed while being read")
    return h, data.reshape(nsamps, h["nifs"], h["nchans"]).astype(np.float32)
