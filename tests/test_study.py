"""Trade studies: spec and grid, forward-product cache, metric kernels, runs on real processes."""
import json
import math
import threading

import numpy as np
import pytest
import zarr
from click.testing import CliRunner

from cluster import wait_until_settled
from references import best_rotation, catalogue_alm
from mission.cli import main
from mission.campaign.spec import SpecError, dump_spec, parse_spec
from mission.study import (StudyCancelled, StudySpec, complete_forward_keys, example_study, forward_key, forward_spec,
                           open_study, plan_study, run_study, solve_point)
from workers import study_metrics as sm


SEFD = {"SKA1-Mid": 1.7, "GBT": 10.0}


def small_study(**update) -> StudySpec:
    """2 telescopes × 2 night counts × 2 seeds of the example's distant Earth twin, mid-transition SNR."""
    base = example_study().base.model_dump(mode="json")
    base["target"]["distance"] = 10.0
    base["noise"]["eirp_per_person"] = 1000.0
    data = {"name": "small", "base": base, "axes": {"telescope": ["SKA1-Mid", "GBT"], "nights": [1, 4]},
            "replicates": 2, "outputs": {"maps": True, "map_lat": 12}}
    data.update(update)
    return StudySpec.model_validate(data)


# --- spec and grid --------------------------------------------------------------------------------

def test_example_round_trips_through_yaml_and_json():
    s = example_study()
    for fmt in ("yaml", "json"):
        import yaml

        again = parse_spec(yaml.safe_load(dump_spec(s, fmt)), model=StudySpec)
        assert again.spec_hash() == s.spec_hash()
    assert s.n_points == math.prod(len(v) for _, v in s.dims()) <= 200


def errors(data) -> list[str]:
    with pytest.raises(SpecError) as e:
        parse_spec(data, model=StudySpec)
    return e.value.lines


def test_validation_errors_name_field_paths():
    d = example_study().model_dump(mode="json")
    d["axes"]["telescope"][1] = "Nonesuch"
    d["axes"]["tilt"] = [-5, "1 m"]
    lines = errors(d)
    assert any(x.startswith("axes.tilt.0:") for x in lines)
    assert any(x.startswith("axes.tilt.1:") and "length" in x for x in lines)
    d["axes"]["tilt"] = None
    lines = errors(d)
    assert lines[0].startswith("axes.telescope.1:") and "unknown telescope 'Nonesuch'" in lines[0]
    d = example_study().model_dump(mode="json")
    d["axes"]["nights"] = [3, 3]
    d["axes"]["target"] = ["Proxima Cen b"]
    lines = errors(d)
    assert any(x.startswith("axes.nights:") and "duplicate" in x for x in lines)
    assert any(x.startswith("axes.distance:") and "either" in x for x in lines)
    d = example_study().model_dump(mode="json")
    d["base"]["noise"] = {"kind": "snr", "snr": 5}
    d["axes"]["seed"] = [1, 2]
    lines = errors(d)
    assert any(x.startswith("axes.telescope:") and "link_budget" in x for x in lines)
    assert any(x.startswith("replicates:") for x in lines)


def test_grid_points_are_the_base_with_one_value_per_axis():
    s = small_study()
    assert [n for n, _ in s.dims()] == ["telescope", "nights", "replicate"] and s.shape == (2, 2, 2)
    spec = s.point_spec((1, 0, 1))
    assert spec.observer.telescope == "GBT" and spec.observation.nights == 1 and spec.seed == s.base.seed + 1
    assert spec.noise == s.base.noise and spec.target == s.base.target
    names = {s.point_spec(idx).name for _, idx in s.iter_points()}
    assert len(names) == s.n_points
    with pytest.raises(IndexError):
        s.point_spec((2, 0, 0))


def test_forward_key_ignores_exactly_what_only_sets_the_noise():
    s = small_study()
    a = s.point_spec((0, 0, 0))
    key = forward_key(forward_spec(a))
    same = [s.point_spec((1, 0, 1)),  # other telescope and seed
            a.model_copy(update={"noise": a.noise.model_copy(update={"eirp_per_person": 1.0})}),
            a.model_copy(update={"target": a.target.model_copy(update={"distance": 99.0})})]
    assert all(forward_key(forward_spec(x)) == key for x in same)
    differ = [s.point_spec((0, 1, 0)),  # nights
              a.model_copy(update={"target": a.target.model_copy(update={"planet": a.target.planet.model_copy(
                  update={"tilt": 0.0})})}),
              a.model_copy(update={"emission": a.emission.model_copy(update={"model": "delta"})})]
    assert all(forward_key(forward_spec(x)) != key for x in differ)
    # a ground telescope's site sets the observing windows: the key must keep it
    g = a.model_copy(update={"observer": a.observer.model_copy(update={"kind": "ground", "telescope": "GBT"}),
                             "target": a.target.model_copy(update={"name": "Barnard's star b"})})
    g2 = g.model_copy(update={"observer": g.observer.model_copy(update={"telescope": "SKA1-Mid"})})
    assert forward_key(forward_spec(g)) != forward_key(forward_spec(g2))


def test_shared_forward_product_matches_each_points_own_campaign_plan():
    """The cache is valid only if every point's own plan has the geometry's blocks and its σ."""
    from mission.campaign.planner import plan_campaign
    from mission.campaign.blocks import block_payload

    noise_keys = {"seed", "noise_sigma", "noise_kind", "noise_dof"}
    s = small_study(axes={"telescope": ["SKA1-Mid", "GBT"], "nights": [2]}, replicates=1)
    plan = plan_study(s)
    assert len(plan.geometries) == 1
    geo = plan.campaign_plan(plan.forward_keys[0])
    for p in plan.points:
        own = plan_campaign(s.point_spec(p.index))
        assert [{k: v for k, v in block_payload(own, b).items() if k not in noise_keys} for b in own.blocks] == \
               [{k: v for k, v in block_payload(geo, b).items() if k not in noise_keys} for b in geo.blocks]
        assert p.sigma == pytest.approx(own.blocks[0].noise_sigma, rel=1e-12)
    # σ ∝ SEFD: the link budget is the only place the telescope enters
    sig = {s.labels(p.index)["telescope"]: p.sigma for p in plan.points}
    assert sig["GBT"] / sig["SKA1-Mid"] == pytest.approx(SEFD["GBT"] / SEFD["SKA1-Mid"], rel=1e-12)
    for tel, sefd in SEFD.items():  # and σ is Eq. 17 computed by hand
        assert sig[tel] == pytest.approx(link_budget_sigma(sefd, s.base), rel=1e-9)


