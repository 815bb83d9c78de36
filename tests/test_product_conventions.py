"""Every product kind opens cleanly in xarray and follows the CF basics (issue 17 "Products").

Product kinds: a simulated spectrogram (with its truth group), an imported spectrogram, a
map, a campaign store (blocks, stack groups, map group) and a trade-study store (metrics,
maps, forward groups). Each is opened with
``xr.open_zarr`` and ``xr.open_datatree`` under ``warnings.simplefilter("error")``; every
``units`` attribute is parsed by astropy with the custom unit defined *here* from the
documentation (not imported from technomap); cf_xarray must find the map's axes.
"""
import json
import warnings

import astropy.units as u
import numpy as np
import pytest
import xarray as xr
import yaml
from click.testing import CliRunner

from mission.cli import main

SMALL = ["--times", "64", "--channels", "40", "--min-population", "2000000"]


def run(*args):
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    return r


@pytest.fixture(scope="module")
def products(tmp_path_factory):
    d = tmp_path_factory.mktemp("kinds")
    run("simulate", "--out", d / "s.zarr", "--f0", "1.42GHz", "--tilt", "20deg", "--snr", "20", *SMALL)
    run("export", d / "s.zarr", "--out", d / "s.fil", "--tstart", "60310 MJD", "--source-name", "X",
        "--ra", "10deg", "--dec", "5deg", "--telescope", "GBT")
    run("import", d / "s.fil", "--out", d / "imp.zarr", "--f0", "1.42GHz")
    run("invert", d / "s.zarr", "--lmax", "4", "--out", d / "m.zarr", "--grid", "19x36")
    spec = yaml.safe_load(CliRunner().invoke(main, ["campaign", "example", "--observer", "distant"]).output)
    spec["observation"].update(nights=2, channels=40, time_step="1436.068176 s")
    spec["inversion"]["lmax"] = 3
    spec["transmitters"]["min_population"] = 2000000
    (d / "c.yaml").write_text(yaml.safe_dump(spec))
    run("campaign", "run", d / "c.yaml", "--out", d / "c.zarr", "--workers", "1", "--no-plots")
    study = yaml.safe_load(CliRunner().invoke(main, ["study", "example"]).output)
    study["base"]["observation"].update(channels=40, time_step="1436.068176 s")
    study["base"]["inversion"]["lmax"] = 3
    study["base"]["transmitters"]["min_population"] = 2000000
    study.update(axes={"target": ["Ross 128 b", "YZ Ceti b"], "telescope": ["SKA1-Mid", "GBT"], "nights": [1]},
                 replicates=1, outputs={"maps": True, "map_lat": 8})
    (d / "study.yaml").write_text(yaml.safe_dump(study))
    run("study", "run", d / "study.yaml", "--out", d / "study.zarr", "--workers", "1")
    return {"spectrogram": d / "s.zarr", "imported": d / "imp.zarr", "map": d / "m.zarr", "campaign": d / "c.zarr",
            "study": d / "study.zarr"}


KINDS = ["spectrogram", "imported", "map", "campaign", "study"]


