"""SETI files that the SETI tools use well (issue 17).

References outside our code: astropy AltAz for the pointing, h5py + hdf5plugin as an
independent HDF5/bitshuffle reader, the radiometer equation in closed form for the
baseline, numpy's log10 for what SETI plotting tools draw, the target catalogue for RA/Dec.
"""
import math
import os

import astropy.units as u
import h5py
import numpy as np
import pytest
from astropy.coordinates import AltAz, EarthLocation, SkyCoord
from astropy.time import Time
from click.testing import CliRunner

from mission.catalogs import get_target, get_telescope
from mission.cli import main
from workers.products import open_product

SMALL = ["--times", "96", "--channels", "48", "--min-population", "2000000", "--f0", "1.42GHz"]
OBS = ["--tstart", "60310.25 MJD", "--source-name", "Proxima b", "--ra", "217.42894deg", "--dec", "-62.67949deg"]


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    path = tmp_path_factory.mktemp("seti") / "n.zarr"
    r = run("simulate", "--out", path, "--snr", "8", "--seed", "3", *SMALL)
    assert r.exit_code == 0, r.output
    return path


def test_split_exports_carry_each_files_own_pointing(noisy, tmp_path):
    r = run("export", noisy, "--out", tmp_path / "s.h5", *OBS, "--telescope", "Parkes", "--split", "16")
    assert r.exit_code == 0, r.output
    files = sorted(p for p in os.listdir(tmp_path) if p.startswith("s_"))
    assert len(files) == 6
    site = get_telescope("Parkes")
    loc = EarthLocation.from_geodetic(site.lon, site.lat, site.height)
    src = SkyCoord(217.42894 * u.deg, -62.67949 * u.deg, frame="icrs")
    azs = []
    for name in files:
        with h5py.File(tmp_path / name) as fh:
            a = fh["data"].attrs
            aa = src.transform_to(AltAz(obstime=Time(float(a["tstart"]), format="mjd", scale="utc"), location=loc))
            assert float(a["az_start"]) == pytest.approx(aa.az.to_value(u.deg), abs=1e-6)
            assert float(a["za_start"]) == pytest.approx(90 - aa.alt.to_value(u.deg), abs=1e-6)
            azs.append(float(a["az_start"]))
    assert max(abs(((z - azs[0] + 180) % 360) - 180) for z in azs) > 5.0  # the pointing moves over ~6 h


def test_setigen_default_float64_h5_imports_with_a_note(tmp_path):
    """setigen's default .h5: float64 data under nbits = 32 (blimpy reads it as stored)."""
    data = np.random.default_rng(0).normal(10.0, 1.0, (16, 1, 32))  # float64
    with h5py.File(tmp_path / "sg.h5", "w") as f:
        f.attrs["CLASS"], f.attrs["VERSION"] = "FILTERBANK", "1.0"
        d = f.create_dataset("data", data=data)
        for k, v in {"fch1": 6095.214842353016, "foff": -2.7939677238464355e-06, "nchans": 32, "nifs": 1,
                     "nbits": 32, "tstart": 56789.0, "tsamp": 18.253611008, "source_name": b"synthetic",
                     "src_raj": 1.0, "src_dej": 2.0, "telescope_id": 6, "machine_id": 10, "data_type": 1}.items():
            d.attrs[k] = v
    r = run("import", tmp_path / "sg.h5", "--out", tmp_path / "sg.zarr")
    assert r.exit_code == 0, r.output
    assert "nbits: header says 32 but data are float64" in r.output and "as stored" in r.output
    back = open_product(tmp_path / "sg.zarr")
    np.testing.assert_array_equal(back["power"].values, data[:, 0, ::-1])  # foff < 0 → ascending
    with h5py.File(tmp_path / "int.h5", "w") as f:  # integers must still match nbits
        f.attrs["CLASS"], f.attrs["VERSION"] = "FILTERBANK", "1.0"
        d = f.create_dataset("data", data=np.zeros((4, 1, 8), np.int16))
        for k, v in {"fch1": 1400.0, "foff": -1e-5, "nchans": 8, "nifs": 1, "nbits": 8, "tsamp": 1.0}.items():
            d.attrs[k] = v
    r = run("import", tmp_path / "int.h5", "--out", tmp_path / "int.zarr")
    assert r.exit_code != 0 and "nbits" in r.output and not (tmp_path / "int.zarr").exists()


def test_hdf5plugin_and_h5netcdf_are_dependencies():
    import tomllib

    with open(os.path.join(os.path.dirname(__file__), "..", "pyproject.toml"), "rb") as fh:
        deps = tomllib.load(fh)["project"]["dependencies"]
    names = {d.split(">")[0].split("=")[0].split("[")[0].strip().lower() for d in deps}
    assert {"hdf5plugin", "h5netcdf"} <= names


