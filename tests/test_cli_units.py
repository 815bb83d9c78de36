"""Units at the CLI edge (issue 17 "Units: never guess").

Every dimensional option is an astropy quantity: a bare number is refused with a one-line
error naming the unit, angles and times take units, ``ly`` is ``lyr``, and derived band
checks fire. References are astropy conversions computed here, not values from our code.
"""
import math

import astropy.units as u
import numpy as np
import pytest
from astropy.time import Time
from click.testing import CliRunner

from mission.cli import main
from workers.products import open_product

SMALL = ["--times", "60", "--channels", "40", "--min-population", "2000000"]


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def product(tmp_path_factory):
    path = tmp_path_factory.mktemp("u") / "p.zarr"
    assert run("simulate", "--out", path, "--f0", "1.42GHz", *SMALL).exit_code == 0
    return path


@pytest.mark.parametrize("cmd, option, value, kind", [
    ("simulate", "--f0", "1.42", "frequency"),
    ("simulate", "--distance", "10", "distance"),
    ("simulate", "--period", "24", "time"),
    ("simulate", "--radius", "6371", "length"),
    ("simulate", "--tilt", "20", "angle"),
    ("simulate", "--azimuth", "5", "angle"),
    ("simulate", "--beam-width", "2.9", "angle"),
    ("import", "--radius", "6371", "length"),
    ("import", "--tilt", "20", "angle"),
    ("import", "--rotation-period", "24", "time"),
    ("import", "--phase-origin", "60310.25", "MJD"),
    ("export", "--ra", "10", "angle"),
    ("export", "--dec", "-5", "angle"),
    ("export", "--tstart", "60310.25", "MJD"),
    ("export", "--split-seconds", "600", "time"),
    ("budget", "--dt", "300", "time"),
    ("infer", "--period", "24", "time"),
])
def test_bare_numbers_are_refused_naming_the_unit(tmp_path, cmd, option, value, kind):
    args = {"simulate": ["simulate", "--out", tmp_path / "x.zarr"],
            "import": ["import", tmp_path / "missing.h5", "--out", tmp_path / "x.zarr"],
            "export": ["export", tmp_path / "x.zarr", "--out", tmp_path / "x.h5"],
            "budget": ["budget", "--eirp", "1e10W"],
            "infer": ["infer", tmp_path / "x.zarr"]}[cmd]
    r = run(*args, option, value)
    assert r.exit_code == 2, r.output
    err = r.output.strip().splitlines()
    assert "Traceback" not in r.output
    assert option in err[-1] and "no unit" in err[-1] and kind in err[-1], err[-1]
    assert not (tmp_path / "x.zarr").exists()


def test_angles_take_units_and_rad_equals_deg(tmp_path):
    a, b = tmp_path / "a.zarr", tmp_path / "b.zarr"
    assert run("simulate", "--out", a, "--tilt", "20deg", "--azimuth", "10deg", *SMALL).exit_code == 0
    rad = float((20 * u.deg).to_value(u.rad))  # astropy's conversion, independent of our parser
    r = run("simulate", "--out", b, "--tilt", f"{rad!r}rad", "--azimuth", f"{math.radians(10)!r} rad", *SMALL)
    assert r.exit_code == 0, r.output
    da, db = open_product(a), open_product(b)
    assert da.attrs["tilt_deg"] == pytest.approx(20.0) and db.attrs["tilt_deg"] == pytest.approx(20.0)
    np.testing.assert_allclose(da.power.values, db.power.values, rtol=1e-12)


def test_ly_is_lyr_everywhere(tmp_path):
    a = run("budget", "--distance", "10ly", "--sefd", "1.7Jy", "--snr", "5", "--dt", "72s", "--json")
    pc = float((10 * u.lyr).to_value(u.pc))
    b = run("budget", "--distance", f"{pc!r}pc", "--sefd", "1.7Jy", "--snr", "5", "--dt", "72s", "--json")
    assert a.exit_code == 0 and b.exit_code == 0, a.output
    import json

    assert json.loads(a.output)["result"]["eirp_min_w"] == pytest.approx(json.loads(b.output)["result"]["eirp_min_w"], rel=1e-12)
    from mission.campaign.spec import PlanetSpec
    from mission.catalogs import _to_value

    assert _to_value("distance_pc", "10 ly", u.pc) == pytest.approx(pc, rel=1e-12)
    assert PlanetSpec(radius="6371 km", rotation_period="1 d").rotation_period == pytest.approx(24.0)
    from mission.campaign import spec as cs

    assert cs._to_unit("pc")("10 ly") == pytest.approx(pc, rel=1e-12)


