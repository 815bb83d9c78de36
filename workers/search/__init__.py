"""``technomap search`` kernels: the rotational-Doppler statistic, its nulls, and injections (issue 29).

* :mod:`.statistic` — the mirror correlation S(k, w, V) of a whitened dynamic spectrum over the
  period × boxcar × Doppler-span grid;
* :mod:`.nulls` — null realisations from the data (per-channel circular shifts), the
  false-alarm probability with the look-elsewhere effect, the detection threshold;
* :mod:`.inject` — the simulator's population spectrogram in units of the observation's
  radiometer noise (link budget), for injection–recovery upper limits.

Pure numpy/scipy: no file, no Dask, no CLI (the mission layer, :mod:`mission.search`, reads the
files in chunks and drives these).
"""
from .nulls import (METHOD, channel_shifts, false_alarm_probability, grid_maxima, standardise,
                    threshold)
from .statistic import DRIFT_SLOPES, SearchGrid, correlations, drifting, lag_sigma, make_grid, statistic, whiten

__all__ = ["DRIFT_SLOPES", "METHOD", "SearchGrid", "channel_shifts", "correlations", "drifting", "lag_sigma", "false_alarm_probability", "grid_maxima",
           "make_grid", "standardise", "statistic", "threshold", "whiten"]
