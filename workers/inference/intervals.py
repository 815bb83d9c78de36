"""Posterior densities, draws and intervals from log-evidence curves (step 5); no paper equation.

Posteriors ∝ exp(logZ) with flat priors (:func:`_density`, a cubic spline of a
:class:`Curve`, mirrored about 0 for the inclination); :func:`_sample` draws from them;
:func:`shortest_interval` (of draws) and :func:`hpd_interval` (highest density on a grid, for
the inclination) give the 68 % / 95 % intervals of an :class:`Estimate`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Curve:
    """A log-evidence curve: ``x`` trial values (SI/radians) and ``log_evidence`` − its max."""

    name: str
    x: np.ndarray
    log_evidence: np.ndarray
    kind: str  # "conditional" or "profile"


def _density(grid, logz, n=4001):
    """Fine grid (holding every node) and normalised density ∝ exp(logZ), log-linear between nodes.

    Piecewise-linear in log density, so the density's maximum is the curve's largest node —
    the estimate — and no spline can overshoot between nodes into a peak the evidence never
    showed. Zero outside the grid.
    """
    x, y = np.asarray(grid, float), np.asarray(logz, float)
    fx = np.union1d(np.linspace(x[0], x[-1], n), x)
    fy = np.interp(fx, x, y)
    p = np.exp(fy - fy.max())
    p /= np.trapezoid(p, fx)
    return fx, p


def _sample(fx, p, rng, size):
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(fx))])
    cdf /= cdf[-1]
    return np.interp(rng.random(size), cdf, fx)


def shortest_interval(samples, q: float, value: float | None = None) -> tuple[float, float]:
    """Shortest interval holding a fraction ``q`` of ``samples`` (HPD for a unimodal density);
    with ``value``, the shortest such interval that also contains ``value`` (a window of q·n
    draws stretched to ``value`` if needed), so an estimate is never outside its own interval."""
    s = np.sort(np.asarray(samples, float))
    n = s.size
    k = max(1, int(math.ceil(q * n)) - 1)
    a, b = s[: n - k], s[k:]
    if value is not None:
        a, b = np.minimum(a, value), np.maximum(b, value)
    i = int(np.argmin(b - a))
    return float(a[i]), float(b[i])


def hpd_interval(x, p, q: float) -> tuple[float, float]:
    """Smallest interval [a, b] holding mass ``q`` of a unimodal gridded density p(x)."""
    x, p = np.asarray(x, float), np.asarray(p, float)
    w = np.gradient(x) * p
    order = np.argsort(-p)
    keep = order[: int(np.searchsorted(np.cumsum(w[order]) / w.sum(), q)) + 1]
    return float(x[keep].min()), float(x[keep].max())


@dataclass(frozen=True)
class Estimate:
    """One inferred quantity in SI/radians: evidence-maximum ``value``, posterior ``sigma``,
    and the shortest 68 % and 95 % intervals (``fixed`` when it was given, not inferred)."""

    value: float
    sigma: float
    interval68: tuple
    interval95: tuple
    fixed: bool = False

    @classmethod
    def from_samples(cls, value, samples):
        """σ and the shortest 68 % / 95 % intervals of ``samples`` that contain ``value``."""
        return cls(float(value), float(np.std(samples)), shortest_interval(samples, 0.6827, value),
                   shortest_interval(samples, 0.9545, value))

    @classmethod
    def from_density(cls, value, x, p, samples):
        """Intervals as highest-density sets of a gridded density p(x) (σ from ``samples``).

        Unlike :meth:`from_samples` this keeps a boundary where the density peaks (a tilt
        whose posterior is largest at 0° gets [0, x]).
        """
        return cls(float(value), float(np.std(samples)), hpd_interval(x, p, 0.6827), hpd_interval(x, p, 0.9545))

    @classmethod
    def given(cls, value):
        v = float(value)
        return cls(v, 0.0, (v, v), (v, v), True)


#: quantities that are positive by definition: no interval bound of theirs may be negative
POSITIVE = ("rotation_period", "edge_offset", "doppler_span", "radius")


class IntervalRefused(ValueError):
    """An estimate fell outside its own interval: no honest interval can be reported."""


def check_estimates_inside(estimates: dict) -> None:
    """Fail loudly when an inferred value lies outside its own 68 % or 95 % interval.

    The construction of :mod:`.driver` makes this impossible (each estimate is the maximum of
    its own gridded density, or its intervals are built to contain it), so this is a guard
    against a regression, kept loud. Before that construction it happened when the evidence
    curve was jagged or multimodal on the trial grid (the interval sat around another peak;
    issue 14: ``edge_offset`` 1.4543e-6 with a 95 % interval [1.44957e-6, 1.45039e-6]); such
    intervals must not be reported. Also: no bound of a :data:`POSITIVE` quantity may be negative
    (their draws are truncated to positive values by the flat priors on P, e > 0).

    Raises
    ------
    IntervalRefused
        (a ValueError) naming the quantity, its value and the interval.
    """
    for name, e in estimates.items():
        if e.fixed:
            continue
        if name in POSITIVE and min(e.interval68[0], e.interval95[0]) < 0:
            raise IntervalRefused(f"{name}: a negative interval bound ({min(e.interval68[0], e.interval95[0]):.6g}) "
                                  "for a positive quantity: the draws were not truncated")
        for q, (a, b) in (("68", e.interval68), ("95", e.interval95)):
            tol = 1e-9 * max(abs(a), abs(b), abs(e.value))
            if not (a - tol <= e.value <= b + tol):
                raise IntervalRefused(f"{name}: the estimate {e.value:.6g} lies outside its own {q}% interval "
                                 f"[{a:.6g}, {b:.6g}]: the evidence curve is jagged or multimodal on the trial "
                                 "grid, so no honest interval can be given; fix the period (--period), use more "
                                 "rotations or a smaller lmax")