@pytest.mark.parametrize("args", [["--span", "1.5"], ["--span", "1"],
                                  ["--f0", "1.42Hz", "--channel-width", "10Hz"]])
def test_band_half_span_of_one_or_more_is_an_error(tmp_path, args):
    r = run("simulate", "--out", tmp_path / "x.zarr", *SMALL, *args)
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert ">= 1" in r.output.strip().splitlines()[-1]
    assert not (tmp_path / "x.zarr").exists()


def test_one_channel_doppler_span_is_noted(tmp_path):
    # B/f0 = 1.55e-6 for Earth; 10 kHz channels at 1 GHz are 1e-5 wide
    r = run("simulate", "--out", tmp_path / "x.zarr", *SMALL, "--f0", "1GHz", "--channel-width", "10kHz")
    assert r.exit_code == 0
    assert "every signal lands in one channel" in r.stderr


def test_export_times_and_angles_with_units(tmp_path, product):
    h5py = pytest.importorskip("h5py")
    out = tmp_path / "e.h5"
    iso = "2024-01-01T06:00:00"
    r = run("export", product, "--out", out, "--tstart", iso, "--source-name", "X",
            "--ra", "10.5hourangle", "--dec", "-5deg", "--telescope", "GBT")
    assert r.exit_code == 0, r.output
    with h5py.File(out) as fh:
        a = fh["data"].attrs
        assert float(a["tstart"]) == pytest.approx(Time(iso, scale="utc").mjd, abs=1e-9)
        assert float(a["src_raj"]) == pytest.approx(10.5, abs=1e-9)  # sigproc RA in hours
        assert float(a["src_dej"]) == pytest.approx(-5.0)
    r = run("export", product, "--out", tmp_path / "f.h5", "--tstart", "60310.25 MJD", "--source-name", "X",
            "--ra", "10deg", "--dec", "-5deg", "--telescope", "GBT")
    assert r.exit_code == 0, r.output
    with h5py.File(tmp_path / "f.h5") as fh:
        assert float(fh["data"].attrs["tstart"]) == pytest.approx(60310.25)


@pytest.mark.parametrize("observer", ["distant", "ground"])
@pytest.mark.parametrize("fmt", ["yaml", "json"])
def test_study_example_prints_axes_in_the_specs_units(observer, fmt):
    """Before: ``distance: [1.533, 3.066]`` (pc) beside ``units: {distance: lyr}``. Every axis value
    now carries its unit, the one the spec used; the printed spec reads back as the same study."""
    import yaml

    from mission.study import StudySpec, example_study

    r = run("study", "example", "--observer", observer, "--format", fmt)
    assert r.exit_code == 0, r.output
    doc = yaml.safe_load(r.output)
    axes, spec = doc["axes"], example_study(observer)
    for name in ("distance", "eirp_per_person", "eirp_total", "tilt"):
        if name not in axes:
            continue
        unit = axes["units"].get(name, {"distance": "pc", "tilt": "deg"}.get(name, "W"))
        printed = [u.Quantity(v) for v in axes[name]]  # strings with units, parsed by astropy
        assert all(q.unit == u.Unit(unit) for q in printed), (name, axes[name])
        stored = {"distance": u.pc, "tilt": u.deg}.get(name, u.W)
        np.testing.assert_allclose([q.to_value(stored) for q in printed], getattr(spec.axes, name), rtol=1e-12)
    if observer == "distant":
        assert axes["distance"] == ["5.0 lyr", "10.0 lyr"]
    assert StudySpec.model_validate(doc).spec_hash() == spec.spec_hash()
