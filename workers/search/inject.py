"""The simulator's population spectrogram in units of an observation's radiometer noise (issue 29).

Injection–recovery needs the population's dynamic spectrum expressed the way a file holds it:
per-pixel SNR, the pixel value over the radiometer noise of that pixel. With transmitters of
equal EIRP E (each source power p = 1, one power unit = E watts),

    SNR[k, j] = P[k, j] / σ_pixel,   σ_pixel = SEFD √(Δν/(n_pol Δt)) · 4π d² / E

(:func:`workers.linkbudget.pixel_noise_sigma`, paper Eq. 17), with P the bin-integrated
spectrogram of :func:`workers.spectrogram.synthesize` (paper Eq. 5). The SNR is linear in E, so
one synthesis serves a whole EIRP ladder.

Population model (stated in the search output): ``n`` transmitters uniform on the sphere
(sin latitude and longitude uniform), equal EIRP, the horizon beam of width γ, a planet of
radius R and period P seen equator-on (tilt 0), monochromatic tones at the Doppler centre
(the rest frequency, in the frame of the file), the rotation phase at the first spectrum
uniform in [0, 2π).
"""
from __future__ import annotations

import numpy as np

from ..emission import HorizonBeam
from ..geometry import Planet
from ..grids import FrequencyGrid, TimeGrid
from ..linkbudget import pixel_noise_sigma
from ..spectrogram import synthesize


def random_population(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """(lat, lon) [rad] of ``n`` transmitters uniform on the sphere."""
    return np.arcsin(rng.uniform(-1.0, 1.0, int(n))), rng.uniform(0.0, 2 * np.pi, int(n))


def population_snr(lat, lon, planet: Planet, times: TimeGrid, freqs: FrequencyGrid, *, eirp_w: float,
                   distance_m: float, sefd_jy: float, dnu_hz: float, dt_s: float, n_pol: int = 2,
                   beam_width: float = np.radians(5.0), phase0: float = 0.0) -> np.ndarray:
    """Per-pixel SNR of the population (module notes), shape (times.n, freqs.n).

    Parameters
    ----------
    lat, lon : ndarray [rad]
    planet : Planet
        Radius [m], period [s], tilt 0 for the equator-on model.
    times : TimeGrid [s since the first spectrum]
    freqs : FrequencyGrid
        Fractional offsets from the Doppler centre (positive = blueshift).
    eirp_w : float
        EIRP per transmitter [W].
    distance_m, sefd_jy, dnu_hz, dt_s, n_pol
        The observation: distance [m], SEFD [Jy], channel width [Hz], time step [s], summed
        polarisations.
    beam_width : float
        γ of the horizon beam [rad].
    phase0 : float
        Rotation angle at t = 0 [rad].
    """
    p = synthesize(lat, lon, np.ones(np.size(lat)), HorizonBeam(beam_width=float(beam_width)), planet, times,
                   freqs, phase0=phase0)
    return p / pixel_noise_sigma(sefd_jy, distance_m, eirp_w, dnu_hz, dt_s, n_pol)
