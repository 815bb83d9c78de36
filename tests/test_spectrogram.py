"""Forward model against closed forms, conservation laws and symmetries (paper Section 2)."""
import math

import numpy as np
import pytest

from workers.emission import DeltaModel, GaussianModel, HorizonBeam, make_model
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.spectrogram import pixel_deposits, synthesize, synthesize_catalog
from workers.transmitters import LatLonGrid, Transmitters, cities, ylm_map

EARTH = Planet()
GAMMA = math.radians(2.9)
T1200 = TimeGrid.rotations(EARTH.period, 1200)
F600 = FrequencyGrid.symmetric(2e-6, 600)


def crossings(power_t):
    """Split a 1-D time series into runs of nonzero bins → list of index arrays."""
    idx = np.flatnonzero(power_t > 0)
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def test_single_equatorial_source_closed_form():
    lon = math.radians(-90.0)  # 90° W: rising at t = 0 (paper Fig. 3 caption)
    P = synthesize([0.0], [lon], [1.0], HorizonBeam(), EARTH, T1200, F600)
    b = EARTH.doppler_span
    f = F600.centers
    # maximum offset = R Ω / c, within one channel
    used = f[P.sum(0) > 0]
    assert abs(used.max() - b) <= F600.step and abs(used.min() + b) <= F600.step
    runs = crossings(P.sum(1))
    assert len(runs) == 2
    rise, set_ = runs
    # visible γ/Ω per crossing (exactly: cos ψ ∈ [0, sin γ] ⇒ Δψ = γ)
    dwell = GAMMA / EARTH.omega
    assert P[rise].sum() * T1200.step == pytest.approx(dwell, rel=1e-9)
    assert P[set_].sum() * T1200.step == pytest.approx(dwell, rel=1e-9)
    assert 11 * 60 < dwell < 12 * 60  # the paper's "approximately 12 minutes"
    # blueshifted as it rises (at t = 0), redshifted as it sets
    assert rise[0] == 0
    assert np.all(f[P[rise].sum(0) > 0] > 0) and np.all(f[P[set_].sum(0) > 0] < 0)
    # rise and set centroids are (π − γ)/Ω apart: ≈ 11.8 h, the paper's "12 hours later"
    t = T1200.centers
    c_rise = np.average(t[rise], weights=P[rise].sum(1))
    c_set = np.average(t[set_], weights=P[set_].sum(1))
    assert c_set - c_rise == pytest.approx((math.pi - GAMMA) / EARTH.omega, abs=T1200.step)


def horizon_power_time(lat, gamma=GAMMA):
    """Closed form at tilt 0: ξ = cos α cos ψ ∈ [0, sin γ] ⇒ two arcs of π/2 − acos(min(1, sin γ/cos α))."""
    c = np.minimum(1.0, np.sin(gamma) / np.cos(lat))
    return 2 * (np.pi / 2 - np.arccos(c)) / EARTH.omega


@pytest.mark.parametrize("grid", [(1200, 600), (37, 11), (5, 3)])
def test_power_is_conserved_on_any_grid(grid):
    rng = np.random.default_rng(1)
    lat = np.arcsin(rng.uniform(-0.95, 0.95, 300))
    lon = rng.uniform(-np.pi, np.pi, 300)
    p = rng.uniform(1, 5, 300)
    times = TimeGrid.rotations(EARTH.period, grid[0])
    freqs = FrequencyGrid.symmetric(2e-6, grid[1])
    P = synthesize(lat, lon, p, HorizonBeam(), EARTH, times, freqs)
    assert P.sum() * times.step == pytest.approx(np.sum(p * horizon_power_time(lat)), rel=1e-10)


def test_delta_model_closed_form_weight():
    # equatorial source, tilt 0: one crossing per limb, power-time W/(Ω·A·|sin χ|) = sin γ / Ω
    P = synthesize([0.0], [0.3], [2.0], DeltaModel(), EARTH, T1200, F600)
    assert P.sum() * T1200.step == pytest.approx(2 * 2.0 * math.sin(GAMMA) / EARTH.omega)
    assert np.count_nonzero(P) == 2


