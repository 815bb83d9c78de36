"""workers.truth: analytic limb crossings against closed forms and against pixel_deposits."""
import math

import numpy as np
import pytest

from workers.emission import DeltaModel, HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.spectrogram import pixel_deposits
from workers.truth import limb_crossings, truth_table

GAMMA = math.radians(2.9)
EARTH = Planet()
B = EARTH.doppler_span


def test_equatorial_closed_form():
    """Equator, tilt 0: crossings last γ/Ω, offsets span [B cos γ, B] rising, mirrored setting."""
    lon = math.radians(30.0)
    times = TimeGrid(0.0, EARTH.period / 100, 100)
    cr = limb_crossings([0.0], [lon], HorizonBeam(GAMMA), EARTH, times)
    assert list(cr["crossing"]) == ["setting", "rising"]  # the setting arc comes first for lon > 0
    om = EARTH.omega
    dur = cr["t_end_s"] - cr["t_start_s"]
    np.testing.assert_allclose(dur, GAMMA / om, rtol=1e-12)
    rise, sets = (cr["crossing"] == "rising"), (cr["crossing"] == "setting")
    # rising: χ = Ωt + lon from −π/2 to −π/2 + γ  ⇒  t = (3π/2 − lon)/Ω (mod P)
    assert cr["t_start_s"][rise][0] == pytest.approx((1.5 * math.pi - lon) / om, rel=1e-12)
    assert cr["u_start"][rise][0] == pytest.approx(B, rel=1e-12)       # rises blueshifted at +B
    assert cr["u_max"][rise][0] == pytest.approx(B, rel=1e-12)
    assert cr["u_min"][rise][0] == pytest.approx(B * math.cos(GAMMA), rel=1e-12)
    # setting: χ from π/2 − γ to π/2 ⇒ starts at (π/2 − γ − lon)/Ω, ends at −B
    assert cr["t_start_s"][sets][0] == pytest.approx((0.5 * math.pi - GAMMA - lon) / om, rel=1e-12)
    assert cr["u_end"][sets][0] == pytest.approx(-B, rel=1e-12)
    assert cr["u_min"][sets][0] == pytest.approx(-B, rel=1e-12)
    assert cr["u_max"][sets][0] == pytest.approx(-B * math.cos(GAMMA), rel=1e-12)
    # mean offset B sin γ / γ (∫ cos over the arc / γ), chord drift B (cos γ − 1) Ω / γ
    np.testing.assert_allclose(np.abs(cr["u_mean"]), B * math.sin(GAMMA) / GAMMA, rtol=1e-12)
    np.testing.assert_allclose(cr["drift_rate_per_s"], B * (math.cos(GAMMA) - 1) * om / GAMMA, rtol=1e-9)
    assert not cr["partial"].any()


def test_agrees_with_pixel_deposits():
    """Each source's deposits fill exactly the time bins of its crossings, with p × duration."""
    rng = np.random.default_rng(3)
    n = 40
    lat = np.arcsin(rng.uniform(-1, 1, n))
    lon = rng.uniform(-np.pi, np.pi, n)
    power = rng.uniform(1, 10, n)
    planet = Planet(tilt=math.radians(30.0), azimuth=math.radians(40.0))
    model = HorizonBeam(GAMMA)
    times = TimeGrid(1234.5, 137.0, 900)   # ~1.43 rotations, starting off the origin
    freqs = FrequencyGrid.symmetric(2e-6, 300)  # wider than B: nothing out of band
    src, flat, w = pixel_deposits(lat, lon, power, model, planet, times, freqs)
    cr = limb_crossings(lat, lon, model, planet, times)
    k, j = np.divmod(flat, freqs.n)
    for s in range(n):
        mine = cr["source"] == s
        dep = src == s
        dur = (cr["t_end_s"][mine] - cr["t_start_s"][mine]).sum()
        # power-time conservation: Σ w Δt = p Σ durations (box beam, all in band)
        assert (w[dep].sum() * times.step) == pytest.approx(power[s] * dur, rel=1e-9, abs=1e-9)
        # the time bins touched are those the crossing intervals overlap
        bins = set()
        for ta, tb in zip(cr["t_start_s"][mine], cr["t_end_s"][mine]):
            k0 = int(np.floor((ta - times.start) / times.step))
            k1 = int(np.ceil((tb - times.start) / times.step)) - 1
            bins |= set(range(max(k0, 0), min(k1, times.n - 1) + 1))
        assert set(k[dep & (w > 0)]) <= bins
        assert len(bins - set(k[dep & (w > 0)])) <= sum(mine)  # at most a zero-length sliver per crossing
        # channels lie inside the crossings' offset range
        if dep.any():
            lo = np.floor((cr["u_min"][mine].min() - freqs.start) / freqs.step) - 1
            hi = np.floor((cr["u_max"][mine].max() - freqs.start) / freqs.step) + 1
            assert lo <= j[dep].min() and j[dep].max() <= hi


