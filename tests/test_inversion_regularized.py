"""Regularized inversion: kernels vs closed form and the forward model, adjoint/normal
equations vs the explicit matrix, recovery, gaps, and the reported null space."""
import math

import numpy as np
import pytest

from references import real_slot_basis, synthesize, ylm_table
from test_inversion_analytic import eq12_spectrogram, random_alm
from workers.emission import DeltaModel, HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.harmonics import alm_from_sources, lm_arrays, lm_index, n_coeffs
from workers.inversion import (NormalEquations, alm_to_real, design_matrix, invert_regularized,
                               real_to_alm, response_kernel)
from workers.spectrogram import synthesize_catalog
from workers.transmitters import LatLonGrid, ylm_map

TILT30 = math.radians(30)


def test_real_packing_round_trip():
    alm = random_alm(7, seed=3)
    assert np.allclose(real_to_alm(alm_to_real(alm, 7), 7), alm, atol=1e-15)
    x = np.random.default_rng(2).normal(size=n_coeffs(7))
    assert np.allclose(alm_to_real(real_to_alm(x, 7), 7), x)


def test_kernel_matches_closed_form_eq12():
    planet = Planet(azimuth=0.7)
    freqs = FrequencyGrid.symmetric(2e-6, 120)
    times = TimeGrid.rotations(planet.period, 24)
    alm = random_alm(6, seed=1)
    W = DeltaModel().equivalent_width
    truth = eq12_spectrogram(alm, 6, planet, W, times, freqs)
    pred = response_kernel(6, planet, DeltaModel(), freqs).predict(alm, times)
    assert np.max(np.abs(pred - truth)) < 1e-9 * np.max(np.abs(truth))


@pytest.mark.parametrize("model", [DeltaModel(), HorizonBeam()], ids=["delta", "horizon"])
def test_kernel_matches_forward_model_at_tilt(model):
    """Independent truth: the simulator on a fine grid catalogue. Grid discretisation limits
    the agreement: ~1% for the horizon beam, ~7% for the delta beam, which puts each ring
    of cells into a single channel (lumpy in u)."""
    planet = Planet(tilt=TILT30, azimuth=0.3)
    freqs = FrequencyGrid.symmetric(2e-6, 40)
    times = TimeGrid.rotations(planet.period, 72)
    tx = ylm_map("0,0,0.6+2,1,re+3,2,im,0.5", LatLonGrid(720, 1440))
    d = synthesize_catalog(tx, model, planet, times, freqs)
    pred = response_kernel(4, planet, model, freqs).predict(alm_from_sources(tx.lat, tx.lon, tx.power, 4), times)
    tol = 0.1 if isinstance(model, DeltaModel) else 0.02
    assert np.sqrt(np.mean((pred - d) ** 2)) < tol * np.sqrt(np.mean(d ** 2))


@pytest.mark.parametrize("weights", ["scalar", "per_channel", "per_pixel"])
def test_normal_equations_match_explicit_matrix(weights):
    planet = Planet(tilt=TILT30, azimuth=0.2)
    freqs = FrequencyGrid.symmetric(2e-6, 30)
    times = TimeGrid(1000.0, planet.period / 40, 31)
    K = response_kernel(3, planet, HorizonBeam(), freqs)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(times.n, freqs.n))
    mask = rng.random(times.n) > 0.3
    sig = {"scalar": 0.5, "per_channel": rng.uniform(0.5, 2, freqs.n),
           "per_pixel": rng.uniform(0.5, 2, (times.n, freqs.n))}[weights]
    ne = NormalEquations(3).add_block(d, times, K, noise_sigma=sig, mask=mask)
    A = design_matrix(K, times, mask)
    w = (1.0 / np.broadcast_to(sig, d.shape) ** 2)[mask].ravel()
    assert np.allclose(ne.H, A.T @ (w[:, None] * A), rtol=1e-10, atol=1e-12 * np.abs(ne.H).max())
    assert np.allclose(ne.rhs, A.T @ (w * d[mask].ravel()), rtol=1e-10, atol=1e-12 * np.abs(ne.rhs).max())
    # the matrix-free forward model is the explicit matrix
    x = rng.normal(size=n_coeffs(3))
    assert np.allclose(A @ x, K.predict(real_to_alm(x, 3), times)[mask].ravel(), atol=1e-14)


