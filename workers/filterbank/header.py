"""SETI filterbank interchange: FBH5 (HDF5) and sigproc ``.fil``, with no blimpy dependency.

Two layers, kept apart (style guide §4):

* **Pure coders** — :func:`make_header`, :func:`check_header`, :func:`encode_sigproc_header` /
  :func:`decode_sigproc_header`, :func:`to_file_order` / :func:`spectrogram_from_file`. They
  turn a spectrogram's grids into header fields and back, and bytes into dicts and back,
  without touching storage. Invariant: ``decode_sigproc_header(encode_sigproc_header(h))``
  returns ``h`` (angles to the 1e-9 s packing precision), and ``spectrogram_from_file``
  undoes ``to_file_order`` exactly, in either frequency order.
* **File I/O** — :func:`write_fbh5`, :func:`read_fbh5`, :func:`write_fil`, :func:`read_fil`
  (h5py and struct only). Writes are atomic: a temporary file beside the target is renamed
  into place, so a failure never leaves a half-written file. Reads check the header and
  the data size *before* returning anything: a truncated file is refused, not half-read.

Format (what blimpy, turboSETI and setigen read; see the references)
--------------------------------------------------------------------
FBH5: file attributes ``CLASS = "FILTERBANK"``, ``VERSION = "1.0"`` (blimpy exits if either
is missing); dataset ``data`` of shape (nsamps, nifs = 1, nchans), float32, channel 0 at
``fch1``; the header fields are attributes of ``data``:

============  =======  =====================================================================
field         type     meaning
============  =======  =====================================================================
fch1          float64  centre frequency of channel 0 [MHz]
foff          float64  channel spacing [MHz], **signed** (< 0: descending, the usual order)
nchans        int32    number of channels (= data.shape[2])
nifs          int32    number of IFs (= data.shape[1]; only 1 is supported)
nbits         int32    bits per sample (32: float32)
tstart        float64  MJD (UTC) of the start of the first spectrum
tsamp         float64  spectrum interval [s]
source_name   bytes    target name
src_raj       float64  right ascension, J2000 [hours] (FBH5; see ``.fil`` below)
src_dej       float64  declination, J2000 [degrees] (FBH5)
telescope_id  int32    sigproc telescope id (:data:`TELESCOPE_IDS`; 0 = fake/unknown)
machine_id    int32    sigproc backend id (0 = FAKE: the data are simulated)
data_type     int32    1 = filterbank
nbeams        int32    beams in the observation (1)
ibeam         int32    beam in this file (1)
nfpc          int32    fine channels per coarse channel; written so that blimpy does not
                       guess 64 coarse channels (FBH5 only: not a sigproc keyword)
az_start      float64  telescope azimuth at the start [deg]
za_start      float64  telescope zenith angle at the start [deg]
rawdatafile   bytes    the file the data came from
============  =======  =====================================================================

Strings are stored as fixed-length ASCII bytes, because blimpy's H5Reader calls
``.decode('ascii')`` on ``source_name`` and ``rawdatafile``. technomap also writes
``technomap_*`` attributes on the *root* group (f0, the exact grids), which blimpy ignores
and :func:`read_fbh5` returns as ``extra`` so an import of our own export is exact.

sigproc ``.fil``: ``HEADER_START``, keyword/value pairs, ``HEADER_END``, then the raw
little-endian samples, time-major. Each keyword is an int32 length and the ASCII name;
values are int32 (``<i``), float64 (``<d``) or an int32 length plus ASCII bytes
(:data:`SIGPROC_KEYWORDS`). Only the standard keywords are written, because blimpy raises
on unknown ones (so no ``nfpc`` in ``.fil``). ``src_raj`` and ``src_dej`` use sigproc's
packed sexagesimal doubles hhmmss.s and ±ddmmss.s (:func:`pack_sigproc_angle`).

turboSETI and file lengths
--------------------------
turboSETI searches **straight** drift lines across the **whole** file. A transmitter is
visible only for a limb crossing of γ/Ω (≈ 11.6 min for Earth and γ = 2.9°) and its drift
changes sign between rising and setting, so a day-long file hides every crossing: use short
files (:func:`split_bounds`, ``technomap export --split-seconds``) or enough channels that
a crossing's track is a long straight line. turboSETI (2.3.2) pads the time axis to a power
of two and finds nothing, silently, when that length is large against nchans; split files
therefore hold a power-of-two number of spectra, and spectra left over at the end that
would not fill a file are not exported (the CLI says how many).

Frequency convention
--------------------
A product channel j with fractional offset u_j (``frequency`` coordinate, channel centre)
is at the absolute frequency f_j = f0 (1 + u_j): positive u is blueshift.

References
----------
.. [1] D. Lorimer, *SIGPROC* user guide, header keywords (sigproc.sourceforge.net).
.. [2] UCBerkeleySETI/blimpy: ``blimpy/io/sigproc.py`` (keyword types),
       ``blimpy/io/hdf_writer.py`` and ``hdf_reader.py`` (FBH5 layout),
       ``blimpy/ephemeris/observatory_info.csv`` (telescope ids).
.. [3] Lebofsky et al. 2019, PASP 131, 124505, "The Breakthrough Listen search for
       intelligent life: public data, formats, reduction and archiving".
"""
from __future__ import annotations

