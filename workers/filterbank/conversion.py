"""Spectrogram <-> filterbank block conversion: frequency order, grids and file splitting (pure).

:func:`to_file_order` turns a (time, frequency ascending) power array into the
(nsamps, nifs = 1, nchans) float32 block both formats store, channel 0 at ``fch1``;
:func:`spectrogram_from_file` undoes it exactly, in either frequency order, and rebuilds the
product's :class:`~workers.grids.TimeGrid` and :class:`~workers.grids.FrequencyGrid` from the
header (:mod:`.header`). Channel j is at f_j = f0 (1 + u_j), with u_j the fractional offset
of its centre (the product's ``frequency`` coordinate).

turboSETI and file lengths
--------------------------
turboSETI searches **straight** drift lines across the **whole** file. A transmitter is
visible only for a limb crossing of γ/Ω (≈ 11.6 min for Earth and γ = 2.9°) and its drift
changes sign between rising and setting, so a day-long file hides every crossing: use short
files (:func:`split_bounds`, ``technomap export --split-seconds``) or enough channels that
a crossing's track is a long straight line. turboSETI (2.3.2) pads the time axis to a power
of two and finds nothing, silently, when that length is large against nchans; split files
therefore hold a power-of-two number of spectra, and spectra left over at the end that
would not fill a file are not exported (the CLI says how many).
"""
from __future__ import annotations

import math

import numpy as np

from ..grids import FrequencyGrid, TimeGrid
from .header import _check_finite


def to_file_order(power, descending: bool = True) -> np.ndarray:
    """(time, frequency ascending) power → FBH5/fil block (nsamps, 1, nchans) float32.

    Values are cast to float32 (filterbank precision); with ``descending`` the channel
    axis is reversed so channel 0 is the highest frequency.
    """
    p = np.asarray(power)
    if p.ndim != 2:
        raise ValueError(f"power: expected a (time, frequency) array, got shape {p.shape}")
    p = p[:, ::-1] if descending else p
    return np.ascontiguousarray(p, dtype=np.float32)[:, None, :]


def spectrogram_from_file(header: dict, data, f0_hz: float | None = None, *,
                          time_start_s: float = 0.0, extra: dict | None = None):
    """Filterbank block → (power(time, frequency ascending), TimeGrid, FrequencyGrid, f0) (pure).

    Parameters
    ----------
    header : dict
        Checked header (:func:`check_header`).
    data : ndarray, shape (nsamps, 1, nchans)
    f0_hz : float, optional
        Reference frequency [Hz]; default the file's technomap value (``extra``) or the band
        centre f_c = fch1 + (nchans − 1) foff / 2.
    time_start_s : float
        Time of the first spectrum's start [s since the phase origin].
    extra : dict, optional
        ``technomap_*`` root attributes of our own FBH5 files. When they agree with the
        header (to 1e-6 channel) their exact grids are used, so our round trip is exact.

    Returns
    -------
    power : ndarray float64, shape (nsamps, nchans)
    times : TimeGrid
    freqs : FrequencyGrid
        u_j = f_j/f0 − 1, ascending.
    f0 : float
        The f0 used [Hz].
    """
    extra = extra or {}
    n = header["nchans"]
    fch1 = header["fch1"] * 1e6
    foff = header["foff"] * 1e6
    if f0_hz is None:
        f0_hz = float(extra.get("technomap_f0_hz", fch1 + 0.5 * (n - 1) * foff))
    _check_finite("f0", f0_hz, positive=True)
    block = np.asarray(data)[:, 0, :].astype(np.float64)
    f_low = fch1 if foff > 0 else fch1 + (n - 1) * foff  # centre of the lowest channel
    if foff < 0:
        block = block[:, ::-1]
    step = abs(foff) / f0_hz
    start = (f_low - f0_hz) / f0_hz - 0.5 * step
    if "technomap_channel_width" in extra and float(extra.get("technomap_f0_hz", -1)) == f0_hz:
        s2, w2 = float(extra["technomap_frequency_start"]), float(extra["technomap_channel_width"])
        if abs(w2 - step) <= 1e-6 * step and abs(s2 - start) <= 1e-6 * step:
            start, step = s2, w2
    if n < 2:
        raise ValueError("nchans: a spectrogram product needs at least 2 channels, the file has 1")
    freqs = FrequencyGrid(start, step, int(n))
    times = TimeGrid(float(time_start_s), header["tsamp"], int(block.shape[0]))
    return block, times, freqs, f0_hz


