"""workers.filterbank: header coder against the FBH5/sigproc spec, exact round trips, bad input.

Expected values are hand-computed from the spec (blimpy's sigproc keyword table and FBH5
layout), never copied from the code's output.
"""
import math
import os
import struct

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workers import filterbank as fb
from workers.grids import FrequencyGrid, TimeGrid

F0 = 1.4e9
# 8 channels of Δu = 1e-8 (14 Hz at 1.4 GHz) centred on 0: centres ±0.5e-8 … ±3.5e-8
FREQS = FrequencyGrid(-4e-8, 1e-8, 8)
TIMES = TimeGrid(0.0, 2.0, 16)
OBS = dict(tstart_mjd=60310.25, source_name="Proxima b", ra_deg=217.42894, dec_deg=-62.67949,
           telescope_id=4)


def _data(n_t=16, n_f=8, seed=0):
    # multiples of 1/8 below 2**20 are exact in float32
    return np.random.default_rng(seed).integers(0, 2**23, size=(n_t, n_f)) / 8.0


def test_header_fields_descending_hand_computed():
    h = fb.make_header(F0, FREQS, TIMES, **OBS)
    # highest channel centre u = +3.5e-8 → 1400 MHz · (1 + 3.5e-8) = 1400.000049 MHz
    assert h["fch1"] == pytest.approx(1400.000049, abs=1e-9)
    assert h["foff"] == pytest.approx(-14e-6, rel=1e-12)  # −14 Hz in MHz
    assert (h["nchans"], h["nifs"], h["nbits"], h["data_type"]) == (8, 1, 32, 1)
    assert (h["nbeams"], h["ibeam"], h["nfpc"]) == (1, 1, 8)
    assert h["tstart"] == 60310.25 and h["tsamp"] == 2.0
    assert h["src_raj"] == pytest.approx(217.42894 / 15.0, rel=1e-15)  # hours
    assert h["src_dej"] == -62.67949  # degrees
    assert h["telescope_id"] == 4 and h["machine_id"] == 0


def test_header_fields_ascending():
    h = fb.make_header(F0, FREQS, TIMES, descending=False, **OBS)
    assert h["fch1"] == pytest.approx(1399.999951, abs=1e-9)
    assert h["foff"] == pytest.approx(+14e-6, rel=1e-12)


@pytest.mark.parametrize("name, tid", [("GBT", 6), ("Green Bank", 6), ("Parkes / Murriyang", 4),
                                       ("parkes", 4), ("Effelsberg", 8), ("ATA", 9), ("VLA", 12),
                                       ("Arecibo", 1), ("MeerKAT", 64), ("FAST", 21)])
def test_sigproc_telescope_ids(name, tid):
    assert fb.telescope_id(name) == (tid, True)


@pytest.mark.parametrize("name", ["SKA1-Mid", "ngVLA main", "", None])
def test_unknown_telescopes_are_fake(name):
    assert fb.telescope_id(name) == (0, False)


def test_fbh5_layout_checked_with_h5py(tmp_path):
    path = tmp_path / "a.h5"
    h = fb.make_header(F0, FREQS, TIMES, rawdatafile="x.zarr", **OBS)
    power = _data()
    fb.write_fbh5(path, h, fb.to_file_order(power, True), extra={"technomap_f0_hz": F0})
    with h5py.File(path, "r") as f:
        assert f.attrs["CLASS"] == "FILTERBANK" and f.attrs["VERSION"] == "1.0"
        d = f["data"]
        assert d.shape == (16, 1, 8) and d.dtype == np.float32
        assert d.compression is None
        a = d.attrs
        for k in ("fch1", "foff", "nchans", "nifs", "nbits", "tstart", "tsamp", "source_name",
                  "src_raj", "src_dej", "telescope_id", "machine_id", "data_type", "nbeams",
                  "ibeam", "nfpc", "az_start", "za_start", "rawdatafile"):
            assert k in a, k
        assert a["nchans"] == 8 and a["nifs"] == 1 and a["nbits"] == 32 and a["data_type"] == 1
        assert a["nfpc"] == 8
        assert a["foff"] < 0 and a["fch1"] == pytest.approx(1400.000049, abs=1e-9)
        # blimpy's H5Reader calls .decode('ascii') on these two
        assert a["source_name"].decode("ascii") == "Proxima b"
        assert a["rawdatafile"].decode("ascii") == "x.zarr"
        # channel 0 = fch1 = the highest frequency = the product's last channel
        np.testing.assert_array_equal(d[:, 0, 0], power[:, -1].astype(np.float32))
        assert f.attrs["technomap_f0_hz"] == F0