def test_snr_convention_sigma_matches_the_planner():
    from mission.campaign.planner import plan_campaign

    base = small_study().base.model_dump(mode="json")
    base["noise"] = {"kind": "snr", "snr": 7.0}
    s = StudySpec.model_validate({"name": "snr", "base": base, "axes": {"tilt": [0.0, 30.0]}})
    plan = plan_study(s)
    for p in plan.points:
        assert p.sigma == pytest.approx(plan_campaign(s.point_spec(p.index)).blocks[0].noise_sigma, rel=1e-12)
    assert [g.mirror for g in plan.geometries.values()].count(True) == 1  # tilt 0: observer in the equator


# --- normal-equation algebra and metric kernels -----------------------------------------------------

def test_cached_normal_equations_plus_noise_equal_a_fresh_accumulation():
    from workers.emission import HorizonBeam
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.inversion import NormalEquations, response_kernel

    rng = np.random.default_rng(0)
    planet = Planet(tilt=math.radians(25))
    freqs = FrequencyGrid.symmetric(1.8e-6, 40)
    times = TimeGrid.rotations(planet.period, 32)
    kernel = response_kernel(4, planet, HorizonBeam(), freqs)
    count = rng.integers(0, 4, times.n).astype(float)
    good = count > 0
    signal = rng.normal(size=(times.n, freqs.n))
    noise = rng.normal(size=(times.n, freqs.n))
    sigma = 0.3
    unit = np.where(good, 1 / np.sqrt(np.maximum(count, 1)), 1.0)[:, None]
    ne1 = NormalEquations(4).add_block(np.where(good[:, None], signal, np.nan), times, kernel, noise_sigma=unit,
                                       mask=good)
    fresh = NormalEquations(4).add_block(np.where(good[:, None], signal + noise, np.nan), times, kernel,
                                         noise_sigma=unit * sigma, mask=good)
    for known in (True, False):
        got = sm.noisy_normal_equations(ne1, signal, noise, times, kernel, count, sigma, known=known)
        np.testing.assert_allclose(got.H, fresh.H, rtol=1e-10, atol=1e-12 * np.abs(fresh.H).max())
        np.testing.assert_allclose(got.rhs, fresh.rhs, rtol=1e-10, atol=1e-12 * np.abs(fresh.rhs).max())
        assert got.dWd == pytest.approx(fresh.dWd, rel=1e-10) and got.n_data == fresh.n_data
        assert got.noise_known is known


def bump(lat0, lon0, lat, lon, width=0.25):
    d = sm.angular_distance(lat[:, None], lon[None, :], lat0, lon0)
    return np.exp(-0.5 * (d / width) ** 2)


def test_local_maxima_and_peaks_wrap_in_longitude():
    lat, lon = sm.metric_grid(8)
    m = bump(0.5, math.pi - 0.01, lat, lon) + 0.5 * bump(-0.7, 0.3, lat, lon)
    plat, plon, val = sm.top_peaks(m, lat, lon, 10)
    assert len(plat) == 2 and val[0] > val[1]
    assert sm.angular_distance(plat[0], plon[0], 0.5, math.pi - 0.01) < 0.1  # across the ±180° seam
    assert sm.angular_distance(plat[1], plon[1], -0.7, 0.3) < 0.1
    assert not sm.local_maxima(np.ones((4, 8))).any()  # a plateau has no maximum


def test_peak_recovery_radius_significance_and_mirror():
    lat, lon = sm.metric_grid(8)
    truth = bump(0.6, 1.0, lat, lon) + bump(-0.2, -2.0, lat, lon)
    plat, plon, _ = sm.top_peaks(truth, lat, lon, 10)
    small = np.full(truth.shape, 0.01)
    r = math.radians(22.5)
    assert sm.peak_recovery(truth, small, plat, plon, lat, lon, r) == 1.0
    assert sm.peak_recovery(truth, np.full(truth.shape, 10.0), plat, plon, lat, lon, r) == 0.0  # not significant
    shifted = bump(0.6, 1.0 + 2 * r, lat, lon) + bump(-0.2, -2.0, lat, lon)
    assert sm.peak_recovery(shifted, small, plat, plon, lat, lon, r) == 0.5
    mirrored = bump(-0.6, 1.0, lat, lon) + bump(0.2, -2.0, lat, lon)
    assert sm.peak_recovery(mirrored, small, plat, plon, lat, lon, r) == 0.0
    assert sm.peak_recovery(mirrored, small, plat, plon, lat, lon, r, mirror=True) == 1.0


def test_small_kernels():
    assert sm.angular_distance(0.0, 0.0, math.pi / 2, 0.0) == pytest.approx(math.pi / 2)
    assert sm.angular_distance(0.3, 0.0, -0.3, math.pi) == pytest.approx(math.pi)
    lat, _ = sm.metric_grid(6)
    north = np.where(lat[:, None] > 0, 2.0, 1.0) * np.ones((lat.size, 4))
    assert sm.area_mean(north, lat) == pytest.approx(1.5)
    assert sm.area_median(np.full((lat.size, 4), 3.0), lat) == 3.0
    mean, std, n = sm.replicate_stats(np.array([[1.0, 3.0], [2.0, np.nan]]))
    np.testing.assert_allclose(mean, [2.0, 2.0])
    assert std[0] == pytest.approx(math.sqrt(2)) and np.isnan(std[1]) and list(n) == [2, 1]
    x = np.array([10.0, 100.0, 1000.0])
    assert sm.min_value_for_quality(x, [0.1, 0.5, 0.95], 0.9) == pytest.approx(10 ** (2 + 0.4 / 0.45))
    assert sm.min_value_for_quality(x, [0.95, 0.96, 0.97], 0.9) == 10.0
    assert math.isnan(sm.min_value_for_quality(x, [0.1, 0.2, np.nan], 0.9))
    w = sm.gaussian_window(8, math.pi / 8)
    assert w[0] == 1.0 and np.all(np.diff(w) <= 0)


