"""Simulation-based intervals at the estimate: the spread of the estimator on clumpy maps (step 7).

Why. The evidence marginalises a map of degree ≤ l_max. Point-like transmitters (cities) put
power at every degree, and at high SNR that structure moves the maximum: the tilt by 10–30° at
l_max 5, SNR 100, far beyond what the residual temperature of :mod:`.calibration` measures (it
sees the residual *after* the fit, where the estimate has already absorbed the part along its
own template). The bias belongs to the map,
not to the noise, so only maps can measure it.

Method (a parametric bootstrap of the whole estimator). At the estimate (P̂, ê, β̂) the
rows are re-made K times from a catalogue of point transmitters (default: the GeoNames cities
≥ 100,000, the simulator's default source model) turned by a uniformly random rotation of the
sphere and mirrored in the equator half the time, through the simulator's point-source forward
model (:func:`workers.spectrogram.synthesize`, paper Eqs. 1–5 and 10) on the same time rows
and channels; the signal is scaled to the data's total power and the recorded noise σ is added.
Each replicate is inferred by the same maximiser (:func:`~.driver._infer` with ``point_only``:
period held at P̂, no temperatures, curves or draws, at l_max ≤ :data:`~.driver.INJECTION_LMAX`,
one kernel cache for all replicates) and its error against its known truth is kept: absolute for the tilt and the
sub-observer latitude [rad], relative for the edge, the Doppler span and the radius. With
r the root-mean-square error of the K replicates (bias included), the intervals become

    value ± t_{K−1}(q) · r · √(1 + 1/K)        (q = 0.8413, 0.9772: the 68 % and 95 % levels)

(a Student-t prediction interval for one more error, K − 1 degrees of freedom), joined with the
curve-based intervals (the wider of the two at each end), clipped to the physical range of
the tilt, and σ = max(σ_curve, r). The driver then marginalises the edge, span and radius over
the widened tilt along the profile's ridge ê(β) (:func:`~.driver._along_ridge`), the edge's
half-channel systematic term (:data:`~.driver.EDGE_SYSTEMATIC_CHANNELS`) included. Every
interval contains the estimate (a join of intervals that each contain it). The rotation period is held at P̂ in the replicates (its curve covers
on its own) and keeps its curve-based interval.

What it assumes, plainly: that the transmitter map is as clumpy as the catalogue (Earth's
cities). A smoother map makes these intervals conservative; a map clumpier than the catalogue
would still under-cover. Cost: K replicate maximisations (≈ 2.4 s each at l_max 10 on the
default 1200 × 600 product: 16 in 38 s, ``benchmarks/bench_infer.py --default-product``).

Units: SI and radians (as :mod:`.driver`).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import stats

from ..geometry import C_LIGHT, Planet
from ..grids import TimeGrid
from ..spectrogram import synthesize
from .intervals import Estimate, check_estimates_inside
from .rows import RestFrameRows

#: quantities whose replicate error is relative (value/truth − 1); the rest (angles) absolute
RELATIVE = ("edge_offset", "doppler_span", "radius")
#: smallest number of replicates that give a usable spread
MIN_INJECTIONS = 4
#: the one-sided levels of the 68.27 % and 95.45 % intervals
LEVELS = {"interval68": 0.841345, "interval95": 0.97725}


def random_orientation(lat, lon, rng):
    """(lat, lon) [rad] of points after a uniformly random rotation of the sphere, mirrored in the
    equator with probability ½ (the map and its mirror give the same data up to the sign of the
    sub-observer latitude)."""
    from scipy.spatial.transform import Rotation

    xyz = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=1)
    v = Rotation.random(random_state=np.random.default_rng(rng.integers(2 ** 63))).apply(xyz)
    if rng.random() < 0.5:
        v[:, 2] = -v[:, 2]
    return np.arcsin(np.clip(v[:, 2], -1.0, 1.0)), np.arctan2(v[:, 1], v[:, 0])


def _time_lattice(rows: RestFrameRows):
    """(TimeGrid spanning the rows, index of every row in it); rows must lie on one lattice."""
    t = np.asarray(rows.time, float)
    k = np.rint((t - t.min()) / rows.step).astype(int)
    if np.max(np.abs(t - (t.min() + k * rows.step))) > 1e-6 * rows.step:
        raise ValueError("injections: the rows' times are not on one lattice of their time step, so they "
                         "cannot be re-made by the forward model; use injections=0")
    return TimeGrid(float(t.min()) - 0.5 * rows.step, rows.step, int(k.max()) + 1), k


def replicate_rows(rows: RestFrameRows, model, planet: Planet, lat, lon, power, rng,
                   noise_sigma: float | None = None) -> RestFrameRows:
    """The rows re-made from point transmitters (lat, lon [rad], power) on ``planet``: the same
    times, channels and noise σ (the recorded one, else ``noise_sigma``: the noise scale the
    evidence fitted at the estimate), the signal scaled to the data's total power."""
    grid, k = _time_lattice(rows)
    sig = synthesize(lat, lon, power, model, planet, grid, rows.freqs)[k]
    data_total, sig_total = float(np.sum(rows.power)), float(np.sum(sig))
    if not (data_total > 0 and sig_total > 0):
        raise ValueError("injections: the data carry no net power to scale the replicates to")
    sig *= data_total / sig_total
    if rows.noise_sigma is not None:
        sigma = np.asarray(rows.noise_sigma, float)
    elif noise_sigma is not None and np.isfinite(noise_sigma) and noise_sigma >= 0:
        sigma = np.full(rows.n, float(noise_sigma))
    else:
        raise ValueError("injections: the rows record no noise sigma and no fitted noise scale was given")
    noisy = sig + rng.normal(0.0, 1.0, sig.shape) * sigma[:, None]
    return dataclasses.replace(rows, power=noisy)


