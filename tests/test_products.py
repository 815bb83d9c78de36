"""Product coder round trips, units on every variable, atomic writes."""
import math
import os

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings, strategies as st

from workers.emission import GaussianModel, HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.products import (decode_grids, decode_model, decode_planet, open_product,
                              spectrogram_dataset, truth_dataset, write_product)
from workers.transmitters import Transmitters


@settings(max_examples=30, deadline=None)
@given(st.floats(-1e5, 1e5), st.floats(1.0, 1e4), st.integers(1, 50), st.floats(1e-9, 1e-6),
       st.integers(2, 40), st.floats(0, math.pi), st.floats(-3, 3))
def test_decode_undoes_encode(t0, dt, nt, df, nf, tilt, az):
    times, freqs = TimeGrid(t0, dt, nt), FrequencyGrid(-nf * df / 2, df, nf)
    planet = Planet(7e6, 5e4, tilt, az)
    model = GaussianModel(beam_sigma=0.01, line_sigma=1e-9)
    ds = spectrogram_dataset(np.zeros((nt, nf)), times, freqs, planet=planet, model=model)
    t2, f2 = decode_grids(ds)
    assert (t2.start, t2.step, t2.n) == pytest.approx((t0, dt, nt))
    assert (f2.start, f2.step, f2.n) == pytest.approx((freqs.start, df, nf))
    p2 = decode_planet(ds)
    assert (p2.radius, p2.period, p2.tilt, p2.azimuth) == pytest.approx((7e6, 5e4, tilt, az))
    assert decode_model(ds) == model


def small_product():
    times, freqs = TimeGrid(0.0, 60.0, 8), FrequencyGrid.symmetric(2e-6, 6)
    ds = spectrogram_dataset(np.arange(48.0).reshape(8, 6), times, freqs, planet=Planet(),
                             model=HorizonBeam(), power_unit="population", signal=np.ones((8, 6)))
    tx = Transmitters(np.array([0.1]), np.array([0.2]), np.array([3.0]), "population", {"catalog": "test"})
    return ds, truth_dataset(tx)


def test_every_variable_and_coordinate_has_units(tmp_path):
    ds, truth = small_product()
    path = write_product(ds, tmp_path / "p.zarr", groups={"truth": truth})
    back = open_product(path)
    for name in list(back.data_vars) + list(back.coords):
        assert "units" in back[name].attrs, name
    tb = xr.open_zarr(path, group="truth", consolidated=False)
    for name in tb.data_vars:
        assert "units" in tb[name].attrs, name
    np.testing.assert_array_equal(back.power.values, ds.power.values)
    assert back.attrs["software_version"]


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    ds, truth = small_product()
    bad = truth.copy()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(xr.Dataset, "to_zarr", boom)
    with pytest.raises(RuntimeError):
        write_product(ds, tmp_path / "p.zarr", groups={"truth": bad})
    assert os.listdir(tmp_path) == []


def test_failed_overwrite_keeps_previous(tmp_path, monkeypatch):
    ds, truth = small_product()
    path = write_product(ds, tmp_path / "p.zarr")
    real = xr.Dataset.to_zarr
    calls = []

    def second_fails(self, *a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("interrupted")
        return real(self, *a, **k)

    monkeypatch.setattr(xr.Dataset, "to_zarr", second_fails)
    with pytest.raises(RuntimeError):
        write_product(ds * 0 + 7, path, groups={"truth": truth})
    np.testing.assert_array_equal(open_product(path).power.values, ds.power.values)
    assert sorted(os.listdir(tmp_path)) == ["p.zarr"]


def test_open_rejects_non_products(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        open_product(tmp_path / "nope.zarr")
    xr.Dataset({"a": ("x", [1.0])}).to_zarr(tmp_path / "other.zarr", zarr_format=3, consolidated=False)
    with pytest.raises(ValueError, match="not a technomap spectrogram"):
        open_product(tmp_path / "other.zarr")