def test_blocks_merge_like_one_block():
    planet = Planet(tilt=TILT30)
    freqs = FrequencyGrid.symmetric(2e-6, 30)
    K = response_kernel(3, planet, DeltaModel(), freqs)
    full = TimeGrid(0.0, planet.period / 20, 20)
    d = np.random.default_rng(0).normal(size=(20, 30))
    one = NormalEquations(3).add_block(d, full, K, noise_sigma=1.0)
    a = NormalEquations.from_block(d[:8], TimeGrid(0.0, full.step, 8), K, noise_sigma=1.0)
    b = NormalEquations.from_block(d[8:], TimeGrid(8 * full.step, full.step, 12), K, noise_sigma=1.0)
    merged = a + b
    assert np.allclose(merged.H, one.H) and np.allclose(merged.rhs, one.rhs)
    assert merged.n_data == one.n_data and np.isclose(merged.dWd, one.dWd)
    with pytest.raises(ValueError, match="noise_sigma"):
        a + NormalEquations.from_block(d[:8], TimeGrid(0.0, full.step, 8), K)


def test_delta_closed_form_recovery_1e3():
    lmax = 10
    planet = Planet(azimuth=0.4)
    freqs = FrequencyGrid.symmetric(2e-6, 300)
    times = TimeGrid.rotations(planet.period, 48)
    alm = random_alm(lmax)
    d = eq12_spectrogram(alm, lmax, planet, DeltaModel().equivalent_width, times, freqs)
    r = invert_regularized(d, times, freqs, planet, DeltaModel(), lmax)
    l, m = lm_arrays(lmax)
    even = (l + m) % 2 == 0
    assert np.array_equal(r.constrained, even)
    assert np.max(np.abs(r.alm[even] - alm[even])) / np.max(np.abs(alm[even])) < 1e-3


def _single(spec, tilt, model=HorizonBeam(), lmax=4, mask=None):
    planet = Planet(tilt=tilt, azimuth=0.0)
    freqs = FrequencyGrid.symmetric(2e-6, 80)
    times = TimeGrid.rotations(planet.period, 144)
    tx = ylm_map(spec, LatLonGrid(360, 720))
    d = synthesize_catalog(tx, model, planet, times, freqs)
    sig = 0.01 * np.abs(d).max()
    d = d + np.random.default_rng(0).normal(size=d.shape) * sig
    r = invert_regularized(d, times, freqs, planet, model, lmax, noise_sigma=sig, mask=mask)
    return r, alm_from_sources(tx.lat, tx.lon, tx.power, lmax)


@pytest.mark.parametrize("l, m", [(2, 1), (3, 2)])
def test_odd_modes_recovered_at_tilt_30(l, m):
    r, truth = _single(f"{l},{m},re", TILT30)
    i = lm_index(l, m)
    assert r.constrained[i]
    assert abs(r.alm[i] - truth[i]) < 0.05 * abs(truth[i])


@pytest.mark.parametrize("l, m", [(2, 1), (3, 2)])
def test_odd_modes_unconstrained_at_tilt_0(l, m):
    r, truth = _single(f"{l},{m},re", 0.0, model=DeltaModel())
    i = lm_index(l, m)
    assert not r.constrained[i]
    ratio = r.variance_ratio[i]
    assert ratio > 0.99  # posterior = prior, not a confident zero
    assert r.alm_sigma[i] > 10 * abs(r.alm[i])


@pytest.mark.parametrize("tilt", [0.0, TILT30])
def test_y10_unconstrained_at_any_tilt(tilt):
    r, truth = _single("1,0,re+0,0,0.5", tilt, model=DeltaModel())
    i = lm_index(1, 0)
    assert not r.constrained[i] and r.variance_ratio[i] > 0.99
    assert r.constrained[lm_index(0, 0)]


