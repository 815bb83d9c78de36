"""Filterbank observation header: the shared field model, telescope ids and validation (pure).

:func:`make_header` turns a spectrogram's grids and the observation metadata into header
fields; :func:`check_header` validates fields read from (or about to be written to) a file
and returns a clean copy. Both the FBH5 (:mod:`.fbh5`) and sigproc ``.fil`` (:mod:`.sigproc`,
:mod:`.fil`) layers use this one model; neither touches storage here.

Header fields (what blimpy, turboSETI and setigen read; see the references)
---------------------------------------------------------------------------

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
src_raj       float64  right ascension, J2000 [hours] (FBH5; see ``.fil`` in :mod:`.sigproc`)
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

Frequency convention
--------------------
A product channel j with fractional offset u_j (``frequency`` coordinate, channel centre)
is at the absolute frequency f_j = f0 (1 + u_j): positive u is blueshift.

References
----------
.. [1] D. Lorimer, *SIGPROC* user guide, header keywords (sigproc.sourceforge.net).
.. [2] UCBerkeleySETI/blimpy: ``blimpy/io/hdf_writer.py`` and ``hdf_reader.py`` (FBH5
       header attributes), ``blimpy/ephemeris/observatory_info.csv`` (telescope ids).
"""
from __future__ import annotations

import math
import re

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
