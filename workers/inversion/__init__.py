"""Spherical-harmonic inversion of rotational-Doppler spectrograms (paper Sec. 3 and beyond).

* :func:`invert_analytic` — the paper's recipe (Eqs. 13–16): θ = 0, whole rotations,
  delta model; exact latitude-space quadrature of the binned data.
* :func:`invert_regularized` — evidence-regularized least squares on exact harmonic
  response kernels: any beam, line width, axis tilt and time coverage; posterior σ and
  the constrained/null-space mask.
* :class:`NormalEquations` — block-accumulable AᵀWA, AᵀWd (merge with ``+``).
* :mod:`.metrics` — correlations and per-mode errors against catalogue truth.

Both methods return an :class:`InversionResult`. Conventions: README "Conventions" and
:mod:`workers.harmonics` (packing l² + l + m, Condon–Shortley, Y_lm = sph_harm_y).
"""
from .analytic import invert_analytic, power_spectrum
from .kernels import (InversionResult, ResponseKernel, alm_to_real, design_matrix,
                      real_to_alm, response_kernel)
from .metrics import map_correlation, mode_correlation, mode_errors, score, truth_alm
from .regularized import NormalEquations, Posterior, invert_regularized

METHODS = ("analytic", "regularized")


def invert(power, times, freqs, planet, model, lmax: int = 20, *, method: str = "regularized",
           **kwargs) -> InversionResult:
    """Dispatch to :func:`invert_analytic` or :func:`invert_regularized` by ``method``."""
    if method == "analytic":
        return invert_analytic(power, times, freqs, planet, model, lmax, **kwargs)
    if method == "regularized":
        return invert_regularized(power, times, freqs, planet, model, lmax, **kwargs)
    raise ValueError(f"method: must be one of {METHODS}, got {method!r}")


__all__ = ["invert", "invert_analytic", "invert_regularized", "power_spectrum", "METHODS",
           "InversionResult", "ResponseKernel", "response_kernel", "design_matrix",
           "alm_to_real", "real_to_alm", "NormalEquations", "Posterior", "truth_alm",
           "mode_correlation", "map_correlation", "mode_errors", "score"]
