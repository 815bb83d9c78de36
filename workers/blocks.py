"""One campaign block, computed inside a Dask task from a small parameter payload.

The payload (:func:`block_payload` in ``mission.campaign.blocks``) holds plain numbers and short
arrays only; the transmitter catalogue is rebuilt inside the task (memoised per process),
so no large array travels through the task graph. The result is deterministic for a given
(campaign seed, block index): noise comes from ``SeedSequence([seed, block])``, so a task
retried on another worker produces identical bytes.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from .emission import at_distance, make_model
from .geometry import Planet, geometry_segments
from .grids import FrequencyGrid, TimeGrid
from .spectrogram import Drift, synthesize
from .transmitters import catalog_from_spec


@functools.lru_cache(maxsize=8)
def cached_catalog(spec: str, min_population: int):
    """The catalogue for ``spec`` (immutable; memoised so a worker loads it once)."""
    return catalog_from_spec(spec, min_population)


def block_geometry(p: dict, centers: np.ndarray) -> list:
    """The block's fixed-geometry runs: (slice, Planet, ρ = R/D) each (:func:`workers.geometry.geometry_segments`).

    ``p`` holds per-sample ``psi``, ``tilt``, ``azimuth`` [rad] and, optionally,
    ``distance`` [m] (the observer's distance from the planet's centre; absent or inf: far)
    and ``frame_rate`` [rad/s] (the observer frame's rotation rate, ω_f; absent: 0), held at
    its mean over each run (Earth from the Moon: one run per sample).
    Within a run the geometry is held at the middle of its range, so every surface point is
    within 2e-4 rad of its true direction (beam entries within 2.7 s for Earth); Earth seen
    from the Moon gets one run per sample.
    """
    psi, tilt, az = (np.asarray(p[k], float) for k in ("psi", "tilt", "azimuth"))
    omega = 2 * math.pi / p["period"]
    dist = np.asarray(p.get("distance", np.full(psi.size, np.inf)), float)
    rho = np.where(np.isfinite(dist), p["radius"] / dist, 0.0)
    offset = np.unwrap(psi - omega * centers)
    frame = np.asarray(p.get("frame_rate", np.zeros(psi.size)), float)
    return [(sl, Planet(p["radius"], p["period"], th, ph, float(np.mean(frame[sl]))), off, r)
            for sl, (th, ph, off, r) in geometry_segments(tilt, az, offset, rho)]


def block_signal(p: dict) -> np.ndarray:
    """Noise-free observed-frame spectrogram of one block, shape (n_time_max, n_chan).

    Rows beyond the block's valid samples are NaN. The tones carry the block's Doppler
    factor β(t) (paper Section 2: orbital and observer motion), so each row is in the
    observer's frame on the block's channel lattice starting at ``freq_start``, at the β of
    its bin centre: the drift within a bin is removed before binning, as a pipeline does
    with native-resolution data (:class:`workers.spectrogram.Drift`, ``per_bin``).
    """
    tx = cached_catalog(p["catalog"], p["min_population"])
    model = make_model(p["model"], **p["model_kwargs"])
    n, step = p["n_time"], p["time_step"]
    freqs = FrequencyGrid(p["freq_start"], p["channel_width"], p["n_chan"])
    out = np.full((p["n_time_max"], p["n_chan"]), np.nan)
    t0 = p["t0"]
    centers = t0 + step * (np.arange(n) + 0.5)
    beta = np.asarray(p["beta"], float)
    for sl, planet, phase0, rho in block_geometry(p, centers):
        times = TimeGrid(t0 + step * sl.start, step, sl.stop - sl.start)
        drift = Drift(centers[sl], beta[sl], per_bin=True) if np.any(beta[sl]) else None
        out[sl] = synthesize(tx.lat, tx.lon, tx.power, at_distance(model, rho), planet, times, freqs, phase0=phase0,
                             drift=drift)
    if "spread" in p:  # a moon bounce: every line convolved with the lunar Doppler-spread profile (per row)
        from .moon_bounce import apply_spread

        out[:n] = apply_spread(out[:n], p["spread"], p["channel_width"])
    return out


def block_noise(shape, sigma: float, seed: int, block: int, kind: str = "gaussian", dof=None) -> np.ndarray:
    """Radiometer noise of one block from ``SeedSequence([seed, block])`` (deterministic)."""
    from .noise import add_noise

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(block)]))
    return add_noise(np.zeros(shape), sigma, rng, kind=kind, dof=dof if kind == "chi2" else None)


def compute_block(p: dict) -> np.ndarray:
    """Observed (noisy) spectrogram of one block as float32, NaN-padded to ``n_time_max``."""
    sig = block_signal(p)
    n = p["n_time"]
    if p.get("noise_sigma", 0.0) > 0:
        sig[:n] += block_noise((n, p["n_chan"]), p["noise_sigma"], p["seed"], p["block"],
                               p.get("noise_kind", "gaussian"), p.get("noise_dof"))
    return sig.astype(np.float32)