import math
import os
import re
import struct
import uuid

import numpy as np

from ..grids import FrequencyGrid, TimeGrid

#: sigproc telescope ids. 0–12 and 20 follow blimpy's ``observatory_info.csv`` (the
#: Breakthrough Listen table); FAST = 21 and MeerKAT = 64 follow sigproc's ``aliases.c``.
#: Forks disagree above 11 (one assigns VLA = 15); SKA, ngVLA and lunar sites have no id.
TELESCOPE_IDS = {
    "Fake": 0, "Arecibo": 1, "Ooty": 2, "Nancay": 3, "Parkes": 4, "Jodrell": 5, "GBT": 6,
    "GMRT": 7, "Effelsberg": 8, "ATA": 9, "SRT": 10, "LOFAR": 11, "VLA": 12, "CHIME": 20,
    "FAST": 21, "MeerKAT": 64,
}
_TELESCOPE_ALIASES = {
    "murriyang": "Parkes", "parkesmurriyang": "Parkes", "greenbank": "GBT",
    "greenbanktelescope": "GBT", "jodrellbank": "Jodrell", "lovell": "Jodrell",
    "allentelescopearray": "ATA", "verylargearray": "VLA", "jvla": "VLA",
    "sardinia": "SRT", "ao": "Arecibo", "meerkat64": "MeerKAT",
}

#: standard sigproc header keywords and their binary types ("<i" int32, "<d" float64,
#: "str" int32 length + ASCII, "angle" packed sexagesimal float64)
SIGPROC_KEYWORDS = {
    "telescope_id": "<i", "machine_id": "<i", "data_type": "<i", "barycentric": "<i",
    "pulsarcentric": "<i", "nbits": "<i", "nsamples": "<i", "nchans": "<i", "nifs": "<i",
    "nbeams": "<i", "ibeam": "<i", "rawdatafile": "str", "source_name": "str",
    "az_start": "<d", "za_start": "<d", "tstart": "<d", "tsamp": "<d", "fch1": "<d",
    "foff": "<d", "refdm": "<d", "period": "<d", "src_raj": "angle", "src_dej": "angle",
}

_INT_FIELDS = ("nchans", "nifs", "nbits", "telescope_id", "machine_id", "data_type", "nbeams",
               "ibeam", "nfpc")
_FLOAT_FIELDS = ("fch1", "foff", "tstart", "tsamp", "src_raj", "src_dej", "az_start", "za_start")
_STR_FIELDS = ("source_name", "rawdatafile")
#: fields every header we write carries, and every header we read must carry
REQUIRED_FIELDS = ("fch1", "foff", "nchans", "nifs", "nbits", "tsamp")
#: fields we always write (FBH5; ``.fil`` drops ``nfpc``)
WRITTEN_FIELDS = ("fch1", "foff", "nchans", "nifs", "nbits", "tstart", "tsamp", "source_name",
                  "src_raj", "src_dej", "telescope_id", "machine_id", "data_type", "nbeams",
                  "ibeam", "nfpc", "az_start", "za_start", "rawdatafile")
MJD_UNIX_EPOCH = 40587.0


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", str(name).lower())


