"""Analytic recipe (paper Eqs. 13–16) against closed-form paper Eq. 12 spectrograms.

The truth spectrogram is built here from a_lm directly with ``scipy.special.lpmv`` and
factorials (paper Eqs. 11–12), integrated over channels in latitude and averaged over time
bins — independent of the forward-model and kernel code.
"""
import math

import numpy as np
import pytest
from scipy.special import lpmv, roots_legendre

from workers.emission import DeltaModel
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.harmonics import legendre_rings, legendre_table, lm_arrays, lm_index, n_coeffs
from workers.inversion import invert_analytic, real_to_alm
from workers.inversion.analytic import power_spectrum


def k_lm_channels(l, m, b, freqs, W):
    """K_lm per channel (paper Eq. 12, θ = 0 delta model) integrated in latitude: du/(b√(1−u²/b²)) = dα."""
    x, w = roots_legendre(20)
    A = math.sqrt((2 * l + 1) / (4 * math.pi) * math.factorial(l - m) / math.factorial(l + m))
    e = freqs.edges
    out = np.zeros(freqs.n, complex)
    for j in range(freqs.n):
        for sgn in (1, -1):
            ua, ub = sorted((max(0.0, min(b, sgn * e[j])), max(0.0, min(b, sgn * e[j + 1]))))
            if ub <= ua:
                continue
            a0, a1 = math.acos(ub / b), math.acos(ua / b)  # latitude range of the channel
            al = a0 + (a1 - a0) * 0.5 * (x + 1)
            integ = np.sum(0.5 * (a1 - a0) * w * (lpmv(m, l, np.sin(al)) + lpmv(m, l, -np.sin(al))))
            out[j] += W * A * (-sgn * 1j) ** m * integ
    return out


def eq12_spectrogram(alm, lmax, planet, W, times, freqs, phase0=0.0):
    """Paper Eq. 12 (θ = 0 delta model), channel-integrated and time-bin averaged."""
    b, omega = planet.doppler_span, planet.omega
    out = np.zeros((times.n, freqs.n))
    for l in range(lmax + 1):
        for m in range(0, l + 1):
            K = k_lm_channels(l, m, b, freqs, W)
            tf = np.exp(-1j * m * (omega * times.centers + planet.azimuth + phase0)) \
                * np.sinc(m * times.step / planet.period)
            term = alm[lm_index(l, m)] * tf[:, None] * K[None, :]
            out += term.real if m == 0 else 2 * term.real
    return out


def random_alm(lmax, seed=0):
    return real_to_alm(np.random.default_rng(seed).normal(size=n_coeffs(lmax)), lmax)


@pytest.fixture(scope="module")
def closed_form():
    lmax = 10
    planet = Planet(azimuth=0.4)
    freqs = FrequencyGrid.symmetric(2e-6, 600)
    times = TimeGrid.rotations(planet.period, 96)
    alm = random_alm(lmax)
    d = eq12_spectrogram(alm, lmax, planet, DeltaModel().equivalent_width, times, freqs, phase0=0.1)
    return lmax, planet, freqs, times, alm, d


def test_legendre_table_matches_sph_harm_y():
    lat = np.linspace(-1.5, 1.5, 41)
    assert np.allclose(legendre_table(25, np.sin(lat)), legendre_rings(25, lat), atol=1e-13, rtol=0)


def test_recovers_closed_form_to_1e7(closed_form):
    lmax, planet, freqs, times, alm, d = closed_form
    r = invert_analytic(d, times, freqs, planet, DeltaModel(), lmax, phase0=0.1)
    l, m = lm_arrays(lmax)
    even = (l + m) % 2 == 0
    assert np.array_equal(r.constrained, even)
    assert np.all(np.isnan(r.alm[~even]))
    err = np.max(np.abs(r.alm[even] - alm[even])) / np.max(np.abs(alm[even]))
    assert err < 1e-7


