r"""Radiometer noise injection for simulated spectrograms.

Noise is added to the noise-free ``signal`` (the simulator's ``power`` variable, README
"Power" convention) with a per-pixel standard deviation σ in the same power units. σ comes
from one of two conventions:

* **brightest pixel** (paper Sec. 4): σ = max(signal) / SNR, so the brightest noise-free
  pixel has the requested SNR (the paper uses SNR = 5). See :func:`brightest_pixel_sigma`.
* **link budget**: σ from a telescope, distance and EIRP scale,
  :func:`workers.linkbudget.pixel_noise_sigma` (paper Eq. 17).

Two noise distributions are offered by :func:`add_noise`:

``"gaussian"``
    n = σ · N(0, 1), independent per pixel.

``"chi2"``
    Radiometer (square-law detector) statistics. A pixel that sums k = 2 n_pol Δν Δt
    squared Gaussian voltage components (:func:`radiometer_dof`) measures the system noise
    power B as B·X/k with X ~ χ²_k, whose standard deviation is B·sqrt(2/k) — the radiometer
    equation. After subtracting the known mean background B, the noise is

    .. math:: n = \sigma\,\frac{X - k}{\sqrt{2k}}, \qquad X \sim \chi^2_k,

    with σ = B sqrt(2/k). **Choice:** n has mean exactly 0 (mean-preserving: E[signal + n] =
    signal) and standard deviation exactly σ, the Gaussian-equivalent σ, in every pixel; only
    the shape differs (skewness sqrt(8/k), tending to the Gaussian as k → ∞). The noise does
    not depend on the signal: the source's own contribution to the fluctuations
    ("self-noise", a factor 1 + signal/B on the std) is neglected. That factor is
    1 + SNR_pixel / sqrt(n_pol Δν Δt): +19% at the paper's brightest pixel (SNR 5,
    10 Hz × 72 s, one polarisation, sqrt(720) = 26.8), under 4% for pixels with SNR < 1.

Determinism: every function that draws random numbers takes ``rng_or_seed`` — an int seed,
a :class:`numpy.random.SeedSequence`, or a :class:`numpy.random.Generator` (which is advanced).
The same seed and inputs always give the same noise. There is no global random state.
"""
from __future__ import annotations

import numbers

import numpy as np

__all__ = ["KINDS", "radiometer_dof", "make_rng", "noise", "add_noise", "brightest_pixel_sigma"]

#: Names accepted by the ``kind`` argument of :func:`add_noise`.
KINDS = ("gaussian", "chi2")


def radiometer_dof(n_pol: int, dnu_hz: float, dt_s: float) -> float:
    """Degrees of freedom of a radiometer pixel, k = 2 · n_pol · Δν · Δt.

    Parameters
    ----------
    n_pol : int
        Number of summed polarisations, 1 or 2.
    dnu_hz : float
        Channel width, Hz (> 0).
    dt_s : float
        Integration time, s (> 0).

    Returns
    -------
    float
        k (dimensionless). sqrt(2/k) = 1/sqrt(n_pol Δν Δt) is the fractional radiometer noise.
    """
    if isinstance(n_pol, bool) or n_pol not in (1, 2):
        raise ValueError(f"n_pol: must be 1 or 2 polarisations, got {n_pol!r}")
    for name, v, unit in (("dnu_hz", dnu_hz, "Hz"), ("dt_s", dt_s, "s")):
        if not (isinstance(v, numbers.Real) and np.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be a positive finite number in {unit}, got {v!r}")
    return 2.0 * n_pol * float(dnu_hz) * float(dt_s)


def make_rng(rng_or_seed) -> np.random.Generator:
    """Return a :class:`numpy.random.Generator` from a seed, SeedSequence or Generator.

    Parameters
    ----------
    rng_or_seed : int, numpy.random.SeedSequence or numpy.random.Generator
        A Generator is returned as is (and will be advanced by the caller's draws).

    Raises
    ------
    ValueError
        For None (non-deterministic), negative ints, or other types.
    """
    if isinstance(rng_or_seed, np.random.Generator):
        return rng_or_seed
    if isinstance(rng_or_seed, np.random.SeedSequence):
        return np.random.default_rng(rng_or_seed)
    if isinstance(rng_or_seed, numbers.Integral) and not isinstance(rng_or_seed, bool) and rng_or_seed >= 0:
        return np.random.default_rng(int(rng_or_seed))
    raise ValueError(
        "rng_or_seed: must be a non-negative int seed, a numpy SeedSequence or a numpy Generator "
        f"(None would be non-deterministic), got {rng_or_seed!r}"
    )


def _check_sigma(sigma, shape) -> np.ndarray:
    s = np.asarray(sigma, dtype=float)
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f"sigma: must be finite and >= 0 (power units), got {sigma!r}")
    try:
        ok = np.broadcast_shapes(s.shape, shape) == tuple(shape)
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"sigma: shape {s.shape} does not broadcast to the signal shape {tuple(shape)}")
    return s


