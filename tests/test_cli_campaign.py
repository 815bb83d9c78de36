"""`technomap campaign` end to end on the embedded LocalCluster."""
import os

import numpy as np
import pytest
import xarray as xr
from click.testing import CliRunner

from mission.cli import main
from references import best_rotation, catalogue_alm, correlation
from workers.harmonics import lm_arrays
from workers.map_product import alm_from_dataset
from workers.transmitters import cities


def test_run_prints_products_and_resumes(tmp_path, monkeypatch):
    """The README's example campaign end to end. Outside reference for its map: the catalogue
    a_lm computed with ``scipy.special.sph_harm_y`` (tests/references.py), not the pipeline's
    own truth: correlation > 0.9 and no longitude rotation beyond 3°."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    r = CliRunner().invoke(main, ["campaign", "run", "--out", "c.zarr", "--workers", "1"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    assert "dask dashboard: http" in r.output
    assert "products: " + os.path.abspath("c.zarr") in r.output
    for png in ("c_stack.png", "c_stack_uncorrected.png", "c_map.png"):
        assert (tmp_path / png).read_bytes()[:4] == b"\x89PNG"
    m = xr.open_zarr("c.zarr", group="map", consolidated=False)
    assert m.attrs["truth_mode_correlation"] > 0.8
    # outside reference: the catalogue a_lm from sph_harm_y; the map correlates as reported
    # (measured 0.923), on the right longitudes (measured rotation 0.55°; l ≤ 10 resolves ~18°)
    L = int(m.attrs["lmax"])
    l, mm = lm_arrays(L)
    alm, c = alm_from_dataset(m), np.asarray(m["constrained"].values)[l, mm + L].astype(bool)
    truth = catalogue_alm(cities(), L)
    corr = correlation(alm[c & (l >= 1)], truth[c & (l >= 1)])
    assert corr == pytest.approx(m.attrs["truth_mode_correlation"], rel=1e-6) and corr > 0.9
    assert abs(best_rotation(np.where(c, alm, 0), np.where(c, truth, 0), L)) <= 3.0
    s = xr.open_zarr("c.zarr", group="stack", consolidated=False)
    assert np.all(s.coverage.values == 6)  # six rotations folded
    r = CliRunner().invoke(main, ["campaign", "status", "c.zarr"])
    assert "6/6 blocks done" in r.output
    r = CliRunner().invoke(main, ["campaign", "run", "--out", "c.zarr", "--workers", "1", "--no-plots"])
    assert r.exit_code == 0 and "0 computed, 6 already done" in r.output


def test_plan_prints_blocks_and_coverage():
    r = CliRunner().invoke(main, ["campaign", "plan", "ground"])
    assert r.exit_code == 0, r.output
    assert "block   0" in r.output and "km/s" in r.output and "coverage" in r.output
