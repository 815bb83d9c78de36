"""What the paper run simulates: :class:`PaperConfig`, the paper's parameters and the reduced test run.

The defaults are the paper's (Secs. 2 and 4, Figs. 1–7): 1200 × 600 pixels over ±2e-6 and
one sidereal rotation, horizon beam γ = 2.9°, brightest-pixel SNR 5, lmax 20, axis tilt 30°
for Figs. 4 and 8b. :meth:`PaperConfig.quick_run` is the ``--quick`` run (240 × 120 pixels,
lmax 8) that tests use; the quoted numbers (:mod:`mission.paper.numbers`) do not depend on it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PaperConfig"]


@dataclass(frozen=True)
class PaperConfig:
    """What to simulate. Defaults are the paper's; :meth:`quick` is the reduced test run.

    Attributes
    ----------
    n_times, n_channels : int
        Spectrogram pixels of the simulated figures (paper: 1200 × 600 over one rotation).
    half_span : float
        Band half-width as a fractional offset (paper: 2e-6).
    lmax : int
        Largest degree of the reconstructions (paper Fig. 7: 20).
    snr : float
        Brightest-pixel SNR of the noisy data (paper Sec. 4: 5).
    seed : int
        Noise seed (the two noise realisations are spawned from it).
    tilt_deg : float
        Axis tilt toward the observer for Figs. 4 and 8b [deg] (paper: 30).
    beam_width_deg, schematic_beam_deg : float
        Vertical beam γ of the simulations (2.9°) and of the schematic globes (20°).
    central_meridians : tuple of float
        Fig. 2 panels [deg east] (0°, 30° W, 60° W).
    min_population : int
        City threshold (paper Fig. 1: 100,000).
    mmax_spectrum : int
        Largest harmonic drawn in the power-spectrum figures.
    map_grid : (int, int)
        n_lat × n_lon of the map figures and map correlations.
    quick : bool
        Marks the reduced run in the report.
    """

    n_times: int = 1200
    n_channels: int = 600
    half_span: float = 2e-6
    lmax: int = 20
    snr: float = 5.0
    seed: int = 0
    tilt_deg: float = 30.0
    beam_width_deg: float = 2.9
    schematic_beam_deg: float = 20.0
    central_meridians: tuple = (0.0, -30.0, -60.0)
    min_population: int = 100_000
    mmax_spectrum: int = 100
    map_grid: tuple = (181, 360)
    quick: bool = False

    @classmethod
    def quick_run(cls, **kw) -> "PaperConfig":
        """The reduced run: 240 × 120 pixels, lmax 8, coarse map grid."""
        base = dict(n_times=240, n_channels=120, lmax=8, mmax_spectrum=40, map_grid=(61, 120), quick=True)
        base.update(kw)
        return cls(**base)

    def __post_init__(self):
        if not (isinstance(self.n_times, int) and self.n_times >= 16):
            raise ValueError(f"n_times: must be an integer >= 16, got {self.n_times!r}")
        if not (isinstance(self.n_channels, int) and self.n_channels >= 16):
            raise ValueError(f"n_channels: must be an integer >= 16, got {self.n_channels!r}")
        if not (isinstance(self.lmax, int) and 1 <= self.lmax < self.n_times // 2):
            raise ValueError(f"lmax: must be an integer in [1, {self.n_times // 2 - 1}], got {self.lmax!r}")
        if not (np.isfinite(self.snr) and self.snr > 0):
            raise ValueError(f"snr: must be > 0, got {self.snr!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        if not (0.0 < self.tilt_deg < 90.0):
            raise ValueError(f"tilt_deg: the tilted case needs 0 < tilt < 90 deg, got {self.tilt_deg!r}")
