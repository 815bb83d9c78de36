"""Metrics, and the population-map acceptance cases (truth from the catalogue, not the model)."""
import math

import numpy as np
import pytest

from references import catalogue_alm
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
    """Brightest-pixel SNR 5, three seeds, even modes (the analytic recipe's constrained set),
    against the catalogue truth computed with ``scipy.special.sph_harm_y`` (tests/references.py):

    * the analytic recipe is linear, so its error is the noise-free bias plus what its
      propagated σ predicts, √(bias² + Σσ²)/‖a‖ (measured 0.66–0.70 against 0.665), and its
      errors are inside its intervals: mean |â − a|²/σ² within the sampling error of 1;
    * the regularized map is better by a margin (≤ 0.8 × the analytic error; measured 0.73),
      and its posterior σ is honest to ~25% (mean |â − a|²/σ² ≤ 1.6; measured 1.14–1.33).
    """
    d, times, freqs, planet, kernel, truth = population
    sig = d.max() / 5
    l, m = lm_arrays(20)
    even = (l + m) % 2 == 0
    truth = catalogue_alm(cities(), 20)
    norm = np.sqrt(np.sum(np.abs(truth[even]) ** 2))

    def rel(alm):
        return np.sqrt(np.sum(np.abs(alm[even] - truth[even]) ** 2)) / norm

    bias = rel(invert_analytic(d, times, freqs, planet, HorizonBeam(), 20).alm)
    assert bias < 0.06  # noise-free, l ≤ 20 of a point catalogue (measured 0.045)
    n_modes = int(even.sum())
    for seed in range(3):
        dn = d + np.random.default_rng(seed).normal(size=d.shape) * sig
        ra = invert_analytic(dn, times, freqs, planet, HorizonBeam(), 20, noise_sigma=sig)
        rr = invert_regularized(dn, times, freqs, planet, HorizonBeam(), 20, kernel=kernel, noise_sigma=sig)
        ea, er = rel(ra.alm), rel(rr.alm)
        assert ea == pytest.approx(mode_errors(ra.alm, truth, even, lmax=20)["rms_rel"], rel=1e-9)
        predicted = math.sqrt(bias ** 2 + np.sum(ra.alm_sigma[even] ** 2) / norm ** 2)
        assert ea == pytest.approx(predicted, rel=0.1), (seed, ea, predicted)
        z2a = np.mean(np.abs(ra.alm[even] - truth[even]) ** 2 / ra.alm_sigma[even] ** 2)
        assert abs(z2a - 1) < 4 * math.sqrt(1 / n_modes) + 0.1, (seed, z2a)
        assert er < 0.8 * ea, (seed, er, ea)
        z2r = np.mean(np.abs(rr.alm[even] - truth[even]) ** 2 / rr.alm_sigma[even] ** 2)
        assert z2r < 1.6, (seed, z2r)