def telescope_id(name: str | None) -> tuple[int, bool]:
    """sigproc ``telescope_id`` for a telescope name, and whether the name was known.

    Names match ignoring case and punctuation ("Parkes / Murriyang" → 4, "gbt" → 6).
    Unknown or missing names give ``(0, False)``: 0 is sigproc's "fake" id.
    """
    if not name:
        return 0, False
    key = _norm(name)
    for canon, tid in TELESCOPE_IDS.items():
        if key == _norm(canon):
            return tid, True
    if key in _TELESCOPE_ALIASES:
        return TELESCOPE_IDS[_TELESCOPE_ALIASES[key]], True
    for canon, tid in TELESCOPE_IDS.items():  # "Parkes 64m", "Effelsberg 100m"
        if tid and key.startswith(_norm(canon)):
            return tid, True
    return 0, False


def telescope_name(tid: int) -> str | None:
    """Inverse of :func:`telescope_id` (None for ids not in :data:`TELESCOPE_IDS`)."""
    for canon, t in TELESCOPE_IDS.items():
        if t == int(tid):
            return canon
    return None


# --------------------------------------------------------------------------- pure coders

def make_header(f0_hz: float, freqs: FrequencyGrid, times: TimeGrid, *, tstart_mjd: float,
                source_name: str, ra_deg: float, dec_deg: float, telescope_id: int = 0,
                machine_id: int = 0, descending: bool = True, nfpc: int | None = None,
                az_deg: float = 0.0, za_deg: float = 0.0, rawdatafile: str = "") -> dict:
    """Filterbank header fields for a spectrogram on ``freqs`` × ``times`` (pure).

    Parameters
    ----------
    f0_hz : float
        Rest (reference) frequency f0 [Hz]; channel j is at f0 (1 + u_j).
    freqs : FrequencyGrid
        Channels in fractional offset u = Δf/f0 (ascending, centres at start + (j + ½) step).
    times : TimeGrid
        Spectra; ``tsamp`` = ``times.step`` [s].
    tstart_mjd : float
        MJD (UTC) of the start of the first spectrum (the product's first bin edge).
    source_name : str
    ra_deg, dec_deg : float
        J2000 position [deg]; stored as ``src_raj`` [hours] and ``src_dej`` [deg].
    descending : bool
        True: channel 0 is the highest frequency and ``foff`` < 0 (the usual filterbank
        order); False: ascending, ``foff`` > 0.
    nfpc : int, optional
        Fine channels per coarse channel (default ``freqs.n``: the file is one coarse channel).

    Returns
    -------
    dict
        Header fields (:data:`WRITTEN_FIELDS`) with Python int/float/str values; frequencies
        in MHz.
    """
    _check_finite("f0", f0_hz, positive=True)
    for name, v in (("tstart", tstart_mjd), ("ra", ra_deg), ("dec", dec_deg)):
        _check_finite(name, v)
    if not -90.0 <= dec_deg <= 90.0:
        raise ValueError(f"dec: must be within [-90, 90] deg, got {dec_deg!r}")
    u = freqs.centers
    df = f0_hz * freqs.step  # channel width [Hz]
    if descending:
        fch1_hz, foff_hz = f0_hz + f0_hz * u[-1], -df
    else:
        fch1_hz, foff_hz = f0_hz + f0_hz * u[0], df
    return {
        "fch1": fch1_hz / 1e6, "foff": foff_hz / 1e6, "nchans": int(freqs.n), "nifs": 1,
        "nbits": 32, "tstart": float(tstart_mjd), "tsamp": float(times.step),
        "source_name": str(source_name), "src_raj": (float(ra_deg) % 360.0) / 15.0,
        "src_dej": float(dec_deg), "telescope_id": int(telescope_id),
        "machine_id": int(machine_id), "data_type": 1, "nbeams": 1, "ibeam": 1,
        "nfpc": int(freqs.n if nfpc is None else nfpc), "az_start": float(az_deg),
        "za_start": float(za_deg), "rawdatafile": str(rawdatafile),
    }


def _check_finite(name, v, positive=False):
    if v is None or not np.isfinite(v) or (positive and v <= 0):
        rule = "a positive finite number" if positive else "finite"
        raise ValueError(f"{name}: must be {rule}, got {v!r}")


