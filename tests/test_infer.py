"""Host-planet inference (issue 8): injection–recovery of period, Doppler span, inclination, radius.

Truth always comes from the injection (the planet handed to the forward simulator), never
from numbers produced by the inference code. Injected maps are random band-limited maps
(E|a_lm|² ∝ (l+1)⁻², l ≤ 4, positive) on a fine latitude grid with one cell per time bin in
longitude, so the simulator's point-cell representation is exact to ≲ 1e-3 of the peak.
"""
import itertools
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.stats import binom

from mission.cli import main
from workers.emission import DeltaModel, HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.harmonics import lm_arrays, n_coeffs, synthesize_map
from workers.inference.driver import infer_planet
from workers.inference.evidence import EvidenceModel
from workers.inference.intervals import IntervalRefused, hpd_interval, shortest_interval
from workers.inference.kernel_family import KernelFamily
from workers.inference.periodogram import PeriodNotFound, harmonic_periodogram
from workers.inference.rows import RestFrameRows
from workers.inversion import NormalEquations, response_kernel
from workers.spectrogram import synthesize_catalog
from workers.transmitters import LatLonGrid, grid_map

QUANTITIES = ("rotation_period", "doppler_span", "tilt", "radius")


def smooth_map(rng, L=4, n_lat=1440, n_lon=64):
    l, m = lm_arrays(L)
    a = np.zeros(n_coeffs(L), complex)
    for i, (li, mi) in enumerate(zip(l, m)):
        if mi >= 0:
            a[i] = 0.35 * (rng.normal() + (1j * rng.normal() if mi > 0 else 0.0)) / (li + 1)
    for i, (li, mi) in enumerate(zip(l, m)):
        if mi < 0:
            a[i] = (-1) ** abs(mi) * np.conj(a[li * li + li - mi])
    a[0] = math.sqrt(4 * math.pi)  # mean intensity 1
    grid = LatLonGrid(n_lat, n_lon)
    return grid_map(np.maximum(synthesize_map(a, L, grid.lat, grid.lon).real, 0.0), grid)


def inject(period_h, tilt_deg, snr, seed, n_rot=4, n_per=64, n_chan=48, radius_m=6.371e6, model=HorizonBeam()):
    """Noisy rest-frame rows of a random map and the injected truth (SI, radians)."""
    rng = np.random.default_rng(seed)
    tx = smooth_map(rng, n_lon=n_per)
    planet = Planet(radius_m, period_h * 3600.0, math.radians(tilt_deg), 0.0)
    times = TimeGrid(0.0, planet.period / n_per, n_rot * n_per)
    b = planet.doppler_span
    freqs = FrequencyGrid.symmetric(1.25 * b, n_chan)
    signal = synthesize_catalog(tx, model, planet, times, freqs)
    sigma = signal.max() / snr
    rows = RestFrameRows(signal + rng.normal(0.0, sigma, signal.shape), times.centers, times.step, freqs,
                         np.full(times.n, sigma))
    truth = {"rotation_period": planet.period, "doppler_span": b, "tilt": planet.tilt, "radius": radius_m,
             "edge_offset": b * math.cos(planet.tilt)}
    return rows, truth


_CITIES = {}


def inject_city(snr, seed, n_rot=4, n_per=64, n_chan=48, model=HorizonBeam()):
    """Noisy rows of the GeoNames city map (point sources: power at every l) and the truth.

    Random per seed: period log-uniform in 10–100 h, axis isotropic within 60° of the sky plane
    (cos tilt uniform), rotation phase uniform, and the map mirrored in the equator half the
    time. Made by the simulator's point-source forward model (:func:`workers.spectrogram.
    synthesize`), independently of the inference code."""
    from workers.spectrogram import synthesize
    from workers.transmitters import cities

    tx = _CITIES.setdefault("tx", cities(100_000))
    rng = np.random.default_rng(seed)
    period_h = float(np.exp(rng.uniform(math.log(10.0), math.log(100.0))))
    tilt = float(np.arccos(rng.uniform(math.cos(math.radians(60.0)), 1.0)))
    phase0 = float(rng.uniform(0.0, 2 * math.pi))
    lat = -tx.lat if rng.random() < 0.5 else tx.lat
    planet = Planet(6.371e6, period_h * 3600.0, tilt, 0.0)
    times = TimeGrid(0.0, planet.period / n_per, n_rot * n_per)
    b = planet.doppler_span
    freqs = FrequencyGrid.symmetric(1.25 * b, n_chan)
    signal = synthesize(lat, tx.lon, tx.power / tx.power.sum(), model, planet, times, freqs, phase0=phase0)
    sigma = signal.max() / snr
    rows = RestFrameRows(signal + rng.normal(0.0, sigma, signal.shape), times.centers, times.step, freqs,
                         np.full(times.n, sigma))
    truth = {"rotation_period": planet.period, "doppler_span": b, "tilt": tilt, "radius": 6.371e6,
             "edge_offset": b * math.cos(tilt)}
    return rows, truth