@pytest.fixture(scope="module", params=[0.0, 40.0, 170.0], ids=lambda p: f"phase{p:g}")
def standalone(request, tmp_path_factory):
    """One study point and its standalone campaign at phase_at_start = param, plus an outside
    reference for both (it shares neither ``stack_inputs`` nor the planner's phase0): the stack
    built here with numpy from the campaign store's raw rows, folded on the rotation phase Ω t
    (t since the campaign start, Ω from the spec's period), each row weighted by the link-budget
    σ of Eq. 17 computed by hand, and inverted with the spec's phase_at_start as ψ₀ (README time
    origin: ψ = Ω t + phase_at_start). σ is taken as known everywhere: the study's
    ``noise_scale = "known"`` is the campaign's ``inversion.noise_scale = "known"``."""
    import types

    import xarray as xr
    import zarr
    from distributed import Client, LocalCluster

    from mission.campaign.planner import plan_campaign
    from mission.campaign.blocks import run_blocks
    from mission.campaign.mapping import invert_to_store
    from mission.campaign.stacking import stack_inputs, stack_store
    from mission.study.run import _submit_forward
    from workers.emission import HorizonBeam
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.harmonics import lm_arrays
    from workers.inversion import invert
    from workers.map_product import alm_from_dataset

    phase_deg = request.param
    base = small_study().base.model_dump(mode="json")
    base["target"]["planet"]["phase_at_start"] = phase_deg
    base["inversion"]["noise_scale"] = "known"
    s = small_study(base=base, axes={"nights": [2]}, replicates=1, noise_scale="known", outputs={})
    spec = s.point_spec((0, 0))
    cplan = plan_campaign(spec)
    out = str(tmp_path_factory.mktemp("standalone") / "campaign.zarr")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as client:
        run_blocks(cplan, out, client)
        stack_store(cplan, out, client)
        splan = plan_study(s)
        fp = _submit_forward(client, splan, splan.forward_keys[0], None, "t")[0].result()
    got, _, count = solve_point(fp, splan.points[0].sigma, spec.seed, known_noise=True)
    g = zarr.open_group(out, mode="r")
    raw, t = np.asarray(g["power"][...], float), np.asarray(g["time"][...], float)
    o, pl = spec.observation, spec.target.planet
    rest = FrequencyGrid.symmetric(o.span, o.channels)
    np.testing.assert_allclose(g["frequency"][...], np.broadcast_to(rest.centers, g["frequency"].shape), rtol=1e-12)
    assert not np.any(g["beta"][...])  # a distant observer without an orbit: no Doppler term to undo
    period = pl.rotation_period * 3600
    n_phase = int(round(period / o.time_step))
    k = np.floor((2 * np.pi * t / period) % (2 * np.pi) / (2 * np.pi / n_phase)).astype(int) % n_phase
    n = np.bincount(k.ravel(), minlength=n_phase)
    stack = np.stack([np.bincount(k.ravel(), raw[..., j].ravel(), minlength=n_phase) for j in range(rest.n)], 1)
    np.testing.assert_array_equal(n, 2)  # two whole rotations, one row per bin each
    sigma = link_budget_sigma(SEFD["SKA1-Mid"], spec) / np.sqrt(n)
    planet = Planet(pl.radius * 1e3, period, math.radians(pl.tilt), math.radians(pl.azimuth))
    lmax = spec.inversion.lmax
    ref = invert(stack / n[:, None], TimeGrid(0.0, period / n_phase, n_phase), rest, planet,
                 HorizonBeam(math.radians(spec.emission.beam_width)), lmax,
                 noise_sigma=sigma[:, None] * np.ones((1, rest.n)), phase0=math.radians(phase_deg), noise_scale="known")
    c_power = stack_inputs(cplan, out)[0]
    l, mm = lm_arrays(lmax)

    def campaign_map(scale):  # the campaign's own map, with inversion.noise_scale = scale
        inv = spec.inversion.model_copy(update={"noise_scale": scale})
        invert_to_store(plan_campaign(spec.model_copy(update={"inversion": inv})), out, plot=False)
        with xr.open_zarr(out, group="map", consolidated=False) as m:
            m = m.load()
        return types.SimpleNamespace(alm=alm_from_dataset(m), alm_sigma=m["alm_sigma"].values[l, mm + lmax])

    estimated = (solve_point(fp, splan.points[0].sigma, spec.seed, known_noise=False)[0], campaign_map("estimated"))
    return types.SimpleNamespace(phase_deg=phase_deg, lmax=lmax, n_phase=n_phase, count=count, stack=stack / n[:, None],
                                 c_power=c_power, got=got, ref=ref, own=campaign_map("known"), estimated=estimated)


def test_campaign_map_matches_a_numpy_stack_reference(standalone):
    """The campaign's own stack is the numpy one (folded in ψ: rolled by the start phase in whole
    bins); the reference map sits on the catalogue truth (sph_harm_y; best-fit rotation within 3°,
    measured 0.3°, −0.9°: l ≤ 8 resolves ~20°); the campaign's map is the reference up to a
    rotation of half a phase bin (it bins in ψ, not Ω t), and equal to it at phase 0."""
    from workers.transmitters import cities

    r, lmax = standalone, standalone.lmax
    roll = int(np.floor(math.radians(r.phase_deg) / (2 * np.pi / r.n_phase) + 0.5))
    np.testing.assert_allclose(r.c_power, np.roll(r.stack, roll, axis=0), rtol=1e-6, atol=1e-6 * np.abs(r.stack).max())
    truth = np.where(r.ref.constrained, catalogue_alm(cities(), lmax), 0.0)
    assert abs(best_rotation(np.where(r.ref.constrained, r.ref.alm, 0.0), truth, lmax)) <= 3.0
    delta = best_rotation(r.own.alm, r.ref.alm, lmax)
    assert abs(delta) <= 0.5 * 360.0 / r.n_phase + 1e-9, f"campaign map rotated by {delta:.2f} deg"
    if r.phase_deg == 0.0:  # the same rows in the same bins: equal but for the store's float32
        np.testing.assert_allclose(r.own.alm, r.ref.alm, atol=1e-4 * np.abs(r.ref.alm).max())
        np.testing.assert_allclose(r.own.alm_sigma, r.ref.alm_sigma, rtol=1e-3)