def test_midpoint_baseline_is_far_worse(closed_form):
    lmax, planet, freqs, times, alm, d = closed_form
    r = invert_analytic(d, times, freqs, planet, DeltaModel(), lmax, phase0=0.1, quadrature="midpoint")
    l, m = lm_arrays(lmax)
    even = (l + m) % 2 == 0
    assert np.max(np.abs(r.alm[even] - alm[even])) / np.max(np.abs(alm[even])) > 1e-3


def test_midpoint_converges_as_sqrt_n_spline_does_not():
    """b inside a channel (here 0.3 of the way): the midpoint sum loses that channel's
    ∝ √Δu share of the 1/√(b − u) edge, so its error falls only as N^(−1/2); the
    latitude-space spline of the cumulative keeps it and is exact to ~1e-7 already."""
    planet = Planet()
    b = planet.doppler_span
    times = TimeGrid.rotations(planet.period, 16)
    alm = np.zeros(n_coeffs(2), complex)
    alm[0], alm[lm_index(2, 0)] = 1.0, 0.5
    errs, spl, ns = [], [], [100, 400, 1600]
    for k in ns:
        h = b / (k + 0.3)
        freqs = FrequencyGrid(0.0, h, k + 2)  # u > 0 half only
        d = eq12_spectrogram(alm, 2, planet, 1.0, times, freqs)
        model = DeltaModel(beam_width=math.pi / 2)
        r = invert_analytic(d, times, freqs, planet, model, 2, quadrature="midpoint")
        errs.append(abs(r.alm[0] - 1.0))
        spl.append(abs(invert_analytic(d, times, freqs, planet, model, 2).alm[0] - 1.0))
    slope = np.polyfit(np.log(ns), np.log(errs), 1)[0]
    assert -0.6 < slope < -0.4
    assert max(spl) < 1e-7


def test_single_y31_keeps_sign_of_odd_m():
    """Odd m with even l + m: the sgn(Δf)^m factor must be kept or the halves cancel."""
    planet = Planet()
    freqs = FrequencyGrid.symmetric(2e-6, 300)
    times = TimeGrid.rotations(planet.period, 48)
    alm = np.zeros(n_coeffs(3), complex)
    alm[lm_index(3, 1)], alm[lm_index(3, -1)] = 0.3 - 0.7j, -(0.3 + 0.7j)
    d = eq12_spectrogram(alm, 3, planet, 0.05, times, freqs)
    r = invert_analytic(d, times, freqs, planet, DeltaModel(beam_width=math.asin(0.05)), 3)
    assert abs(r.alm[lm_index(3, 1)] - (0.3 - 0.7j)) < 1e-5
    assert np.isnan(r.alm[lm_index(2, 1)]) and not r.constrained[lm_index(2, 1)]


def test_power_spectrum_matches_closed_form(closed_form):
    lmax, planet, freqs, times, alm, d = closed_form
    W = DeltaModel().equivalent_width
    ps = power_spectrum(d, times, freqs, planet, DeltaModel(), lmax)
    # Parseval on the m = 0 row: mean over time of P = P̃_0
    assert np.allclose(np.sqrt(ps[0]), np.abs(d.mean(axis=0) / (W * freqs.step)), rtol=1e-10, atol=1e-300)
    assert ps.shape == (lmax + 1, freqs.n)


def test_noise_sigma_propagation_matches_monte_carlo():
    planet = Planet()
    freqs = FrequencyGrid.symmetric(2e-6, 80)
    times = TimeGrid.rotations(planet.period, 24)
    sig = 0.1
    rng = np.random.default_rng(1)
    draws = [invert_analytic(rng.normal(size=(24, 80)) * sig, times, freqs, planet, DeltaModel(), 4).alm
             for _ in range(300)]
    r = invert_analytic(np.zeros((24, 80)), times, freqs, planet, DeltaModel(), 4, noise_sigma=sig)
    emp = np.sqrt(np.mean(np.abs(np.array(draws)) ** 2, axis=0))
    ok = r.constrained
    assert np.allclose(emp[ok], r.alm_sigma[ok], rtol=0.15)