def run_trials(cases, lmax=5, injections=0, quantities=QUANTITIES, **kw):
    """Inference on each (period_h, tilt_deg, snr, seed): hits in 68/95 % intervals, pulls, failures.

    A trial whose inference refuses to report an interval (an estimate outside its own interval,
    :class:`~workers.inference.intervals.IntervalRefused`) counts as a miss for every quantity:
    a refusal is honest, but it is not coverage."""
    hits68 = {q: 0 for q in quantities}
    hits95 = {q: 0 for q in quantities}
    pulls = {q: [] for q in quantities}
    rel = {q: [] for q in quantities}
    failed = 0
    for case in cases:
        rows, truth = inject_city(*case) if len(case) == 2 else inject(*case, **kw)
        try:
            res = infer_planet(rows, HorizonBeam(), lmax, injections=injections)
        except PeriodNotFound:
            failed += 1
            continue
        except IntervalRefused:
            continue  # counted in n, covering nothing
        for q in quantities:
            e, t = res.estimates[q], truth[q]
            hits68[q] += e.interval68[0] <= t <= e.interval68[1]
            hits95[q] += e.interval95[0] <= t <= e.interval95[1]
            pulls[q].append((e.value - t) / e.sigma)
            rel[q].append(e.value - t if q == "tilt" else (e.value - t) / t)
    return hits68, hits95, pulls, rel, failed


# ------------------------------------------------------------------ implementations agree

def test_evidence_normal_equations_match_the_inversion():
    """The sufficient-statistics assembly equals NormalEquations.add_block on the same kernel."""
    rows, truth = inject(24, 25, 5, 0, n_rot=3)
    P, lat = truth["rotation_period"], truth["tilt"]
    lmax = 5
    times = TimeGrid(rows.time[0] - rows.step / 2, rows.step, rows.n)
    kernel = response_kernel(lmax, Planet(6.371e6, P, lat, 0.0), HorizonBeam(), rows.freqs)
    ref = NormalEquations(lmax).add_block(rows.power, times, kernel, noise_sigma=rows.noise_sigma[0])
    ne = EvidenceModel(rows, HorizonBeam(), lmax).normal_equations(P, truth["edge_offset"], lat)
    scale = np.abs(ref.H).max()
    np.testing.assert_allclose(ne.H, ref.H, atol=1e-5 * scale)  # the kernel family is exact to ~1e-6
    np.testing.assert_allclose(ne.rhs, ref.rhs, atol=1e-5 * np.abs(ref.rhs).max())
    assert ne.dWd == pytest.approx(ref.dWd) and ne.n_data == ref.n_data


def test_known_axis_rows_match_the_inversion_with_that_axis():
    """Per-row planner geometry (φ, θ, extra phase) reproduces response_kernel(θ, φ, ψ₀)."""
    rows, truth = inject(24, 0, 5, 1, n_rot=3)
    th, phi, chi = 0.6, 0.7, 0.3
    P, lmax = truth["rotation_period"], 4
    known = RestFrameRows(rows.power, rows.time, rows.step, rows.freqs, rows.noise_sigma,
                          known_phase=np.full(rows.n, chi), azimuth=np.full(rows.n, phi), tilt=np.full(rows.n, th))
    s = math.sin(th) * math.cos(phi)
    ev = EvidenceModel(known, HorizonBeam(), lmax)
    ne = ev.normal_equations(P, truth["doppler_span"] * math.sqrt(1 - s * s), 0.0)
    times = TimeGrid(rows.time[0] - rows.step / 2, rows.step, rows.n)
    kernel = response_kernel(lmax, Planet(6.371e6, P, th, phi), HorizonBeam(), rows.freqs, phase0=chi)
    ref = NormalEquations(lmax).add_block(rows.power, times, kernel, noise_sigma=rows.noise_sigma[0])
    np.testing.assert_allclose(ne.H, ref.H, atol=1e-5 * np.abs(ref.H).max())
    np.testing.assert_allclose(ne.rhs, ref.rhs, atol=1e-5 * np.abs(ref.rhs).max())


@pytest.mark.parametrize("model", [HorizonBeam(), DeltaModel(), HorizonBeam(profile="gaussian")],
                         ids=["horizon", "delta", "horizon-gaussian"])
@pytest.mark.parametrize("lat", [0.0, 0.4, -0.6])
def test_kernel_family_matches_response_kernel(model, lat):
    """One tabulated antiderivative per latitude gives the exact kernel at any Doppler span."""
    freqs = FrequencyGrid.symmetric(2e-6, 90)
    lmax = 6
    fam = KernelFamily(lmax, lat, model, freqs)
    l, m = lm_arrays(lmax)
    pos = l * l + l + np.abs(m)
    tilt, az = abs(lat), (0.0 if lat >= 0 else math.pi)
    beta = math.atan2(math.sin(az), math.cos(tilt) * math.cos(az))
    for b in (1.1e-6, 1.55e-6):
        planet = Planet(b * 299_792_458.0 * 86400 / (2 * math.pi), 86400.0, tilt, az)
        ref = response_kernel(lmax, planet, model, freqs).values[pos] * np.exp(1j * np.abs(m) * beta)[:, None]
        KR, KI = fam(b)
        np.testing.assert_allclose(KR + 1j * KI, ref.T, atol=1e-5 * np.abs(ref).max())


def test_interval_helpers():
    rng = np.random.default_rng(0)
    lo, hi = shortest_interval(rng.normal(size=200_000), 0.6827)
    assert lo == pytest.approx(-1.0, abs=0.02) and hi == pytest.approx(1.0, abs=0.02)
    x = np.linspace(0, 5, 5001)
    lo, hi = hpd_interval(x, np.exp(-0.5 * x * x), 0.6827)  # half-normal: one-sided from 0
    assert lo == 0.0 and hi == pytest.approx(1.0, abs=0.01)


