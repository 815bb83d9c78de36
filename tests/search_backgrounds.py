"""Breakthrough Listen-like test backgrounds for ``technomap search``, written by setigen (issue 29).

setigen (Brzycki et al. 2022, AJ 163, 222; the dev extra) builds the frames and writes the FBH5
files through blimpy, so the files are what the BL tools read, not what our own writer makes.
A background is chi-squared radiometer noise (setigen's ``chi2`` noise, 2·Δν·Δt degrees of
freedom per sample) under a bandpass (a smooth ripple plus a roll-off towards both band
edges, multiplying the noise), and, with ``rfi=True``:

* stationary tones (constant frequency, all spectra, a few at 20-200 × the noise),
* drifting tones (straight drifts of ±0.05-0.5 Hz/s),
* broadband bursts (Gaussian in time, 1-3 spectra wide, across the whole band).

The test geometry (:data:`GEOMETRY`) is a small fast rotator so a 128-spectrum file holds
four rotations: the statistic needs spectra half a period apart, not a particular planet.
"""
from __future__ import annotations

import math

import numpy as np

#: channels, spectra, channel width [Hz], time step [s], first channel [Hz]
SHAPE = dict(fchans=2048, tchans=128, df=2.0, dt=10.0, fch1=1.42e9)
#: a fast rotator whose Doppler span covers ±600 channels; period 640 s (half-period 32 steps)
PERIOD_S = 640.0
SPAN_HZ = 600 * SHAPE["df"]


def radius_m(f0_hz: float) -> float:
    """Radius giving the span ±SPAN_HZ at f0 for PERIOD_S (B/f0 = RΩ/c, paper Sec. 2)."""
    return SPAN_HZ / f0_hz * 299_792_458.0 * PERIOD_S / (2 * math.pi)


def frame(seed: int, *, rfi=True, shape=None):
    """(setigen Frame holding the background (module notes), its bandpass in frame channel order);
    deterministic for ``seed``."""
    import astropy.units as u
    import setigen as stg

    s = dict(SHAPE, **(shape or {}))
    fr = stg.Frame(fchans=s["fchans"], tchans=s["tchans"], df=s["df"] * u.Hz, dt=s["dt"] * u.s,
                   fch1=s["fch1"] * u.Hz, ascending=False, seed=seed)
    rng = np.random.default_rng(seed + 7919)
    fr.add_noise(x_mean=10.0, noise_type="chi2")
    x = np.linspace(-1, 1, s["fchans"])
    bandpass = (1 + 0.2 * np.sin(2 * np.pi * 3 * x + rng.uniform(0, 2 * np.pi))) / (1 + (x / 0.95) ** 20)
    fr.data *= bandpass[None, :]
    kinds = {"stationary", "drifting", "bursts"} if rfi is True else set(rfi or ())
    n = s["fchans"]
    for _ in range(4 if "stationary" in kinds else 0):  # stationary tones
        f = fr.get_frequency(int(rng.integers(50, n - 50)))
        fr.add_signal(stg.constant_path(f_start=f, drift_rate=0 * u.Hz / u.s),
                      stg.constant_t_profile(level=fr.get_intensity(snr=float(rng.uniform(20, 200)))),
                      stg.gaussian_f_profile(width=2 * s["df"] * u.Hz), stg.constant_bp_profile(level=1))
    for _ in range(4 if "drifting" in kinds else 0):  # drifting tones
        f = fr.get_frequency(int(rng.integers(50, n - 50)))
        rate = float(rng.choice([-1, 1]) * rng.uniform(0.05, 0.5))
        fr.add_signal(stg.constant_path(f_start=f, drift_rate=rate * u.Hz / u.s),
                      stg.constant_t_profile(level=fr.get_intensity(snr=float(rng.uniform(20, 100)))),
                      stg.gaussian_f_profile(width=2 * s["df"] * u.Hz), stg.constant_bp_profile(level=1))
    t = np.arange(s["tchans"])
    for _ in range(3 if "bursts" in kinds else 0):  # broadband bursts across the band
        t0, w = rng.uniform(0, s["tchans"]), rng.uniform(0.5, 1.5)
        amp = fr.noise_std * rng.uniform(3, 10)
        fr.data += (amp * np.exp(-0.5 * ((t - t0) / w) ** 2))[:, None] * bandpass[None, :]
    return fr, bandpass


def write(path, seed: int, *, rfi: bool = True, shape=None, inject=None) -> str:
    """Write the background (plus ``inject``, an SNR-unit spectrogram in *frequency-ascending* order,
    times the local noise σ) as FBH5 through setigen/blimpy; returns the path."""
    fr, bandpass = frame(seed, rfi=rfi, shape=shape)
    if inject is not None:  # the frame is descending (foff < 0); σ of a channel is noise_std · bandpass
        fr.data += np.asarray(inject)[:, ::-1] * (fr.noise_std * bandpass)[None, :]
    fr.save_h5(str(path))
    return str(path)