@pytest.mark.parametrize("kwargs, match", [
    (dict(planet=Planet(tilt=0.3)), "tilt.*regularized"),
    (dict(times=TimeGrid(0.0, Planet().period / 50, 48)), "whole rotations.*regularized"),
    (dict(lmax=30), "lmax"),
    (dict(nan=True), "gaps.*regularized"),
])
def test_bad_input(kwargs, match):
    planet = kwargs.get("planet", Planet())
    times = kwargs.get("times", TimeGrid.rotations(Planet().period, 48))
    freqs = FrequencyGrid.symmetric(2e-6, 100)
    d = np.zeros((times.n, freqs.n))
    if kwargs.get("nan"):
        d[3, 4] = np.nan
    with pytest.raises(ValueError, match=match):
        invert_analytic(d, times, freqs, planet, DeltaModel(), kwargs.get("lmax", 10))


def test_lmax_beyond_channel_resolution():
    planet = Planet()
    with pytest.raises(ValueError, match="lmax.*channels"):
        invert_analytic(np.zeros((96, 20)), TimeGrid.rotations(planet.period, 96),
                        FrequencyGrid.symmetric(2e-6, 20), planet, DeltaModel(), 20)


def test_power_spectrum_rows_m_gt_0_match_closed_form():
    """A single Y_32 (+ its m = −2 partner): |P̃_2(u)|² = |a_32 K_32(u)|² / (W Δu)², other rows 0."""
    planet = Planet()
    freqs = FrequencyGrid.symmetric(2e-6, 120)
    times = TimeGrid.rotations(planet.period, 48)
    W = DeltaModel().equivalent_width
    lmax = 4
    alm = np.zeros(n_coeffs(lmax), complex)
    a = 0.4 + 0.3j
    alm[lm_index(3, 2)], alm[lm_index(3, -2)] = a, np.conj(a)  # (−1)^2 conj: a real map
    d = eq12_spectrogram(alm, lmax, planet, W, times, freqs)
    ps = power_spectrum(d, times, freqs, planet, DeltaModel(), lmax)
    expect = np.abs(a * k_lm_channels(3, 2, planet.doppler_span, freqs, W)) ** 2 / (W * freqs.step) ** 2
    np.testing.assert_allclose(ps[2], expect, rtol=1e-8, atol=1e-12 * expect.max())
    assert np.all(ps[[0, 1, 3, 4]] < 1e-20 * expect.max())


@pytest.mark.parametrize("snr, lo, hi", [(0.01, 0.0, 0.1), (1e3, 0.7, 1.0)])
def test_constrained_flags_follow_measured_snr(snr, lo, hi):
    """Issue 14: every even l + m mode was flagged constrained at any SNR, even 0.01. Now
    a mode is flagged when its measured |â|/σ ≥ MIN_MODE_SNR; the reference is the
    closed-form (paper Eq. 12) spectrogram of random a_lm and the noise σ we add."""
    min_snr = 3.0  # the stated threshold (workers.inversion.analytic.MIN_MODE_SNR)
    lmax = 8
    planet = Planet(azimuth=0.4)
    freqs, times = FrequencyGrid.symmetric(2e-6, 200), TimeGrid.rotations(planet.period, 48)
    alm = random_alm(lmax, seed=5)
    d = eq12_spectrogram(alm, lmax, planet, DeltaModel().equivalent_width, times, freqs)
    sig = np.abs(d).max() / snr
    dn = d + np.random.default_rng(1).normal(size=d.shape) * sig
    r = invert_analytic(dn, times, freqs, planet, DeltaModel(), lmax, noise_sigma=sig)
    l, m = lm_arrays(lmax)
    even = (l + m) % 2 == 0
    assert not np.any(r.constrained & ~even)
    frac = np.count_nonzero(r.constrained) / np.count_nonzero(even)
    assert lo <= frac <= hi, frac
    snr_true = np.abs(alm) / r.alm_sigma  # with the true a_lm: a flagged mode is really measured
    assert np.all(snr_true[r.constrained] > min_snr / 2)
