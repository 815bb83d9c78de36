"""1-D maximisers and curves of the log evidence (inference step 4); no paper equation.

The period and the edge are maximised conditionally, by bracketing and bounded Brent
(:func:`_maximize`; the evidence in e has cusps where the sharp edge of a channel-integrated
kernel crosses a channel boundary, so parabolas alone are unsafe); the inclination is
*profiled* (the edge re-maximised at each trial latitude, giving the ridge ê(β)). logZ is
even in β_obs (mirror symmetry), so the profile is symmetric about 0 and the interval may be
one-sided [0, x] (``mirror``). :func:`_smooth_curve` tabulates a (calibrated) curve until it has dropped by a set
depth at both ends and is smooth near its global maximum (issue 14); :class:`_Cached` memoises evaluations; :func:`_ridge` maximises a
near-quadratic function by 3-point parabolas. The functions are generic: f is any 1-D callable.
"""
from __future__ import annotations

import math

import numpy as np


class _Cached:
    def __init__(self, f):
        self.f, self.v = f, {}

    def __call__(self, x):
        k = round(float(x), 12)
        if k not in self.v:
            self.v[k] = float(self.f(float(x)))
        return self.v[k]

    def points(self):
        x = np.array(sorted(self.v))
        return x, np.array([self.v[k] for k in x])


def _parabola(xs, ys):
    """Vertex and σ = 1/√(−f'') of a parabola through 3 points (σ = inf if not concave)."""
    if not np.all(np.isfinite(ys)):
        return None, math.inf
    A = np.vstack([np.asarray(xs) ** 2, xs, np.ones(3)]).T
    a, b, _ = np.linalg.solve(A, ys)
    if a >= 0:
        return None, math.inf
    return -b / (2 * a), 1.0 / math.sqrt(-2 * a)


def _maximize(f, x0, h, lo=-math.inf, hi=math.inf, mirror=False, max_iter=60, width=True, xatol=None):
    """Maximise a 1-D function that may have cusps (sharp edges crossing channel edges).

    Walks uphill from ``x0`` in steps ``h`` until the maximum is bracketed, refines it with
    bounded Brent inside the bracket, and measures the width where f has dropped by ½ on
    each side (the profile-likelihood 1σ, robust to non-quadratic curves). Returns
    (x̂, σ̂) — or (x̂, f(x̂)) with ``width=False``; x̂ is always an evaluated point no worse than
    any other evaluated one.
    ``mirror``: f is even about ``lo`` (= 0), so points below it are evaluated by reflection.
    """
    from scipy.optimize import minimize_scalar

    def clip(x):
        return min(abs(x - lo) + lo, hi) if mirror else min(max(x, lo), hi)

    seen = {}

    def g(x):
        x = clip(float(x))
        if x not in seen:
            seen[x] = f(x)
        return seen[x]

    x = clip(float(x0))
    f0 = g(x)
    for _ in range(max_iter):  # bracket
        fp, fm = g(x + h), g(x - h)
        if fp > f0 and fp >= fm and clip(x + h) != x:
            x, f0 = clip(x + h), fp
        elif fm > f0 and clip(x - h) != x:
            x, f0 = clip(x - h), fm
        else:
            break
    a, b = (x - h, x + h) if mirror else (max(x - h, lo), min(x + h, hi))
    if b > a:
        tol = xatol if xatol is not None else 0.02 * h
        res = minimize_scalar(lambda z: -g(z), bounds=(a, b), method="bounded",
                              options={"xatol": max(tol, 1e-12 * max(abs(x), 1.0)), "maxiter": 40})
        if -res.fun > f0:
            x, f0 = clip(float(res.x)), -float(res.fun)
    best = max(seen, key=seen.get)
    x, f0 = best, seen[best]

    def half_width(sign):
        d = h
        for _ in range(30):  # expand until f has dropped by 1/2 (or a bound is hit)
            z = x + sign * d
            if (not mirror and (z < lo or z > hi)) or z > hi:
                return d
            if g(z) < f0 - 0.5:
                break
            d *= 2.0
        else:
            return d
        lo_d, hi_d = 0.5 * d if d > h else 0.0, d
        for _ in range(5):  # bisection on the ½ drop (to ~3 %)
            mid = 0.5 * (lo_d + hi_d)
            if g(x + sign * mid) < f0 - 0.5:
                hi_d = mid
            else:
                lo_d = mid
        return 0.5 * (lo_d + hi_d)

    if not width:
        return float(x), float(f0)
    if width == "parabola":  # through the best point and its nearest evaluated neighbours
        xs = np.array(sorted(seen))
        i = int(np.searchsorted(xs, x))
        if 0 < i < xs.size - 1:
            _, s = _parabola(xs[i - 1:i + 2], [seen[v] for v in xs[i - 1:i + 2]])
            if math.isfinite(s):
                return float(x), float(s)
    s = 0.5 * (half_width(+1) + half_width(-1))
    return float(x), float(max(s, 1e-300))