def test_study_point_equals_its_standalone_campaign(standalone):
    """A grid point is its campaign's map (same spec, same seed): with σ taken as known, the
    same map as the numpy-stack reference (up to half a phase bin of rotation; equal at phase 0)
    and as the campaign's own ``invert_to_store``; with the noise scale estimated (the default
    of both), the campaign's map too."""
    r, lmax = standalone, standalone.lmax
    np.testing.assert_array_equal(r.count, 2)
    delta = best_rotation(r.got.alm, r.ref.alm, lmax)
    assert abs(delta) <= 0.5 * 360.0 / r.n_phase + 1e-9, f"study map rotated by {delta:.2f} deg against the reference"
    if r.phase_deg == 0.0:
        np.testing.assert_allclose(r.got.alm, r.ref.alm, atol=1e-4 * np.abs(r.ref.alm).max())
        np.testing.assert_allclose(r.got.alm_sigma, r.ref.alm_sigma, rtol=1e-3)
    np.testing.assert_allclose(r.got.alm, r.own.alm, atol=1e-4 * np.abs(r.own.alm).max())
    np.testing.assert_allclose(r.got.alm_sigma, r.own.alm_sigma, rtol=1e-3)
    got, own = r.estimated  # the default: the noise scale fitted by evidence, in the study as in the campaign
    np.testing.assert_allclose(got.alm, own.alm, atol=1e-4 * np.abs(own.alm).max())
    np.testing.assert_allclose(got.alm_sigma, own.alm_sigma, rtol=1e-3)


# --- runs on a real multi-process cluster -------------------------------------------------------------

@pytest.fixture(scope="module")
def client(cluster):
    c = cluster.client()
    yield c
    c.close()


@pytest.fixture(scope="module")
def study_run(client, tmp_path_factory):
    s = small_study()
    store = str(tmp_path_factory.mktemp("study") / "small.zarr")
    res = run_study(s, store, client, batch=3)
    return s, store, res


@pytest.mark.cluster
def test_cache_is_hit_and_every_point_is_done(study_run):
    s, store, res = study_run
    assert sorted(res.computed) == list(range(s.n_points)) and res.skipped == []
    # 2 night counts → 2 forward products (1 + 4 block tasks) shared by 8 campaigns
    assert res.forward_computed == 2 and res.forward_blocks == 1 + 4
    assert res.forward_shared == s.n_points - 2 and res.forward_loaded == 0
    assert len(complete_forward_keys(store)) == 2
    ds = open_study(store)
    assert ds["done"].values.all() and ds["n_done"].values.min() == 2
    assert ds["map_correlation"].dims == ("telescope", "nights", "replicate")
    assert ds["median_sigma"].attrs["units"] == "population sr-1" and ds["nights"].attrs["units"] == "1"
    maps = zarr.open_group(store, mode="r")["intensity"][...]
    assert maps.shape == (2, 2, 2, 12, 24) and np.isfinite(maps).all()


def link_budget_sigma(sefd_jy, spec):
    """Paper Eq. 17's radiometer σ of one pixel, by hand: SEFD √(Δν/(n_pol Δt)) · 4π d² / EIRP per person."""
    o, pc = spec.observation, 3.0856775814913673e16
    dnu = 2 * o.span / o.channels * o.f0 * 1e9
    return sefd_jy * 1e-26 * math.sqrt(dnu / (spec.noise.npol * o.time_step)) * 4 * math.pi \
        * (spec.target.distance * pc) ** 2 / spec.noise.eirp_per_person


@pytest.mark.cluster
def test_reported_snr_scales_with_sefd_and_sqrt_nights(study_run):
    """Each point got its telescope's σ and its night count, and the values are the link budget.

    Outside reference: σ from Eq. 17 typed in here (SEFD in Jy, 10 pc, 1000 W per person, the
    spec's channel and time step) and the brightest pixel of one rotation simulated here from
    the city catalogue: one night's stack has one row per phase bin, so SNR = max S / σ.
    (The measured growth of the stack's SNR as √N is tested on real noise in test_stacking.)
    """
    from workers.emission import HorizonBeam
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.spectrogram import synthesize_catalog
    from workers.transmitters import cities

    s, store, _ = study_run
    spec, o = s.base, s.base.observation
    period = spec.target.planet.rotation_period * 3600
    n_phase = int(round(period / o.time_step))
    peak = synthesize_catalog(cities(), HorizonBeam(math.radians(spec.emission.beam_width)),
                              Planet(spec.target.planet.radius * 1e3, period, math.radians(spec.target.planet.tilt)),
                              TimeGrid.rotations(period, n_phase), FrequencyGrid.symmetric(o.span, o.channels)).max()
    snr = open_study(store)["snr_peak_mean"]
    for tel, sefd in SEFD.items():
        np.testing.assert_allclose(snr.sel(telescope=tel, nights=1), peak / link_budget_sigma(sefd, spec), rtol=1e-6)
    ska, gbt = snr.sel(telescope="SKA1-Mid"), snr.sel(telescope="GBT")
    np.testing.assert_allclose(ska / gbt, SEFD["GBT"] / SEFD["SKA1-Mid"], rtol=1e-9)  # σ ∝ SEFD
    n1, n4 = snr.sel(nights=1), snr.sel(nights=4)
    np.testing.assert_allclose(n4 / n1, 2.0, rtol=1e-9)  # co-adding N whole rotations: √N


