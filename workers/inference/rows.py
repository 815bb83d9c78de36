"""Inputs of the host-planet inference: Doppler-corrected rest-frame rows, and BLAS scoping.

:class:`RestFrameRows` holds the dynamic spectrum P(t, Δf) of paper Sec. 3 (Eq. 9) as
time-bin rows in the planet's rest frame, the offset fractional (u = Δf/f0), with absolute
times, per-row noise σ and — for an observer on the Moon — the axis and the rotation-phase
terms known per row from the planner. :func:`blas_threads` scopes BLAS to one thread for the
evidence scans. Both are pure: stores are read in :mod:`mission.infer`.

Units: SI and radians (times [s], offsets fractional).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..grids import FrequencyGrid


@dataclass(frozen=True)
class RestFrameRows:
    """Doppler-corrected spectrogram rows in the planet's rest frame, with absolute times.

    Attributes
    ----------
    power : ndarray, shape (n, freqs.n)
        Time-bin averages of channel-integrated power (README "Power"), finite.
    time : ndarray, shape (n,)
        Bin centres [s] since the phase origin (any order; gaps allowed).
    step : float
        Time-bin width Δt [s] (all rows).
    freqs : FrequencyGrid
        Rest-frame channels (fractional offset u).
    noise_sigma : ndarray, shape (n,), or None
        Per-row noise σ [power units]; None: unknown (the evidence estimates one scale).
    known_phase : ndarray, shape (n,), or None
        Rotation-phase terms known from the observer geometry beyond Ω t [rad]
        (ψ_planner − Ω_planner t, the Moon's motion); None: 0 (an unknown, fixed axis).
    azimuth, tilt : ndarray, shape (n,), or None
        Known axis azimuth φ and polar angle θ per row [rad] (Earth seen from the Moon: the
        planner's geometry); None: an unknown, fixed axis, whose |sub-observer latitude| is
        inferred (as θ at φ = 0).
    frame_ratio : ndarray, shape (n,), or None
        ε = ω_f/Ω per row (a known axis only): the observer frame's rotation rate about its z
        axis over the spin rate (Earth seen from the Moon: the Moon's orbital rate over the
        planner's sidereal Ω, ≈ 0.036), which the Doppler carries as the range rate
        (:func:`workers.geometry.track`); None or 0: a fixed frame. Taken at the planner's Ω:
        a trial period differs by ≲ 1e-3, which moves the frame term by < 4e-5 of the Doppler.
    """

    power: np.ndarray
    time: np.ndarray
    step: float
    freqs: FrequencyGrid
    noise_sigma: np.ndarray | None = None
    known_phase: np.ndarray | None = None
    azimuth: np.ndarray | None = None
    tilt: np.ndarray | None = None
    frame_ratio: np.ndarray | None = None

    def __post_init__(self):
        p = np.asarray(self.power, float)
        n = p.shape[0] if p.ndim == 2 else -1
        if p.ndim != 2 or p.shape[1] != self.freqs.n:
            raise ValueError(f"power: expected shape (rows, {self.freqs.n}), got {p.shape}")
        if n < 2:
            raise ValueError(f"power: needs at least 2 rows, got {n}")
        if not np.all(np.isfinite(p)):
            raise ValueError("power: contains NaN or infinite values (drop gap rows first)")
        if (self.azimuth is None) != (self.tilt is None):
            raise ValueError("azimuth, tilt: give both (a known axis per row) or neither (an unknown axis)")
        if self.frame_ratio is not None and self.azimuth is None:
            raise ValueError("frame_ratio: needs the axis per row (azimuth, tilt)")
        for name in ("time", "noise_sigma", "known_phase", "azimuth", "tilt", "frame_ratio"):
            v = getattr(self, name)
            if v is not None and np.shape(v) != (n,):
                raise ValueError(f"{name}: expected shape ({n},), got {np.shape(v)}")
        if not (np.isfinite(self.step) and self.step > 0):
            raise ValueError(f"step: must be a positive time-bin width in s, got {self.step!r}")
        if self.noise_sigma is not None and not np.all(np.asarray(self.noise_sigma) > 0):
            raise ValueError("noise_sigma: must be > 0 for every row (or None when unknown)")

    @property
    def n(self) -> int:
        return int(np.shape(self.power)[0])

    @property
    def span(self) -> float:
        """Time covered, first bin start to last bin end [s]."""
        t = np.asarray(self.time, float)
        return float(t.max() - t.min() + self.step)

    @property
    def axis_known(self) -> bool:
        return self.azimuth is not None

    @property
    def weights(self) -> np.ndarray:
        """Row weights 1/σ² (ones when σ is unknown), shape (n,)."""
        if self.noise_sigma is None:
            return np.ones(self.n)
        return 1.0 / np.asarray(self.noise_sigma, float) ** 2


# ----------------------------------------------------------------------------- BLAS threads

def blas_threads(n: int = 1):
    """Scope BLAS (numpy's and scipy's OpenBLAS) to ``n`` threads, restoring them afterwards.

    The evidence scans are thousands of products of ~100 × 300 matrices; on a loaded machine
    BLAS threads only contend (measured: 0.3 ms single-threaded vs 8 ms with 2 threads for a
    300 × 121 Gram matrix on 2 shared cores). A context manager from ``threadpoolctl``.
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=int(n), user_api="blas")
