"""Earth seen from the Moon: the axis moves through the campaign, and the inversion follows it."""
import numpy as np
import pytest
import xarray as xr
from distributed import Client, LocalCluster

from mission.campaign.mapping import invert_to_store, varying_geometry
from mission.campaign.planner import plan_campaign
from mission.campaign.blocks import run_blocks
from mission.campaign.stacking import stack_store
from mission.campaign.spec import example_spec


@pytest.fixture(scope="module")
def moon_store(tmp_path_factory):
    plan = plan_campaign(example_spec("moon"))
    store = str(tmp_path_factory.mktemp("moon") / "moon.zarr")
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as client:
        run_blocks(plan, store, client)
        stack_store(plan, store, client)
        lines = invert_to_store(plan, store, client)
    return plan, store, lines


def test_moon_campaign_maps_earth_with_per_block_geometry(moon_store):
    plan, store, lines = moon_store
    assert varying_geometry(plan)
    assert any("per-block normal equations" in line for line in lines)
    ds = xr.open_zarr(store, group="map", consolidated=False)
    assert ds.attrs["truth_mode_correlation"] > 0.9
    # the tilt (≈27.7° in 2027) makes some odd l+m modes with m ≠ 0 observable
    c = ds["constrained"].values
    l = ds.l.values[:, None]
    m = ds.m.values[None, :]
    odd = ((l + m) % 2 == 1) & (m != 0) & (np.abs(m) <= l)
    assert np.count_nonzero(c[odd] == 1) > 0
    zonal_odd = ((l % 2) == 1) & (m == 0)
    assert np.all(c[np.broadcast_to(zonal_odd, c.shape)] == 0)  # Y_10, Y_30, ... stay invisible
