"""Uniform time and frequency grids of a spectrogram (bin edges, centres, validation)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class _UniformGrid:
    """``n`` contiguous bins of width ``step`` whose first lower edge is ``start``."""

    start: float
    step: float
    n: int

    #: (name of the count, its minimum, name of the step, name of the start) for messages
    _names = ("n", 1, "step", "start")

    def __post_init__(self):
        count, n_min, step, start = self._names
        if not (isinstance(self.n, (int, np.integer)) and self.n >= n_min):
            raise ValueError(f"{count}: must be an integer >= {n_min}, got {self.n!r}")
        if not (np.isfinite(self.step) and self.step > 0):
            raise ValueError(f"{step}: must be > 0, got {self.step!r}")
        if not np.isfinite(self.start):
            raise ValueError(f"{start}: must be finite, got {self.start!r}")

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
class TimeGrid(_UniformGrid):
    """``n`` contiguous time bins of width ``step`` [s] starting at ``start`` [s].

    Times are seconds since the phase origin (prime meridian facing the observer).
    Bin k covers [start + k·step, start + (k+1)·step); its coordinate is the bin centre.
    """

    _names = ("times", 1, "time_step (s)", "time_start")

    @classmethod
    def rotations(cls, period: float, n: int, rotations: float = 1.0, start: float = 0.0):
        """``n`` bins spanning ``rotations`` rotation periods from ``start``."""
        return cls(start, rotations * period / n, int(n))


@dataclass(frozen=True)
class FrequencyGrid(_UniformGrid):
    """``n`` contiguous channels of width ``step`` (fractional offset Δf/f0) from edge ``start``."""

    _names = ("channels", 2, "channel_width", "frequency_start")

    @classmethod
    def symmetric(cls, half_span: float, n: int):
        """``n`` channels covering [−half_span, +half_span] (the paper: ±2e-6, 600 channels)."""
        if not (np.isfinite(half_span) and half_span > 0):
            raise ValueError(f"frequency_span: must be > 0, got {half_span!r}")
        return cls(-half_span, 2.0 * half_span / n, int(n))

    def channels_inside(self, half_width: float) -> int:
        """Channels whose centre lies inside (−half_width, half_width): those that resolve a Doppler
        profile of that half-width (B/f0 = RΩ/c, paper Sec. 2; or an observed emission edge)."""
        return int(np.sum(np.abs(self.centers) < half_width))

    def check_resolves(self, half_width: float, lmax: int, what: str = "(-B, B)") -> None:
        """One-line ValueError unless the channels inside ``what`` = (−half_width, half_width)
        resolve harmonic degree ``lmax`` (l_max + 1 channels: the kernels of degree l change
        sign l times across the span, paper Eq. 12). The shared refusal of a channel as wide as
        the Doppler span (``technomap invert`` at the recorded B, ``technomap infer`` at the
        observed edge)."""
        n_in = self.channels_inside(half_width)
        if n_in < lmax + 1:
            raise ValueError(f"lmax: {n_in} channels inside {what} resolve lmax <= {max(n_in - 1, 0)}, "
                             f"got lmax={lmax}")
