"""The paper's simulations: synthesize the spectrograms, add noise and run the inversions (pure).

:func:`compute_products` builds everything the figures and the scores need, in memory:
the noise-free spectrograms of Fig. 3 (axis ⟂ line of sight) and Fig. 4 right (axis tilted),
their noisy copies at brightest-pixel SNR (paper Sec. 4; Fig. 6, Fig. 8b), the power spectra
|P̃(mΩ, u)|² (Figs. 5, 6 right), the catalogue truth a_lm and the reconstructions: the
paper's analytic recipe (Eqs. 13–16, Fig. 7) and the regularized solver (Figs. 8a, 8b,
beyond the paper). No file is touched.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .config import PaperConfig

__all__ = ["Products", "compute_products"]


@dataclass
class Products:
    """Everything the figures and the accuracy table need (arrays in memory).

    Attributes
    ----------
    planet, planet_tilt : Planet
        Axis ⟂ line of sight, and tilted by ``config.tilt_deg`` toward the observer.
    model : HorizonBeam
    times, freqs : TimeGrid, FrequencyGrid
    tx : Transmitters
        The city catalogue.
    signal, signal_tilt : ndarray (n_t, n_chan)
        Noise-free spectrograms (Fig. 3, Fig. 4 right) [population].
    noisy, noisy_tilt : ndarray
        Signal plus Gaussian noise of σ = brightest pixel / SNR (Fig. 6; Fig. 8b).
    sigma, sigma_tilt : float
        Those σ [population].
    spectrum, spectrum_noisy : ndarray (mmax+1, n_chan)
        |P̃(mΩ, u)|² of ``signal`` and ``noisy`` (Figs. 5, 6 right).
    truth : ndarray, complex
        Catalogue a_lm up to lmax (:func:`workers.inversion.truth_alm`).
    results : dict of InversionResult
        ``analytic_noisy`` (Fig. 7), ``analytic_clean``, ``regularized_noisy`` (Fig. 8a),
        ``regularized_tilt_noisy`` (Fig. 8b), ``regularized_tilt_clean``.
    timings : dict
        Seconds per step.
    """

    planet: object
    planet_tilt: object
    model: object
    times: object
    freqs: object
    tx: object
    signal: np.ndarray
    signal_tilt: np.ndarray
    noisy: np.ndarray
    noisy_tilt: np.ndarray
    sigma: float
    sigma_tilt: float
    spectrum: np.ndarray
    spectrum_noisy: np.ndarray
    truth: np.ndarray
    results: dict
    timings: dict = field(default_factory=dict)


def compute_products(config: PaperConfig, tx=None, on_phase=None) -> Products:
    """Synthesize, add noise and invert (pure: no files; paper Secs. 2–4 and beyond).

    Parameters
    ----------
    config : PaperConfig
    tx : Transmitters, optional
        Catalogue (default: :func:`workers.transmitters.cities` at ``config.min_population``).
    on_phase : callable, optional
        Called with "invert" when the inversions start (after synthesis and noise).

    Returns
    -------
    Products

    Notes
    -----
    Noise: σ = max(signal)/SNR (:func:`workers.noise.brightest_pixel_sigma`, paper Sec. 4),
    Gaussian, seeded by two children of ``SeedSequence(config.seed)`` (tilt 0, tilted).
    The analytic recipe is run as the paper does (θ = 0, whole rotation, l + m even); the
    regularized solver gets the true σ. The tilted inversion is regularized only (the
    analytic recipe needs θ = 0).
    """
    from workers.emission import HorizonBeam
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.inversion import invert_analytic, invert_regularized, power_spectrum, truth_alm
    from workers.noise import add_noise, brightest_pixel_sigma
    from workers.spectrogram import synthesize_catalog
    from workers.transmitters import cities

    timings = {}
    clock = time.perf_counter()

    def lap(name):
        nonlocal clock
        now = time.perf_counter()
        timings[name] = now - clock
        clock = now

    if tx is None:
        tx = cities(config.min_population)
    lap("catalogue")
    planet = Planet()
    planet_tilt = Planet(tilt=math.radians(config.tilt_deg))
    model = HorizonBeam(beam_width=math.radians(config.beam_width_deg))
    times = TimeGrid.rotations(planet.period, config.n_times)
    freqs = FrequencyGrid.symmetric(config.half_span, config.n_channels)
    signal = synthesize_catalog(tx, model, planet, times, freqs)
    signal_tilt = synthesize_catalog(tx, model, planet_tilt, times, freqs)
    lap("synthesis")
    seeds = np.random.SeedSequence(config.seed).spawn(2)
    sigma = brightest_pixel_sigma(signal, config.snr)
    sigma_tilt = brightest_pixel_sigma(signal_tilt, config.snr)
    noisy = add_noise(signal, sigma, seeds[0])
    noisy_tilt = add_noise(signal_tilt, sigma_tilt, seeds[1])
    mmax = min(config.mmax_spectrum, (config.n_times - 1) // 2)
    spectrum = power_spectrum(signal, times, freqs, planet, model, mmax)
    spectrum_noisy = power_spectrum(noisy, times, freqs, planet, model, mmax)
    lap("noise_and_spectra")
    if on_phase is not None:
        on_phase("invert")
    lmax = config.lmax
    truth = truth_alm(tx, lmax)
    results = {
        "analytic_noisy": invert_analytic(noisy, times, freqs, planet, model, lmax, noise_sigma=sigma),
        "analytic_clean": invert_analytic(signal, times, freqs, planet, model, lmax),
    }
    lap("inversion_analytic")
    results["regularized_noisy"] = invert_regularized(noisy, times, freqs, planet, model, lmax,
                                                      noise_sigma=sigma)
    lap("inversion_regularized")
    results["regularized_tilt_noisy"] = invert_regularized(noisy_tilt, times, freqs, planet_tilt, model,
                                                           lmax, noise_sigma=sigma_tilt)
    results["regularized_tilt_clean"] = invert_regularized(signal_tilt, times, freqs, planet_tilt, model,
                                                           lmax)
    lap("inversion_tilted")
    return Products(planet, planet_tilt, model, times, freqs, tx, signal, signal_tilt, noisy, noisy_tilt,
                    float(sigma), float(sigma_tilt), spectrum, spectrum_noisy, truth, results, timings)