def check_injections(rows: RestFrameRows, n_injections) -> None:
    """Raise a one-line ValueError unless K = ``n_injections`` ≥ :data:`MIN_INJECTIONS` can be run on ``rows``."""
    if isinstance(n_injections, bool) or not (isinstance(n_injections, (int, np.integer))
                                              and n_injections >= MIN_INJECTIONS):
        raise ValueError(f"injections: must be an integer >= {MIN_INJECTIONS} (or 0: off), got {n_injections!r}")
    if rows.axis_known:
        raise ValueError("injections: the simulation-based intervals need one fixed, unknown axis (a distant "
                         "observer); these rows carry the axis per row")
    _time_lattice(rows)


def injection_errors(rows: RestFrameRows, model, estimates: dict, n_injections: int, infer, *, seed: int = 0,
                     catalogue=None, noise_sigma: float | None = None, on_progress=None) -> dict:
    """Replicate errors of the estimator at ``estimates`` (module notes): {quantity: array (K,)}.

    ``catalogue``: a :class:`~workers.transmitters.Transmitters` (default: cities ≥ 100,000);
    ``infer``: the estimator, ``infer(rows, period) -> PlanetInference`` (:func:`~.driver.infer_planet`
    passes itself, period held, no temperatures); ``noise_sigma``: the fitted noise scale, used
    when the rows record no σ; ``on_progress(k, K)`` before the first (k = 0) and after each replicate.
    """
    check_injections(rows, n_injections)
    if catalogue is None:
        from ..transmitters import cities
        catalogue = cities(100_000)
    P = estimates["rotation_period"].value
    beta = estimates["tilt"].value
    truth = {"edge_offset": estimates["edge_offset"].value, "tilt": beta, "sub_observer_latitude": beta,
             "doppler_span": estimates["doppler_span"].value}
    truth["radius"] = C_LIGHT * truth["doppler_span"] * P / (2 * math.pi)
    planet = Planet(truth["radius"], P, beta, 0.0)
    rng = np.random.default_rng([int(seed), 14])
    power = np.asarray(catalogue.power, float) / float(np.sum(catalogue.power))
    errors = {q: [] for q in truth}
    failed = 0
    if on_progress is not None:
        on_progress(0, int(n_injections))
    for k in range(int(n_injections)):
        lat, lon = random_orientation(np.asarray(catalogue.lat, float), np.asarray(catalogue.lon, float), rng)
        rep = replicate_rows(rows, model, planet, lat, lon, power, rng, noise_sigma)
        try:
            est = infer(rep, P).estimates
        except ValueError:  # a replicate the estimator refuses: no error measured (reported as n_used)
            failed += 1
        else:
            for q, t in truth.items():
                v = est[q].value
                errors[q].append(v / t - 1.0 if q in RELATIVE else v - t)
        if on_progress is not None:
            on_progress(k + 1, int(n_injections))
    if int(n_injections) - failed < MIN_INJECTIONS:
        raise ValueError(f"injections: only {int(n_injections) - failed} of {n_injections} replicates could be "
                         "inferred; the estimate is too uncertain to calibrate by injection")
    return {q: np.asarray(v, float) for q, v in errors.items()}


def widen(estimates: dict, errors: dict, lo_tilt: float = 0.0, hi_tilt: float = math.pi / 2) -> dict:
    """Estimates whose intervals cover the replicate spread (module notes); others unchanged."""
    out = dict(estimates)
    for q, d in errors.items():
        e = estimates[q]
        K = d.size
        rms = float(np.sqrt(np.mean(d * d)))
        scale = abs(e.value) if q in RELATIVE else 1.0
        new = {}
        for name, level in LEVELS.items():
            w = float(stats.t.ppf(level, K - 1)) * rms * math.sqrt(1.0 + 1.0 / K) * scale
            a, b = getattr(e, name)
            a, b = min(a, e.value - w), max(b, e.value + w)
            if q in ("tilt", "sub_observer_latitude"):
                a, b = max(a, lo_tilt), min(b, hi_tilt)
            elif q in RELATIVE:  # positive quantities (a relative error below −100 % is no value)
                a = max(a, 0.0)
            new[name] = (a, b)
        out[q] = Estimate(e.value, max(e.sigma, rms * scale), new["interval68"], new["interval95"], e.fixed)
    check_estimates_inside(out)
    return out
