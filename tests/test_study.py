"""Trade studies: spec and grid, forward-product cache, metric kernels, runs on real processes."""
import json
import math
import threading

import numpy as np
import pytest
import zarr
from click.testing import CliRunner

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


def test_study_point_equals_its_standalone_campaign(tmp_path):
    """With the radiometer σ taken as known, a grid point is the campaign's stacked, inverted map."""
    from distributed import Client, LocalCluster

    from mission.campaign.stacking import stack_inputs
    from mission.campaign.planner import plan_campaign
    from mission.campaign.blocks import run_blocks
    from mission.campaign.stacking import stack_store
    from mission.study.run import _submit_forward
    from workers.inversion import invert

    s = small_study(axes={"nights": [2]}, replicates=1, noise_scale="known", outputs={})
    spec = s.point_spec((0, 0))
    cplan = plan_campaign(spec)
    out = str(tmp_path / "campaign.zarr")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc, \
            Client(lc) as client:
        run_blocks(cplan, out, client)
        stack_store(cplan, out, client)
        splan = plan_study(s)
        fp = _submit_forward(client, splan, splan.forward_keys[0], None, "t")[0].result()
    power, times, freqs, planet, sigma, phase0 = stack_inputs(cplan, out)
    good = np.all(np.isfinite(power), axis=1)
    ref = invert(np.where(good[:, None], power, np.nan), times, freqs, planet, cplan.model, spec.inversion.lmax,
                 noise_sigma=np.where(good, sigma, 1.0)[:, None] * np.ones_like(power), mask=good, phase0=phase0,
                 fit_lmax=spec.inversion.lmax, noise_scale="known")  # the study point's band-limited model
    got, signal, count = solve_point(fp, splan.points[0].sigma, spec.seed, known_noise=True)
    np.testing.assert_array_equal(count, 2)
    # the campaign store keeps float32 spectra; the study stays in float64
    scale = np.abs(ref.alm).max()
    np.testing.assert_allclose(got.alm, ref.alm, atol=1e-4 * scale)
    np.testing.assert_allclose(got.alm_sigma, ref.alm_sigma, rtol=1e-3)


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
    assert ds["mode_correlation"].dims == ("telescope", "nights", "replicate")
    assert ds["median_sigma"].attrs["units"] == "population sr-1" and ds["nights"].attrs["units"] == "1"
    maps = zarr.open_group(store, mode="r")["intensity"][...]
    assert maps.shape == (2, 2, 2, 12, 24) and np.isfinite(maps).all()


@pytest.mark.cluster
def test_reported_snr_scales_with_sefd_and_sqrt_nights(study_run):
    """Bookkeeping across the grid: each point got its telescope's σ and its night count.

    (The measured growth of the stack's SNR as √N is tested on real noise in test_stacking.)
    """
    _, store, _ = study_run
    snr = open_study(store)["snr_peak_mean"]
    ska, gbt = snr.sel(telescope="SKA1-Mid"), snr.sel(telescope="GBT")
    np.testing.assert_allclose(ska / gbt, SEFD["GBT"] / SEFD["SKA1-Mid"], rtol=1e-9)  # σ ∝ SEFD
    n1, n4 = snr.sel(nights=1), snr.sel(nights=4)
    np.testing.assert_allclose(n4 / n1, 2.0, rtol=1e-9)  # co-adding N whole rotations: √N


@pytest.mark.cluster
def test_quality_increases_with_nights_and_sensitivity(study_run):
    _, store, _ = study_run
    ds = open_study(store)
    for name in ("mode_correlation_mean", "map_correlation_mean", "map_snr_mean"):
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
    for name in ("snr_peak", "mode_correlation", "peaks_recovered", "median_sigma"):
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
    assert "no EIRP axis" in r.output