def split_bounds(nsamps: int, per_file: int) -> list[tuple[int, int]]:
    """[start, stop) spectrum ranges of whole files of ``per_file`` spectra each.

    ``per_file`` must be a power of two (turboSETI pads to one). Spectra after the last
    whole file are left out; the caller reports ``nsamps − per_file · len(result)``.
    """
    per_file = int(per_file)
    if per_file < 1 or per_file & (per_file - 1):
        raise ValueError(f"split: spectra per file must be a power of two, got {per_file}")
    if per_file > nsamps:
        raise ValueError(f"split: {per_file} spectra per file exceeds the {nsamps} spectra "
                         f"in the product")
    return [(i * per_file, (i + 1) * per_file) for i in range(nsamps // per_file)]


def power_of_two_floor(x: float) -> int:
    """Largest power of two ≤ x (x ≥ 1)."""
    if not (np.isfinite(x) and x >= 1):
        raise ValueError(f"split: a file must hold at least one spectrum, got {x!r}")
    return 1 << int(math.floor(math.log2(x) + 1e-12))


class ObservedModel:
    """Emission-model stand-in for imported data: only ``params()`` ({"model": "observed"})."""

    name = "observed"

    def params(self) -> dict:
        return {"model": self.name}


BASELINES = ("auto", "radiometer", "floor", "none")


def export_baseline(kind: str, power, *, noise_sigma: float | None = None, npol: int = 1,
                    dnu_hz: float | None = None, dt_s: float | None = None) -> tuple[float, str]:
    """The constant level added to an exported spectrogram, and the kind used (pure).

    technomap products are background-subtracted (zero-mean noise about the signal), but
    SETI plotting tools take log10 of the data (blimpy ``plot_waterfall``, plotSETI), so
    samples ≤ 0 draw blank pictures. Kinds:

    ``radiometer``
        The system-noise level S_sys that the noise σ implies through the radiometer
        equation σ = S_sys / √(n_pol Δν Δt) (the radiometer equation behind paper Eq. 17): B = σ √(n_pol Δν Δt).
        Needs σ, Δν [Hz] and Δt [s].
    ``floor``
        The smallest level that makes every sample positive:
        B = max(0, −min P) + 10⁻³ max |P| (1 for an all-zero array).
    ``auto``
        ``radiometer`` when σ > 0 is known, else ``floor``.
    ``none``
        0 (the product's values, exactly).

    Returns ``(B, kind)`` with B in the power's units.
    """
    p = np.asarray(power, float)
    if kind not in BASELINES:
        raise ValueError(f"baseline: must be one of {', '.join(BASELINES)}, got {kind!r}")
    known = noise_sigma is not None and math.isfinite(noise_sigma) and noise_sigma > 0
    if kind == "auto":
        kind = "radiometer" if known and dnu_hz and dt_s else "floor"
    if kind == "none":
        return 0.0, kind
    if kind == "radiometer":
        if not known:
            raise ValueError("baseline: radiometer needs the product's noise sigma (simulate with --snr or a "
                             "link budget), or use --baseline floor")
        if not (dnu_hz and dnu_hz > 0 and dt_s and dt_s > 0):
            raise ValueError("baseline: radiometer needs the channel width in Hz (give --f0) and the time step")
        return float(noise_sigma) * math.sqrt(npol * dnu_hz * dt_s), kind
    peak = float(np.nanmax(np.abs(p))) if p.size else 0.0
    low = float(np.nanmin(p)) if p.size else 0.0
    return (max(0.0, -low) + 1e-3 * peak) if peak > 0 else 1.0, kind