def test_sigproc_header_bytes_hand_built():
    got = fb.encode_sigproc_header({"nchans": 8, "fch1": 1400.5, "source_name": "abc",
                                    "src_raj": 14.5, "src_dej": -62.5, "nfpc": 8})
    kw = lambda s: struct.pack("<i", len(s)) + s.encode()  # noqa: E731
    want = (kw("HEADER_START") + kw("nchans") + struct.pack("<i", 8)
            + kw("fch1") + struct.pack("<d", 1400.5)
            + kw("source_name") + struct.pack("<i", 3) + b"abc"
            + kw("src_raj") + struct.pack("<d", 143000.0)     # 14h30m00s
            + kw("src_dej") + struct.pack("<d", -623000.0)    # −62°30′00″
            + kw("HEADER_END"))                               # nfpc: not a sigproc keyword
    assert got == want


def test_sigproc_angle_packing_hand_values():
    assert fb.pack_sigproc_angle(14.495262667) == pytest.approx(142942.9456, abs=1e-3)
    assert fb.unpack_sigproc_angle(-623000.0) == -62.5
    assert fb.unpack_sigproc_angle(143000.0) == 14.5


@settings(max_examples=60, deadline=None)
@given(st.floats(-89.999, 89.999), st.floats(0, 23.9999))
def test_sigproc_angle_round_trip(dec, ra):
    assert fb.unpack_sigproc_angle(fb.pack_sigproc_angle(dec)) == pytest.approx(dec, abs=1e-9)
    assert fb.unpack_sigproc_angle(fb.pack_sigproc_angle(ra)) == pytest.approx(ra, abs=1e-9)


def test_sigproc_header_round_trip():
    h = fb.make_header(F0, FREQS, TIMES, rawdatafile="x.zarr", **OBS)
    back, n = fb.decode_sigproc_header(fb.encode_sigproc_header(h) + b"\x00" * 8)
    assert n == len(fb.encode_sigproc_header(h))
    assert set(back) == set(h) - {"nfpc"}
    for k, v in back.items():
        if k in ("src_raj", "src_dej"):
            assert v == pytest.approx(h[k], abs=1e-9)
        else:
            assert v == h[k], k


@pytest.mark.parametrize("descending", [True, False])
@pytest.mark.parametrize("fmt", ["fbh5", "fil"])
def test_file_round_trip_exact(tmp_path, fmt, descending):
    power = _data()
    h = fb.make_header(F0, FREQS, TIMES, descending=descending, **OBS)
    block = fb.to_file_order(power, descending)
    if fmt == "fbh5":
        extra = {"technomap_f0_hz": F0, "technomap_frequency_start": FREQS.start,
                 "technomap_channel_width": FREQS.step}
        fb.write_fbh5(tmp_path / "a.h5", h, block, extra=extra)
        hh, data, ex = fb.read_fbh5(tmp_path / "a.h5")
        p, t, fr, f0 = fb.spectrogram_from_file(hh, data, extra=ex)
        assert fr == FREQS  # exact, from our own root attrs
    else:
        fb.write_fil(tmp_path / "a.fil", h, block)
        hh, data = fb.read_fil(tmp_path / "a.fil")
        p, t, fr, f0 = fb.spectrogram_from_file(hh, data, F0)
        assert fr.n == 8
        assert fr.step == pytest.approx(FREQS.step, rel=1e-9)
        assert fr.start == pytest.approx(FREQS.start, abs=1e-6 * FREQS.step)
    assert f0 == F0
    np.testing.assert_array_equal(p, power)  # exact: the test data are float32-representable
    assert t == TIMES


def test_fil_layout_is_time_major_float32(tmp_path):
    power = _data()
    h = fb.make_header(F0, FREQS, TIMES, descending=False, **OBS)
    fb.write_fil(tmp_path / "a.fil", h, fb.to_file_order(power, False))
    raw = (tmp_path / "a.fil").read_bytes()
    _, n = fb.decode_sigproc_header(raw)
    assert len(raw) - n == 16 * 8 * 4
    np.testing.assert_array_equal(np.frombuffer(raw[n:], "<f4").reshape(16, 8), power)