@pytest.mark.cluster
def test_quality_increases_with_nights_and_sensitivity(study_run):
    _, store, _ = study_run
    ds = open_study(store)
    for name in ("map_correlation_mean", "map_snr_mean"):
        q = ds[name]
        assert (q.sel(nights=4) > q.sel(nights=1)).all(), name
        order = np.argsort(ds["sefd"].values)  # most sensitive first
        for n in ds.nights.values:
            assert np.all(np.diff(q.sel(nights=n).values[order]) < 0), name
    peaks = ds["peaks_recovered_mean"]
    assert (peaks.sel(nights=4) >= peaks.sel(nights=1)).all()
    assert (peaks.sel(telescope="SKA1-Mid") >= peaks.sel(telescope="GBT")).all()


@pytest.mark.cluster
def test_without_the_cache_every_point_recomputes_and_results_are_identical(study_run, client, tmp_path):
    s, store, _ = study_run
    res = run_study(s, str(tmp_path / "nocache.zarr"), client, cache=False, batch=4)
    assert res.forward_computed == s.n_points and res.forward_blocks == 4 * (1 + 4)
    a, b = open_study(store), open_study(str(tmp_path / "nocache.zarr"))
    for name in ("snr_peak", "map_correlation", "peaks_recovered", "median_sigma"):
        np.testing.assert_array_equal(a[name].values, b[name].values)


@pytest.mark.cluster
def test_resume_skips_finished_points_and_reads_stored_forward_products(client, tmp_path):
    s = small_study(outputs={})
    store = str(tmp_path / "resume.zarr")
    cancel = threading.Event()

    def progress(done, total):
        if done >= 3:
            cancel.set()

    with pytest.raises(StudyCancelled):
        run_study(s, store, client, batch=2, flush_every=1, cancel=cancel, on_progress=progress)
    done_before = zarr.open_group(store, mode="r")["done"][...].astype(bool)
    n_before = int(done_before.sum())
    assert 3 <= n_before < s.n_points
    # a forward product already executing when the run was cancelled still finishes and writes
    # itself: read what is stored only once nothing of the cancelled run is left on the workers
    wait_until_settled(client, "study-")
    stored = complete_forward_keys(store)
    assert len(stored) >= 1
    res = run_study(s, store, client, batch=2)
    flat_done = {int(i) for i in np.flatnonzero(done_before.ravel())}
    assert set(res.skipped) == flat_done and set(res.computed).isdisjoint(flat_done)
    assert len(res.computed) == s.n_points - n_before
    assert res.forward_computed == 2 - len(stored) and res.forward_loaded >= 1
    again = run_study(s, store, client)
    assert again.computed == [] and len(again.skipped) == s.n_points and again.forward_computed == 0


@pytest.mark.cluster
def test_a_store_of_another_study_is_refused(study_run, client):
    from mission.campaign.store import StoreMismatch

    _, store, _ = study_run
    with pytest.raises(StoreMismatch, match="refusing to overwrite"):
        run_study(small_study(replicates=3), store, client)


# --- command line ------------------------------------------------------------------------------------

def test_cli_example_and_validate(tmp_path):
    r = CliRunner().invoke(main, ["study", "example", "--format", "json"])
    assert r.exit_code == 0
    good = tmp_path / "good.json"
    good.write_text(r.output)
    r = CliRunner().invoke(main, ["study", "validate", str(good)])
    assert r.exit_code == 0 and "valid study" in r.output and "108 campaigns" in r.output
    d = json.loads(good.read_text())
    d["axes"]["telescope"].append("Nonesuch")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    r = CliRunner().invoke(main, ["study", "validate", str(bad)])
    assert r.exit_code == 2 and "axes.telescope.3: 'Nonesuch'" in r.output


@pytest.mark.cluster
def test_cli_run_on_a_scheduler_and_report(study_run, cluster, tmp_path):
    spec = tmp_path / "tiny.yaml"
    spec.write_text(dump_spec(small_study(axes={"telescope": ["SKA1-Mid", "GBT"]}, replicates=1, outputs={})))
    out = tmp_path / "tiny.zarr"
    r = CliRunner().invoke(main, ["study", "run", str(spec), "--out", str(out), "--scheduler", cluster.address])
    assert r.exit_code == 0, r.output
    assert "2 computed, 0 already done" in r.output and "forward products: 1 computed" in r.output
    _, store, _ = study_run
    csv = tmp_path / "small.csv"
    r = CliRunner().invoke(main, ["study", "report", store, "--csv", str(csv)])
    assert r.exit_code == 0, r.output
    assert "telescope" in r.output and "map corr" in r.output and "8/8 campaigns done" in r.output
    assert len(csv.read_text().splitlines()) == 1 + 4
    base = store.removesuffix(".zarr")
    import os

    assert os.path.exists(f"{base}_quality_vs_nights.png")
    assert "requirements plot skipped" in r.output
    # the same report as one JSON document (issue 17); its rows are the printed table's
    import json

    r = CliRunner().invoke(main, ["study", "report", store, "--no-plots", "--format", "json"])
    doc = json.loads(r.stdout)
    assert doc["done"] == doc["total"] == 8 and len(doc["rows"]) == 4 and doc["written"] == []


# --- issue 16: one correlation metric, checked against scipy's Y_lm on a grid ----------------------------

def _sph_map(alm, lmax, lat, lon):
    """Real map Σ a_lm Y_lm with scipy.special.sph_harm_y (polar = π/2 − lat), independent of workers.harmonics."""
    from scipy.special import sph_harm_y

    polar, az = np.meshgrid(np.pi / 2 - lat, lon, indexing="ij")
    out = np.zeros(polar.shape, complex)
    for l in range(lmax + 1):
        for m in range(-l, l + 1):
            out += alm[l * l + l + m] * sph_harm_y(l, m, polar, az)
    return out.real


