"""`technomap simulate` end to end, and its bad-input errors."""
import os

import numpy as np
import pytest
from click.testing import CliRunner

from mission.cli import main
from workers.products import open_product

SMALL = ["--times", "120", "--channels", "60"]


def run(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def test_simulate_writes_product_and_plot(tmp_path):
    out, png = tmp_path / "s.zarr", tmp_path / "s.png"
    r = run("simulate", "--out", str(out), "--plot", str(png), *SMALL)
    assert r.exit_code == 0, r.output
    assert str(out) in r.output
    ds = open_product(out)
    assert ds.power.shape == (120, 60)
    assert ds.attrs["catalog_n_sources"] > 5000
    assert ds.attrs["model"] == "horizon" and ds.attrs["beam_width_deg"] == pytest.approx(2.9)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_snr_noise_is_seeded(tmp_path):
    a, b = tmp_path / "a.zarr", tmp_path / "b.zarr"
    for p in (a, b):
        assert run("simulate", "--out", str(p), "--snr", "5", "--seed", "7", *SMALL).exit_code == 0
    da, db = open_product(a), open_product(b)
    np.testing.assert_array_equal(da.power.values, db.power.values)
    assert da.attrs["noise_convention"] == "brightest_pixel"
    assert da.attrs["noise_sigma"] == pytest.approx(float(da.signal.max()) / 5)


def test_simulate_ylm_and_csv_sources(tmp_path):
    csv = tmp_path / "tx.csv"
    csv.write_text("lat,lon,power\n0,-90,1\n45,10,2\n")
    assert run("simulate", "--out", str(tmp_path / "c.zarr"), "--sources", str(csv), *SMALL).exit_code == 0
    assert open_product(tmp_path / "c.zarr").attrs["catalog_n_sources"] == 2
    assert run("simulate", "--out", str(tmp_path / "y.zarr"), "--sources", "ylm:2,1,re", *SMALL).exit_code == 0


@pytest.mark.parametrize("args,needle", [
    (["--tilt", "200deg"], "--tilt"), (["--tilt", "20"], "--tilt"),
    (["--line-width", "-1"], "--line-width"),
    (["--beam-width", "-2deg"], "--beam-width"),
    (["--channels", "1"], "--channels"),
    (["--radius", "5 s"], "--radius"),
    (["--sources", "ylm:2,5"], "sources"),
    (["--snr", "5", "--distance", "10lyr"], "noise"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, needle):
    out = tmp_path / "bad.zarr"
    r = CliRunner().invoke(main, ["simulate", "--out", str(out), *SMALL, *args])
    assert r.exit_code != 0
    assert "Traceback" not in r.output
    assert needle in r.output
    assert not out.exists() and os.listdir(tmp_path) == []


@pytest.mark.parametrize("content,needle", [("lat,lon\n1,2\n", "power"), ("lat,lon,power\nnan,2,1\n", "NaN"),
                                            ("lat,lon,power\n95,2,1\n", "lat")])
def test_bad_csv(tmp_path, content, needle):
    csv = tmp_path / "tx.csv"
    csv.write_text(content)
    r = CliRunner().invoke(main, ["simulate", "--out", str(tmp_path / "x.zarr"), "--sources", str(csv), *SMALL])
    assert r.exit_code != 0 and needle in r.output and "Traceback" not in r.output
    assert not (tmp_path / "x.zarr").exists()


def test_help_states_units():
    r = run("simulate", "--help")
    for unit in ("angle units", "fractional", "Hz"):
        assert unit in r.output


def test_link_budget_noise_matches_the_radiometer_equation(tmp_path):
    """σ per pixel = SEFD √(Δν/Δt) 4π d² / (EIRP per person), written out here (paper Eq. 17)."""
    out = tmp_path / "lb.zarr"
    r = run("simulate", "--out", str(out), "--telescope", "SKA1-Mid", "--distance", "10lyr",
            "--eirp-per-person", "1W", "--f0", "1GHz", "--seed", "3", *SMALL)
    assert r.exit_code == 0, r.output
    ds = open_product(out)
    dnu = 1e9 * 4e-6 / 60  # f0 × channel width (±2e-6 over 60 channels)
    dt = 86164.0905 / 120
    d = 10 * 9.4607304725808e15
    sigma = 1.7e-26 * np.sqrt(dnu / dt) * 4 * np.pi * d**2 / 1.0
    assert ds.attrs["noise_convention"] == "link_budget"
    assert ds.attrs["noise_sigma"] == pytest.approx(sigma, rel=1e-9)
    assert ds.attrs["noise_eirp_per_unit_w"] == 1.0 and ds.attrs["noise_telescope"] == "SKA1-Mid"
    resid = (ds.power - ds.signal).values
    assert resid.std() == pytest.approx(sigma, rel=0.02)  # 7,200 pixels: 1.7% standard error ×1.2


def test_chi2_noise_has_the_requested_sigma(tmp_path):
    out = tmp_path / "chi.zarr"
    r = run("simulate", "--out", str(out), "--sefd", "1.7Jy", "--distance", "10lyr", "--eirp-total", "1e12W",
            "--f0", "1GHz", "--noise", "chi2", *SMALL)
    assert r.exit_code == 0, r.output
    ds = open_product(out)
    resid = (ds.power - ds.signal).values
    assert ds.attrs["noise_kind"] == "chi2"
    assert resid.std() == pytest.approx(ds.attrs["noise_sigma"], rel=0.03)
    assert abs(resid.mean()) < 4 * ds.attrs["noise_sigma"] / np.sqrt(resid.size)
