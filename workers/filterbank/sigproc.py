"""sigproc ``.fil`` header coder: keyword packing and unpacking, with no blimpy dependency (pure).

Format: ``HEADER_START``, keyword/value pairs, ``HEADER_END``, then the raw little-endian
samples, time-major (read and written by :mod:`.fil`). Each keyword is an int32 length and
the ASCII name; values are int32 (``<i``), float64 (``<d``) or an int32 length plus ASCII
bytes (:data:`SIGPROC_KEYWORDS`). Only the standard keywords are written, because blimpy
raises on unknown ones (so no ``nfpc`` in ``.fil``). ``src_raj`` and ``src_dej`` use
sigproc's packed sexagesimal doubles hhmmss.s and ±ddmmss.s (:func:`pack_sigproc_angle`).

Invariant: ``decode_sigproc_header(encode_sigproc_header(h))`` returns ``h`` (angles to the
1e-9 s packing precision).

References
----------
.. [1] D. Lorimer, *SIGPROC* user guide, header keywords (sigproc.sourceforge.net).
.. [2] UCBerkeleySETI/blimpy: ``blimpy/io/sigproc.py`` (keyword types).
"""
from __future__ import annotations

import math
import struct

#: standard sigproc header keywords and their binary types ("<i" int32, "<d" float64,
#: "str" int32 length + ASCII, "angle" packed sexagesimal float64)
SIGPROC_KEYWORDS = {
    "telescope_id": "<i", "machine_id": "<i", "data_type": "<i", "barycentric": "<i",
    "pulsarcentric": "<i", "nbits": "<i", "nsamples": "<i", "nchans": "<i", "nifs": "<i",
    "nbeams": "<i", "ibeam": "<i", "rawdatafile": "str", "source_name": "str",
    "az_start": "<d", "za_start": "<d", "tstart": "<d", "tsamp": "<d", "fch1": "<d",
    "foff": "<d", "refdm": "<d", "period": "<d", "src_raj": "angle", "src_dej": "angle",
}


def pack_sigproc_angle(value: float) -> float:
    """Hours (or degrees) → sigproc packed sexagesimal double ±hhmmss.s (or ±ddmmss.s)."""
    sign = -1.0 if value < 0 else 1.0
    total = abs(float(value)) * 3600.0
    dd = math.floor(total / 3600.0)
    mm = math.floor((total - 3600.0 * dd) / 60.0)
    ss = total - 3600.0 * dd - 60.0 * mm
    if ss >= 60.0:  # rounding at the boundary
        ss -= 60.0
        mm += 1
    if mm >= 60:
        mm -= 60
        dd += 1
    return sign * (10000.0 * dd + 100.0 * mm + ss)


def unpack_sigproc_angle(packed: float) -> float:
    """Inverse of :func:`pack_sigproc_angle`: ±ddmmss.s → decimal hours (or degrees)."""
    sign = -1.0 if packed < 0 else 1.0
    a = abs(float(packed))
    dd = math.floor(a / 10000.0)
    a -= 10000.0 * dd
    mm = math.floor(a / 100.0)
    ss = a - 100.0 * mm
    return sign * (dd + mm / 60.0 + ss / 3600.0)


def _kw(name: str) -> bytes:
    b = name.encode("ascii")
    return struct.pack("<i", len(b)) + b


def encode_sigproc_header(header: dict) -> bytes:
    """sigproc header bytes (HEADER_START … HEADER_END) for ``header`` (pure).

    Only keywords of :data:`SIGPROC_KEYWORDS` are written (others, e.g. ``nfpc``, are
    skipped: blimpy raises on unknown keywords). ``src_raj`` [hours] and ``src_dej`` [deg]
    are packed as sexagesimal doubles.
    """
    out = [_kw("HEADER_START")]
    for key, value in header.items():
        kind = SIGPROC_KEYWORDS.get(key)
        if kind is None or value is None:
            continue
        if kind == "<i":
            payload = struct.pack("<i", int(value))
        elif kind == "<d":
            payload = struct.pack("<d", float(value))
        elif kind == "angle":
            payload = struct.pack("<d", pack_sigproc_angle(float(value)))
        else:
            s = str(value).encode("ascii", "replace")
            payload = struct.pack("<i", len(s)) + s
        out.append(_kw(key) + payload)
    out.append(_kw("HEADER_END"))
    return b"".join(out)


def decode_sigproc_header(buf: bytes) -> tuple[dict, int]:
    """Parse a sigproc header from the start of ``buf`` (pure).

    Returns
    -------
    (dict, int)
        The header (``src_raj`` in hours, ``src_dej`` in degrees) and its length in bytes
        (the data start).

    Raises
    ------
    ValueError
        Not a sigproc file, an unknown keyword (its size cannot be known, so it cannot be
        skipped), or a header cut short.
    """
    mv = memoryview(buf)
    pos = 0

    def take(n, what):
        nonlocal pos
        if pos + n > len(mv):
            raise ValueError(f"header: file ends inside the sigproc header (reading {what} at "
                             f"byte {pos}); the file is truncated")
        b = bytes(mv[pos:pos + n])
        pos += n
        return b

    def keyword():
        (n,) = struct.unpack("<i", take(4, "a keyword length"))
        if not 1 <= n <= 80:
            raise ValueError(f"header: bad keyword length {n} at byte {pos - 4}; not a sigproc "
                             f"filterbank file")
        try:
            return take(n, "a keyword").decode("ascii")
        except UnicodeDecodeError:
            raise ValueError(f"header: non-ASCII keyword at byte {pos - n}; not a sigproc "
                             f"filterbank file") from None

    if keyword() != "HEADER_START":
        raise ValueError("header: does not start with HEADER_START; not a sigproc filterbank file")
    h = {}
    while True:
        key = keyword()
        if key == "HEADER_END":
            return h, pos
        kind = SIGPROC_KEYWORDS.get(key)
        if kind is None:
            raise ValueError(f"header: unknown sigproc keyword {key!r} at byte {pos - len(key)}")
        if kind == "<i":
            (h[key],) = struct.unpack("<i", take(4, key))
        elif kind in ("<d", "angle"):
            (v,) = struct.unpack("<d", take(8, key))
            h[key] = unpack_sigproc_angle(v) if kind == "angle" else v
        else:
            (n,) = struct.unpack("<i", take(4, key))
            if not 0 <= n <= 4096:
                raise ValueError(f"{key}: bad string length {n} in the sigproc header")
            h[key] = take(n, key).decode("ascii", "replace")