# ------------------------------------------------------------------ period search

@pytest.mark.parametrize("period_h,tilt_deg", [(10, 60), (30, 0), (100, 20)])
def test_periodogram_recovers_the_injected_period(period_h, tilt_deg):
    rows, truth = inject(period_h, tilt_deg, 8, 7)
    pg = harmonic_periodogram(rows, 5)
    assert pg.period == pytest.approx(truth["rotation_period"], rel=5e-3)
    assert pg.significance > 6 and pg.repetition > 0.5


@pytest.mark.parametrize("n_rot", [1.0, 1.5])
def test_periodogram_refuses_less_than_two_rotations(n_rot):
    rows, _ = inject(24, 20, 20, 3, n_rot=1)
    if n_rot != 1.0:
        rows, _ = inject(24, 20, 20, 3, n_rot=2)
        keep = rows.time < n_rot * 24 * 3600
        rows = RestFrameRows(rows.power[keep], rows.time[keep], rows.step, rows.freqs, rows.noise_sigma[keep])
    with pytest.raises(PeriodNotFound, match="less than two rotations"):
        harmonic_periodogram(rows, 5)


# ------------------------------------------------------------------ coverage

def binomial_bounds(n, q, tail=0.005):
    return int(binom.ppf(tail, n, q)), int(binom.isf(tail, n, q)) + 1


def test_coverage_within_sampling_error_at_moderate_snr():
    """20 injections (P 10–100 h, inclination 0–60°, SNR 8): interval coverage and bias."""
    grid = list(itertools.product([10, 30, 100], [0, 20, 40, 60]))
    cases = [(*grid[i % len(grid)], 8, 1000 + i) for i in range(20)]
    hits68, hits95, pulls, _, failed = run_trials(cases)
    n = len(cases) - failed
    assert failed <= 1, f"{failed} period searches failed at SNR 8"
    lo68, hi68 = binomial_bounds(n, 0.6827)
    lo95, _ = binomial_bounds(n, 0.9545)
    for q in QUANTITIES:
        assert lo68 <= hits68[q] <= hi68, (q, hits68[q], n)
        assert hits95[q] >= lo95, (q, hits95[q], n)
        assert abs(np.mean(pulls[q])) < 3 / math.sqrt(n), (q, np.mean(pulls[q]))


def coverage_table(snr, hits68, hits95, pulls, rel, n):
    print(f"SNR {snr}: {n} injections")
    for q in hits68:
        unit = "rad" if q == "tilt" else "relative"
        print(f"  {q:16s} coverage 68% {hits68[q]}/{n}  95% {hits95[q]}/{n}  mean pull {np.mean(pulls[q]):+.2f}  "
              f"rms pull {np.sqrt(np.mean(np.square(pulls[q]))):.2f}  bias {np.mean(rel[q]):+.2e} ({unit})")


#: injections per SNR of the city-map grid (binomial bounds at 0.1 % per tail, n = 24: 68 % ≥ 9,
#: 95 % ≥ 19; n is too small for the 68 % upper bound, 24, to bite). ~8 min per SNR on a loaded
#: 2-core machine
N_CITY_INJECTIONS = 24


#: the grid's quantities: the issue's four and the emission edge they derive from
GRID_QUANTITIES = (*QUANTITIES, "edge_offset")


@pytest.mark.slow
@pytest.mark.parametrize("snr", [10, pytest.param(100, marks=pytest.mark.long)])
def test_injection_recovery_grid(snr):
    """City-map injections (random period 10–100 h, axis, phase; seeds varied), lmax 5: the map has
    power far above lmax, so this tests the structure-above-lmax calibration (issue 14), as a user
    gets it (``injections="auto"``: 16 injections at the estimate widen the intervals wherever an
    edge/tilt temperature exceeds 2 or the tilt's 95 % interval reaches 60° — at SNR 10 the
    temperatures are 2–7, and without injections the tilt held the truth in only 9 of the first
    12 (issue 25); at SNR 100 they reach 40–1100). 68 % and 95 %
    intervals of period, Doppler span, tilt, radius and emission edge must cover within binomial error
    (two-sided for 68 %, one-sided for 95 %: over-coverage there is safe); a refused interval
    counts as a miss. SNR 100 takes ≈ 12 min (marker ``long``: not in CI). Table: pytest -s."""
    print()
    cases = [(snr, 7000 + 1000 * snr + i) for i in range(N_CITY_INJECTIONS)]
    hits68, hits95, pulls, rel, failed = run_trials(cases, injections="auto", quantities=GRID_QUANTITIES)
    n = len(cases) - failed
    coverage_table(snr, hits68, hits95, pulls, rel, n)
    assert failed <= 1, f"{failed} period searches failed at SNR {snr}"
    lo68, hi68 = binomial_bounds(n, 0.6827, 0.001)
    lo95, _ = binomial_bounds(n, 0.9545, 0.001)
    for q in GRID_QUANTITIES:
        assert lo68 <= hits68[q] <= hi68, (snr, q, "68%", hits68[q], n)
        assert hits95[q] >= lo95, (snr, q, "95%", hits95[q], n)


# ------------------------------------------------------------------ CLI and stores

def run(*args, ok=True):
    r = CliRunner().invoke(main, [str(a) for a in args])
    if ok:
        assert r.exit_code == 0, r.output
    return r