def test_the_one_map_correlation_equals_a_grid_correlation_made_with_scipy():
    """`mode corr` and `map corr` were identical in every row: by Parseval they are one metric.

    The study keeps one, ``map_correlation``, and it must equal the area-weighted Pearson
    correlation of the two maps (made from the constrained modes, l ≥ 1) synthesised with
    scipy.special.sph_harm_y on a fine lat/lon grid.
    """
    from workers.blocks import cached_catalog
    from workers.inversion import InversionResult, truth_alm
    from workers.harmonics import lm_arrays

    lmax = 8
    truth = truth_alm(cached_catalog("cities", 100_000), lmax)
    l, m = lm_arrays(lmax)
    rng = np.random.default_rng(3)
    noise = (rng.normal(size=truth.size) + 1j * rng.normal(size=truth.size)) * 0.6 * np.abs(truth[l >= 1]).mean()
    pos = np.where(m >= 0, noise, 0)
    neg = np.array([(-1) ** abs(mm) * np.conj(pos[ll * ll + ll - mm]) if mm < 0 else 0 for ll, mm in zip(l, m)])
    alm = truth + pos + neg
    alm[m == 0] = alm[m == 0].real + 0j
    modes = (m != 0) & ~((l == 5) & (np.abs(m) == 2))  # a tilted geometry's unconstrained modes, say
    res = InversionResult("regularized", lmax, alm, np.full(alm.size, 0.1), modes, np.zeros(alm.size), 1.0, "x",
                          np.zeros((lmax + 1, 1)), np.arange(lmax + 1))
    sig = np.zeros((4, 2 * 4))
    got = sm.point_metrics(res, truth, signal=sig, row_weight=np.ones(4), sigma=1.0, modes=modes)
    corr = [k for k in sm.METRICS if "correlation" in k]
    assert corr == ["map_correlation", "full_map_correlation"], f"correlation metrics {corr}: one per mode set " \
        "(the constrained modes, every mode), never two of one set (one metric by Parseval)"
    n = 180
    lat = -np.pi / 2 + np.pi * (np.arange(n) + 0.5) / n
    lon = 2 * np.pi * (np.arange(2 * n) + 0.5) / (2 * n)
    refs = {}
    for name, sel in (("map_correlation", modes & (l >= 1)), ("full_map_correlation", l >= 1)):
        A, T = _sph_map(np.where(sel, alm, 0), lmax, lat, lon), _sph_map(np.where(sel, truth, 0), lmax, lat, lon)
        w = np.cos(lat)[:, None] * np.ones_like(A)
        A, T = A - np.average(A, weights=w), T - np.average(T, weights=w)
        refs[name] = np.average(A * T, weights=w) / np.sqrt(np.average(A * A, weights=w) * np.average(T * T, weights=w))
        assert 0.3 < refs[name] < 0.95  # a hard case: neither perfect nor noise
        assert got[name] == pytest.approx(refs[name], abs=2e-4), name
    assert abs(refs["map_correlation"] - refs["full_map_correlation"]) > 1e-3  # two different mode sets


# --- issue 16: the planner's answer ----------------------------------------------------------------------

def test_requirement_brackets_every_entry():
    from mission.study import requirement

    x = np.array([100.0, 1000.0, 10000.0])
    std = np.full(3, 0.01)
    r = requirement(x, [0.5, 0.8, 0.95], std, 0.9, 0.96, "W")
    # closed form: linear in log10 x between 1000 (0.8) and 10000 (0.95)
    assert r["bound"] == "interpolated" and r["value"] == pytest.approx(10 ** (3 + 0.1 / 0.15))
    assert (r["lo"]["x"], r["hi"]["x"]) == (1000.0, 10000.0) and "between 1000 W: q=0.800 and 1e+04 W" in r["text"]
    r = requirement(x, [0.92, 0.94, 0.95], std, 0.9, 0.96, "W")
    assert r["bound"] == "at_most" and r["text"].startswith("≤ 100 W (met at the lowest grid value")
    r = requirement(x, [0.5, 0.6, 0.7], std, 0.9, 0.96, "W")
    assert r["bound"] == "more_than" and r["value"] is None and r["text"].startswith("> 1e+04 W (not met on the grid")
    r = requirement(x, [0.5, 0.6, 0.7], std, 0.95, 0.949, "W")
    assert r["bound"] == "above_ceiling" and "ceiling 0.949" in r["text"]
    r = requirement(x * 3.0, [0.5, 0.8, 0.95], std, 0.9, 0.96, "kW", factor=1e-3)  # printed in the spec's unit
    assert r["lo"]["x"] == pytest.approx(3.0) and "3 kW" in r["text"]


def test_axis_units_are_kept_as_the_spec_wrote_them():
    s = small_study(axes={"distance": ["5 lyr", "10 lyr"], "eirp_per_person": ["1 kW", "10 kW"]})
    assert s.axes.units == {"distance": "lyr", "eirp_per_person": "kW"}
    assert s.axes.distance[1] == pytest.approx(3.06601, rel=1e-5)  # stored in pc ...
    unit, factor = s.axes.display("distance")
    assert unit == "lyr" and s.axes.distance[1] * factor == pytest.approx(10.0, rel=1e-12)  # ... printed in lyr
    again = StudySpec.model_validate(s.model_dump(mode="json"))
    assert again.axes.units == s.axes.units and again.spec_hash() == s.spec_hash()
    lines = errors({**s.model_dump(mode="json"), "axes": {"distance": [3.0], "units": {"distance": "kg"}}})
    assert any(x.startswith("axes.units.distance:") and "not a unit of pc" in x for x in lines)


GBT_STUDY = {"telescope": ["GBT"], "distance": ["10 lyr"], "nights": [1, 3], "eirp_per_person": ["300 W", "3000 W"]}


@pytest.fixture(scope="module")
def answer_run(client, tmp_path_factory):
    s = small_study(axes=GBT_STUDY, outputs={})
    store = str(tmp_path_factory.mktemp("answer") / "gbt.zarr")
    run_study(s, store, client, batch=4)
    return s, store


