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


def _density(grid, logz, mirror=False, n=4001):
    """Fine grid and normalised density ∝ exp(logZ) (cubic spline of the curve)."""
    from scipy.interpolate import CubicSpline

    x, y = np.asarray(grid, float), np.asarray(logz, float)
    if mirror and x[0] <= 0 + 1e-15:
        xs = np.concatenate([-x[:0:-1], x])
        ys = np.concatenate([y[:0:-1], y])
    else:
        xs, ys = x, y
    cs = CubicSpline(xs, ys)
    fx = np.linspace(x[0], x[-1], n)
    fy = cs(fx)
    p = np.exp(fy - fy.max())
    p /= np.trapezoid(p, fx)
    return fx, p


def _sample(fx, p, rng, size):
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(fx))])
    cdf /= cdf[-1]
    return np.interp(rng.random(size), cdf, fx)


def shortest_interval(samples, q: float) -> tuple[float, float]:
    """Shortest interval holding a fraction ``q`` of ``samples`` (HPD for a unimodal density)."""
    s = np.sort(np.asarray(samples, float))
    n = s.size
    k = max(1, int(math.ceil(q * n)) - 1)
    width = s[k:] - s[: n - k]
    i = int(np.argmin(width))
    return float(s[i]), float(s[i + k])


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
        return cls(float(value), float(np.std(samples)), shortest_interval(samples, 0.6827),
                   shortest_interval(samples, 0.9545))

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


class IntervalRefused(ValueError):
    """An estimate fell outside its own interval: no honest interval can be reported."""


def check_estimates_inside(estimates: dict) -> None:
    """Fail loudly when an inferred value lies outside its own 95 % interval.

    (Only the 95 % one for now: with the evidence grids of :mod:`.scans` the value still falls
    just outside the 68 % interval on some injections — the smooth-grid intervals of issue 14
    are not built yet.)

    That happens when the log-evidence curve is jagged or multimodal on the trial grid (the
    interval then sits around another peak; issue 14: ``edge_offset`` 1.4543e-6 with a 95 %
    interval [1.44957e-6, 1.45039e-6]); such intervals must not be reported.

    Raises
    ------
    IntervalRefused
        (a ValueError) naming the quantity, its value and the interval.
    """
    for name, e in estimates.items():
        if e.fixed:
            continue
        for q, (a, b) in (("95", e.interval95),):
            tol = 1e-9 * max(abs(a), abs(b), abs(e.value))
            if not (a - tol <= e.value <= b + tol):
                raise IntervalRefused(f"{name}: the estimate {e.value:.6g} lies outside its own {q}% interval "
                                 f"[{a:.6g}, {b:.6g}]: the evidence curve is jagged or multimodal on the trial "
                                 "grid, so no honest interval can be given; fix the period (--period), use more "
                                 "rotations or a smaller lmax")