def check_header(header: dict, data_shape: tuple | None = None, *, fmt: str = "fbh5") -> dict:
    """Validate filterbank header fields (and the data shape), returning a clean copy.

    Raises a one-line ValueError naming the field: a missing required field
    (:data:`REQUIRED_FIELDS`), ``foff`` = 0 or non-finite, ``nchans`` that disagrees with the
    data, ``nifs`` ≠ 1 (unsupported), ``nbits`` ≠ 32 for ``.fil``, ``tsamp`` ≤ 0.

    Parameters
    ----------
    data_shape : tuple, optional
        (nsamps, nifs, nchans) of the data block, checked against the header.
    fmt : {"fbh5", "fil"}
    """
    h = {}
    for k, v in header.items():
        if isinstance(v, (bytes, np.bytes_)):
            v = bytes(v).decode("ascii", "replace").rstrip("\x00")
        elif isinstance(v, np.ndarray) and v.size == 1:
            v = v.item()
        elif isinstance(v, np.generic):
            v = v.item()
        h[k] = v
    for k in REQUIRED_FIELDS:
        if k not in h:
            raise ValueError(f"{k}: missing from the {fmt} header")
    for k in _INT_FIELDS:
        if k in h:
            try:
                iv = int(h[k])
            except (TypeError, ValueError):
                raise ValueError(f"{k}: must be an integer, got {h[k]!r}") from None
            if iv != h[k]:
                raise ValueError(f"{k}: must be an integer, got {h[k]!r}")
            h[k] = iv
    for k in _FLOAT_FIELDS:
        if k in h:
            try:
                h[k] = float(h[k])
            except (TypeError, ValueError):
                raise ValueError(f"{k}: must be a number, got {h[k]!r}") from None
            if not math.isfinite(h[k]):
                raise ValueError(f"{k}: must be finite, got {h[k]!r}")
    if h["foff"] == 0:
        raise ValueError("foff: channel spacing is 0 MHz; the header must give a signed, "
                         "non-zero channel width")
    if h["tsamp"] <= 0:
        raise ValueError(f"tsamp: must be > 0 s, got {h['tsamp']!r}")
    if h["nchans"] < 1:
        raise ValueError(f"nchans: must be >= 1, got {h['nchans']!r}")
    if h["nifs"] != 1:
        raise ValueError(f"nifs: only single-IF data (nifs = 1) are supported, header says "
                         f"{h['nifs']}")
    if fmt == "fil" and h["nbits"] != 32:
        raise ValueError(f"nbits: only 32-bit float .fil data are supported, header says "
                         f"{h['nbits']}")
    if h.get("data_type", 1) != 1:
        raise ValueError(f"data_type: only filterbank data (data_type = 1) are supported, "
                         f"header says {h['data_type']}")
    if data_shape is not None:
        if len(data_shape) != 3:
            raise ValueError(f"data: expected shape (nsamps, nifs, nchans), got {tuple(data_shape)}")
        if data_shape[2] != h["nchans"]:
            raise ValueError(f"nchans: header says {h['nchans']} but data has {data_shape[2]} "
                             f"channels")
        if data_shape[1] != h["nifs"]:
            raise ValueError(f"nifs: header says {h['nifs']} but data has {data_shape[1]} IFs")
        if data_shape[0] < 1:
            raise ValueError("nsamps: the file holds no spectra")
    return h


def to_file_order(power, descending: bool = True) -> np.ndarray:
    """(time, frequency ascending) power → FBH5/fil block (nsamps, 1, nchans) float32.

    Values are cast to float32 (filterbank precision); with ``descending`` the channel
    axis is reversed so channel 0 is the highest frequency.
    """
    p = np.asarray(power)
    if p.ndim != 2:
        raise ValueError(f"power: expected a (time, frequency) array, got shape {p.shape}")
    p = p[:, ::-1] if descending else p
    return np.ascontiguousarray(p, dtype=np.float32)[:, None, :]


