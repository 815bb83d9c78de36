"""Noise injection: requested sigma, determinism, chi^2 moments, brightest-pixel convention."""
import math

import numpy as np
import pytest

from workers import noise as nz

SHAPE = (400, 250)  # 1e5 pixels
N = SHAPE[0] * SHAPE[1]


def _std_tolerance(sigma, n, excess_kurtosis=0.0):
    # Standard error of the sample std: sigma * sqrt((2 + kurt) / (4 n)); allow 4 of them.
    return 4 * sigma * math.sqrt((2 + excess_kurtosis) / (4 * n))


@pytest.mark.parametrize("sigma", [0.3, 7.0])
def test_gaussian_sigma_and_mean(sigma):
    signal = np.linspace(0, 100, N).reshape(SHAPE)
    out = nz.add_noise(signal, sigma, 1)
    resid = out - signal
    assert abs(resid.std() - sigma) < _std_tolerance(sigma, N)
    assert abs(resid.mean()) < 4 * sigma / math.sqrt(N)


@pytest.mark.parametrize("dof", [4.0, 1440.0])
def test_chi2_mean_variance_and_skew(dof):
    sigma = 2.0
    resid = nz.add_noise(np.zeros(SHAPE), sigma, 2, kind="chi2", dof=dof)
    kurt = 12.0 / dof  # excess kurtosis of chi^2_k
    assert abs(resid.std() - sigma) < _std_tolerance(sigma, N, kurt)
    assert abs(resid.mean()) < 4 * sigma / math.sqrt(N)
    # skewness of chi^2_k is sqrt(8/k); standard error of sample skewness ~ sqrt(6/N)
    z = resid / resid.std()
    assert abs((z**3).mean() - math.sqrt(8 / dof)) < 4 * math.sqrt(6 / N) * (1 + 8 / dof)


def test_chi2_is_a_shifted_scaled_chisquare():
    # n = sigma (X - k)/sqrt(2k) => X = k + n sqrt(2k)/sigma must be >= 0 and have mean k, var 2k
    k, sigma = 6.0, 1.5
    n = nz.noise(SHAPE, sigma, 5, kind="chi2", dof=k)
    x = k + n * math.sqrt(2 * k) / sigma
    assert x.min() >= -1e-9
    assert abs(x.mean() - k) < 4 * math.sqrt(2 * k / N)
    assert abs(x.var() - 2 * k) < 4 * 2 * k * math.sqrt((2 + 12 / k) / N)


def test_radiometer_dof_and_equation():
    k = nz.radiometer_dof(1, 10.0, 72.0)
    assert k == 1440.0
    # fractional noise of a chi^2_k power estimate is sqrt(2/k) = 1/sqrt(n_pol dnu dt)
    assert math.sqrt(2 / k) == pytest.approx(1 / math.sqrt(720.0))
    assert nz.radiometer_dof(2, 10.0, 72.0) == 2 * k
    with pytest.raises(ValueError, match="n_pol"):
        nz.radiometer_dof(3, 10.0, 72.0)
    with pytest.raises(ValueError, match="dt_s"):
        nz.radiometer_dof(1, 10.0, -1.0)


@pytest.mark.parametrize("kind, dof", [("gaussian", None), ("chi2", 100.0)])
def test_determinism(kind, dof):
    sig = np.ones((30, 20))
    a = nz.add_noise(sig, 1.0, 42, kind=kind, dof=dof)
    b = nz.add_noise(sig, 1.0, 42, kind=kind, dof=dof)
    c = nz.add_noise(sig, 1.0, np.random.SeedSequence(42), kind=kind, dof=dof)
    d = nz.add_noise(sig, 1.0, np.random.default_rng(42), kind=kind, dof=dof)
    e = nz.add_noise(sig, 1.0, 43, kind=kind, dof=dof)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    np.testing.assert_array_equal(a, d)
    assert not np.array_equal(a, e)
    np.testing.assert_array_equal(sig, 1.0)  # input untouched


def test_generator_is_advanced():
    rng = np.random.default_rng(0)
    a = nz.add_noise(np.zeros(10), 1.0, rng)
    b = nz.add_noise(np.zeros(10), 1.0, rng)
    assert not np.array_equal(a, b)


def test_sigma_broadcast_and_zero():
    sig = np.zeros(SHAPE)
    sigma = np.where(np.arange(SHAPE[0]) < 200, 1.0, 5.0)[:, None]
    out = nz.add_noise(sig, sigma, 3)
    assert abs(out[:200].std() - 1.0) < _std_tolerance(1.0, N // 2)
    assert abs(out[200:].std() - 5.0) < _std_tolerance(5.0, N // 2)
    np.testing.assert_array_equal(nz.add_noise(sig, 0.0, 3), sig)


def test_dtype_preserved():
    assert nz.add_noise(np.zeros(5, np.float32), 1.0, 0).dtype == np.float32
    assert nz.add_noise(np.zeros(5, int), 1.0, 0).dtype == np.float64


def test_brightest_pixel_sigma():
    signal = np.array([[0.0, 3.0], [np.nan, 12.5]])
    assert nz.brightest_pixel_sigma(signal, 5) == pytest.approx(2.5)
    out = nz.add_noise(np.full(SHAPE, 0.0) + np.eye(*SHAPE) * 10.0, nz.brightest_pixel_sigma([10.0], 5), 9)
    assert abs((out - np.eye(*SHAPE) * 10).std() - 2.0) < _std_tolerance(2.0, N)
    with pytest.raises(ValueError, match="signal"):
        nz.brightest_pixel_sigma(np.zeros(4), 5)
    with pytest.raises(ValueError, match="snr"):
        nz.brightest_pixel_sigma(np.ones(4), 0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(sigma=-1.0), "sigma"), (dict(sigma=float("nan")), "sigma"),
    (dict(sigma=np.ones(7)), "sigma"), (dict(kind="poisson"), "kind"),
    (dict(kind="chi2"), "dof"), (dict(kind="chi2", dof=-3.0), "dof"),
    (dict(dof=10.0), "dof"), (dict(rng_or_seed=None), "rng_or_seed"),
    (dict(rng_or_seed=-1), "rng_or_seed"),
])
def test_bad_input(kwargs, match):
    args = dict(signal=np.zeros((3, 4)), sigma=1.0, rng_or_seed=0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=f"^{match}"):
        nz.add_noise(**args)