def test_partial_phase_coverage():
    planet = Planet(tilt=TILT30)
    times = TimeGrid.rotations(planet.period, 144)
    mask = (times.centers % planet.period) < 0.7 * planet.period
    r, truth = _single("2,1,re+0,0,0.5+2,2,im,0.5", TILT30, mask=mask)
    for l, m in [(0, 0), (2, 1), (2, 2)]:
        i = lm_index(l, m)
        assert r.constrained[i] and abs(r.alm[i] - truth[i]) < 0.05 * np.abs(truth).max()


def test_map_and_sigma_map():
    """Outside references, all from ``scipy.special.sph_harm_y`` (tests/references.py): the map
    must be Σ â_lm Y_lm; its σ must be the posterior covariance propagated through basis maps
    built here; and on the constrained modes it must equal the injected I = Re Y_21 + 0.5 Y_00
    within 4 σ (SNR 100, θ = 30°). Measured: |z| ≤ 0.71, error 0.34% of the peak."""
    r, _ = _single("2,1,re+0,0,0.5", TILT30, lmax=3)
    lat, lon = np.radians(np.arange(-80, 81, 20.0)), np.radians(np.arange(-180, 180, 30.0))
    got, sig = r.map(lat, lon), r.map_sigma(lat, lon)
    assert got.shape == sig.shape == (lat.size, lon.size)
    ref = synthesize(r.alm, 3, lat, lon)
    np.testing.assert_allclose(got, ref.real, atol=1e-12 * np.abs(ref).max())
    assert np.abs(ref.imag).max() < 1e-12 * np.abs(ref).max()  # a_l,−m = (−1)^m conj(a_lm): a real map
    B = real_slot_basis(3, lat, lon).reshape(n_coeffs(3), -1)
    np.testing.assert_allclose(sig.ravel(), np.sqrt(np.einsum("ip,ij,jp->p", B, r.covariance, B)), rtol=1e-10)
    # the truth, typed in: I = Re Y_21 + 0.5 Y_00, i.e. real slots x[0,0] = 0.5, x[2,1] = Re a_21 = 0.5
    x_true = np.zeros(n_coeffs(3))
    x_true[lm_index(0, 0)] = x_true[lm_index(2, 1)] = 0.5
    table = ylm_table(3, lat, lon)
    Y = table[lm_index(2, 1)].real + 0.5 * table[lm_index(0, 0)].real
    np.testing.assert_allclose((x_true @ B).reshape(Y.shape), Y, atol=1e-14)
    l, m = lm_arrays(3)
    c = r.constrained[l * l + l + np.abs(m)]  # per real slot: both slots of (l, |m|) share the flag
    assert not c[lm_index(1, 0)] and not c[lm_index(3, 0)] and c.sum() == n_coeffs(3) - 2  # null space: m = 0, l odd
    sig_c = np.sqrt(np.einsum("ip,ij,jp->p", B[c], r.covariance[np.ix_(c, c)], B[c]))
    err = (alm_to_real(r.alm, 3)[c] - x_true[c]) @ B[c]
    peak = np.abs(Y).max()
    assert np.all(np.abs(err) <= 4 * sig_c), np.abs(err / sig_c).max()
    assert np.abs(err).max() < 2 / 100 * peak and sig_c.max() < 3 / 100 * peak  # ∝ 1/SNR at SNR 100
    # the full map (null modes at their prior) still holds the truth within its σ
    assert np.all(np.abs(got - Y) <= 4 * sig)


def test_bad_input():
    planet = Planet()
    freqs = FrequencyGrid.symmetric(2e-6, 20)
    times = TimeGrid.rotations(planet.period, 48)
    with pytest.raises(ValueError, match="lmax.*channels"):
        invert_regularized(np.zeros((48, 20)), times, freqs, planet, DeltaModel(), 20)
    with pytest.raises(ValueError, match="lmax.*harmonics"):
        invert_regularized(np.zeros((48, 20)), times, freqs, planet, DeltaModel(), 30)
    with pytest.raises(ValueError, match="power"):
        invert_regularized(np.zeros((47, 20)), times, freqs, planet, DeltaModel(), 4)
    with pytest.raises(ValueError, match="prior_slope"):
        invert_regularized(np.ones((48, 20)), times, freqs, planet, DeltaModel(), 4, prior_slope=-1)