def spectrogram_from_file(header: dict, data, f0_hz: float | None = None, *,
                          time_start_s: float = 0.0, extra: dict | None = None):
    """Filterbank block → (power(time, frequency ascending), TimeGrid, FrequencyGrid, f0) (pure).

    Parameters
    ----------
    header : dict
        Checked header (:func:`check_header`).
    data : ndarray, shape (nsamps, 1, nchans)
    f0_hz : float, optional
        Reference frequency [Hz]; default the file's technomap value (``extra``) or the band
        centre f_c = fch1 + (nchans − 1) foff / 2.
    time_start_s : float
        Time of the first spectrum's start [s since the phase origin].
    extra : dict, optional
        ``technomap_*`` root attributes of our own FBH5 files. When they agree with the
        header (to 1e-6 channel) their exact grids are used, so our round trip is exact.

    Returns
    -------
    power : ndarray float64, shape (nsamps, nchans)
    times : TimeGrid
    freqs : FrequencyGrid
        u_j = f_j/f0 − 1, ascending.
    f0 : float
        The f0 used [Hz].
    """
    extra = extra or {}
    n = header["nchans"]
    fch1 = header["fch1"] * 1e6
    foff = header["foff"] * 1e6
    if f0_hz is None:
        f0_hz = float(extra.get("technomap_f0_hz", fch1 + 0.5 * (n - 1) * foff))
    _check_finite("f0", f0_hz, positive=True)
    block = np.asarray(data)[:, 0, :].astype(np.float64)
    f_low = fch1 if foff > 0 else fch1 + (n - 1) * foff  # centre of the lowest channel
    if foff < 0:
        block = block[:, ::-1]
    step = abs(foff) / f0_hz
    start = (f_low - f0_hz) / f0_hz - 0.5 * step
    if "technomap_channel_width" in extra and float(extra.get("technomap_f0_hz", -1)) == f0_hz:
        s2, w2 = float(extra["technomap_frequency_start"]), float(extra["technomap_channel_width"])
        if abs(w2 - step) <= 1e-6 * step and abs(s2 - start) <= 1e-6 * step:
            start, step = s2, w2
    if n < 2:
        raise ValueError("nchans: a spectrogram product needs at least 2 channels, the file has 1")
    freqs = FrequencyGrid(start, step, int(n))
    times = TimeGrid(float(time_start_s), header["tsamp"], int(block.shape[0]))
    return block, times, freqs, f0_hz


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


def split_bounds(nsamps: int, per_file: int) -> list[tuple[int, int]]:
    """[start, stop) spectrum ranges of whole files of ``per_file`` spectra each.

    ``per_file`` must be a power of two (turboSETI pads to one). Spectra after the last
    whole file are left out; the caller reports ``nsamps − per_file · len(result)``.
    """
    per_file = int(per_file)
    if per_file < 1 or per_file & (per_file - 1):
        raise ValueError(f"split: spectra per file must be a power of two, got {per_file}")
    if per_file > nsamps:
        raise ValueError(f"split: {per_file} spectra per file exceeds the {nsamps} spectra "
                         f"in the product")
    return [(i * per_file, (i + 1) * per_file) for i in range(nsamps // per_file)]


def power_of_two_floor(x: float) -> int:
    """Largest power of two ≤ x (x ≥ 1)."""
    if not (np.isfinite(x) and x >= 1):
        raise ValueError(f"split: a file must hold at least one spectrum, got {x!r}")
    return 1 << int(math.floor(math.log2(x) + 1e-12))


class ObservedModel:
    """Emission-model stand-in for imported data: only ``params()`` ({"model": "observed"})."""

    name = "observed"

    def params(self) -> dict:
        return {"model": self.name}


# --------------------------------------------------------------------------- file I/O edge

def _atomic(path, write):
    path = os.fspath(path)
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise ValueError(f"out: directory {parent} does not exist")
    tmp = os.path.join(parent, f".{os.path.basename(path)}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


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

    return _atomic(path, write)


def read_fbh5(path):
    """Read an FBH5 file → (header dict, data (nsamps, 1, nchans), root ``technomap_*`` attrs).

    The header is checked (:func:`check_header`) against the data shape before the data
    are read; a truncated or corrupt file raises a one-line ValueError.
    """
    import h5py

    try:
        import hdf5plugin  # noqa: F401 - registers compression filters when available
    except ImportError:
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
        if header["nbits"] != nbits or ds.dtype.kind not in "fiu":
            raise ValueError(f"nbits: header says {header['nbits']} but data are {ds.dtype}")
        try:
            data = ds[()]
        except OSError as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(f"data: cannot read the data of {path} (truncated or corrupt, or "
                             f"a compression filter is missing: {reason})") from None
        extra = {k: (v.item() if isinstance(v, np.generic) else v)
                 for k, v in f.attrs.items() if k.startswith("technomap_")}
    return header, data, extra


def write_fil(path, header: dict, data) -> str:
    """Write a sigproc ``.fil`` file atomically (header: standard keywords only; float32 data)."""
    data = np.asarray(data, dtype="<f4")
    h = check_header(header, data.shape, fmt="fil")
    head = encode_sigproc_header(h)

    def write(tmp):
        with open(tmp, "wb") as fh:
            fh.write(head)
            fh.write(np.ascontiguousarray(data).tobytes())

    return _atomic(path, write)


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