def test_gaussian_tends_to_delta_as_widths_shrink():
    rng = np.random.default_rng(2)
    lat, lon = np.arcsin(rng.uniform(-0.9, 0.9, 200)), rng.uniform(-np.pi, np.pi, 200)
    times, freqs = TimeGrid.rotations(EARTH.period, 240), FrequencyGrid.symmetric(2e-6, 120)
    ref = synthesize(lat, lon, np.ones(200), DeltaModel(), EARTH, times, freqs)
    errs = []
    for s in (1e-2, 1e-3, 1e-4, 1e-5):
        g = GaussianModel(beam_sigma=s, line_sigma=s * 1e-7, beam_width=GAMMA)
        # same equivalent width as the delta model: rescale by W_delta / W_gauss
        P = synthesize(lat, lon, np.ones(200), g, EARTH, times, freqs) * DeltaModel().equivalent_width / g.equivalent_width
        errs.append(np.abs(P - ref).sum() / ref.sum())
    assert all(b < a for a, b in zip(errs, errs[1:]))
    assert errs[-1] < 2e-3


def test_tilt_30_hides_the_far_south():
    planet = Planet(tilt=math.radians(30))
    lon = np.linspace(-np.pi, np.pi, 40, endpoint=False)
    south = np.full(40, math.radians(-61.0))
    P = synthesize(south, lon, np.ones(40), HorizonBeam(), planet, T1200, F600)
    assert P.sum() == 0.0
    mid = np.full(40, math.radians(-55.0))
    assert synthesize(mid, lon, np.ones(40), HorizonBeam(), planet, T1200, F600).sum() > 0


def test_north_south_mirror_symmetry_at_zero_tilt():
    rng = np.random.default_rng(3)
    lat, lon = np.arcsin(rng.uniform(0, 0.95, 100)), rng.uniform(-np.pi, np.pi, 100)
    a = synthesize(lat, lon, np.ones(100), HorizonBeam(), EARTH, T1200, F600)
    b = synthesize(-lat, lon, np.ones(100), HorizonBeam(), EARTH, T1200, F600)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * a.max())


def test_longitude_shift_is_a_time_shift():
    rng = np.random.default_rng(4)
    lat, lon = np.arcsin(rng.uniform(-0.9, 0.9, 50)), rng.uniform(-np.pi, np.pi, 50)
    shift_bins = 37
    dlon = shift_bins * 2 * np.pi / T1200.n
    a = synthesize(lat, lon, np.ones(50), HorizonBeam(), EARTH, T1200, F600)
    b = synthesize(lat, lon + dlon, np.ones(50), HorizonBeam(), EARTH, T1200, F600)
    np.testing.assert_allclose(np.roll(a, -shift_bins, axis=0), b, atol=1e-9 * a.max())


@pytest.mark.parametrize("name", ["horizon", "gaussian", "delta"])
def test_linear_in_sources_and_ring_path_matches_point_path(name):
    model = make_model(name)
    planet = Planet(tilt=math.radians(30), azimuth=0.4)
    tx = ylm_map("2,1,re+0,0", LatLonGrid(30, 60), offset=0.5)
    fast = synthesize_catalog(tx, model, planet, T1200, F600)
    slow = synthesize(tx.lat, tx.lon, tx.power, model, planet, T1200, F600)
    np.testing.assert_allclose(fast, slow, atol=1e-10 * np.abs(slow).max())
    half = tx.lat.size // 2
    parts = (synthesize(tx.lat[:half], tx.lon[:half], tx.power[:half], model, planet, T1200, F600)
             + synthesize(tx.lat[half:], tx.lon[half:], tx.power[half:], model, planet, T1200, F600))
    np.testing.assert_allclose(parts, slow, atol=1e-10 * np.abs(slow).max())


def test_multiple_rotations_repeat():
    rng = np.random.default_rng(5)
    lat, lon = np.arcsin(rng.uniform(-0.9, 0.9, 40)), rng.uniform(-np.pi, np.pi, 40)
    times = TimeGrid.rotations(EARTH.period, 600, rotations=3)
    P = synthesize(lat, lon, np.ones(40), HorizonBeam(), EARTH, times, F600)
    np.testing.assert_allclose(P[:200], P[200:400], atol=1e-9 * P.max())
    np.testing.assert_allclose(P[:200], P[400:], atol=1e-9 * P.max())