def test_high_snr_tilt_30_within_sigma_of_truth():
    """Issue 14: at SNR 1e4 the ~1% model error of the discretised map dominates the
    recorded σ; with that σ trusted the fit was biased far beyond it (a_00 = 0.34 against
    0.50). The noise scale now floats when the evidence calls for it. Truth: the grid map's
    a_lm straight from scipy.special.sph_harm_y."""
    from scipy.special import sph_harm_y

    planet = Planet(tilt=TILT30, azimuth=0.0)
    freqs = FrequencyGrid.symmetric(2e-6, 80)
    times = TimeGrid.rotations(planet.period, 144)
    tx = ylm_map("2,1,re+0,0,0.5", LatLonGrid(360, 720))
    d = synthesize_catalog(tx, HorizonBeam(), planet, times, freqs)
    sig = 1e-4 * np.abs(d).max()
    d = d + np.random.default_rng(0).normal(size=d.shape) * sig
    r = invert_regularized(d, times, freqs, planet, HorizonBeam(), 4, noise_sigma=sig)
    for l, m in [(0, 0), (2, 1), (2, 2)]:
        t = np.sum(tx.power * np.conj(sph_harm_y(l, m, np.pi / 2 - tx.lat, tx.lon)))
        i = lm_index(l, m)
        assert abs(r.alm[i] - t) < 0.03 * 0.5, (l, m, r.alm[i], t)  # 3% of a_00's truth
    # a_00 (the mean, fed by the whole map) within a few σ; the others sit within ~5σ of the
    # truth: the kernel's own ~0.1% discretisation error is not white noise
    t00 = np.sum(tx.power) / np.sqrt(4 * np.pi)
    assert abs(r.alm[0] - t00) < 3 * r.alm_sigma[0], (r.alm[0], t00, r.alm_sigma[0])


def test_truncated_normal_equations_equal_a_direct_build():
    """The internal degrees tried (workers.inversion.fit_degree) reuse the leading block of the
    normal equations: it must be what a kernel built at the lower degree gives directly."""
    planet = Planet(tilt=TILT30, azimuth=0.2)
    freqs = FrequencyGrid.symmetric(2e-6, 40)
    times = TimeGrid.rotations(planet.period, 36)
    d = np.random.default_rng(1).normal(size=(times.n, freqs.n))
    big = NormalEquations(6).add_block(d, times, response_kernel(6, planet, HorizonBeam(), freqs), noise_sigma=0.7)
    small = NormalEquations(3).add_block(d, times, response_kernel(3, planet, HorizonBeam(), freqs), noise_sigma=0.7)
    t = big.truncate(3)
    assert t.lmax == 3 and t.n_data == small.n_data and np.isclose(t.dWd, small.dWd)
    np.testing.assert_allclose(t.H, small.H, rtol=1e-10, atol=1e-12 * np.abs(small.H).max())
    np.testing.assert_allclose(t.rhs, small.rhs, rtol=1e-10, atol=1e-12 * np.abs(small.rhs).max())


def test_band_limited_map_is_fitted_at_lmax():
    """A map with no power above l = 2 gains no evidence from modes above lmax, so the degree
    chosen by evidence is lmax itself and the reported modes stay within 3σ of the truth
    (the truth from scipy.special.sph_harm_y on the grid map). Before (fixed ⌈2.4·lmax⌉ = 10):
    fit_lmax 10, a_21 off by 1.7σ at SNR 100 and by 10.5σ at SNR 1e4."""
    from scipy.special import sph_harm_y

    r, _ = _single("2,1,re+0,0,0.5", TILT30)
    assert r.info["fit_lmax"] == 4
    tx = ylm_map("2,1,re+0,0,0.5", LatLonGrid(360, 720))
    for l, m in [(0, 0), (2, 1), (2, 2)]:
        t = np.sum(tx.power * np.conj(sph_harm_y(l, m, np.pi / 2 - tx.lat, tx.lon)))
        assert abs(r.alm[lm_index(l, m)] - t) < 3 * r.alm_sigma[lm_index(l, m)], (l, m)