SIM = ["--sources", "cities", "--tilt", "25deg", "--channels", "64", "--span", "2.2e-6", "--rotation-period", "20h",
       "--snr", "15", "--seed", "4"]


def test_cli_infers_a_simulate_product(tmp_path):
    """Outside reference: the injection (20 h, 6371 km, 25°) and the closed forms B = RΩ/c and
    edge = B cos θ computed here. Each truth must lie within 3σ of the estimate, σ being what the
    CLI reports, and inside the reported 95% interval (the edge offset too: 2.3σ off before its
    half-channel systematic term, see README); σ itself must be smaller than a third of the old
    hand-set tolerances (2e-3, 3%, 6°), the radius's combined in quadrature with that term's
    share (½ channel / edge = 2.0 % here, 64 channels), so the bound is tighter than those were.
    The reported values obey R = cB/Ω and edge = B cos θ."""
    path = tmp_path / "s.zarr"
    run("simulate", "--out", path, "--rotations", "4", "--times", "384", *SIM)
    r = run("infer", path, "--format", "json", "--lmax", "12", "--plot-prefix", tmp_path / "p")
    doc = json.loads(r.stdout)  # progress goes to stderr, phase by phase
    assert all(f"[{k}/3] {p} done in" in r.stderr for k, p in enumerate(("read", "infer", "plots"), 1)), r.stderr
    units = {"rotation_period": "h", "radius": "km", "tilt": "deg", "sub_observer_latitude": "deg",
             "doppler_span": "1", "edge_offset": "1"}
    for name, unit in units.items():
        e = doc[name]
        assert e["unit"] == unit and e["interval95"][0] <= e["interval68"][0] <= e["value"] <= e["interval68"][1] \
            <= e["interval95"][1], (name, e)
        assert e["sigma"] == pytest.approx((e["interval68"][1] - e["interval68"][0]) / 2, rel=0.2), (name, e)
    c = 299_792_458.0
    b = 6.371e6 * 2 * math.pi / (20 * 3600) / c
    truth = {"rotation_period": 20.0, "radius": 6371.0, "tilt": 25.0, "sub_observer_latitude": 25.0,
             "doppler_span": b, "edge_offset": b * math.cos(math.radians(25))}
    for name, t in truth.items():
        e = doc[name]
        assert doc["truth"][name] == pytest.approx(t, rel=1e-9), name  # the store recorded the injection
        assert abs(e["value"] - t) <= 3 * e["sigma"], (name, e, t)
        assert e["interval95"][0] <= t <= e["interval95"][1], (name, e, t)
    floor = 0.5 * (2 * 2.2e-6 / 64) / truth["edge_offset"]  # the edge's systematic σ, relative
    assert doc["rotation_period"]["sigma"] < 2e-3 * 20 / 3
    assert doc["radius"]["sigma"] < math.hypot(0.03 / 3, floor) * 6371
    assert doc["tilt"]["sigma"] < 6.0 / 3
    # the reported quantities are one consistent geometry: R = c B P / 2π, edge = B cos θ
    B, P = doc["doppler_span"]["value"], doc["rotation_period"]["value"] * 3600
    assert doc["radius"]["value"] * 1e3 == pytest.approx(c * B * P / (2 * math.pi), rel=1e-6)
    assert doc["edge_offset"]["value"] == pytest.approx(B * math.cos(math.radians(doc["tilt"]["value"])), rel=1e-6)
    assert (tmp_path / "p_periodogram.png").exists() and (tmp_path / "p_likelihood.png").exists()
    # every calibrated curve says how sure its temperature is: ν ≥ 2, or null (T = 1: no calibration)
    method = doc["method"]
    assert set(method["degrees_of_freedom"]) == set(method["temperatures"]), method
    for k, nu in method["degrees_of_freedom"].items():
        assert (nu is None and method["temperatures"][k] == 1.0) or (nu >= 2.0 and method["temperatures"][k] > 1.0)
    assert "warning" not in method, method  # temperatures ≈ 1.5 here: the intervals cover
    assert method["injections"]["n"] == 0 and "temperature" in method["injections"]["skipped"], method  # auto: none
    assert method["edge_systematic_sigma"] == pytest.approx(0.5 * 2 * 2.2e-6 / 64)


def test_cli_warns_plainly_where_the_intervals_are_known_to_under_cover(tmp_path):
    """SNR 200 on the city map at lmax 5: the temperatures reach the hundreds, where the plain
    95 % span/radius/tilt intervals held the truth in only 16–18 of 24 injections (issue 14).
    With ``--injections 0`` the JSON and the text report must say so in words, naming the
    quantities and the remedy; by default (auto) the injections run instead (progress shown),
    the intervals are widened to contain the plain ones, and the report says what they assume.
    Outside reference: the injected tilt (25°) lies inside the widened 95 % interval."""
    path = tmp_path / "h.zarr"
    run("simulate", "--out", path, "--rotations", "4", "--times", "256", "--sources", "cities", "--tilt", "25deg",
        "--channels", "48", "--span", "2.2e-6", "--rotation-period", "20h", "--snr", "200", "--seed", "4")
    plain = json.loads(run("infer", path, "--format", "json", "--lmax", "5", "--injections", "0").stdout)
    assert max(plain["method"]["temperatures"].values()) > 10
    warning = plain["method"]["warning"]
    assert all(q in warning for q in ("doppler_span", "radius", "tilt", "under-cover", "--injections")), warning
    assert "injections" not in plain["method"]
    text = run("infer", path, "--lmax", "5", "--injections", "0").stdout
    assert any(line.startswith("warning: ") and "under-cover" in line for line in text.splitlines()), text
    r = run("infer", path, "--format", "json", "--lmax", "5")
    doc = json.loads(r.stdout)
    assert "injections 16/16" in r.stderr and "injections done in" in r.stderr, r.stderr
    method = doc["method"]
    assert "warning" not in method and "cities" in method["note_injections"], method
    assert method["injections"]["n"] == 16 and method["injections"]["rms_error_units"]["tilt"] == "deg"
    for q in ("tilt", "doppler_span", "radius", "edge_offset"):
        (a, b), (a0, b0) = doc[q]["interval95"], plain[q]["interval95"]
        assert a <= a0 <= doc[q]["value"] <= b0 <= b and doc[q]["value"] == plain[q]["value"], q
    assert doc["tilt"]["interval95"][0] <= 25.0 <= doc["tilt"]["interval95"][1], doc["tilt"]


