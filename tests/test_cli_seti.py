"""`technomap export`, `import` and `truth` through click's CliRunner."""
import csv
import math
import os

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mission.cli import main
from workers.emission import HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.products import open_product, spectrogram_dataset, write_product

F0 = 1.42e9
OBS = {"obs_start_mjd": 60310.25, "source_name": "Proxima b", "ra_deg": 217.42894,
       "dec_deg": -62.67949, "telescope": "Parkes / Murriyang", "f0_hz": F0}


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def make_product(path, extra=OBS, n_t=100, n_f=64, t0=0.0):
    planet = Planet()
    times = TimeGrid(t0, 60.0, n_t)
    freqs = FrequencyGrid.symmetric(2e-6, n_f)
    power = np.random.default_rng(1).integers(0, 2**20, (n_t, n_f)) / 4.0  # exact in float32
    ds = spectrogram_dataset(power, times, freqs, planet=planet, model=HorizonBeam(), extra=extra)
    write_product(ds, path)
    return power, times, freqs


@pytest.mark.parametrize("order", ["descending", "ascending"])
def test_fbh5_round_trip_exact_and_header(tmp_path, order):
    power, times, freqs = make_product(tmp_path / "p.zarr", t0=300.0)
    r = run("export", tmp_path / "p.zarr", "--out", tmp_path / "p.h5", "--order", order, "--baseline", "none")
    assert r.exit_code == 0, r.output
    with h5py.File(tmp_path / "p.h5", "r") as f:
        assert f.attrs["CLASS"] == "FILTERBANK" and f.attrs["VERSION"] == "1.0"
        d = f["data"]
        assert d.shape == (100, 1, 64) and d.dtype == np.float32
        a = d.attrs
        df_mhz = F0 * freqs.step / 1e6
        assert a["foff"] == pytest.approx(-df_mhz if order == "descending" else df_mhz, rel=1e-12)
        top = F0 * (1 + freqs.centers[-1]) / 1e6
        bottom = F0 * (1 + freqs.centers[0]) / 1e6
        assert a["fch1"] == pytest.approx(top if order == "descending" else bottom, abs=1e-9)
        assert a["tstart"] == 60310.25 and a["tsamp"] == 60.0
        assert a["src_raj"] == pytest.approx(217.42894 / 15) and a["src_dej"] == -62.67949
        assert a["source_name"] == b"Proxima b" and a["rawdatafile"] == b"p.zarr"
        assert a["telescope_id"] == 4 and a["machine_id"] == 0 and a["data_type"] == 1
        assert a["nfpc"] == 64 and a["nbits"] == 32 and a["nifs"] == 1 and a["nchans"] == 64
        assert 0.0 <= a["za_start"] <= 180.0 and 0.0 <= a["az_start"] < 360.0
    r = run("import", tmp_path / "p.h5", "--out", tmp_path / "back.zarr")
    assert r.exit_code == 0, r.output
    back = open_product(tmp_path / "back.zarr")
    np.testing.assert_array_equal(back["power"].values, power)
    np.testing.assert_array_equal(back["frequency"].values, freqs.centers)
    np.testing.assert_array_equal(back["time"].values, times.centers)
    assert back.attrs["f0_hz"] == F0 and back.attrs["model"] == "observed"
    assert back.attrs["source_name"] == "Proxima b" and back.attrs["telescope"] == "Parkes"
    assert back.attrs["ra_deg"] == pytest.approx(217.42894, rel=1e-12)


@pytest.mark.parametrize("order", ["descending", "ascending"])
def test_fil_round_trip_exact(tmp_path, order):
    power, times, freqs = make_product(tmp_path / "p.zarr")
    r = run("export", tmp_path / "p.zarr", "--out", tmp_path / "p.fil", "--order", order, "--baseline", "none")
    assert r.exit_code == 0, r.output
    from workers.filterbank import SIGPROC_KEYWORDS, decode_sigproc_header

    hdr, _ = decode_sigproc_header((tmp_path / "p.fil").read_bytes())
    assert set(hdr) <= set(SIGPROC_KEYWORDS) and "nfpc" not in hdr  # standard keywords only
    assert (hdr["foff"] < 0) == (order == "descending") and hdr["nbits"] == 32
    r = run("import", tmp_path / "p.fil", "--out", tmp_path / "back.zarr", "--f0", "1.42GHz",
            "--rotation-period", "24.84h", "--phase-origin", "60310.25 MJD")
    assert r.exit_code == 0, r.output
    back = open_product(tmp_path / "back.zarr")
    np.testing.assert_array_equal(back["power"].values, power)
    np.testing.assert_allclose(back["frequency"].values, freqs.centers, rtol=0, atol=1e-6 * freqs.step)
    np.testing.assert_allclose(back["time"].values, times.centers, rtol=0, atol=1e-3)  # MJD double: ~µs
    assert back.attrs["rotation_period_s"] == pytest.approx(24.84 * 3600)
    assert back.attrs["dec_deg"] == pytest.approx(-62.67949, abs=1e-9)


