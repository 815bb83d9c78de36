"""Campaign physics checked against references outside the project (issue 13).

Every reference here is computed directly: spherical harmonics with scipy, light-time and
time scales with astropy ``Time``, topocentric elevations with astropy ``AltAz``.
"""
import math

import numpy as np
import pytest
import xarray as xr
from distributed import Client, LocalCluster
from scipy.special import sph_harm_y

from mission.campaign.blocks import run_blocks
from mission.campaign.mapping import invert_to_store
from mission.campaign.planner import plan_campaign
from mission.campaign.spec import CampaignSpec
from mission.campaign.stacking import stack_store


@pytest.fixture(scope="module")
def client():
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as c:
        yield c


def _truth_alm(lat_deg, lon_deg, power, lmax):
    """a_lm = Σ p conj(Y_lm) with scipy directly (paper Eq. 11, Condon–Shortley)."""
    polar, az = np.radians(90.0 - np.asarray(lat_deg)), np.radians(np.asarray(lon_deg))
    out = np.full((lmax + 1, 2 * lmax + 1), np.nan + 0j)
    for l in range(lmax + 1):
        for m in range(-l, l + 1):
            out[l, m + lmax] = np.sum(power * np.conj(sph_harm_y(l, m, polar, az)))
    return out


def _distant_spec(phase_deg):
    return CampaignSpec.model_validate({
        "name": "phase", "target": {"orbit": "none", "planet": {"tilt": 20.0, "phase_at_start": phase_deg}},
        "transmitters": {"min_population": 3_000_000},
        "observer": {"kind": "distant"},
        "observation": {"nights": 2, "time_step": 23.9344696 * 3600 / 240, "channels": 120},
        "inversion": {"lmax": 4}})


@pytest.mark.parametrize("phase_deg", [0.0, 40.0, 170.0])
def test_start_phase_does_not_rotate_the_distant_map(client, tmp_path, phase_deg):
    """Defect 1: the map of a noise-free campaign matches scipy's a_lm of the catalogue at any start phase."""
    from workers.blocks import cached_catalog

    plan = plan_campaign(_distant_spec(phase_deg))
    store = str(tmp_path / "c.zarr")
    run_blocks(plan, store, client)
    stack_store(plan, store, client)
    invert_to_store(plan, store, client)
    ds = xr.open_zarr(store, group="map", consolidated=False)
    tx = cached_catalog(plan.spec.transmitters.catalog_spec(), plan.spec.transmitters.min_population)
    truth = _truth_alm(np.degrees(tx.lat), np.degrees(tx.lon), tx.power, 4)
    got = ds["alm"].values
    ok = (ds["constrained"].values == 1) & np.isfinite(truth) & np.isfinite(got)
    corr = np.real(np.vdot(truth[ok], got[ok])) / (np.linalg.norm(truth[ok]) * np.linalg.norm(got[ok]))
    assert corr > 0.9, f"start phase {phase_deg} deg: map/truth correlation {corr:.3f}"


def test_moon_rotation_phase_ignores_the_spec_start_phase():
    """Defect 1, Moon: Earth's orientation comes from the ephemeris, so phase_at_start cannot rotate it.

    The reference is astropy's Earth rotation angle directly: ψ − ERA is the same for both
    specs (it is the frame's orientation, independent of the spec)."""
    from astropy.time import Time

    def spec(phase):
        return CampaignSpec.model_validate({
            "target": {"orbit": "none", "planet": {"phase_at_start": phase}}, "observer": {"kind": "moon"},
            "observation": {"nights": 1, "block_duration": 2.0, "time_step": 600.0, "channels": 64}})

    a, b = plan_campaign(spec(0.0)), plan_campaign(spec(170.0))
    era = Time(a.blocks[0].mjd, format="mjd", scale="utc").earth_rotation_angle(0.0).rad
    da = np.angle(np.exp(1j * (a.blocks[0].psi - era)))
    db = np.angle(np.exp(1j * (b.blocks[0].psi - era)))
    np.testing.assert_allclose(da, db, atol=1e-9)
    assert np.ptp(np.unwrap(da)) < 0.01  # ψ follows Earth's rotation angle (the frame moves slowly)