@pytest.mark.parametrize("bad", ["3", "-1", "many"])
def test_cli_bad_injection_count_is_one_line_naming_the_option(bad, tmp_path):
    r = run("infer", tmp_path / "none.zarr", "--injections", bad, ok=False)
    assert r.exit_code == 2 and "--injections" in r.output and "integer >= 4" in r.output, r.output
    assert "Traceback" not in r.output


def test_cli_less_than_two_rotations_asks_for_the_period(tmp_path):
    path = tmp_path / "one.zarr"
    run("simulate", "--out", path, "--rotations", "1.5", "--times", "144", *SIM)
    r = run("infer", path, ok=False)
    assert r.exit_code != 0
    errors = [line for line in r.output.splitlines() if not line.startswith("[")]  # all else: progress lines
    assert len(errors) == 1 and "less than two rotations" in errors[0] and "--rotation-period" in errors[0], r.output
    r = run("infer", path, "--rotation-period", "20h", "--lmax", "6", "--format", "json")
    doc = json.loads(r.stdout)
    assert doc["rotation_period"]["fixed"] and doc["rotation_period"]["value"] == pytest.approx(20.0)
    assert doc["radius"]["value"] == pytest.approx(6371.0, rel=0.05)


def test_campaign_store_rows_are_doppler_corrected(tmp_path):
    """A distant campaign with an orbit: β(t) drifts by many channels; inference in the rest frame."""
    from mission.infer import infer_product, load_inputs
    from mission.campaign.planner import plan_campaign
    from mission.campaign.blocks import block_payload, block_task
    from mission.campaign.store import prepare_store
    from mission.campaign.spec import CampaignSpec

    spec = CampaignSpec.model_validate({
        "name": "infer-orbit", "seed": 2,
        "target": {"planet": {"tilt": 30, "rotation_period": 20, "phase_at_start": 40},
                   "orbit": {"period": 365, "k_planet": 20, "t_periastron": 61400}},
        "transmitters": {"catalog": "ylm", "ylm": "0,0,re,3+1,1,re,0.5+2,1,im,0.4+2,2,re,0.4+3,1,re,0.3"},
        "observer": {"kind": "distant", "sefd": 1.7},
        "observation": {"nights": 4, "block_duration": 20, "time_step": 20 * 3600 / 64, "channels": 48,
                        "span": 2.4e-6},
        "noise": {"kind": "snr", "snr": 8}})
    plan = plan_campaign(spec)
    assert np.ptp(np.concatenate([b.beta for b in plan.blocks])) > 20 * plan.rest.step  # drift ≫ a channel
    store = str(tmp_path / "c.zarr")
    prepare_store(plan, store)
    for b in plan.blocks:
        block_task(store, block_payload(plan, b))
    inp = load_inputs(store)
    assert inp.rows.n == sum(b.n_time for b in plan.blocks) and inp.rows.freqs == plan.rest
    res, _ = infer_product(store, lmax=5)
    est = res.estimates
    P = est["rotation_period"]
    assert P.interval95[0] <= 20 * 3600 <= P.interval95[1] and P.sigma < 1e-2 * P.value
    R = est["radius"]
    assert R.interval95[0] * 0.98 <= 6.371e6 <= R.interval95[1] * 1.02
    assert est["tilt"].interval95[0] - 0.1 <= math.radians(30) <= est["tilt"].interval95[1] + 0.1


# The distant example out of the box (`technomap campaign run`, then `technomap infer`, each 95 %
# interval holding its truth) is tests/test_readme_numbers.py::test_distant_example_infer_holds_the_truth,
# whose one run also checks README's figures for it.


# The Moon example through `technomap infer` (planner geometry per sample) is
# tests/test_readme_numbers.py::test_moon_store_uses_planner_geometry, whose one run also checks
# README's figures for it.


