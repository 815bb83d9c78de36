"""Maps that stay right as the SNR rises (issue 14), on the GeoNames city map.

Outside reference: the truth a_lm = Σ_i p_i conj(Y_lm(lat_i, lon_i)) straight from
``scipy.special.sph_harm_y`` (not the project's harmonics). The correlation is taken over the
modes the geometry can see: l ≥ 1, not the zonal odd modes (the delta-limit null space at any
tilt), and at tilt 0 only even l + m. Both tests are slow (~1 inversion at internal degree 48
per point); ``benchmarks/bench_high_snr.py`` prints the same figures with in-run baselines.
"""
import math

import numpy as np
import pytest
from scipy.special import sph_harm_y

from workers.emission import HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.inversion import invert_regularized, response_kernel
from workers.noise import add_noise, brightest_pixel_sigma
from workers.spectrogram import synthesize_catalog
from workers.transmitters import cities

pytestmark = pytest.mark.slow

FREQS = FrequencyGrid.symmetric(2e-6, 600)
#: allowed fall of the correlation between successive SNRs (one noise realisation per SNR)
SLACK = 0.005


def _lm(lmax):
    l = np.concatenate([[ll] * (2 * ll + 1) for ll in range(lmax + 1)])
    return l, np.concatenate([np.arange(-ll, ll + 1) for ll in range(lmax + 1)])


def _truth(tx, lmax):
    l, m = _lm(lmax)
    return np.array([np.sum(tx.power * np.conj(sph_harm_y(ll, mm, np.pi / 2 - tx.lat, tx.lon)))
                     for ll, mm in zip(l, m)])


def _corr(a, t, tilt, lmax):
    l, m = _lm(lmax)
    sel = (l >= 1) & (m >= 0) & ~((m == 0) & (l % 2 == 1)) & (((l + m) % 2 == 0) | (tilt != 0))
    w = np.where(m == 0, 1.0, 2.0)[sel]  # the −m half of a real map counted through m > 0
    a, t = a[sel], t[sel]
    return float(np.sum(w * (a * np.conj(t)).real) / np.sqrt(np.sum(w * abs(a) ** 2) * np.sum(w * abs(t) ** 2)))


def _setup(tilt):
    tx, model = cities(), HorizonBeam()
    planet = Planet(tilt=math.radians(tilt))
    times = TimeGrid.rotations(planet.period, 1200)
    clean = synthesize_catalog(tx, model, planet, times, FREQS)
    return tx, model, planet, times, clean, response_kernel(48, planet, model, FREQS)


@pytest.mark.parametrize("tilt", [0, 20, 30])
def test_truth_correlation_never_falls_as_snr_rises(tilt):
    """SNR 5 → 20 → 50 → 200 → noise-free, lmax 10 and 20. Before (internal degree fixed at
    ⌈2.4·lmax⌉ = 24): tilt 30°, lmax 10 gave 0.982 → 0.970 → 0.966 from SNR 50. After
    (degree by evidence, 48): 0.987 → 0.988 → 0.989; tilt 30°, lmax 20, SNR 200: 0.972."""
    tx, model, planet, times, clean, K = _setup(tilt)
    for lmax in (10, 20):
        T, c = _truth(tx, lmax), []
        for snr in (5, 20, 50, 200, None):
            sig = brightest_pixel_sigma(clean, snr) if snr else None
            d = add_noise(clean, sig, 11) if snr else clean
            r = invert_regularized(d, times, FREQS, planet, model, lmax, noise_sigma=sig, kernel=K)
            c.append(_corr(r.alm, T, tilt, lmax))
        assert all(b >= a - SLACK for a, b in zip(c, c[1:])), (tilt, lmax, np.round(c, 4))
        assert c[-1] > 0.95, (tilt, lmax, c)
        if tilt == 30 and lmax == 20:
            assert c[3] >= 0.85, c


@pytest.mark.parametrize("tilt, lmax", [
    (0, 10), (0, 20),
    pytest.param(30, 10, marks=pytest.mark.xfail(strict=True, reason=(
        "issue 14: conservative at lmax 10, tilt 30: 81% within 1 sigma (95.9-96.6% within 2); the band "
        "11 <= l <= 48 integrated out under the prior's single slope widens sigma (78.7% with sigma known)"))),
    (30, 20)])
def test_constrained_components_cover_at_snr_50(tilt, lmax):
    """60–78% of the constrained real components within 1σ of the truth and ≥ 90% within 2σ,
    SNR 50, 4 seeds (bench_high_snr: the same figures): tilt 0: 71.6% / 97.0% (lmax 10),
    72.8% / 96.9% (20); tilt 30°: 81.2% / 96.6% (10; 68.1% / 88.4% at the old fixed degree 24),
    74.4% / 92.5% (20)."""
    tx, model, planet, times, clean, K = _setup(tilt)
    T = _truth(tx, lmax)
    _, m = _lm(lmax)
    sig = brightest_pixel_sigma(clean, 50)
    z = []
    for seed in range(4):
        r = invert_regularized(add_noise(clean, sig, seed), times, FREQS, planet, model, lmax, noise_sigma=sig,
                               kernel=K)
        c = r.constrained & (m >= 0)
        s = np.where(m == 0, r.alm_sigma, r.alm_sigma / np.sqrt(2))  # σ of one real component
        z += [((r.alm - T).real / s)[c], ((r.alm - T).imag / s)[c & (m > 0)]]
    z = np.abs(np.concatenate(z))
    assert z.size > 100
    assert 0.60 <= np.mean(z < 1) <= 0.78 and np.mean(z < 2) >= 0.90, (np.mean(z < 1), np.mean(z < 2), z.size)