def test_bitshuffle_round_trip(noisy, tmp_path):
    import hdf5plugin  # noqa: F401 - registers the filter for the independent h5py read below

    r = run("export", noisy, "--out", tmp_path / "b.h5", *OBS, "--telescope", "GBT", "--compression", "bitshuffle",
            "--baseline", "none")
    assert r.exit_code == 0, r.output
    power = open_product(noisy)["power"].values
    with h5py.File(tmp_path / "b.h5") as fh:
        assert "32008" in fh["data"]._filters  # the bitshuffle filter id (hdf5plugin.BSHUF_ID)
        np.testing.assert_array_equal(fh["data"][()][:, 0, ::-1], power.astype(np.float32))
    r = run("import", tmp_path / "b.h5", "--out", tmp_path / "b.zarr")
    assert r.exit_code == 0, r.output
    np.testing.assert_array_equal(open_product(tmp_path / "b.zarr")["power"].values, power.astype(np.float32))


def test_default_baseline_is_the_radiometer_level_and_log_plots_work(noisy, tmp_path):
    r = run("export", noisy, "--out", tmp_path / "r.h5", *OBS, "--telescope", "GBT")
    assert r.exit_code == 0, r.output
    ds = open_product(noisy)
    power, sigma = ds["power"].values, float(ds.attrs["noise_sigma"])
    assert np.mean(power <= 0) > 0.2  # the product itself is zero-mean noise about the signal
    with h5py.File(tmp_path / "r.h5") as fh:
        data = fh["data"][:, 0, :].astype(float)
        a = fh["data"].attrs
        dnu, dt = abs(float(a["foff"])) * 1e6, float(a["tsamp"])
        base = float(fh.attrs["technomap_baseline"])
    assert base == pytest.approx(sigma * math.sqrt(1 * dnu * dt), rel=1e-9)  # S_sys = σ √(n_pol Δν Δt)
    assert np.all(data > 0) and np.all(np.isfinite(10 * np.log10(data)))  # what plot_waterfall draws
    np.testing.assert_allclose(data[:, ::-1] - base, power, rtol=0, atol=base * 1e-6)
    r = run("import", tmp_path / "r.h5", "--out", tmp_path / "r.zarr")
    assert r.exit_code == 0 and "subtracting the export baseline" in r.output
    np.testing.assert_allclose(open_product(tmp_path / "r.zarr")["power"].values, power, atol=base * 1e-6)


def test_readme_product_records_an_observation_and_exports(tmp_path):
    s = tmp_path / "s.zarr"
    r = run("simulate", "--out", s, "--times", "64", "--channels", "32", "--min-population", "2000000",
            "--target", "Proxima Cen b", "--start", "2027-01-15T00:00:00")
    assert r.exit_code == 0, r.output
    r = run("export", s, "--file-format", "fbh5", "--f0", "1.42GHz", "--telescope", "Parkes", "--out", tmp_path / "s.h5")
    assert r.exit_code == 0, r.output
    t = get_target("Proxima Cen b")
    with h5py.File(tmp_path / "s.h5") as fh:
        a, data = fh["data"].attrs, fh["data"][()]
        assert float(a["tstart"]) == pytest.approx(Time("2027-01-15T00:00:00", scale="utc").mjd, abs=1e-9)
        assert float(a["src_raj"]) == pytest.approx(t.ra.to_value(u.hourangle), rel=1e-12)
        assert float(a["src_dej"]) == pytest.approx(t.dec.to_value(u.deg), rel=1e-12)
        assert a["source_name"] == b"Proxima Cen b" and int(a["telescope_id"]) == 4
    assert np.all(data > 0)  # noise-free product: the 'floor' baseline keeps log plots finite


def test_every_missing_field_in_one_error(tmp_path):
    s = tmp_path / "s.zarr"
    assert run("simulate", "--out", s, "--times", "32", "--channels", "16", "--min-population", "2000000").exit_code == 0
    r = run("export", s, "--f0", "1.42GHz", "--out", tmp_path / "x.h5")
    assert r.exit_code == 2 and "Traceback" not in r.output
    line = r.output.strip().splitlines()[-1]
    for opt in ("--tstart", "--source-name", "--ra", "--dec", "--telescope"):
        assert opt in line, line
    assert not (tmp_path / "x.h5").exists()


def test_telescope_id_zero_only_when_asked_for(noisy, tmp_path):
    r = run("export", noisy, "--out", tmp_path / "f.h5", *OBS)
    assert r.exit_code == 2 and "telescope_id" in r.output  # no silent placeholder
    r = run("export", noisy, "--out", tmp_path / "f.h5", *OBS, "--telescope", "fake")
    assert r.exit_code == 0 and "telescope_id = 0" in r.output
    with h5py.File(tmp_path / "f.h5") as fh:
        assert int(fh["data"].attrs["telescope_id"]) == 0


def test_split_seconds_says_before_writing_that_spectra_are_dropped(noisy, tmp_path):
    # 96 spectra of 897.5 s (one sidereal day); 25 h = 100 spectra → 64 per file: 1 file, 32 dropped
    r = run("export", noisy, "--out", tmp_path / "d.h5", *OBS, "--telescope", "GBT", "--split-seconds", "25h")
    assert r.exit_code == 0, r.output
    out = r.output
    assert "not exported" in out and out.index("not exported") < out.index("wrote ")