def noise(shape, sigma, rng_or_seed, kind: str = "gaussian", dof: float | None = None) -> np.ndarray:
    r"""Draw a zero-mean noise realisation with standard deviation ``sigma``.

    Parameters
    ----------
    shape : tuple of int
        Output shape, e.g. (n_time, n_frequency).
    sigma : float or array_like
        Standard deviation in power units (>= 0), broadcastable to ``shape`` (e.g. a
        per-time σ of shape (n_time, 1)).
    rng_or_seed : int, SeedSequence or Generator
        Source of randomness; see :func:`make_rng`.
    kind : {"gaussian", "chi2"}
        Distribution; see the module docstring.
    dof : float, optional
        Degrees of freedom k > 0 for ``kind="chi2"`` (required there, e.g.
        :func:`radiometer_dof`); must be None for ``"gaussian"``.

    Returns
    -------
    ndarray of float64, shape ``shape``
        Noise with mean 0 and standard deviation ``sigma`` per pixel.
    """
    if kind not in KINDS:
        raise ValueError(f"kind: must be one of {', '.join(KINDS)}, got {kind!r}")
    shape = (int(shape),) if np.ndim(shape) == 0 else tuple(int(n) for n in shape)
    s = _check_sigma(sigma, shape)
    if kind == "gaussian":
        if dof is not None:
            raise ValueError(f"dof: only used with kind='chi2', got dof={dof!r} with kind='gaussian'")
        rng = make_rng(rng_or_seed)
        return s * rng.standard_normal(shape)
    if dof is None or not (isinstance(dof, numbers.Real) and np.isfinite(dof) and dof > 0):
        raise ValueError(f"dof: kind='chi2' needs a positive finite number of degrees of freedom (2 n_pol dnu dt), got {dof!r}")
    rng = make_rng(rng_or_seed)
    k = float(dof)
    x = rng.chisquare(k, shape)
    # mean-preserving, unit-variance standardisation of chi^2_k: (X - k) / sqrt(2k)
    return s * ((x - k) / np.sqrt(2.0 * k))


def add_noise(signal, sigma, rng_or_seed, kind: str = "gaussian", dof: float | None = None) -> np.ndarray:
    """Return ``signal`` plus radiometer noise of standard deviation ``sigma``.

    Parameters
    ----------
    signal : array_like
        Noise-free spectrogram in power units, any shape (usually (time, frequency)).
    sigma : float or array_like
        Per-pixel noise standard deviation in the same units, >= 0, broadcastable to
        ``signal``. From :func:`brightest_pixel_sigma` or
        :func:`workers.linkbudget.pixel_noise_sigma`.
    rng_or_seed : int, SeedSequence or Generator
        Source of randomness; the same seed gives the same output.
    kind : {"gaussian", "chi2"}, default "gaussian"
        Noise distribution (module docstring). Both have mean 0 and std ``sigma``.
    dof : float, optional
        χ² degrees of freedom k = 2 n_pol Δν Δt (:func:`radiometer_dof`); only for "chi2".

    Returns
    -------
    ndarray
        Noisy spectrogram, same shape as ``signal``; same dtype if ``signal`` is floating,
        else float64. ``signal`` is not modified.
    """
    sig = np.asarray(signal)
    if not np.issubdtype(sig.dtype, np.number) or np.issubdtype(sig.dtype, np.complexfloating):
        raise ValueError(f"signal: must be a real numeric array, got dtype {sig.dtype}")
    out_dtype = sig.dtype if np.issubdtype(sig.dtype, np.floating) else np.dtype(np.float64)
    n = noise(sig.shape, sigma, rng_or_seed, kind=kind, dof=dof)
    return (sig.astype(np.float64) + n).astype(out_dtype, copy=False)


def brightest_pixel_sigma(signal, snr: float) -> float:
    """Noise σ for which the brightest noise-free pixel has a given SNR (paper Sec. 4).

    Parameters
    ----------
    signal : array_like
        Noise-free spectrogram in power units; NaNs are ignored.
    snr : float
        Required SNR of the brightest pixel (> 0); the paper uses 5.

    Returns
    -------
    float
        σ = max(signal) / snr, in power units.
    """
    if isinstance(snr, bool) or not (isinstance(snr, numbers.Real) and np.isfinite(snr) and snr > 0):
        raise ValueError(f"snr: must be a positive finite number, got {snr!r}")
    arr = np.asarray(signal, dtype=float)
    finite = arr[np.isfinite(arr)]
    peak = float(finite.max()) if finite.size else float("nan")
    if not peak > 0:
        raise ValueError(
            f"signal: the brightest finite pixel must be positive to set sigma = max(signal)/snr, got max = {peak!r}"
        )
    return peak / float(snr)
