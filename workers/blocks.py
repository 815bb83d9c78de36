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

from .emission import make_model
from .geometry import Planet
from .grids import FrequencyGrid, TimeGrid
from .spectrogram import Drift, synthesize
from .transmitters import catalog_from_spec


@functools.lru_cache(maxsize=8)
def cached_catalog(spec: str, min_population: int):
    """The catalogue for ``spec`` (immutable; memoised so a worker loads it once)."""
    return catalog_from_spec(spec, min_population)


def _segments(tilt: np.ndarray, azimuth: np.ndarray, max_len: int):
    """Split sample indices into runs of at most ``max_len`` (fixed geometry per run)."""
    n = tilt.size
    if np.ptp(tilt) < 1e-9 and np.ptp(azimuth) < 1e-9:
        return [slice(0, n)]
    return [slice(i, min(n, i + max_len)) for i in range(0, n, max_len)]


def block_signal(p: dict) -> np.ndarray:
    """Noise-free observed-frame spectrogram of one block, shape (n_time_max, n_chan).

    Rows beyond the block's valid samples are NaN. The tones carry the block's Doppler
    factor β(t) (paper Section 2: orbital and observer motion), so each row is in the
    observer's frame on the block's channel lattice starting at ``freq_start``.
    """
    tx = cached_catalog(p["catalog"], p["min_population"])
    model = make_model(p["model"], **p["model_kwargs"])
    n, step = p["n_time"], p["time_step"]
    freqs = FrequencyGrid(p["freq_start"], p["channel_width"], p["n_chan"])
    out = np.full((p["n_time_max"], p["n_chan"]), np.nan)
    t0 = p["t0"]
    centers = t0 + step * (np.arange(n) + 0.5)
    psi, tilt, az, beta = (np.asarray(p[k], float) for k in ("psi", "tilt", "azimuth", "beta"))
    omega = 2 * math.pi / p["period"]
    seg_len = max(1, int(p.get("segment_s", 1800.0) // step))
    for sl in _segments(tilt, az, seg_len):
        idx = np.arange(sl.start, sl.stop)
        mid = idx[idx.size // 2]
        planet = Planet(p["radius"], p["period"], float(tilt[mid]), float(az[mid]))
        phase0 = float(psi[mid] - omega * centers[mid])
        times = TimeGrid(t0 + step * sl.start, step, idx.size)
        drift = Drift(centers[idx], beta[idx]) if np.any(beta[idx]) else None
        out[sl] = synthesize(tx.lat, tx.lon, tx.power, model, planet, times, freqs, phase0=phase0, drift=drift)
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
