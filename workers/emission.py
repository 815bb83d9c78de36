"""Emission models: the vertical beam pattern and the line profile of each transmitter.

Every model exposes the same interface, used by :func:`workers.spectrogram.synthesize`:

``support`` (ξ_lo, ξ_hi)
    the interval of ξ = x/R (the sine of the observer's elevation seen from the
    transmitter) outside which the gain is zero;
``gain(xi)``
    dimensionless gain toward the observer, **peak 1**;
``equivalent_width``
    W = ∫ g dξ. All built-in models default to W = sin γ, so one limb crossing delivers the
    same time-integrated power in each of them and they can be compared pixel by pixel;
``line_sigma``
    Gaussian line-profile σ in fractional-offset units (0 = monochromatic).

How γ maps onto the models
--------------------------
* :class:`HorizonBeam` (default): the observer must be above the local horizon and inside the
  vertical beam, 0 ≤ ξ ≤ sin γ. An equatorial transmitter with the axis perpendicular to the
  line of sight crosses this band in Δψ = γ, i.e. a dwell of γ/Ω = 2.9°/360° × 23.93 h
  = 11.6 min per limb crossing — the paper's "approximately 12 minutes".
* :class:`GaussianModel` (paper Eq. 5): g = exp(−ξ²/2σ_b²), with σ_b = sin γ/√(2π) by default,
  which gives the same peak and the same W as the horizon beam. The paper normalises the beam
  to unit area, 1/(√(2π) σ_b) exp(−ξ²/2σ_b²) = g/W. **Difference:** the Gaussian is centred on
  the limb and so half of its response comes from ξ < 0, transmitters *behind* the limb whose
  signal the planet blocks; a source appears ≈ σ_b/(Ω cos α) earlier and leaves later than it
  physically could. The horizon beam is the physically honest version.
* :class:`DeltaModel` (paper Section 3 and Appendix A): g = W δ(ξ) and a monochromatic line.
  Its spectrogram has the closed form the analytic inversion (paper Eq. 16) inverts exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: the paper's vertical beam width γ [rad]
DEFAULT_BEAM_WIDTH = math.radians(2.9)


def _check_width(name, value, upper=None):
    if not (np.isfinite(value) and value > 0 and (upper is None or value <= upper)):
        rng = f"(0, {upper:g}]" if upper is not None else "> 0"
        raise ValueError(f"{name}: must be {rng}, got {value!r}")


def _check_line(line_sigma):
    if not (np.isfinite(line_sigma) and line_sigma >= 0):
        raise ValueError(f"line_width: must be >= 0 (fractional offset), got {line_sigma!r}")


@dataclass(frozen=True)
class HorizonBeam:
    """Near-horizontal beam truncated at the local horizon (the default model).

    Parameters
    ----------
    beam_width : float
        γ [rad]: the box 0 ≤ elevation ≤ γ, or, with ``profile="gaussian"``, the
        equivalent width of a Gaussian in elevation truncated at the horizon
        (σ_el = γ / √(π/2), so ∫ g dξ ≈ sin γ).
    line_sigma : float
        Gaussian line σ in fractional-offset units (0: monochromatic).
    profile : {"box", "gaussian"}
    """

    beam_width: float = DEFAULT_BEAM_WIDTH
    line_sigma: float = 0.0
    profile: str = "box"
    name = "horizon"

    def __post_init__(self):
        _check_width("beam_width", self.beam_width, math.pi / 2)
        _check_line(self.line_sigma)
        if self.profile not in ("box", "gaussian"):
            raise ValueError(f"profile: must be 'box' or 'gaussian', got {self.profile!r}")

    @property
    def elevation_sigma(self) -> float:
        return self.beam_width / math.sqrt(math.pi / 2)

    @property
    def support(self):
        if self.profile == "box":
            return 0.0, math.sin(self.beam_width)
        return 0.0, math.sin(min(6.0 * self.elevation_sigma, math.pi / 2))

    def gain(self, xi):
        xi = np.asarray(xi, float)
        lo, hi = self.support
        inside = (xi >= lo) & (xi <= hi)
        if self.profile == "box":
            return inside.astype(float)
        el = np.arcsin(np.clip(xi, 0.0, 1.0))
        return np.where(inside, np.exp(-0.5 * (el / self.elevation_sigma) ** 2), 0.0)

    @property
    def equivalent_width(self) -> float:
        if self.profile == "box":
            return math.sin(self.beam_width)
        from scipy.integrate import quad

        return quad(lambda x: float(self.gain(x)), *self.support)[0]

    @property
    def resolution(self) -> float:
        """ξ scale the time quadrature must resolve (inf: gain is flat inside support)."""
        return math.inf if self.profile == "box" else 0.25 * math.sin(self.elevation_sigma)

    def params(self) -> dict:
        return {"model": self.name, "beam_width_deg": math.degrees(self.beam_width),
                "line_sigma": self.line_sigma, "beam_profile": self.profile,
                "beam_equivalent_width": self.equivalent_width}


@dataclass(frozen=True)
class GaussianModel:
    """The paper's Gaussian model (paper Eq. 5): Gaussian beam in ξ and Gaussian line.

    Parameters
    ----------
    beam_sigma : float, optional
        σ_b in planet radii. Default sin γ/√(2π) (equal peak and equivalent width to the
        horizon beam of width γ).
    line_sigma : float
        σ_f in fractional-offset units.
    beam_width : float
        γ [rad], used only for the default ``beam_sigma``.
    truncate : float
        The beam is evaluated within ±truncate·σ_b (6σ: neglected power < 2e-9).
    """

    beam_sigma: float | None = None
    line_sigma: float = 0.0
    beam_width: float = DEFAULT_BEAM_WIDTH
    truncate: float = 6.0
    name = "gaussian"

    def __post_init__(self):
        _check_width("beam_width", self.beam_width, math.pi / 2)
        if self.beam_sigma is not None:
            _check_width("beam_sigma", self.beam_sigma, 1.0)
        _check_line(self.line_sigma)

    @property
    def sigma_b(self) -> float:
        if self.beam_sigma is not None:
            return self.beam_sigma
        return math.sin(self.beam_width) / math.sqrt(2 * math.pi)

    @property
    def support(self):
        s = self.truncate * self.sigma_b
        return -s, s

    def gain(self, xi):
        xi = np.asarray(xi, float)
        lo, hi = self.support
        return np.where((xi >= lo) & (xi <= hi), np.exp(-0.5 * (xi / self.sigma_b) ** 2), 0.0)

    @property
    def equivalent_width(self) -> float:
        return self.sigma_b * math.sqrt(2 * math.pi) * math.erf(self.truncate / math.sqrt(2))

    @property
    def resolution(self) -> float:
        return 0.25 * self.sigma_b

    def params(self) -> dict:
        return {"model": self.name, "beam_width_deg": math.degrees(self.beam_width),
                "beam_sigma": self.sigma_b, "line_sigma": self.line_sigma,
                "beam_equivalent_width": self.equivalent_width}


@dataclass(frozen=True)
class DeltaModel:
    """The paper's delta-function model (paper Eq. 10): g = W δ(ξ), monochromatic line.

    ``line_sigma`` may be set > 0 to keep the thin beam but broaden the line.
    """

    beam_width: float = DEFAULT_BEAM_WIDTH
    line_sigma: float = 0.0
    name = "delta"

    def __post_init__(self):
        _check_width("beam_width", self.beam_width, math.pi / 2)
        _check_line(self.line_sigma)

    support = (0.0, 0.0)

    @property
    def equivalent_width(self) -> float:
        return math.sin(self.beam_width)

    def params(self) -> dict:
        return {"model": self.name, "beam_width_deg": math.degrees(self.beam_width),
                "line_sigma": self.line_sigma, "beam_equivalent_width": self.equivalent_width}


@dataclass(frozen=True)
class FiniteDistanceBeam:
    """A beam model seen by an observer at a finite distance D (ρ = R/D): its gain in ξ.

    The wrapped model's gain is a function of the observer's elevation e seen from the
    transmitter; for a distant observer sin e = ξ, at a finite distance
    sin e = (ξ − ρ)/√(1 − 2ρξ + ρ²) (:func:`workers.geometry.elevation_sine`). This wrapper
    exposes the same interface in ξ, so the synthesizer and the inversion kernels need no
    change: ``support`` is the base support mapped with
    :func:`workers.geometry.los_for_elevation`, ``gain(ξ) = base.gain(sin e(ξ))``.

    The line-of-sight Doppler factor also changes, u = u_∞ / √(1 − 2ρξ + ρ²), by at most ρ²/2
    near the limb (1.4e-4 of B/f0 ≈ 2e-10 for the Moon, 1/50 of a 1e-8 channel); it is
    neglected.
    """

    base: object
    distance_ratio: float
    line_sigma: float = 0.0

    @property
    def name(self) -> str:
        return self.base.name

    @property
    def support(self):
        from .geometry import los_for_elevation

        lo, hi = self.base.support
        return float(los_for_elevation(lo, self.distance_ratio)), float(los_for_elevation(hi, self.distance_ratio))

    def gain(self, xi):
        from .geometry import elevation_sine

        return self.base.gain(elevation_sine(xi, self.distance_ratio))

    @property
    def equivalent_width(self) -> float:
        lo, hi = self.support
        if not np.isfinite(self.resolution):
            return hi - lo
        from scipy.integrate import quad

        return quad(lambda x: float(self.gain(x)), lo, hi, limit=200)[0]

    @property
    def resolution(self) -> float:
        return self.base.resolution

    def params(self) -> dict:
        return {**self.base.params(), "line_sigma": self.line_sigma, "observer_distance_ratio": self.distance_ratio}


#: below this ρ = R/D the elevation differs from asin ξ by less than ρ rad (< 2e-4″): not modelled
NEGLIGIBLE_DISTANCE_RATIO = 1e-9


def at_distance(model, distance_ratio: float):
    """``model`` as seen from an observer at ρ = R/D (:class:`FiniteDistanceBeam`), or itself when ρ is negligible.

    Raises
    ------
    ValueError
        For the delta model at a finite distance: its closed form (paper Eq. 10) is the
        distant-observer limit.
    """
    if not (np.isfinite(distance_ratio) and 0.0 <= distance_ratio < 1.0):
        raise ValueError(f"distance_ratio: must be in [0, 1) (planet radius / observer distance), got {distance_ratio!r}")
    if distance_ratio < NEGLIGIBLE_DISTANCE_RATIO:
        return model
    if isinstance(model, DeltaModel):
        raise ValueError("emission.model: 'delta' is the distant-observer limit (paper Eq. 10); an observer at "
                         f"{1 / distance_ratio:.1f} planet radii needs 'horizon' or 'gaussian'")
    if isinstance(model, FiniteDistanceBeam):
        model = model.base
    return FiniteDistanceBeam(model, float(distance_ratio), model.line_sigma)


MODELS = {"horizon": HorizonBeam, "gaussian": GaussianModel, "delta": DeltaModel}


def make_model(name: str, **kwargs):
    """Build an emission model by name (``horizon``, ``gaussian`` or ``delta``)."""
    try:
        cls = MODELS[name]
    except KeyError:
        raise ValueError(f"model: must be one of {sorted(MODELS)}, got {name!r}") from None
    return cls(**kwargs)