def test_estimate_outside_its_own_interval_fails_loudly():
    """Issue 14: infer reported edge_offset 1.4543e-6 with a 95% interval [1.44957e-6,
    1.45039e-6] (around a secondary peak). Such a result must be an error naming the field."""
    from workers.inference.intervals import Estimate, check_estimates_inside

    bad = {"edge_offset": Estimate(1.4543e-6, 2e-10, (1.4497e-6, 1.4503e-6), (1.44957e-6, 1.45039e-6)),
           "rotation_period": Estimate.given(86164.0)}
    with pytest.raises(ValueError, match=r"edge_offset: the estimate 1\.4543e-06 lies outside its own 68% interval"):
        check_estimates_inside(bad)
    inside68 = {"tilt": Estimate(0.30, 0.01, (0.29, 0.31), (0.31, 0.33))}  # a 95 % one that misses it
    with pytest.raises(ValueError, match=r"tilt: the estimate 0\.3 lies outside its own 95% interval"):
        check_estimates_inside(inside68)
    check_estimates_inside({"edge_offset": Estimate(1.45e-6, 2e-10, (1.4497e-6, 1.4503e-6), (1.449e-6, 1.451e-6))})


# ------------------------------------------------------------------ issue 14: calibration, grids, intervals

def test_predict_and_adjoint_match_the_inversion():
    """The model image A x and Aᵀ W v of the evidence model against NormalEquations.add_block on
    response_kernel (outside reference): Aᵀ W (A x) = H x and Aᵀ W d = rhs."""
    rows, truth = inject(24, 25, 5, 0, n_rot=3)
    P, lat, lmax = truth["rotation_period"], truth["tilt"], 5
    times = TimeGrid(rows.time[0] - rows.step / 2, rows.step, rows.n)
    kernel = response_kernel(lmax, Planet(6.371e6, P, lat, 0.0), HorizonBeam(), rows.freqs)
    ref = NormalEquations(lmax).add_block(rows.power, times, kernel, noise_sigma=rows.noise_sigma[0])
    ev = EvidenceModel(rows, HorizonBeam(), lmax)
    x = np.random.default_rng(3).normal(size=ref.H.shape[0])
    e = truth["edge_offset"]
    HX = ref.H @ x
    np.testing.assert_allclose(ev.adjoint(P, e, lat, ev.predict(P, e, lat, x)), HX, atol=1e-5 * np.abs(HX).max())
    np.testing.assert_allclose(ev.adjoint(P, e, lat, rows.power), ref.rhs, atol=1e-5 * np.abs(ref.rhs).max())


def _rows_like(shape, step=1.0):
    return RestFrameRows(np.zeros(shape), np.arange(shape[0]) * step, step, FrequencyGrid.symmetric(1.0, shape[1]),
                         np.ones(shape[0]))


@pytest.mark.parametrize("L", [1, 4, 9])
def test_temperature_is_the_long_run_variance_of_the_residual(L):
    """Closed form: a residual that is white noise averaged over L time bins (unit variance)
    has autocovariance C(k) = (L − |k|)/L; for a template x the sandwich ratio is
    J/H = Σ_k C(k) R_x(k)/R_x(0), computed here by a direct sum over lags (R_x the template's
    autocorrelation in time; white across channels). White residual (L = 1): 1."""
    from workers.inference.calibration import temperature

    rng = np.random.default_rng(L)
    shape = (2048, 64)
    z = rng.normal(size=(shape[0] + L - 1, shape[1]))
    r = np.stack([z[i:i + shape[0]] for i in range(L)]).sum(0) / math.sqrt(L)
    u = rng.normal(size=(shape[0] + 63, 1))
    slow = np.stack([u[i:i + shape[0]] for i in range(64)]).sum(0)  # correlated over 64 bins
    x = slow * rng.choice([-1.0, 1.0], shape[1])[None, :]
    R0 = np.sum(x * x)
    expected = 1.0 + 2 * sum((L - k) / L * np.sum(x[:-k] * x[k:]) / R0 for k in range(1, L))
    T = temperature(r, {"x": x}, _rows_like(shape))["x"]
    assert T == pytest.approx(max(expected, 1.0), rel=0.1), expected


