"""Metrics, and the population-map acceptance cases (truth from the catalogue, not the model)."""
import numpy as np
import pytest

from test_inversion_analytic import random_alm
from workers.emission import HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.harmonics import lm_arrays
from workers.inversion import (invert_analytic, invert_regularized, map_correlation,
                               mode_correlation, mode_errors, response_kernel, score, truth_alm)
from workers.spectrogram import synthesize_catalog
from workers.transmitters import cities


def test_correlations_of_identical_and_opposite_maps():
    a = random_alm(8, seed=4)
    assert mode_correlation(a, a, lmax=8) == pytest.approx(1.0)
    assert mode_correlation(-a, a, lmax=8) == pytest.approx(-1.0)
    assert map_correlation(a, a, lmax=8) == pytest.approx(1.0)
    e = mode_errors(a, a, lmax=8)
    assert e["max_rel"] == 0 and e["rms_rel"] == 0


def test_mode_and_map_correlation_agree_by_parseval():
    a, b = random_alm(6, seed=1), random_alm(6, seed=2)
    c = a + 0.5 * b
    assert mode_correlation(c, a, lmax=6, l_min=1) == pytest.approx(map_correlation(c, a, lmax=6, n_lat=64, n_lon=128), abs=2e-3)


def test_mask_restricts_modes():
    a = random_alm(4, seed=0)
    l, m = lm_arrays(4)
    even = (l + m) % 2 == 0
    b = np.where(even, a, 0)  # wrong only on odd modes
    assert mode_correlation(b, a, even, lmax=4) == pytest.approx(1.0)
    assert mode_correlation(b, a, lmax=4) < 1.0


@pytest.fixture(scope="module")
def population():
    tx = cities()
    planet = Planet()
    freqs = FrequencyGrid.symmetric(2e-6, 600)
    times = TimeGrid.rotations(planet.period, 1200)
    d = synthesize_catalog(tx, HorizonBeam(), planet, times, freqs)
    kernel = response_kernel(20, planet, HorizonBeam(), freqs)
    return d, times, freqs, planet, kernel, truth_alm(tx, 20)


def test_population_map_noise_free_correlates(population):
    """Paper default (horizon beam, θ = 0), l ≤ 20: even modes vs catalogue truth ≥ 0.98.
    Measured: analytic 0.9990, regularized 0.9954 (mode and map space alike)."""
    d, times, freqs, planet, kernel, truth = population
    ra = invert_analytic(d, times, freqs, planet, HorizonBeam(), 20)
    rr = invert_regularized(d, times, freqs, planet, HorizonBeam(), 20, kernel=kernel)
    for r in (ra, rr):
        s = score(r, truth)
        assert s.mode_correlation >= 0.98 and s.map_correlation >= 0.98


def test_snr5_regularized_beats_analytic(population):
    """Brightest-pixel SNR 5, three seeds: rms error over the even modes (the analytic
    recipe's constrained set), regularized below analytic in every seed."""
    d, times, freqs, planet, kernel, truth = population
    sig = d.max() / 5
    l, m = lm_arrays(20)
    even = (l + m) % 2 == 0
    for seed in range(3):
        dn = d + np.random.default_rng(seed).normal(size=d.shape) * sig
        ra = invert_analytic(dn, times, freqs, planet, HorizonBeam(), 20)
        rr = invert_regularized(dn, times, freqs, planet, HorizonBeam(), 20, kernel=kernel, noise_sigma=sig)
        ea = mode_errors(ra.alm, truth, even, lmax=20)["rms_rel"]
        er = mode_errors(rr.alm, truth, even, lmax=20)["rms_rel"]
        assert er < ea
