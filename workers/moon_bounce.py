r"""Earth's leakage reflected by the Moon into a ground telescope: link budget and lunar Doppler spread.

Pure numpy kernels in SI units (the SEFD in jansky, as every telescope quotes it). The
geometry that feeds them (distances, range rates, the libration spread per sample) comes from
``mission.campaign.ephemeris.moon_reflection``.

Link budget (the bistatic radar equation)
-----------------------------------------
A transmitter of EIRP P at distance d₁ from the Moon, a receiving telescope at d₂:

.. math:: F = \frac{P}{4\pi d_1^2}\,\frac{\sigma_{\rm Moon}}{4\pi d_2^2},\qquad
          \sigma_{\rm Moon} = 0.07\,\pi R_{\rm Moon}^2

[W m⁻² channel-integrated], with σ_Moon the Moon's radar cross-section, 0.07 of its geometric
disk, with no significant frequency dependence within a factor of two from 8 mm to 8 m [1]_.
That is paper Eq. 17 with the *effective distance* d_eff² = 4π d₁² d₂² / σ_Moon
(:func:`effective_distance`), so every Eq. 17 kernel of :mod:`workers.linkbudget` applies
unchanged (``pixel_noise_sigma(sefd, d_eff, ...)``).

The Moon's own thermal emission adds to the system noise (:func:`moon_sefd_increment_jy`):
ΔSEFD = min(S_Moon, 2 k T_b / A_eff), with S_Moon = 2 k T_b Ω_Moon / λ² (Rayleigh–Jeans) the
Moon's flux density: an unresolved Moon adds its flux density (one polarisation of an
unpolarised source adds S/2 to T_A A_eff / k, i.e. S to the SEFD = 2 k T_sys / A_eff), a Moon
filling the beam adds T_b to T_sys. T_b = :data:`MOON_BRIGHTNESS_K` = 225 K.

Lunar Doppler spread
--------------------
Each surface point p (from the Moon's centre) adds to the two-leg range rate
δṙ(p) = g·p, g = dû_T/dt + dû_R/dt + (û_T + û_R) × ω_s, with û_T, û_R the unit vectors
from transmitter and receiver to the Moon's centre and ω_s the Moon's spin (IAU rotation
model): the Moon's apparent rotation seen from each end. With a surface reflecting as a
Lambert disk (weight ∝ cos i over the hemisphere facing Earth, i.e. a uniformly bright
projected disk) the echo of a monochromatic line is the semicircle profile of
:func:`spread_kernel`, of RMS width (:func:`spread_rms`)

.. math:: \sigma_{\dot r}^2 = R_{\rm Moon}^2\left(\tfrac14 |g_\perp|^2 + \tfrac1{18} g_\parallel^2\right)

(g_∥ along the Moon→Earth direction, moments of a cos-weighted hemisphere: ⟨μ⟩ = 2/3,
⟨μ²⟩ = 1/2, ⟨n_⊥²⟩ = 1/4 per transverse axis); half-width of the semicircle = 2 σ.
The real Moon is quasi-specular at cm wavelengths (most echo power near the sub-radar
point), so this is an upper bound on the spread there; at metre wavelengths it is closer.

References
----------
.. [1] Pettengill, G. H. 1965, "Lunar radar reflections", in *Solar System Radio Astronomy*
   (Aarons, ed.), Plenum, p. 67: σ/πR² ≈ 0.07.
"""
from __future__ import annotations

import math

import numpy as np

from .linkbudget import JANSKY, _positive

__all__ = ["MOON_RADIUS_M", "MOON_ALBEDO", "MOON_BRIGHTNESS_K", "BOLTZMANN", "radar_cross_section",
           "effective_distance", "bounce_flux", "moon_flux_density_jy", "moon_sefd_increment_jy",
           "spread_rms", "spread_kernel", "apply_spread"]

#: Moon's mean radius, m (IAU WGCCRE 2009, Archinal et al. 2011: 1737.4 km).
MOON_RADIUS_M = 1_737_400.0
#: radar cross-section over the geometric disk πR² (Pettengill 1965), no significant frequency dependence
MOON_ALBEDO = 0.07
#: disk-averaged lunar brightness temperature, K. Estimate: 200-230 K is the range of disk-average
#: values at cm-dm wavelengths (Krotikov & Troitskii 1964, recalled, unverified); McKinley et al. 2013
#: (AJ 145, 23) model the Moon at ~230 K in the MWA band (recalled). 225 K taken at every frequency.
MOON_BRIGHTNESS_K = 225.0
#: Boltzmann constant, J/K (exact, SI 2019)
BOLTZMANN = 1.380649e-23
_C = 299_792_458.0


def radar_cross_section(albedo: float = MOON_ALBEDO, radius_m: float = MOON_RADIUS_M) -> float:
    """σ_Moon = albedo · π R² [m²] (0.07 πR² ≈ 6.64e11 m², Pettengill 1965)."""
    return float(_positive("albedo", albedo, "radar albedo", "(1)") * math.pi
                 * _positive("radius_m", radius_m, "radius", "m") ** 2)


