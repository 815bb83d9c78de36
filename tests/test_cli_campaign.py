"""`technomap campaign` end to end on the embedded LocalCluster."""
import os

import numpy as np
import xarray as xr
from click.testing import CliRunner

from mission.cli import main


def test_run_prints_products_and_resumes(tmp_path, monkeypatch):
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
