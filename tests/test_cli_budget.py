"""`technomap budget`, `telescopes`, `targets` through click's CliRunner."""
import json
import math

import pytest
from click.testing import CliRunner

from mission.cli import main

LY = 9.4607304725808e15  # m, IAU light-year


def run(*args):
    return CliRunner().invoke(main, list(args))


def test_d_max_paper_example():
    r = run("budget", "--eirp", "1e10W", "--telescope", "SKA1-Mid", "--snr", "10", "--dt", "300s", "--dnu", "10Hz")
    assert r.exit_code == 0, r.output
    assert "d_max = 16.92 lyr" in r.output  # sqrt(1e10/(4 pi 10 1.7e-26) sqrt(30)) m = 16.92 ly


def test_json_d_max_units():
    r = run("budget", "--eirp", "10GW", "--sefd", "1700mJy", "--dt", "5min", "--dnu", "0.01kHz", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    d = math.sqrt(1e10 / (4 * math.pi * 10 * 1.7e-26) * math.sqrt(30))
    assert out["mode"] == "max_distance" and out["inputs"]["dt_s"] == 300 and out["inputs"]["sefd_jy"] == 1.7
    assert out["result"]["d_max_m"] == pytest.approx(d, rel=1e-9)
    assert out["result"]["d_max_lyr"] == pytest.approx(d / LY, rel=1e-9)


def test_min_eirp_from_distance_in_pc_and_lyr():
    a = json.loads(run("budget", "--distance", "10lyr", "--sefd", "1.7Jy", "--snr", "5", "--dt", "72s", "--json").output)
    b = json.loads(run("budget", "--distance", f"{10 * LY / 3.0856775814913673e16}pc", "--sefd", "1.7Jy",
                       "--snr", "5", "--dt", "72s", "--json").output)
    expected = 4 * math.pi * (10 * LY) ** 2 * 5 * 1.7e-26 * math.sqrt(10 / 72)
    assert a["result"]["eirp_min_w"] == pytest.approx(expected, rel=1e-9)
    assert b["result"]["eirp_min_w"] == pytest.approx(expected, rel=1e-9)


def test_snr_from_both():
    r = run("budget", "--eirp", "1e10W", "--distance", "1lyr", "--sefd", "1.7Jy", "--json")
    out = json.loads(r.output)
    expected = 1e10 / (4 * math.pi * LY**2 * 1.7e-26) * math.sqrt(300 / 10)
    assert out["result"]["snr"] == pytest.approx(expected, rel=1e-9)


def test_enriquez_convention():
    p = json.loads(run("budget", "--eirp", "1e10W", "--sefd", "1.7Jy", "--json").output)
    e = json.loads(run("budget", "--eirp", "1e10W", "--sefd", "1.7Jy", "--convention", "enriquez2017",
                       "--npol", "2", "--json").output)
    assert e["n_pol"] == 2 and e["convention"] == "enriquez2017"
    assert e["result"]["d_max_m"] / p["result"]["d_max_m"] == pytest.approx(2**0.25)
    r = run("budget", "--eirp", "1e10W", "--npol", "2")
    assert r.exit_code == 2 and "--npol" in r.output


@pytest.mark.parametrize("args, option", [
    (["--dt", "10Hz"], "--dt"), (["--dt", "300"], "--dt"), (["--dnu", "0Hz"], "--dnu"),
    (["--sefd", "-1Jy"], "--sefd"), (["--sefd", "nanJy"], "--sefd"), (["--snr", "nan"], "--snr"),
    (["--snr", "0"], "--snr"), (["--eirp", "1e10 lyr"], "--eirp"), (["--distance", "3s"], "--distance"),
    (["--telescope", "Jodrell"], "--telescope"), (["--eirp", "bogus"], "--eirp"),
])
def test_bad_input_one_line_error(args, option):
    base = ["budget", "--eirp", "1e10W"]
    r = run(*base, *args)
    assert r.exit_code == 2, r.output
    err = [line for line in r.output.splitlines() if line.startswith("Error")]
    assert len(err) == 1 and option in err[0], r.output
    assert "Traceback" not in r.output


def test_unknown_telescope_lists_names():
    r = run("budget", "--eirp", "1e10W", "--telescope", "Jodrell")
    assert "SKA1-Mid" in r.output and "Arecibo" in r.output


def test_usage_errors():
    assert run("budget").exit_code == 2
    assert run("budget", "--eirp", "1W", "--telescope", "GBT", "--sefd", "1Jy").exit_code == 2
    assert run("budget", "--eirp", "1W", "--distance", "1lyr", "--snr", "5").exit_code == 2
    assert run("budget", "--eirp", "1W", "--plot", "x.png").exit_code == 2


def test_paper_quotes():
    out = json.loads(run("budget", "--paper-quotes", "--json").output)
    assert out[0]["paper_value"] == 38.0 and out[0]["ratio"] == pytest.approx(2.245, abs=1e-3)
    assert "16.92 lyr" in run("budget", "--paper-quotes").output


def test_grid_text_json_and_plot(tmp_path):
    r = run("budget", "--grid", "--eirp", "7e8W", "--dt", "72s")
    assert r.exit_code == 0, r.output
    assert "SKA1-Mid" in r.output and "TRAPPIST-1 e" in r.output
    out = json.loads(run("budget", "--grid", "--eirp", "7e8W", "--dt", "72s", "--snr", "5", "--json").output)
    i = out["telescopes"].index("SKA1-Mid")
    j = out["targets"].index("Proxima Cen b")
    d = out["target_distance_lyr"][j] * LY
    expected = 7e8 / (4 * math.pi * d**2 * 1.7e-26) * math.sqrt(72 / 10)
    assert out["brightest_pixel_snr"][j][i] == pytest.approx(expected, rel=1e-9)
    # d_max grid row follows d ~ EIRP^(1/2): one decade in EIRP is sqrt(10) in distance
    row = out["d_max_lyr"][i]
    assert row[1] / row[0] == pytest.approx(math.sqrt(10))
    png = tmp_path / "grid.png"
    r = run("budget", "--grid", "--telescope", "GBT", "--plot", str(png))
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_help_states_units():
    h = run("budget", "--help").output
    for word in ("W", "Jy", "lyr", "Hz", "300s"):
        assert word in h


def test_catalog_listings():
    r = run("telescopes")
    assert r.exit_code == 0 and "SKA1-Mid" in r.output and "estimate" in r.output
    t = json.loads(run("telescopes", "--json").output)
    assert {x["name"] for x in t} >= {"GBT", "FAST"} and all(x["sources"] for x in t)
    r = run("targets")
    assert r.exit_code == 0 and "Proxima Cen b" in r.output
    g = json.loads(run("targets", "--json").output)
    assert len(g) == 12 and all(x["sources"]["rv_kms"].startswith("estimate") for x in g)
