"""`technomap invert` and the map product: round trip, truth metrics, bad input."""
import pytest
import xarray as xr
from click.testing import CliRunner

from mission.cli import main
from workers.harmonics import lm_index
from workers.map_product import alm_from_dataset

SMALL = ["--times", "240", "--channels", "200"]


def run(*args, ok=True):
    r = CliRunner().invoke(main, list(args))
    if ok:
        assert r.exit_code == 0, r.output
    return r


@pytest.fixture(scope="module")
def ylm_product(tmp_path_factory):
    d = tmp_path_factory.mktemp("inv")
    path = d / "y.zarr"
    run("simulate", "--out", str(path), "--sources", "ylm:0,0,re,1+2,2,re,0.5", "--model", "delta", *SMALL)
    return d, path


@pytest.mark.parametrize("method", ["analytic", "regularized"])
def test_invert_recovers_a_known_map(ylm_product, method):
    d, path = ylm_product
    out = d / f"map-{method}.zarr"
    r = run("invert", str(path), "--lmax", "6", "--method", method, "--out", str(out), "--grid", "37x72",
            "--plot", str(d / f"{method}.png"))
    assert "truth: mode correlation" in r.output
    ds = xr.open_zarr(out, consolidated=False)
    alm = alm_from_dataset(ds)
    # Re Y_22 with coefficient 0.5 ⇒ a_22 = a_2,-2 = 0.25 (Y_{l,-m} = (-1)^m conj Y_lm); a_00 = 1
    assert alm[lm_index(0, 0)].real == pytest.approx(1.0, rel=2e-2)
    assert alm[lm_index(2, 2)].real == pytest.approx(0.25, rel=2e-2)
    for name in ("alm", "alm_sigma", "constrained", "intensity", "intensity_sigma", "power_spectrum"):
        assert name in ds and "units" in ds[name].attrs
    assert ds.attrs["method"] == method and ds.attrs["lmax"] == 6
    assert "odd l+m" in ds.attrs["null_space"]
    assert ds.attrs["truth_mode_correlation"] > 0.99
    assert int(ds["constrained"].sel(l=2, m=1).values) == 0  # odd l+m invisible at tilt 0


def test_analytic_refuses_tilt_and_points_to_regularized(tmp_path):
    path = tmp_path / "t.zarr"
    run("simulate", "--out", str(path), "--tilt", "30deg", *SMALL)
    r = run("invert", str(path), "--method", "analytic", "--out", str(tmp_path / "m.zarr"), ok=False)
    assert r.exit_code != 0 and "regularized" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "m.zarr").exists()


def test_lmax_beyond_resolution_and_non_products(ylm_product, tmp_path):
    _, path = ylm_product
    r = run("invert", str(path), "--lmax", "150", "--out", str(tmp_path / "m.zarr"), ok=False)
    assert r.exit_code != 0 and "lmax" in r.output
    xr.Dataset({"a": ("x", [1.0])}).to_zarr(tmp_path / "other.zarr", zarr_format=3, consolidated=False)
    r = run("invert", str(tmp_path / "other.zarr"), ok=False)
    assert r.exit_code != 0 and "not a technomap spectrogram" in r.output
    r = run("invert", str(tmp_path / "missing.zarr"), ok=False)
    assert r.exit_code != 0 and "does not exist" in r.output


def test_tilted_product_reports_the_zonal_null_space(tmp_path):
    path = tmp_path / "t.zarr"
    run("simulate", "--out", str(path), "--tilt", "30deg", "--sources", "ylm:0,0,re,1+2,1,re,0.3", "--model", "delta",
        *SMALL)
    run("invert", str(path), "--lmax", "4", "--out", str(tmp_path / "m.zarr"), "--grid", "19x36")
    ds = xr.open_zarr(tmp_path / "m.zarr", consolidated=False)
    assert "m = 0 with odd l" in ds.attrs["null_space"]
    c = ds["constrained"]
    assert int(c.sel(l=2, m=1).values) == 1  # odd l+m with m != 0: visible at a tilt
    assert int(c.sel(l=1, m=0).values) == 0 and int(c.sel(l=3, m=0).values) == 0  # zonal odd: never
    assert ds.attrs["regularization"] > 0 and "evidence" in ds.attrs["regularization_name"]


@pytest.mark.slow
def test_tilt_30_snr_200_cities_stays_right(tmp_path):
    """Issue 14's reproduction: `simulate --tilt 30 --snr 200 --seed 11` then `invert --lmax 20`
    gave a_00 = -4.3e10 against a truth of 8.25e8. Truth: a_00 = Σ p / √(4π) of the stored
    transmitters (Y_00 = 1/√(4π)), and scipy's sph_harm_y for the other modes."""
    import numpy as np
    from scipy.special import sph_harm_y

    path = tmp_path / "c.zarr"
    run("simulate", "--out", str(path), "--tilt", "30deg", "--snr", "200", "--seed", "11")
    r = run("invert", str(path), "--lmax", "20", "--out", str(tmp_path / "m.zarr"), "--grid", "19x36")
    assert "full-map correlation" in r.output and "mirror" not in r.output
    ds = xr.open_zarr(tmp_path / "m.zarr", consolidated=False)
    truth = xr.open_zarr(path, group="truth", consolidated=False).load()
    lat, lon, p = np.radians(truth.lat.values), np.radians(truth.lon.values), truth.power.values
    alm = alm_from_dataset(ds)
    a00 = p.sum() / np.sqrt(4 * np.pi)
    assert abs(alm[0] - a00) < 0.05 * a00
    t21 = np.sum(p * np.conj(sph_harm_y(2, 1, np.pi / 2 - lat, lon)))
    sig21 = float(ds["alm_sigma"].sel(l=2, m=1).values)
    assert abs(alm[lm_index(2, 1)] - t21) < 3 * sig21 and sig21 < 0.2 * abs(t21)  # honest σ, and small
    assert ds.attrs["truth_mode_correlation"] > 0.85
    assert 0 < ds.attrs["effective_rank"] <= ds.attrs["n_constrained"] + 2 * 21 * 21


def test_tilt_0_prints_full_map_correlation_and_the_mirror(ylm_product, tmp_path):
    _, path = ylm_product
    r = run("invert", str(path), "--lmax", "6", "--out", str(tmp_path / "m.zarr"), "--grid", "19x36")
    assert "full-map correlation" in r.output and "mirror" in r.output
    ds = xr.open_zarr(tmp_path / "m.zarr", consolidated=False)
    assert -1 <= ds.attrs["truth_full_map_correlation"] <= 1