def test_import_defaults_to_band_centre_with_a_note(tmp_path):
    make_product(tmp_path / "p.zarr")
    run("export", tmp_path / "p.zarr", "--out", tmp_path / "p.fil")
    r = run("import", tmp_path / "p.fil", "--out", tmp_path / "b.zarr")
    assert r.exit_code == 0 and "band centre" in r.output
    back = open_product(tmp_path / "b.zarr")
    assert back.attrs["f0_hz"] == pytest.approx(F0, rel=1e-15)  # the band is symmetric about f0


@pytest.mark.parametrize("drop, option", [("obs_start_mjd", "--tstart"), ("source_name", "--source-name"),
                                          ("ra_deg", "--ra"), ("dec_deg", "--dec"), ("f0_hz", "--f0")])
def test_missing_observation_values_are_required(tmp_path, drop, option):
    make_product(tmp_path / "p.zarr", extra={k: v for k, v in OBS.items() if k != drop})
    r = run("export", tmp_path / "p.zarr", "--out", tmp_path / "p.h5")
    assert r.exit_code == 2 and option in r.output and "Traceback" not in r.output
    assert not (tmp_path / "p.h5").exists()
    value = {"--tstart": "60310.25 MJD", "--source-name": "X", "--ra": "10deg", "--dec": "-5deg", "--f0": "1.42GHz"}[option]
    r = run("export", tmp_path / "p.zarr", "--out", tmp_path / "p.h5", option, value)
    assert r.exit_code == 0, r.output


def test_unknown_telescope_gets_id_zero_with_note(tmp_path):
    make_product(tmp_path / "p.zarr", extra={**OBS, "telescope": "SKA1-Mid"})
    r = run("export", tmp_path / "p.zarr", "--out", tmp_path / "p.h5")
    assert r.exit_code == 0 and "telescope_id = 0" in r.output
    with h5py.File(tmp_path / "p.h5", "r") as f:
        assert f["data"].attrs["telescope_id"] == 0


def test_split_into_power_of_two_files(tmp_path):
    make_product(tmp_path / "p.zarr", n_t=100)
    r = run("export", tmp_path / "p.zarr", "--out", tmp_path / "s.h5", "--split-seconds", "2000s")
    assert r.exit_code == 0, r.output
    # 2000 s / 60 s = 33.3 spectra → 32 per file, 3 files, 4 spectra left over
    names = sorted(n for n in os.listdir(tmp_path) if n.endswith(".h5"))
    assert names == ["s_0000.h5", "s_0001.h5", "s_0002.h5"]
    assert "4 spectra" in r.output
    with h5py.File(tmp_path / "s_0001.h5", "r") as f:
        assert f["data"].shape == (32, 1, 64)
        assert f["data"].attrs["tstart"] == pytest.approx(60310.25 + 32 * 60 / 86400, abs=1e-12)
    r = run("export", tmp_path / "p.zarr", "--out", tmp_path / "s.fil", "--split", "30")
    assert r.exit_code == 1 and "power of two" in r.output


def test_bitshuffle_without_plugin_is_a_clear_error(tmp_path, monkeypatch):
    """hdf5plugin is a dependency, but an install can still lack it: the export names the fix.

    ``sys.modules["hdf5plugin"] = None`` makes ``import hdf5plugin`` raise ImportError, as on
    an install without it; with the plugin the same export writes a bitshuffle file.
    """
    import sys

    make_product(tmp_path / "p.zarr")
    monkeypatch.setitem(sys.modules, "hdf5plugin", None)
    r = run("export", tmp_path / "p.zarr", "--out", tmp_path / "p.h5", "--compression", "bitshuffle")
    assert r.exit_code == 1 and "pip install hdf5plugin" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "p.h5").exists()
    monkeypatch.undo()
    r = run("export", tmp_path / "p.zarr", "--out", tmp_path / "p.h5", "--compression", "bitshuffle")
    assert r.exit_code == 0, r.output
    with h5py.File(tmp_path / "p.h5", "r") as f:
        plist = f["data"].id.get_create_plist()
        assert 32008 in [plist.get_filter(i)[0] for i in range(plist.get_nfilters())]  # bitshuffle's filter id