def _ridge(f, x0, h, lo=-math.inf, hi=math.inf, max_iter=4):
    """Maximum of a near-quadratic f by 3-point parabolas of half-width h: (x̂, σ̂, f(x̂)).

    The vertex value of the bracketing parabola stands in for f(x̂) (exact for a quadratic),
    so one maximisation costs 3 evaluations when x0 is within h of the maximum. Points are
    kept inside [lo + h, hi − h].
    """
    a, b = lo + h, hi - h
    x = float(np.clip(x0, a, b))
    for _ in range(max_iter):
        ys = [f(x - h), f(x), f(x + h)]
        v, s = _parabola([x - h, x, x + h], ys)
        if v is None:
            i = int(np.argmax(ys))
            if i == 1 or not np.isfinite(ys[i]):
                return x, h, ys[1]
            x = float(np.clip(x + (i - 1) * h, a, b))
            continue
        if abs(v - x) <= h:
            return float(v), s, _vertex_value([x - h, x, x + h], ys, v)
        x = float(np.clip(np.clip(v, x - 3 * h, x + 3 * h), a, b))
    ys = [f(x - h), f(x), f(x + h)]
    return x, h, max(ys)


def _vertex_value(xs, ys, v):
    A = np.vstack([np.asarray(xs) ** 2, xs, np.ones(3)]).T
    a, b, c = np.linalg.solve(A, ys)
    return float(a * v * v + b * v + c)


def _smooth_curve(f, x, s, lo=-math.inf, hi=math.inf, temp=1.0, n=11, depth=8.0, max_step=0.5, max_points=21):
    """The calibrated curve g = f/``temp`` on a grid around x fine enough that g is smooth there.

    How the grid is chosen: n points over ±4.5 σ_g (σ_g = s √temp, the calibrated width),
    widened (×2, up to 64×) until g has dropped by ``depth`` below its maximum at both ends
    (or a bound is hit); then, wherever g is within ``depth`` of its maximum, any two
    neighbours whose g differ by more than ``max_step`` get a point between them (bisection,
    up to ``max_points`` in all). The maximum is the largest evaluated point — the global
    maximum over everything evaluated, not the starting x. Returns (grid, g) sorted.
    """
    half = 4.5 * s * math.sqrt(temp)
    pts = {}

    def g(z):
        z = float(z)
        if z not in pts:
            pts[z] = f(z) / temp
        return pts[z]

    for _ in range(7):
        a, b = max(x - half, lo), min(x + half, hi)
        for z in np.linspace(a, b, n):
            g(z)
        top = max(pts.values())
        xs = sorted(pts)
        ok_lo = a <= lo or pts[xs[0]] < top - depth
        ok_hi = b >= hi or pts[xs[-1]] < top - depth
        if ok_lo and ok_hi:
            break
        x = max(pts, key=pts.get)  # widen about the best point so far
        half *= 2.0
    while len(pts) < max_points:
        xs = np.array(sorted(pts))
        ys = np.array([pts[z] for z in xs])
        top = ys.max()
        gap = np.abs(np.diff(ys)) > max_step
        near = np.maximum(ys[:-1], ys[1:]) > top - depth
        wide = np.diff(xs) > 1e-9 * max(abs(x), 1e-300)
        todo = np.flatnonzero(gap & near & wide)
        if todo.size == 0:
            break
        for i in todo[np.argsort(-np.maximum(ys[todo], ys[todo + 1]))][: max_points - len(pts)]:
            g(0.5 * (xs[i] + xs[i + 1]))
    xs = np.array(sorted(pts))
    return xs, np.array([pts[z] for z in xs])