def test_delta_model_crossings_are_instants_at_the_deposits():
    rng = np.random.default_rng(5)
    lat = np.arcsin(rng.uniform(-0.9, 0.9, 10))
    lon = rng.uniform(-np.pi, np.pi, 10)
    planet = Planet(tilt=math.radians(20.0))
    model = DeltaModel(GAMMA)
    times = TimeGrid(0.0, EARTH.period / 500, 500)
    freqs = FrequencyGrid.symmetric(2e-6, 400)
    src, flat, w = pixel_deposits(lat, lon, np.ones(10), model, planet, times, freqs)
    cr = limb_crossings(lat, lon, model, planet, times)
    assert np.all(cr["t_start_s"] == cr["t_end_s"])
    got = sorted(zip(src.tolist(), (flat // freqs.n).tolist()))
    k_cr = np.floor((cr["t_start_s"] - times.start) / times.step).astype(int)
    want = sorted(zip(cr["source"].tolist(), k_cr.tolist()))
    assert sorted(set(got)) == sorted(set(want))
    # at the limb cos χ_c = −C/A, so du/dt = −B A Ω cos χ_c = B Ω C, C = sin θ cos φ sin α
    c = math.sin(planet.tilt) * np.sin(lat[cr["source"]])
    np.testing.assert_allclose(cr["drift_rate_per_s"], B * EARTH.omega * c, rtol=1e-9, atol=1e-24)
    # and the offset is u = −B A sin χ_c = ∓B √(A² − C²): rising (+) and setting (−) pairs
    a = np.cos(lat[cr["source"]]) * math.cos(planet.tilt)
    np.testing.assert_allclose(np.abs(cr["u_start"]), B * np.sqrt(a**2 - c**2), rtol=1e-9)


def test_partial_crossings_are_clipped_to_the_grid():
    om = EARTH.omega
    t_rise = 1.5 * math.pi / om  # equatorial lon 0 rises at χ = −π/2
    times = TimeGrid(t_rise + 0.5 * GAMMA / om, 60.0, 100)
    cr = limb_crossings([0.0], [0.0], HorizonBeam(GAMMA), EARTH, times)
    assert cr["partial"][0] and cr["crossing"][0] == "rising"
    assert cr["t_start_s"][0] == times.start
    assert cr["t_end_s"][0] == pytest.approx(t_rise + GAMMA / om, rel=1e-12)
    assert cr["u_max"][0] == pytest.approx(B * math.cos(0.5 * GAMMA), rel=1e-12)


def test_pole_source_is_steady_and_truth_table_columns():
    planet = Planet(tilt=math.radians(1.0))  # pole at ξ = sin 1°: 1° above the limb, inside the beam
    times = TimeGrid(0.0, 100.0, 10)
    truth = {"lat": np.array([90.0]), "lon": np.array([0.0]), "power": np.array([3.0]),
             "name": np.array(["North"])}
    rows = truth_table(truth, HorizonBeam(GAMMA), planet, times, f0_hz=1e9, band=(-2e-6, 2e-6))
    assert len(rows) == 1 and rows[0]["crossing"] == "steady"
    r = rows[0]
    assert (r["name"], r["power"], r["t_start_s"], r["t_end_s"]) == ("North", 3.0, 0.0, 1000.0)
    assert r["f_mean_hz"] == 1e9 and r["drift_rate_hz_per_s"] == 0.0 and r["in_band"]


def test_truth_table_hz_columns():
    times = TimeGrid(0.0, EARTH.period / 100, 100)
    rows = truth_table({"lat": [0.0], "lon": [30.0], "power": [1.0]}, HorizonBeam(GAMMA), EARTH, times,
                       f0_hz=1.42e9)
    for r in rows:
        assert r["drift_rate_hz_per_s"] == pytest.approx(1.42e9 * r["drift_rate_per_s"], rel=1e-15)
        assert r["df_max_hz"] == pytest.approx(1.42e9 * r["u_max"], rel=1e-15)
        assert "name" not in r
