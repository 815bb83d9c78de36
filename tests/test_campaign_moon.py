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
    # Y_10, Y_30, ...: the equal-Doppler limb points of a fixed frame are related by a half-turn,
    # which hides them; the frame's rotation (the range rate, issue 25) shifts the Doppler along
    # each thin-beam circle by δ ≈ 0.02 rad and breaks that, but only weakly: at SNR 20 every odd
    # zonal σ is above 2× every even one (measured: 9.1e7–4.6e8 against 3.6e7–4.4e7)
    sigma = ds["alm_sigma"].values[:, list(ds.m.values).index(0)]
    assert sigma[1::2].min() > 1.5 * sigma[2::2].max()


@pytest.mark.slow
def test_moon_map_at_high_snr_is_fitted_above_lmax(tmp_path):
    """Issue 14 on the varying-geometry path: SNR 200 per block, lmax 10. Outside truth: the
    catalogue's a_lm from ``scipy.special.sph_harm_y``. Before (per-row normal equations at
    lmax 10, band-limited): correlation 0.9765 over the visible modes, 17.5% / 30.8% of the
    constrained components within 1σ / 2σ. After (accumulated at 24, the internal degree by
    evidence): 0.9947, 59.2% / 85.8% — better, still short of the 68% / 95% of a calibrated
    posterior (the cap 24 leaves structure above it to the fitted noise scale)."""
    from scipy.special import sph_harm_y

    from mission.campaign.spec import NoiseSpec
    from workers.blocks import cached_catalog

    spec = example_spec("moon")
    spec = spec.model_copy(update={"noise": NoiseSpec(kind="snr", snr=200.0)})
    plan = plan_campaign(spec)
    store = str(tmp_path / "moon.zarr")
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as client:
        run_blocks(plan, store, client)
        stack_store(plan, store, client)
        invert_to_store(plan, store, client, plot=False)
    ds = xr.open_zarr(store, group="map", consolidated=False)
    lmax = spec.inversion.lmax
    tx = cached_catalog(spec.transmitters.catalog_spec(), spec.transmitters.min_population)
    l, m = np.meshgrid(ds.l.values, ds.m.values, indexing="ij")
    ok = (np.abs(m) <= l) & (m >= 0)
    l, m = l[ok], m[ok]
    got = ds["alm"].values[ok]
    sig = ds["alm_sigma"].values[ok]
    con = ds["constrained"].values[ok] == 1
    truth = np.array([np.sum(tx.power * np.conj(sph_harm_y(a, b, np.pi / 2 - tx.lat, tx.lon))) for a, b in zip(l, m)])
    sel = (l >= 1) & ~((m == 0) & (l % 2 == 1))
    w = np.where(m == 0, 1.0, 2.0)[sel]
    corr = np.sum(w * (got[sel] * np.conj(truth[sel])).real) / np.sqrt(
        np.sum(w * np.abs(got[sel]) ** 2) * np.sum(w * np.abs(truth[sel]) ** 2))
    assert corr >= 0.99, corr
    s = np.where(m == 0, sig, sig / np.sqrt(2))  # σ of one real component
    z = np.abs(np.concatenate([((got - truth).real / s)[con], ((got - truth).imag / s)[con & (m > 0)]]))
    assert z.size > 60 and np.mean(z < 2) >= 0.80, (np.mean(z < 1), np.mean(z < 2), z.size)
    assert lmax == 10