def test_band_centre_is_default_f0():
    h = fb.make_header(F0, FREQS, TIMES, **OBS)
    _, _, fr, f0 = fb.spectrogram_from_file(fb.check_header(h), np.zeros((16, 1, 8), np.float32))
    assert f0 == pytest.approx(F0, rel=1e-15)  # the grid is symmetric about f0
    assert fr.start == pytest.approx(-4e-8, abs=1e-15)


# --------------------------------------------------------------------------- bad input

def _h5(path, attrs, shape=(4, 1, 8), root=True, dtype=np.float32):
    with h5py.File(path, "w") as f:
        if root:
            f.attrs["CLASS"] = "FILTERBANK"
            f.attrs["VERSION"] = "1.0"
        d = f.create_dataset("data", data=np.zeros(shape, dtype))
        for k, v in attrs.items():
            d.attrs[k] = v


GOOD = {"fch1": 1400.0, "foff": -1e-5, "nchans": 8, "nifs": 1, "nbits": 32, "tsamp": 1.0,
        "tstart": 60000.0}


@pytest.mark.parametrize("change, shape, field", [
    ({"nchans": 600}, (4, 1, 8), "nchans: header says 600 but data has 8 channels"),
    ({"foff": 0.0}, (4, 1, 8), "foff"),
    ({"nifs": 2}, (4, 2, 8), "nifs"),
    ({"nbits": 8, "dtype": np.int16}, (4, 1, 8), "nbits"),  # integer data must match nbits (floats need not)
    ({"tsamp": -1.0}, (4, 1, 8), "tsamp"),
    ({"fch1": None}, (4, 1, 8), "fch1: missing"),
])
def test_bad_fbh5_headers_name_the_field(tmp_path, change, shape, field):
    change = dict(change)
    dtype = change.pop("dtype", np.float32)
    attrs = {k: v for k, v in {**GOOD, **change}.items() if v is not None}
    _h5(tmp_path / "b.h5", attrs, shape, dtype=dtype)
    with pytest.raises(ValueError, match=field):
        fb.read_fbh5(tmp_path / "b.h5")


def test_fbh5_without_class_is_refused(tmp_path):
    _h5(tmp_path / "b.h5", GOOD, root=False)
    with pytest.raises(ValueError, match="CLASS"):
        fb.read_fbh5(tmp_path / "b.h5")


def test_truncated_fbh5_is_refused(tmp_path):
    h = fb.make_header(F0, FREQS, TimeGrid(0, 1.0, 4096), **OBS)
    fb.write_fbh5(tmp_path / "a.h5", h, np.ones((4096, 1, 8), np.float32))
    raw = (tmp_path / "a.h5").read_bytes()
    (tmp_path / "t.h5").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="truncated"):
        fb.read_fbh5(tmp_path / "t.h5")


def _fil_bytes(header, nvalues):
    return fb.encode_sigproc_header(header) + np.arange(nvalues, dtype="<f4").tobytes()


def test_truncated_fil_is_refused(tmp_path):
    (tmp_path / "t.fil").write_bytes(_fil_bytes(GOOD, 4 * 8 - 3))  # 3 samples short
    with pytest.raises(ValueError, match="not a whole number of spectra"):
        fb.read_fil(tmp_path / "t.fil")
    (tmp_path / "n.fil").write_bytes(_fil_bytes({**GOOD, "nsamples": 5}, 4 * 8))
    with pytest.raises(ValueError, match="nsamples: header says 5 but the file holds 4"):
        fb.read_fil(tmp_path / "n.fil")
    head = fb.encode_sigproc_header(GOOD)
    (tmp_path / "h.fil").write_bytes(head[: len(head) - 5])
    with pytest.raises(ValueError, match="truncated"):
        fb.read_fil(tmp_path / "h.fil")


@pytest.mark.parametrize("change, field", [({"nbits": 8}, "nbits"), ({"foff": 0.0}, "foff"),
                                           ({"nifs": 2}, "nifs")])
