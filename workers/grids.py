"""Uniform time and frequency grids of a spectrogram (bin edges, centres, validation)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TimeGrid:
    """``n`` contiguous time bins of width ``step`` [s] starting at ``start`` [s].

    Times are seconds since the phase origin (prime meridian facing the observer).
    Bin k covers [start + k·step, start + (k+1)·step); its coordinate is the bin centre.
    """

    start: float
    step: float
    n: int

    def __post_init__(self):
        if not (isinstance(self.n, (int, np.integer)) and self.n >= 1):
            raise ValueError(f"times: must be an integer >= 1, got {self.n!r}")
        if not (np.isfinite(self.step) and self.step > 0):
            raise ValueError(f"time_step: must be a positive duration in s, got {self.step!r}")
        if not np.isfinite(self.start):
            raise ValueError(f"time_start: must be finite, got {self.start!r}")

    @classmethod
    def rotations(cls, period: float, n: int, rotations: float = 1.0, start: float = 0.0):
        """``n`` bins spanning ``rotations`` rotation periods from ``start``."""
        return cls(start, rotations * period / n, int(n))

    @property
    def end(self) -> float:
        return self.start + self.n * self.step

    @property
    def edges(self) -> np.ndarray:
        return self.start + self.step * np.arange(self.n + 1)

    @property
    def centers(self) -> np.ndarray:
        return self.start + self.step * (np.arange(self.n) + 0.5)


@dataclass(frozen=True)
class FrequencyGrid:
    """``n`` contiguous channels of width ``step`` (fractional offset Δf/f0) from edge ``start``."""

    start: float
    step: float
    n: int

    def __post_init__(self):
        if not (isinstance(self.n, (int, np.integer)) and self.n >= 2):
            raise ValueError(f"channels: must be an integer >= 2, got {self.n!r}")
        if not (np.isfinite(self.step) and self.step > 0):
            raise ValueError(f"channel_width: must be > 0, got {self.step!r}")
        if not np.isfinite(self.start):
            raise ValueError(f"frequency_start: must be finite, got {self.start!r}")

    @classmethod
    def symmetric(cls, half_span: float, n: int):
        """``n`` channels covering [−half_span, +half_span] (the paper: ±2e-6, 600 channels)."""
        if not (np.isfinite(half_span) and half_span > 0):
            raise ValueError(f"frequency_span: must be > 0, got {half_span!r}")
        return cls(-half_span, 2.0 * half_span / n, int(n))

    @property
    def edges(self) -> np.ndarray:
        return self.start + self.step * np.arange(self.n + 1)

    @property
    def centers(self) -> np.ndarray:
        return self.start + self.step * (np.arange(self.n) + 0.5)

    @property
    def end(self) -> float:
        return self.start + self.n * self.step