def _direct_quality(client, spec, store, key, tmp):
    """Quality of one grid point from a direct campaign run (blocks, stack, map on Dask) — not the study code."""
    import xarray as xr

    from mission.campaign.pipeline import run_campaign
    from mission.campaign.planner import plan_campaign
    from mission.study import load_forward
    from workers.blocks import cached_catalog
    from workers.inversion import mode_correlation, truth_alm
    from workers.map_product import alm_from_dataset

    out = str(tmp / f"{spec.name}.zarr")
    run_campaign(plan_campaign(spec), out, client, plots=False)
    with xr.open_zarr(out, group="map", consolidated=False) as m:
        alm = alm_from_dataset(m.load())
    lmax = spec.inversion.lmax
    truth = truth_alm(cached_catalog(spec.transmitters.catalog_spec(), spec.transmitters.min_population), lmax)
    return mode_correlation(alm, truth, load_forward(store, key).modes, lmax=lmax, l_min=1)


@pytest.mark.cluster
def test_answer_agrees_with_direct_campaign_runs_at_two_grid_points(answer_run, client, tmp_path):
    """The answer's minimum EIRP at 1 night is bracketed by 300 W and 3000 W; direct campaigns there agree."""
    from mission.study import answer

    s, store = answer_run
    ds = open_study(store)
    ans = answer(ds, "map_correlation", 0.9, store)
    (g,) = ans["groups"]
    assert g["labels"] == {"telescope": "GBT", "sefd": "10 Jy", "distance": "10 lyr"}
    at1 = next(r for r in g["min_eirp"] if r["nights"] == 1)["requirement"]
    assert at1["bound"] == "interpolated" and (at1["lo"]["x"], at1["hi"]["x"]) == (300.0, 3000.0)
    plan = plan_study(s)
    keys = json.loads(ds.attrs["forward_keys"])
    direct = {}
    for e in (0, 1):
        for r in range(2):
            idx = (0, 0, 0, e, r)  # telescope, distance, nights=1, eirp, replicate
            spec = s.point_spec(idx).model_copy(update={"inversion": s.base.inversion})
            key = keys[int(ds["forward_id"].values[idx])]
            direct[e, r] = _direct_quality(client, spec, store, key, tmp_path)
            study_q = float(ds["map_correlation"].values[idx])
            assert direct[e, r] == pytest.approx(study_q, abs=2e-3), (e, r)  # same seed: same noise, same map
        mean, std = ds["map_correlation_mean"].values[0, 0, 0, e], ds["map_correlation_std"].values[0, 0, 0, e]
        assert abs(np.mean([direct[e, 0], direct[e, 1]]) - mean) <= max(std, 1e-3)  # within the replicate scatter
    assert np.mean([direct[0, r] for r in range(2)]) < 0.9 <= np.mean([direct[1, r] for r in range(2)])
    assert plan.n_points == s.n_points


@pytest.mark.cluster
def test_answer_brackets_ceiling_and_units_from_the_cli(answer_run):
    s, store = answer_run
    # the bracket mechanics on the constrained quality (the figures below were measured with it)
    r = CliRunner().invoke(main, ["study", "answer", store, "--threshold", "0.95", "--quality", "constrained",
                                  "--format", "json"])
    assert r.exit_code == 0, r.output
    ans = json.loads(r.output)
    assert ans["quality"]["name"] == "constrained"
    (g,) = ans["groups"]
    assert ans["eirp_unit"] == "W" and ans["nights_unit"] == "blocks"
    bounds = {(row["eirp"], row["requirement"]["bound"]) for row in g["min_nights"]}
    # measured replicate means: q(300 W) = 0.80, 0.90 at 1, 3 blocks; q(3000 W) = 0.99 at both
    assert bounds == {(300.0, "more_than"), (3000.0, "at_most")}
    assert 0.95 < g["ceiling"] < 1.0 and g["lift"] == []  # measured 0.994
    r = CliRunner().invoke(main, ["study", "answer", store, "--threshold", "0.999", "--quality", "constrained"])
    assert r.exit_code == 0, r.output
    assert "ABOVE the ceiling" in r.output and "never (threshold 0.999 > noise-free ceiling" in r.output
    assert "axes.lmax" in r.output and "SEFD only, continuous tracking" in r.output
    csv_path = store.removesuffix(".zarr") + ".csv"
    r = CliRunner().invoke(main, ["study", "report", store, "--plots", "--csv", csv_path])
    assert r.exit_code == 0, r.output
    import csv

    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    assert {float(x["distance [lyr]"]) for x in rows} == {10.0} and "map_correlation_mean [1]" in rows[0]
    assert {float(x["eirp_per_person [W]"]) for x in rows} == {300.0, 3000.0} and "sefd [Jy]" in rows[0]
    assert "distance [lyr]" in r.output and " 10 " in r.output and "3.066" not in r.output
    assert "eirp_per_person [W]" in r.output and "mode corr" not in r.output
    assert "full corr [1]" in r.output and "constrained corr [1]" in r.output
    import os

    assert os.path.exists(store.removesuffix(".zarr") + "_requirements.png")


@pytest.mark.cluster
def test_the_study_store_opens_with_open_datatree(answer_run):
    import xarray as xr

    _, store = answer_run
    tree = xr.open_datatree(store, engine="zarr", consolidated=False)
    assert tree["map_correlation"].dims == ("telescope", "distance", "nights", "eirp_per_person", "replicate")
    fwd = tree["forward"]
    assert len(fwd.children) == 2
    for child in fwd.children.values():
        assert child.attrs["complete"] and "map_correlation" in child.attrs["ceiling"]
        assert child["H"].ndim == 2