def test_bad_files_are_refused_without_output(tmp_path):
    make_product(tmp_path / "p.zarr")
    run("export", tmp_path / "p.zarr", "--out", tmp_path / "p.fil")
    raw = (tmp_path / "p.fil").read_bytes()
    (tmp_path / "t.fil").write_bytes(raw[:-10])
    r = run("import", tmp_path / "t.fil", "--out", tmp_path / "t.zarr")
    assert r.exit_code == 1 and "truncated" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "t.zarr").exists()
    with h5py.File(tmp_path / "bad.h5", "w") as f:
        f.attrs["CLASS"] = "FILTERBANK"
        f.attrs["VERSION"] = "1.0"
        d = f.create_dataset("data", data=np.zeros((4, 1, 512), np.float32))
        d.attrs.update({"fch1": 1400.0, "foff": -1e-5, "nchans": 600, "nifs": 1, "nbits": 32, "tsamp": 1.0})
    r = run("import", tmp_path / "bad.h5", "--out", tmp_path / "b.zarr")
    assert r.exit_code == 1
    assert "nchans: header says 600 but data has 512 channels" in r.output


def test_truth_csv_closed_form(tmp_path):
    """An equatorial source at tilt 0: two crossings per turn, each γ/Ω long, ±RΩ/c."""
    src = tmp_path / "src.csv"
    src.write_text("lat,lon,power\n0,30,5\n60,-100,2\n")
    r = run("simulate", "--out", tmp_path / "s.zarr", "--sources", src, "--times", "200",
            "--channels", "100", "--f0", "1.42GHz")
    assert r.exit_code == 0, r.output
    r = run("truth", tmp_path / "s.zarr", "--out", tmp_path / "t.csv")
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader(open(tmp_path / "t.csv")))
    eq = [row for row in rows if float(row["lat_deg"]) == 0.0]
    assert sorted(row["crossing"] for row in eq) == ["rising", "setting"]
    gamma, omega = math.radians(2.9), 2 * math.pi / (23.9344696 * 3600)  # simulate --period default
    b = 6_371_000.0 * omega / 299_792_458.0
    for row in eq:
        assert float(row["t_end_s"]) - float(row["t_start_s"]) == pytest.approx(gamma / omega, rel=1e-9)
        assert float(row["power"]) == 5.0
        assert row["in_band"] == "True"
    rise = next(row for row in eq if row["crossing"] == "rising")
    assert float(rise["u_start"]) == pytest.approx(b, rel=1e-9)          # rises blueshifted
    assert float(rise["df_max_hz"]) == pytest.approx(1.42e9 * b, rel=1e-9)
    assert float(rise["drift_rate_hz_per_s"]) == pytest.approx(
        1.42e9 * b * (math.cos(gamma) - 1) * omega / gamma, rel=1e-9)
    assert {round(float(row["lat_deg"]), 9) for row in rows} == {0.0, 60.0}


def test_truth_needs_a_truth_group(tmp_path):
    make_product(tmp_path / "p.zarr")
    r = run("truth", tmp_path / "p.zarr", "--out", tmp_path / "t.csv")
    assert r.exit_code == 2 and "truth" in r.output and not (tmp_path / "t.csv").exists()


def test_import_foreign_fbh5_hand_computed(tmp_path):
    """A file we did not write: 4 channels of -1 Hz from 1000.000002 MHz, no technomap attrs."""
    with h5py.File(tmp_path / "x.h5", "w") as f:
        f.attrs["CLASS"] = "FILTERBANK"
        f.attrs["VERSION"] = "1.0"
        data = np.arange(12, dtype=np.float32).reshape(3, 1, 4)
        d = f.create_dataset("data", data=data)
        d.attrs.update({"fch1": 1000.000002, "foff": -1e-6, "nchans": 4, "nifs": 1, "nbits": 32,
                        "tsamp": 10.0, "tstart": 60000.0, "source_name": np.bytes_(b"Voyager1"),
                        "telescope_id": 6, "src_raj": 17.0, "src_dej": 12.0})
    r = run("import", tmp_path / "x.h5", "--out", tmp_path / "x.zarr", "--f0", "1GHz")
    assert r.exit_code == 0, r.output
    ds = open_product(tmp_path / "x.zarr")
    # channels (ascending) at 999.999999, 1000.000000, 1000.000001, 1000.000002 MHz
    np.testing.assert_allclose(ds["frequency"].values, [-1e-9, 0.0, 1e-9, 2e-9], rtol=0, atol=1e-18)
    np.testing.assert_array_equal(ds["power"].values, data[:, 0, ::-1])
    np.testing.assert_array_equal(ds["time"].values, [5.0, 15.0, 25.0])
    assert ds.attrs["telescope"] == "GBT" and ds.attrs["source_name"] == "Voyager1"
    assert ds.attrs["ra_deg"] == 255.0 and ds.attrs["obs_start_mjd"] == 60000.0