def _tree(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return xr.open_datatree(path, engine="zarr")


@pytest.mark.parametrize("kind", KINDS)
def test_opens_without_warnings(products, kind):
    path = products[kind]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_zarr(path)
        tree = xr.open_datatree(path, engine="zarr")
    assert ds.attrs["technomap_product"] == ("spectrogram" if kind == "imported" else kind)
    if kind == "campaign":
        assert {"stack", "stack_uncorrected", "map"} <= set(tree.children)
    if kind == "spectrogram":
        assert "truth" in tree.children
    if kind == "study":
        assert tree["forward"].children and "intensity" in ds  # the forward groups and the maps are listed


@pytest.mark.parametrize("kind", KINDS)
def test_every_units_attribute_parses_with_astropy(products, kind):
    population = u.def_unit("population")  # as the workers/units.py docstring tells a reader
    seen = []
    aliases = {"ly": u.lyr, "degrees_north": u.deg, "degrees_east": u.deg}
    with u.add_enabled_units([population]), u.add_enabled_aliases(aliases):
        for node in _tree(products[kind]).subtree:
            for name, var in node.variables.items():
                assert "units" in var.attrs, f"{node.path}/{name} has no units"
                u.Unit(var.attrs["units"])  # raises ValueError when astropy cannot parse it
                seen.append(var.attrs["units"])
    if kind in ("map", "campaign"):
        assert any("population" in s and "sr" in s for s in seen)
        assert any("population2" in s or "population(2)" in s for s in seen)


@pytest.mark.parametrize("kind", KINDS)
def test_no_variable_hides_a_dataset_attribute(products, kind):
    reserved = set(dir(xr.Dataset))
    for node in _tree(products[kind]).subtree:
        clash = set(map(str, node.variables)) & reserved
        assert not clash, f"{node.path}: {sorted(clash)} hide xr.Dataset attributes"


@pytest.mark.parametrize("kind", KINDS)
def test_cf_basics(products, kind):
    tree = _tree(products[kind])
    root = tree.attrs
    assert root["Conventions"].startswith("CF-")
    assert root["title"] and "technomap" in root["title"]
    assert "technomap" in root["history"] and len(root["history"]) > 20
    for node in tree.subtree:
        missing = [k for k, v in node.variables.items() if not v.attrs.get("long_name")]
        assert not missing, f"{node.path}: no long_name on {missing}"


def test_history_is_the_command_line(products):
    h = _tree(products["spectrogram"]).attrs["history"]
    assert "simulate --out" in h and "--tilt 20deg" in h


def test_map_axes_found_by_cf_xarray(products):
    cf_xarray = pytest.importorskip("cf_xarray")  # noqa: F841 - registers the .cf accessor
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for path, group in ((products["map"], None), (products["campaign"], "map")):
            m = xr.open_zarr(path, group=group)
            assert m["lat"].attrs["units"] == "degrees_north" and m["lon"].attrs["units"] == "degrees_east"
            assert m.cf["X"].name == "lon" and m.cf["Y"].name == "lat"
            assert m.cf["latitude"].name == "lat" and m.cf["longitude"].name == "lon"
            assert isinstance(m.intensity, xr.DataArray)  # not Dataset.map


def test_campaign_store_has_index_coordinates(products):
    ds = xr.open_zarr(products["campaign"])
    for dim in ("block", "sample", "channel"):
        assert dim in ds.indexes, f"no index coordinate on {dim}"
        np.testing.assert_array_equal(ds[dim].values, np.arange(ds.sizes[dim]))
    assert ds.sel(block=1)["start_mjd"].values.item() == pytest.approx(float(ds["start_mjd"].values[1]))


def test_consolidated_metadata_is_dropped_before_a_rewrite(products, tmp_path):
    """`campaign invert` rewrites the map group: the consolidated metadata must follow it."""
    import shutil

    store = tmp_path / "c.zarr"
    shutil.copytree(products["campaign"], store)
    root = json.loads((store / "zarr.json").read_text())
    assert "consolidated_metadata" in root
    from workers.cf import unconsolidate

    unconsolidate(store)
    assert "consolidated_metadata" not in json.loads((store / "zarr.json").read_text())
    xr.Dataset({"extra": ("x", np.arange(3.0), {"units": "1", "long_name": "x"})}).to_zarr(
        store, group="added", mode="w", zarr_format=3, consolidated=False)
    assert "added" in xr.open_datatree(store, engine="zarr", consolidated=False).children


def test_study_store_resumes_consolidated_and_round_trips_its_forward_group(products, tmp_path):
    """A resumed study store is consolidated again; a forward group reads back as written."""
    import shutil

    from mission.study import complete_forward_keys, load_forward, write_forward

    store = tmp_path / "study.zarr"
    shutil.copytree(products["study"], store)
    r = run("study", "run", products["study"].parent / "study.yaml", "--out", store, "--workers", "1")
    assert "0 computed, 4 already done" in r.output
    root = json.loads((store / "zarr.json").read_text())
    assert "forward" in root["consolidated_metadata"]["metadata"]
    (key,) = complete_forward_keys(str(store))
    fp = load_forward(str(store), key)
    assert "count" not in xr.open_datatree(store, engine="zarr")[f"forward/{key}"].variables
    again = tmp_path / "again.zarr"
    write_forward(str(again), fp)
    back = load_forward(str(again), key)
    for name in ("count", "H", "kernel_values", "modes"):
        np.testing.assert_array_equal(getattr(back, name), getattr(fp, name))


# --- netCDF4 downloads and provenance ------------------------------------------------------------------

def test_service_netcdf_download_is_netcdf4_with_complex_and_provenance(products, tmp_path):
    """The service's map.nc: netCDF4 (HDF5 signature, read by xr.open_dataset), a_lm intact, provenance."""
    import h5py

    from mission.service.app import group_netcdf
    from workers.netcdf import decode_complex

    dest = group_netcdf(products["campaign"], "map", tmp_path / "map.nc")
    assert dest.read_bytes()[:8] == b"\x89HDF\r\n\x1a\n"  # netCDF4/HDF5, not netCDF3 ("CDF\x01")
    with h5py.File(dest) as fh:  # an HDF5 reader that knows nothing of xarray
        assert "_NCProperties" in fh.attrs  # the netCDF4 marker netCDF-C looks for
        assert fh["alm_real"].dtype.kind == "f" and fh["alm_imag"].dtype.kind == "f"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        nc = xr.open_dataset(dest, engine="h5netcdf")
    zarr_map = xr.open_zarr(products["campaign"], group="map")
    np.testing.assert_array_equal(decode_complex(nc)["alm"].values, zarr_map["alm"].values)
    np.testing.assert_array_equal(nc["alm_real"].values + 1j * nc["alm_imag"].values, zarr_map["alm"].values)
    spec = json.loads(nc.attrs["spec"])
    assert spec["name"] == "distant-earth-twin" and nc.attrs["seed"] == spec["seed"] == 0
    assert nc.attrs["software_version"] and nc.attrs["Conventions"].startswith("CF-")


def test_map_product_provenance_and_relative_source(products):
    import hashlib

    m = xr.open_zarr(products["map"])
    assert m.attrs["software_version"]
    assert m.attrs["source_product"] == "s.zarr"  # relative to the map product's directory
    power = xr.open_zarr(products["spectrogram"])["power"].values
    assert m.attrs["source_power_sha256"] == hashlib.sha256(np.ascontiguousarray(power, "<f8").tobytes()).hexdigest()
    assert m.attrs["seed"] == 0
    src = json.loads(m.attrs["source_attrs"])
    assert src["tilt_deg"] == pytest.approx(20.0) and src["noise_snr"] == 20
    from workers.netcdf import write_netcdf4

    write_netcdf4(m.load(), products["map"].parent / "m.nc")
    back = xr.open_dataset(products["map"].parent / "m.nc", engine="h5netcdf")
    assert back.attrs["source_product"] == "s.zarr"


def test_netcdf_coder_round_trip_with_nan_complex_and_odd_attrs(tmp_path):
    """decode_complex(netcdf_dataset(ds)) == ds through a real netCDF4 file (h5netcdf write, h5netcdf read)."""
    from workers.netcdf import decode_complex, write_netcdf4

    alm = np.array([[1 + 2j, np.nan + 1j * np.nan], [-3.5 + 0j, 0 - 1e-300j]])
    ds = xr.Dataset({"alm": (("l", "m"), alm, {"units": "population sr-1", "long_name": "a_lm", "flag": True}),
                     "x": (("l",), np.arange(2.0), {"units": "1", "long_name": "x", "meta": {"a": [1, 2]}})},
                    coords={"l": ("l", [0, 1], {"units": "1", "long_name": "l"})},
                    attrs={"ok": False, "none": None, "spec": '{"seed": 3}'})
    write_netcdf4(ds, tmp_path / "r.nc", {"seed": 3})
    raw = xr.open_dataset(tmp_path / "r.nc", engine="h5netcdf")
    assert (raw["alm_real"].attrs["units"], raw["alm_real"].attrs["technomap_units"]) == ("sr-1", "population sr-1")
    assert "_FillValue" not in raw["l"].encoding and "comment" not in decode_complex(raw)["alm"].attrs
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        back = decode_complex(xr.open_dataset(tmp_path / "r.nc", engine="h5netcdf").load())
    np.testing.assert_array_equal(back["alm"].values, alm)  # NaN positions and signed zero included
    assert back["alm"].attrs["long_name"] == "a_lm" and back["alm"].attrs["units"] == "population sr-1"
    assert back["alm"].attrs["flag"] == 1 and json.loads(back["x"].attrs["meta"]) == {"a": [1, 2]}
    assert back.attrs["ok"] == 0 and "none" not in back.attrs and back.attrs["seed"] == 3