def test_ground_example_observing_hours_match_astropy_altaz_windows():
    """Each site's windows on Ross 128 b, from astropy AltAz directly (1-min sampling), match the plan."""
    import astropy.units as u
    from astropy.coordinates import AltAz, EarthLocation, SkyCoord
    from astropy.time import Time

    from mission.campaign.ephemeris import configure_offline

    configure_offline()
    s = example_study("ground")
    assert s.base.observer.kind == "ground" and s.base.target.name == "Ross 128 b"
    s = s.model_copy(update={"axes": s.axes.model_copy(update={"nights": [3]}), "replicates": 1})
    plan = plan_study(StudySpec.model_validate(s.model_dump(mode="json")))
    site = {"SKA1-Mid": (-30.7211, 21.4111, 1050, 15), "FAST": (25.6531, 106.8567, 1000, 50),
            "GBT": (38.4331, -79.8398, 824, 6)}  # lat, lon [deg], height [m], elevation limit [deg]
    star = SkyCoord(ra=176.93499 * u.deg, dec=0.80456 * u.deg)
    start = Time(s.base.observation.start, scale="utc")
    t = start + np.arange(0, 3 * 1440 + 1) * u.min
    step = s.base.observation.time_step
    hours = {}
    for g in plan.geometries.values():
        name = g.spec.observer.telescope
        lat, lon, h, el = site[name]
        loc = EarthLocation(lat=lat * u.deg, lon=lon * u.deg, height=h * u.m)
        up = star.transform_to(AltAz(obstime=t, location=loc)).alt.deg >= el
        edges = np.flatnonzero(np.diff(up.astype(int)))  # contiguous windows over the 3 nights
        bounds = np.concatenate([[0] if up[0] else [], edges + 1, [up.size] if up[-1] else []]).astype(int)
        windows = [(b - a) * 60.0 for a, b in zip(bounds[::2], bounds[1::2])]
        assert len(windows) == g.n_blocks, name
        for ref, got in zip(windows, g.blocks_s):  # a block holds whole time steps of its window
            assert ref - step - 120 <= got <= ref + 120, (name, ref / 3600, got / 3600)
        hours[name] = sum(windows) / 3 / 3600
    # real sites differ: FAST's 50 deg limit gives the shortest nights, GBT's 6 deg the longest
    assert hours["FAST"] < 5 < hours["SKA1-Mid"] < hours["GBT"] < 12


def _req_key(req) -> float:
    """A requirement as a number to order: ≤ x → x, ≈ v → v, not met → inf."""
    return {"at_most": lambda: req["hi"]["x"], "interpolated": lambda: req["value"]}.get(
        req["bound"], lambda: math.inf)()


@pytest.mark.slow
@pytest.mark.cluster
def test_example_is_monotone_beyond_replicate_scatter(client, tmp_path):
    """On the (SEFD-only) example: more nights never need more EIRP, a lower SEFD never needs more
    nights, and quality never falls with nights or sensitivity by more than the replicate scatter."""
    from mission.study import answer

    s = example_study()
    store = str(tmp_path / "example.zarr")
    run_study(s, store, client, batch=16)
    ds = open_study(store)
    q, sd = ds["map_correlation_mean"], ds["map_correlation_std"].fillna(0)
    tol = lambda a, b: 3 * np.hypot(a, b) + 2e-3  # noqa: E731
    for k in range(ds.sizes["nights"] - 1):
        a, b = q.isel(nights=k), q.isel(nights=k + 1)
        assert (b >= a - tol(sd.isel(nights=k), sd.isel(nights=k + 1))).all(), "quality fell with more nights"
    order = np.argsort(ds["sefd"].values)
    for k in range(len(order) - 1):
        a, b = q.isel(telescope=order[k]), q.isel(telescope=order[k + 1])  # a: the more sensitive
        assert (a >= b - tol(sd.isel(telescope=order[k]), sd.isel(telescope=order[k + 1]))).all(), \
            "a more sensitive telescope did worse"
    ans = answer(ds, "map_correlation", 0.9, store)
    by = {(g["labels"]["telescope"], g["labels"]["distance"]): g for g in ans["groups"]}
    for g in ans["groups"]:
        keys = [_req_key(r["requirement"]) for r in g["min_eirp"]]  # in nights order
        assert all(b <= a * 1.02 for a, b in zip(keys, keys[1:])), (g["labels"], keys)
    sefd = dict(zip(ds["telescope"].values, ds["sefd"].values))
    tels = sorted(sefd, key=sefd.get)
    for d in {k[1] for k in by}:
        for lo, hi in zip(tels, tels[1:]):  # lo: lower SEFD
            for ra, rb in zip(by[lo, d]["min_nights"], by[hi, d]["min_nights"]):
                assert _req_key(ra["requirement"]) <= _req_key(rb["requirement"]) * 1.02, (lo, hi, d, ra, rb)
    assert ans["groups"][0]["ceiling"] == pytest.approx(0.994, abs=0.01)  # the README's figure


def test_a_ceiling_that_noisy_points_beat_is_not_called_a_bound():
    """Ground sites (poor phase coverage): the inversion got worse with SNR, GBT 0.60 at 300 W vs 0.04 noise-free."""
    import xarray as xr

    from mission.study.answer import _ceiling_is_bound

    dims = ("nights", "eirp_per_person")
    std = xr.DataArray(np.full((2, 3), 0.01), dims=dims)
    ceil = xr.DataArray(np.full((2, 3), 0.041), dims=dims)
    assert not _ceiling_is_bound(xr.DataArray([[0.60, 0.52, 0.0], [0.66, 0.0, 0.03]], dims=dims), std, ceil)
    assert _ceiling_is_bound(xr.DataArray([[0.03, 0.04, 0.05], [0.02, 0.04, 0.041]], dims=dims), std, ceil)


@pytest.mark.cluster
def test_progress_never_counts_a_point_the_store_does_not_hold(client, tmp_path):
    """The service shows ``done_points`` from this callback as "grid points whose metrics are in
    the store": at every call the store's own ``done`` flags (read back with zarr, not through the
    runner) must hold at least that many points, or a crash right after loses points the user saw
    done. Before: 4 shown, 2 stored (the service's SIGKILL test)."""
    seen = []

    def on_progress(done, total):
        g = zarr.open_group(store, mode="r")
        seen.append((done, int(np.count_nonzero(g["done"][...])), total))

    store = str(tmp_path / "p.zarr")
    run_study(small_study(), store, client, batch=2, on_progress=on_progress, flush_every=3, flush_seconds=1e9)
    assert seen and seen[-1][0] == seen[-1][2] == 8
    assert all(stored >= done for done, stored, _ in seen), seen