def effective_distance(d1_m, d2_m, sigma_m2=None):
    """d_eff = sqrt(4π d₁² d₂² / σ) [m]: the distance at which paper Eq. 17 gives the bounce's flux.

    Parameters
    ----------
    d1_m, d2_m : float or array_like
        Transmitter–Moon and Moon–telescope distances, m (> 0).
    sigma_m2 : float, optional
        Radar cross-section, m² (default :func:`radar_cross_section`).
    """
    d1 = _positive("d1_m", d1_m, "distance", "m")
    d2 = _positive("d2_m", d2_m, "distance", "m")
    s = radar_cross_section() if sigma_m2 is None else _positive("sigma_m2", sigma_m2, "cross-section", "m2")
    return np.sqrt(4.0 * np.pi * d1**2 * d2**2 / s)


def bounce_flux(eirp_w, d1_m, d2_m, sigma_m2=None):
    """F = EIRP/(4π d₁²) · σ/(4π d₂²) [W m⁻²]: the flux at the telescope (bistatic radar equation)."""
    p = _positive("eirp_w", eirp_w, "EIRP", "W")
    return p / (4.0 * np.pi * effective_distance(d1_m, d2_m, sigma_m2) ** 2)


def moon_flux_density_jy(freq_hz, distance_m, t_b_k: float = MOON_BRIGHTNESS_K):
    """S_Moon = 2 k T_b Ω_Moon / λ² [Jy], Ω_Moon = π (R_Moon/d)² (Rayleigh–Jeans, uniform disk).

    ≈ 880 Jy at 1.4 GHz and 4.5 Jy at 100 MHz for 225 K at 384 400 km.
    """
    f = _positive("freq_hz", freq_hz, "frequency", "Hz")
    d = _positive("distance_m", distance_m, "distance", "m")
    omega = np.pi * (MOON_RADIUS_M / d) ** 2
    return 2.0 * BOLTZMANN * t_b_k * omega * (f / _C) ** 2 / JANSKY


def moon_sefd_increment_jy(freq_hz, distance_m, aperture_m2=None, t_b_k: float = MOON_BRIGHTNESS_K):
    """ΔSEFD [Jy] from the Moon in the beam: min(S_Moon, 2 k T_b / A_eff).

    ``aperture_m2`` is the effective area A_eff that forms the beam (None: the Moon is taken as
    unresolved, ΔSEFD = S_Moon). A beam smaller than the Moon (λ²/A_eff < Ω_Moon) is filled:
    T_sys gains T_b, i.e. 2 k T_b / A_eff in SEFD.
    """
    s = moon_flux_density_jy(freq_hz, distance_m, t_b_k)
    if aperture_m2 is None:
        return s
    a = _positive("aperture_m2", aperture_m2, "effective area", "m2")
    return np.minimum(s, 2.0 * BOLTZMANN * t_b_k / a / JANSKY)


def spread_rms(g_perp, g_par=0.0, radius_m: float = MOON_RADIUS_M):
    """RMS of the lunar range-rate spread [m/s] for apparent-rotation gradient components [1/s].

    ``g_perp`` = |g_⊥| (transverse to the Moon→Earth direction), ``g_par`` = g_∥ (along it).
    σ² = R² (|g_⊥|²/4 + g_∥²/18) for a Lambert (uniform projected) disk (module docstring).
    """
    g_perp, g_par = np.asarray(g_perp, float), np.asarray(g_par, float)
    return radius_m * np.sqrt(0.25 * g_perp**2 + g_par**2 / 18.0)


def spread_kernel(half_width: float, step: float) -> np.ndarray:
    """The semicircle profile of half-width ``half_width`` on a channel lattice of ``step`` (same units).

    Returns odd-length weights summing to 1: the profile's exact integral over each channel,
    w(x) ∝ sqrt(1 - (x/a)²) (a uniformly bright disk with a linear velocity gradient). A
    half-width below 1e-3 channel returns ``[1.0]``.
    """
    if not (np.isfinite(half_width) and half_width >= 0 and step > 0):
        raise ValueError(f"half_width={half_width!r}, step={step!r}: need half_width >= 0 and step > 0")
    a = half_width / step
    if a < 1e-3:
        return np.ones(1)
    n = int(math.ceil(a + 0.5))
    edges = np.clip((np.arange(-n, n + 2) - 0.5) / a, -1.0, 1.0)
    cdf = (edges * np.sqrt(1.0 - edges**2) + np.arcsin(edges)) / np.pi + 0.5  # ∫ semicircle, normalised
    w = np.diff(cdf)
    return w / w.sum()


def apply_spread(rows: np.ndarray, half_width, step: float) -> np.ndarray:
    """Each row (time, channel) convolved with :func:`spread_kernel` of its own half-width (same length out).

    ``half_width`` is one value per row (fractional offsets, like ``step``); power is kept except
    what spreads beyond the band's edges.
    """
    rows = np.asarray(rows, float)
    hw = np.broadcast_to(np.asarray(half_width, float), rows.shape[:1])
    out = np.empty_like(rows)
    for i, (row, a) in enumerate(zip(rows, hw)):
        out[i] = np.convolve(row, spread_kernel(float(a), step), mode="same") if np.all(np.isfinite(row)) else row
    return out