def test_gaussian_line_spreads_but_conserves():
    P0 = synthesize([0.2], [0.0], [1.0], HorizonBeam(), EARTH, T1200, F600)
    P1 = synthesize([0.2], [0.0], [1.0], HorizonBeam(line_sigma=5 * F600.step), EARTH, T1200, F600)
    assert P1.sum() == pytest.approx(P0.sum(), rel=1e-6)
    assert np.count_nonzero(P1) > 5 * np.count_nonzero(P0)


@pytest.fixture(scope="module")
def city_spectrogram():
    tx = cities()
    return tx, synthesize_catalog(tx, HorizonBeam(), EARTH, T1200, F600)


def test_fig3_positive_side_at_t0_is_90W(city_spectrogram):
    tx, _ = city_spectrogram
    s, flat, w = pixel_deposits(tx.lat, tx.lon, tx.power, HorizonBeam(), EARTH, T1200, F600)
    k, j = np.divmod(flat, F600.n)
    sel = (k == 0) & (F600.centers[j] > 0)
    lon = np.degrees(tx.lon[s[sel]])
    assert sel.any()
    assert np.all((lon > -91) & (lon < -80))
    assert np.average(lon, weights=w[sel]) == pytest.approx(-88, abs=2.5)
    # and the negative side at t = 0 is 90° E (India)
    sel = (k == 0) & (F600.centers[j] < 0)
    assert np.average(np.degrees(tx.lon[s[sel]]), weights=w[sel]) == pytest.approx(88, abs=2.5)


def test_fig3_pacific_gap_on_positive_side(city_spectrogram):
    _, P = city_spectrogram
    pos = P[:, F600.centers > 0].sum(1)
    h = T1200.centers / 3600
    assert pos[(h > 2.5) & (h < 7.5)].mean() < 0.05 * pos.mean()  # ~5 h of minimal emission
    assert pos[h < 2.0].mean() > 0.2 * pos.mean()  # US west coast before it
    assert pos[(h > 8) & (h < 10)].mean() > 0.5 * pos.mean()  # Japan/Australia/China after


def test_fig3_sides_repeat_twelve_hours_apart(city_spectrogram):
    _, P = city_spectrogram
    pos, neg = P[:, F600.centers > 0].sum(1), P[:, F600.centers < 0].sum(1)
    lag = np.argmax([np.dot(pos, np.roll(neg, -s)) for s in range(T1200.n)])
    assert lag * T1200.step / 3600 == pytest.approx(11.8, abs=0.3)


def test_bad_sources_rejected():
    with pytest.raises(ValueError, match="lat"):
        Transmitters(np.array([np.nan]), np.array([0.0]), np.array([1.0]))
    with pytest.raises(ValueError, match="equal lengths"):
        synthesize([0.0, 1.0], [0.0], [1.0], HorizonBeam(), EARTH, T1200, F600)


@pytest.mark.parametrize("factory,field", [
    (lambda: HorizonBeam(beam_width=-0.1), "beam_width"),
    (lambda: HorizonBeam(line_sigma=-1.0), "line_width"),
    (lambda: GaussianModel(beam_sigma=0.0), "beam_sigma"),
    (lambda: FrequencyGrid.symmetric(2e-6, 1), "channels"),
    (lambda: TimeGrid(0.0, -1.0, 10), "time_step"),
    (lambda: make_model("boxcar"), "model"),
])
def test_bad_parameters_name_the_field(factory, field):
    with pytest.raises(ValueError, match=field):
        factory()


def test_line_broadening_matches_exact_channel_integrals():
    rng = np.random.default_rng(6)
    lat, lon = np.arcsin(rng.uniform(-0.9, 0.9, 60)), rng.uniform(-np.pi, np.pi, 60)
    model = HorizonBeam(line_sigma=2.5 * F600.step)
    fast = synthesize(lat, lon, np.ones(60), model, EARTH, T1200, F600)
    _, flat, w = pixel_deposits(lat, lon, np.ones(60), model, EARTH, T1200, F600)  # exact stencil
    exact = np.bincount(flat, w, minlength=fast.size).reshape(fast.shape)
    assert np.abs(fast - exact).sum() / exact.sum() < 2e-3