def test_bad_fil_headers_name_the_field(tmp_path, change, field):
    (tmp_path / "b.fil").write_bytes(_fil_bytes({**GOOD, **change}, 64))
    with pytest.raises(ValueError, match=field):
        fb.read_fil(tmp_path / "b.fil")


def test_fil_missing_field_and_unknown_keyword(tmp_path):
    h = {k: v for k, v in GOOD.items() if k != "tsamp"}
    (tmp_path / "m.fil").write_bytes(_fil_bytes(h, 32))
    with pytest.raises(ValueError, match="tsamp: missing"):
        fb.read_fil(tmp_path / "m.fil")
    kw = lambda s: struct.pack("<i", len(s)) + s.encode()  # noqa: E731
    raw = kw("HEADER_START") + kw("mystery") + struct.pack("<i", 1) + kw("HEADER_END")
    (tmp_path / "u.fil").write_bytes(raw)
    with pytest.raises(ValueError, match="unknown sigproc keyword 'mystery'"):
        fb.read_fil(tmp_path / "u.fil")
    (tmp_path / "x.fil").write_bytes(b"\x00" * 100)
    with pytest.raises(ValueError, match="not a sigproc"):
        fb.read_fil(tmp_path / "x.fil")


def test_write_checks_header_against_data(tmp_path):
    h = fb.make_header(F0, FREQS, TIMES, **OBS)
    with pytest.raises(ValueError, match="nchans: header says 8 but data has 7"):
        fb.write_fbh5(tmp_path / "a.h5", h, np.zeros((16, 1, 7), np.float32))
    assert not os.listdir(tmp_path)  # nothing half-written


def test_bitshuffle_needs_hdf5plugin(tmp_path):
    h = fb.make_header(F0, FREQS, TIMES, **OBS)
    block = fb.to_file_order(_data(), True)
    try:
        import hdf5plugin  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match="pip install hdf5plugin"):
            fb.write_fbh5(tmp_path / "a.h5", h, block, compression="bitshuffle")
        assert not os.listdir(tmp_path)
    else:
        fb.write_fbh5(tmp_path / "a.h5", h, block, compression="bitshuffle")
        _, data, _ = fb.read_fbh5(tmp_path / "a.h5")
        np.testing.assert_array_equal(data, block)


def test_split_bounds_power_of_two():
    assert fb.split_bounds(100, 32) == [(0, 32), (32, 64), (64, 96)]
    assert fb.power_of_two_floor(8.9) == 8 and fb.power_of_two_floor(1) == 1
    assert fb.power_of_two_floor(1024) == 1024
    with pytest.raises(ValueError, match="power of two"):
        fb.split_bounds(100, 30)
    with pytest.raises(ValueError, match="exceeds"):
        fb.split_bounds(10, 16)


def test_make_header_refuses_placeholders():
    with pytest.raises(ValueError, match="tstart"):
        fb.make_header(F0, FREQS, TIMES, **{**OBS, "tstart_mjd": float("nan")})
    with pytest.raises(ValueError, match="dec"):
        fb.make_header(F0, FREQS, TIMES, **{**OBS, "dec_deg": 95.0})


@pytest.mark.parametrize("fmt", ["h5", "fil"])
def test_blimpy_reads_our_files(tmp_path, fmt):
    """Outside reference: Breakthrough Listen's own reader (blimpy, in the dev extra). Skipped
    without it, except under TECHNOMAP_REQUIRE_BLIMPY (set by .ci/run), where it fails."""
    if os.environ.get("TECHNOMAP_REQUIRE_BLIMPY"):
        import blimpy  # CI: a missing outside reader is a failure, not a skip
    else:
        blimpy = pytest.importorskip("blimpy")
    power = _data()
    h = fb.make_header(F0, FREQS, TIMES, **OBS)
    block = fb.to_file_order(power, True)
    path = tmp_path / f"a.{fmt}"
    (fb.write_fbh5 if fmt == "h5" else fb.write_fil)(path, h, block)
    wf = blimpy.Waterfall(str(path))
    assert wf.header["nchans"] == 8
    assert wf.header["foff"] == pytest.approx(-14e-6)
    assert wf.header["fch1"] == pytest.approx(1400.000049, abs=1e-9)
    assert math.isclose(float(wf.header["tstart"]), 60310.25)
    np.testing.assert_array_equal(np.asarray(wf.data).reshape(16, 8), block[:, 0, :])
