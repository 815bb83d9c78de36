"""Doppler correction and stacking: flux conservation, drift removal, √N growth of SNR."""
import math

import numpy as np
import pytest

from workers.emission import HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.stacking import add_partials, correct_rows, finish, fold
from workers.spectrogram import Drift, synthesize
from workers.transmitters import cities

EARTH = Planet()
REST = FrequencyGrid.symmetric(2e-6, 120)
TIMES = TimeGrid.rotations(EARTH.period, 240)


@pytest.fixture(scope="module")
def catalog():
    return cities()


def observed(tx, beta):
    """Spectrogram in the observer frame on a band wide enough for β, plus its start edge."""
    lo = REST.start + REST.step * math.floor((min(beta.min(), 0) * 1.01 + 0) / REST.step) - 2 * REST.step
    n = REST.n + int(math.ceil((beta.max() - min(beta.min(), 0)) / REST.step)) + 6
    grid = FrequencyGrid(lo, REST.step, n)
    return synthesize(tx.lat, tx.lon, tx.power, HorizonBeam(), EARTH, TIMES, grid,
                      drift=Drift(TIMES.centers, beta)), lo


def test_correction_conserves_flux_and_removes_drift(catalog):
    rest = synthesize(catalog.lat, catalog.lon, catalog.power, HorizonBeam(), EARTH, TIMES, REST)
    beta = 1.2e-6 * np.linspace(0, 1, TIMES.n) ** 2 + 3e-8  # ~36 channels of curved drift
    obs, lo = observed(catalog, beta)
    np.testing.assert_allclose(obs.sum(1), rest.sum(1), rtol=1e-10)  # drift moves, never loses, power
    fixed = correct_rows(obs, lo, REST.step, beta, REST)
    np.testing.assert_allclose(fixed.sum(1), rest.sum(1), rtol=1e-9)  # resampling conserves flux
    # resampling a channel-integrated spectrum splits a tone between neighbouring channels, so
    # compare at 3-channel resolution: the corrected cube matches, the uncorrected one is smeared
    coarse = lambda a: a.reshape(a.shape[0], -1, 3).sum(-1)
    corr = lambda a, b: np.corrcoef(coarse(a).ravel(), coarse(b).ravel())[0, 1]
    naive = correct_rows(obs, lo, REST.step, np.zeros_like(beta), REST)
    assert corr(fixed, rest) > 0.97
    assert corr(naive, rest) < 0.5
    # per-row centroids: each tone's position inside its channel is lost twice (observed and rest
    # binning, ≤ 1/2 channel each), plus the drift inside one bin (β is taken at the bin centre)
    f = REST.centers
    with np.errstate(invalid="ignore"):
        c_fix = (fixed * f).sum(1) / fixed.sum(1)
        c_rest = (rest * f).sum(1) / rest.sum(1)
    ok = rest.sum(1) > 0
    drift_per_bin = np.max(np.abs(np.diff(beta)))
    err = np.abs(c_fix[ok] - c_rest[ok])
    assert np.max(err) < REST.step + 0.5 * drift_per_bin
    assert np.median(err) < 0.15 * REST.step


def test_stack_snr_grows_as_sqrt_n(catalog):
    signal = synthesize(catalog.lat, catalog.lon, catalog.power, HorizonBeam(), EARTH, TIMES, REST)
    sigma = signal.max() / 3
    phase = EARTH.omega * TIMES.centers
    measured = {}
    for n in (1, 4, 16):
        acc = None
        for blk in range(n):
            rng = np.random.default_rng([7, blk])
            part = fold(signal + rng.normal(0, sigma, signal.shape), phase, 1 / sigma**2, TIMES.n)
            acc = part if acc is None else add_partials(acc, part)
        stack, weight, cov = finish(acc)
        assert np.all(cov == n)
        np.testing.assert_allclose(1 / np.sqrt(weight), sigma / np.sqrt(n))  # reported σ
        measured[n] = np.std(stack - signal)  # measured σ
    for n in (4, 16):
        assert measured[1] / measured[n] == pytest.approx(math.sqrt(n), rel=0.03)


def test_fold_skips_nan_rows_and_bins_phase():
    rows = np.ones((4, 3))
    rows[1] = np.nan
    s, w, c = fold(rows, np.array([0.1, 0.2, 3.3, 6.2]), 2.0, 4)
    assert c.tolist() == [1, 0, 1, 1] and w.tolist() == [2, 0, 2, 2]
    stack, weight, cov = finish((s, w, c))
    assert np.isnan(stack[1]).all() and np.all(stack[[0, 2, 3]] == 1)


def test_resampling_variance_closed_form_and_monte_carlo():
    """Issue 25 (validation matrix): the per-channel noise variance of resampled rows.

    A shift by a fraction f of a channel gives every rest channel weights (1 − f, f), so its
    white-noise variance is (1 − f)² + f² of the input's (closed form, independent of the code);
    random shifts average 2/3, which a Monte Carlo of white noise through correct_rows matches.
    The fitted noise scale of such rows came out 0.82 of the white σ before the correction.
    """
    import numpy as np

    from workers.grids import FrequencyGrid
    from workers.stacking import correct_rows, effective_data_count, resampling_variance

    rest = FrequencyGrid.symmetric(2e-6, 200)
    for f in (0.0, 0.1, 0.25, 0.5, 0.9):
        # β such that every rest edge falls f of a channel past an observed edge (β ≪ 1: (1 + β) r ≈ r)
        beta = np.array([f * rest.step])
        got = resampling_variance(rest.start - 3 * rest.step, rest.step, beta, rest)[0]
        assert abs(got - ((1 - f) ** 2 + f ** 2)) < 2e-3, (f, got)
    rng = np.random.default_rng(7)
    beta = rng.uniform(-4e-8, 4e-8, 3000)
    start = rest.start - 10 * rest.step
    noise = rng.normal(size=(beta.size, rest.n + 20))
    rows = correct_rows(noise, start, rest.step, beta, rest)
    factor = resampling_variance(start, rest.step, beta, rest)
    assert abs(np.var(rows) / np.mean(factor) - 1) < 0.02
    assert 0.6 < np.mean(factor) < 0.72
    assert effective_data_count(1000, factor) == round(1000 * np.mean(factor))
    assert effective_data_count(0, []) == 1