@pytest.mark.parametrize("L, period", [(9, None), (1, 32), (4, 16)])
def test_calibration_degrees_of_freedom_match_the_scatter_of_the_temperature(L, period):
    """Outside reference: the scatter of T over 200 residual realisations (a Monte Carlo of the
    estimator itself). Satterthwaite's ν must match 2 E[T]²/Var T within the factor its
    assumptions allow (the periodogram smoothing lowers Var T, so ν may be conservative):
    a wrong padding count (×4) or a missing pair factor (×2) fails. Residuals: white noise
    averaged over L bins, plus (``period``) structure repeating every ``period`` bins, as a
    residual that repeats every rotation does."""
    from workers.inference.calibration import sandwich_terms

    rng = np.random.default_rng(5)
    shape = (512, 32)
    u = rng.normal(size=(shape[0] + 31, 1))
    x = np.stack([u[i:i + shape[0]] for i in range(32)]).sum(0) * rng.choice([-1.0, 1.0], shape[1])[None, :]
    Ts, nus = [], []
    for _ in range(200):
        z = rng.normal(size=(shape[0] + L - 1, shape[1]))
        r = np.stack([z[i:i + shape[0]] for i in range(L)]).sum(0) / math.sqrt(L)
        if period:
            r = r + np.tile(3.0 * rng.normal(size=(period, shape[1])), (shape[0] // period, 1))
        T, nu = sandwich_terms(r, {"x": x}, _rows_like(shape))["x"]
        Ts.append(T)
        nus.append(nu)
    Ts = np.array(Ts)
    nu_mc = 2 * Ts.mean() ** 2 / Ts.var()
    assert 0.35 * nu_mc <= np.median(nus) <= 1.5 * nu_mc, (np.median(nus), nu_mc)


@pytest.mark.parametrize("nu", [2.0, 5.0, 30.0])
def test_student_curve_is_the_t_density(nu):
    """Closed form: a Gaussian log-likelihood curve −x²/2 with ν degrees of freedom in its
    temperature becomes scipy's Student t density (scipy.stats.t) once normalised."""
    from scipy.stats import t as student_t

    from workers.inference.driver import _depth, _student
    from workers.inference.intervals import _density

    depth = _depth(nu)
    x = np.linspace(-math.sqrt(2 * depth), math.sqrt(2 * depth), 2001)
    fx, p = _density(x, _student(-0.5 * x * x, nu), n=20001)
    ref = student_t.pdf(fx, nu)
    mass = student_t.cdf(x[-1], nu) - student_t.cdf(x[0], nu)
    np.testing.assert_allclose(p * mass, ref, rtol=2e-3, atol=1e-6)
    assert _student(-0.5 * x * x, math.inf) == pytest.approx(-0.5 * x * x)  # the Gaussian limit


def test_smooth_curve_finds_the_global_maximum_and_is_smooth_there():
    """A curve with a tall narrow secondary peak far from the start and cusps: the grid ends at
    the global maximum and neighbouring values differ by ≤ 0.5 near it."""
    from workers.inference.scans import _smooth_curve

    def f(x):  # broad peak at 0 (height 0), narrower higher peak at 3 (height 5), cusps every 0.25
        return max(-0.5 * x * x, 5 - 2.0 * (x - 3) ** 2) - 0.3 * abs(math.sin(4 * math.pi * x))

    grid, vals = _smooth_curve(f, 0.0, 1.0, max_points=80)
    assert grid[np.argmax(vals)] == pytest.approx(3.0, abs=0.3) and vals.max() >= 5.0 - 0.5
    near = vals > vals.max() - 8
    assert np.all(np.abs(np.diff(vals))[near[:-1] & near[1:]] <= 0.5 + 1e-12)


def test_shortest_interval_always_contains_the_value():
    rng = np.random.default_rng(1)
    s = rng.normal(size=50_000)
    assert shortest_interval(s, 0.6827, 0.0) == pytest.approx(shortest_interval(s, 0.6827), abs=0.02)
    lo, hi = shortest_interval(s, 0.6827, 2.5)  # a value in the tail: stretched to it, still ≥ 68 %
    assert hi >= 2.5 and lo <= 2.5 and np.mean((s >= lo) & (s <= hi)) >= 0.6827 - 1e-3
    lo, hi = shortest_interval(s, 0.9545, -9.0)  # beyond every draw
    assert lo == -9.0 and np.mean(s <= hi) >= 0.9545 - 1e-3


@pytest.mark.slow
def test_issue_case_every_estimate_inside_its_own_intervals(tmp_path):
    """Issue 14: `simulate --tilt 20deg --times 1800 --rotations 3 --channels 300 --snr 10` gave an
    edge_offset interval that excluded its estimate. Now every estimate lies inside its own 68 %
    and 95 % intervals, and the truth of the injection inside the 95 % ones."""
    path = tmp_path / "s.zarr"
    run("simulate", "--out", path, "--tilt", "20deg", "--times", "1800", "--rotations", "3", "--channels", "300",
        "--snr", "10")
    doc = json.loads(run("infer", path, "--format", "json").stdout)
    for name in ("rotation_period", "radius", "tilt", "doppler_span", "edge_offset"):
        e = doc[name]
        assert e["interval95"][0] <= e["interval68"][0] <= e["value"] <= e["interval68"][1] <= e["interval95"][1], \
            (name, e)
    for name in ("rotation_period", "radius", "tilt", "doppler_span"):
        assert doc[name]["interval95"][0] <= doc["truth"][name] <= doc[name]["interval95"][1], (name, doc[name])


# ------------------------------------------------------------------ issue 25: bands, geometry, replicate cost

def test_cli_refuses_a_channel_wider_than_the_span_in_one_line_as_invert_does(tmp_path):
    """Issue 25 item 4: 2 channels over ±4e-6 (each 4e-6 wide) with B/f0 = 1.55e-6 gave a radius of
    188,000 km with negative interval bounds. `infer` must refuse as a usage error (exit 2), in one
    line naming the field, no traceback; `invert` refuses the same product; and the shared guard
    (FrequencyGrid.check_resolves) words it as invert does. An emission that reaches the band's end
    (band ±1.2e-6 < B/f0) is refused the same way."""
    path = tmp_path / "c.zarr"
    run("simulate", "--out", path, "--channels", "2", "--span", "4e-6", "--rotations", "6", "--times", "192",
        "--snr", "20")
    r = run("infer", path, ok=False)
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output
    err = [line for line in r.output.splitlines() if line.startswith("Error:")]
    assert len(err) == 1 and "channel_width: 4e-06" in err[0] and "channel_width < e/2" in err[0], r.output
    inv = run("invert", path, "--lmax", "5", ok=False)
    assert inv.exit_code != 0 and "channels inside (-B, B) resolve lmax <= 0" in inv.output, inv.output
    freqs = FrequencyGrid.symmetric(4e-6, 2)
    with pytest.raises(ValueError) as exc:
        freqs.check_resolves(1.5496744e-6, 5)
    assert str(exc.value) in inv.output  # the same words as invert's refusal
    narrow = tmp_path / "n.zarr"
    run("simulate", "--out", narrow, "--channels", "100", "--span", "1.2e-6", "--rotations", "6", "--times", "192",
        "--snr", "20")
    r = run("infer", narrow, ok=False)
    assert r.exit_code == 2 and "edge_offset: the emission reaches the band's end" in r.output, r.output


def test_positive_quantities_never_get_a_negative_interval_bound():
    """Issue 25 item 4: a radius or span interval below zero is refused loudly (the guard), and
    the widening of the injections stops at zero for the relative quantities."""
    from workers.inference.injections import widen
    from workers.inference.intervals import Estimate, check_estimates_inside

    with pytest.raises(IntervalRefused, match="radius: a negative interval bound"):
        check_estimates_inside({"radius": Estimate(4.0e6, 3e7, (-1.8e6, 2.5e7), (-1.9e7, 5.9e7))})
    est = {"radius": Estimate(4.0e6, 1e5, (3.9e6, 4.1e6), (3.8e6, 4.2e6))}
    out = widen(est, {"radius": np.array([0.9, -0.8, 1.2, -1.1])})
    assert out["radius"].interval95[0] == 0.0 and out["radius"].interval68[0] >= 0.0, out


def test_geometry_warning_follows_the_estimated_tilt_interval():
    """Issue 25 item 3: the near-pole-on warning is decided by the estimate's own 95 % tilt
    interval (never the truth): reaching 60° warns, naming the geometry; below it, or a given
    tilt, does not."""
    from mission.infer.report import geometry_warning

    w = geometry_warning({"value": 68.6, "interval95": [50.8, 86.4]})
    assert w and "sub-observer latitude >= 60 deg" in w and "within ~39 deg of the equator" in w, w
    assert all(q in w for q in ("tilt", "doppler_span", "radius", "degenerate")), w
    assert geometry_warning({"value": 30.0, "interval95": [10.0, 59.9]}) is None
    assert geometry_warning({"value": 75.0, "interval95": [75.0, 75.0], "fixed": True}) is None


def test_replicate_estimator_is_the_data_estimator_and_shares_kernels():
    """Issue 25 item 6: the injections' replicates use the maximiser of the full estimator
    without its curves and draws (``point_only``) and one kernel cache for all replicates. Its
    maxima agree with the full estimator's (which re-takes them on the refined curve grids:
    tilt within 0.6°, the maximiser's tolerance; edge within 0.1 channel), and a shared cache
    changes no log evidence."""
    from workers.inference import driver

    rows, _ = inject_city(20, 7301)
    full, _ = driver._infer(rows, HorizonBeam(), 5, None, 2000, 0, driver.COARSE_LATITUDES_DEG, 5, False)
    P = full.estimates["rotation_period"].value
    full, _ = driver._infer(rows, HorizonBeam(), 5, P, 2000, 0, driver.COARSE_LATITUDES_DEG, 5, False)
    cache = {}
    pt, _ = driver._infer(rows, HorizonBeam(), 5, P, 0, 0, driver.COARSE_LATITUDES_DEG, 5, False, point_only=True,
                          kernels=cache)
    assert abs(pt.estimates["tilt"].value - full.estimates["tilt"].value) <= math.radians(0.6)
    assert abs(pt.estimates["edge_offset"].value - full.estimates["edge_offset"].value) <= 0.1 * rows.freqs.step
    assert cache["families"] and cache["grams"]
    ev, shared = EvidenceModel(rows, HorizonBeam(), 5, prior_slope=2.0), EvidenceModel(rows, HorizonBeam(), 5,
                                                                                         prior_slope=2.0)
    shared.share_kernels(cache)
    e = pt.estimates["edge_offset"].value
    for lat in (0.1, pt.estimates["tilt"].value):
        assert shared.log_evidence(P, e, lat) == ev.log_evidence(P, e, lat)


@pytest.mark.slow
def test_cli_near_pole_on_axis_covers_the_truth_and_names_the_geometry(tmp_path):
    """Issue 25 item 3, the issue's case: tilt 75°, SNR 20, seed 4, six rotations of the default
    product. Before: radius 4,519 km (tilt 68.6 ± 0.35°) with the true 6,371 km outside every 95 %
    interval and nothing printed. Now the tilt's 95 % interval reaches 60°, so auto injections run
    and a warning names the geometry (decided by the estimate, not the truth); the outside
    reference, the injected truth, lies inside the tilt, span and radius 95 % intervals."""
    path = tmp_path / "t75.zarr"
    run("simulate", "--out", path, "--tilt", "75deg", "--snr", "20", "--seed", "4", "--rotations", "6")
    from mission.infer.report import report_lines

    doc = json.loads(run("infer", path, "--format", "json").stdout)
    assert "sub-observer latitude" in doc["method"]["warning_geometry"]
    lines = report_lines(doc)  # the text report of the same document
    warn = [line for line in lines if line.startswith("warning: sub-observer latitude >= 60 deg")]
    assert len(warn) == 1 and "degenerate" in warn[0], lines
    assert doc["method"]["injections"]["n"] == 16, doc["method"]
    c = 299_792_458.0
    truth = {"tilt": 75.0, "radius": 6371.0, "doppler_span": 6.371e6 * 2 * math.pi / (23.9344696 * 3600) / c}
    for q, t in truth.items():
        lo, hi = doc[q]["interval95"]
        assert lo <= t <= hi and lo >= 0, (q, doc[q], t)
