"""Simulation-based intervals at the estimate (workers/inference/injections.py, issue 14).

Outside references: rotation invariance of the catalogue's angular separations, the closed-form
Student-t prediction quantile (scipy.stats.t), the simulator's own point-source forward model for
the replicate rows, and injected truths for the coverage (tests/test_infer.py's city injections).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from workers.emission import HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.inference import Estimate, RestFrameRows, infer_planet
from workers.inference.injections import (MIN_INJECTIONS, check_injections, random_orientation, replicate_rows,
                                          widen)
from workers.spectrogram import synthesize

from test_infer import inject_city


def _unit(lat, lon):
    return np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=1)


def test_random_orientation_is_a_rotation_or_a_mirrored_one_and_isotropic():
    """Pairwise angular separations are kept (a rigid motion of the sphere); over many draws the
    image of a fixed point averages to the centre (uniform orientation) and half are mirrored."""
    rng = np.random.default_rng(3)
    lat = rng.uniform(-1.2, 1.2, 40)
    lon = rng.uniform(-math.pi, math.pi, 40)
    v = _unit(lat, lon)
    dots = v @ v.T
    images, dets = [], []
    for _ in range(400):
        la, lo = random_orientation(lat, lon, rng)
        w = _unit(la, lo)
        assert np.allclose(w @ w.T, dots, atol=1e-12)
        M, *_ = np.linalg.lstsq(v, w, rcond=None)  # w = v M
        dets.append(np.linalg.det(M))
        images.append(w[0])
    assert np.allclose(np.abs(dets), 1.0, atol=1e-9)
    assert 0.4 < np.mean(np.array(dets) < 0) < 0.6  # mirrored half the time
    assert np.linalg.norm(np.mean(images, axis=0)) < 4 / math.sqrt(400)  # E[R x] = 0 for uniform R


def _rows(n_per=32, n_rot=3, n_chan=32, snr=50.0, seed=0):
    planet = Planet(6.371e6, 20 * 3600.0, math.radians(30), 0.0)
    times = TimeGrid(0.0, planet.period / n_per, n_rot * n_per)
    freqs = FrequencyGrid.symmetric(1.25 * planet.doppler_span, n_chan)
    sig = synthesize(np.array([0.0]), np.array([0.3]), np.array([1.0]), HorizonBeam(), planet, times, freqs)
    sigma = sig.max() / snr
    rng = np.random.default_rng(seed)
    return RestFrameRows(sig + rng.normal(0, sigma, sig.shape), times.centers, times.step, freqs,
                         np.full(times.n, sigma)), planet, times, freqs


def test_replicate_rows_are_the_forward_model_scaled_to_the_data_power_with_its_noise():
    """The replicate equals synthesize() on the same rows, scaled to the data's total power, plus
    noise of the recorded σ (checked from the replicate minus that reference). Rows with a gap
    (a lattice with holes) are re-made on the same rows."""
    rows, planet, times, freqs = _rows()
    keep = np.r_[0:30, 40:rows.n]  # a gap of 10 rows
    rows = dataclasses.replace(rows, power=rows.power[keep], time=rows.time[keep], noise_sigma=rows.noise_sigma[keep])
    lat, lon, p = np.array([0.2, -0.4]), np.array([1.0, 2.5]), np.array([0.7, 0.3])
    rep = replicate_rows(rows, HorizonBeam(), planet, lat, lon, p, np.random.default_rng(1))
    ref = synthesize(lat, lon, p, HorizonBeam(), planet, times, freqs)[keep]
    ref *= rows.power.sum() / ref.sum()
    resid = rep.power - ref
    assert rep.power.shape == rows.power.shape and np.array_equal(rep.time, rows.time)
    assert np.std(resid) == pytest.approx(rows.noise_sigma[0], rel=0.05)
    assert abs(np.mean(resid)) < 5 * rows.noise_sigma[0] / math.sqrt(resid.size)


def test_widen_gives_student_t_prediction_intervals_joined_with_the_curve_intervals():
    """Half-width t_{K−1}(q)·rms·√(1+1/K) (scipy.stats.t, q the one-sided 68.27/95.45 % levels),
    relative for the span, absolute for the tilt; the curve interval is kept where it is wider;
    the tilt is clipped to [0, 89°]; σ ≥ the rms; the estimate stays inside."""
    K = 9
    d_tilt = np.radians(np.array([-6, -3, -1, 0, 1, 2, 4, 6, 9], float))
    d_span = np.full(K, 0.02)
    est = {"tilt": Estimate(math.radians(80), math.radians(1), (math.radians(79), math.radians(81)),
                            (math.radians(70), math.radians(82))),
           "doppler_span": Estimate(1.0e-6, 1e-9, (0.999e-6, 1.001e-6), (0.99e-6, 1.2e-6))}
    out = widen(est, {"tilt": d_tilt, "doppler_span": d_span}, hi_tilt=math.radians(89))
    rms = math.sqrt(np.mean(d_tilt ** 2))
    for name, q in (("interval68", 0.8413447), ("interval95", 0.9772499)):
        w = stats.t.ppf(q, K - 1) * rms * math.sqrt(1 + 1 / K)
        a, b = getattr(out["tilt"], name)
        assert a == pytest.approx(min(math.radians(80) - w, getattr(est["tilt"], name)[0]), rel=1e-6)
        assert b == pytest.approx(min(math.radians(89), max(math.radians(80) + w, getattr(est["tilt"], name)[1])))
        ws = stats.t.ppf(q, K - 1) * 0.02 * math.sqrt(1 + 1 / K) * 1.0e-6
        a, b = getattr(out["doppler_span"], name)
        assert a == pytest.approx(1.0e-6 - ws, rel=1e-9)
        assert b == pytest.approx(max(1.0e-6 + ws, getattr(est["doppler_span"], name)[1]), rel=1e-9)
    assert out["doppler_span"].interval95[1] == pytest.approx(1.2e-6)  # the wider curve end is kept
    assert out["tilt"].interval95[1] == pytest.approx(math.radians(89))
    assert out["tilt"].sigma == pytest.approx(rms) and out["doppler_span"].sigma == pytest.approx(0.02e-6)


@pytest.mark.parametrize("bad", [0 + MIN_INJECTIONS - 1, -1, True, 2.5, "8"])
def test_bad_injection_counts_get_a_one_line_error_naming_the_field_and_range(bad):
    rows, *_ = _rows()
    with pytest.raises(ValueError) as e:
        check_injections(rows, bad)
    msg = str(e.value)
    assert msg.startswith("injections:") and f">= {MIN_INJECTIONS}" in msg and "\n" not in msg


def test_injections_refuse_rows_with_a_known_axis_and_rows_off_the_lattice():
    rows, *_ = _rows()
    known = dataclasses.replace(rows, azimuth=np.zeros(rows.n), tilt=np.full(rows.n, 0.3))
    with pytest.raises(ValueError, match="injections: .*fixed, unknown axis"):
        check_injections(known, 8)
    t = rows.time.copy()
    t[5] += 0.3 * rows.step
    with pytest.raises(ValueError, match="injections: .*lattice"):
        check_injections(dataclasses.replace(rows, time=t), 8)
    with pytest.raises(ValueError, match="injections:"):  # before any inference runs
        infer_planet(known, HorizonBeam(), 3, injections=2)


@pytest.mark.slow
def test_injected_intervals_are_deterministic_contain_the_curve_intervals_and_the_truth():
    """Same seed → identical output (the replicate maps and noise come from the seed); the
    widened intervals contain the curve-based ones; on a city injection at SNR 100, where the
    curve-based tilt interval misses (the case is one of the 12 in the issue's table), the
    injected 95 % intervals hold the truth of tilt, span, radius and emission edge."""
    rows, truth = inject_city(100, 107007)
    base = infer_planet(rows, HorizonBeam(), 5, seed=2)
    a = infer_planet(rows, HorizonBeam(), 5, injections=6, seed=2)
    b = infer_planet(rows, HorizonBeam(), 5, injections=6, seed=2)
    assert not base.estimates["tilt"].interval95[0] <= truth["tilt"] <= base.estimates["tilt"].interval95[1]
    for q in ("tilt", "doppler_span", "radius", "edge_offset"):
        ea, eb, e0 = a.estimates[q], b.estimates[q], base.estimates[q]
        assert (ea.interval68, ea.interval95, ea.sigma) == (eb.interval68, eb.interval95, eb.sigma)
        assert ea.value == e0.value
        assert ea.interval95[0] <= e0.interval95[0] and ea.interval95[1] >= e0.interval95[1]
        assert ea.interval95[0] <= truth[q] <= ea.interval95[1], (q, ea, truth[q])
    assert a.info["injections"]["n"] == 6 and a.info["injections"]["n_used"] <= 6
    assert a.estimates["rotation_period"] == base.estimates["rotation_period"]


def test_replicates_of_rows_without_a_recorded_sigma_take_the_fitted_noise_scale():
    """Unit-weight rows (no σ recorded): the replicate's noise is the σ the evidence fitted,
    not the data minus another map's signal (which is mostly signal); none given is an error."""
    rows, planet, times, freqs = _rows()
    bare = dataclasses.replace(rows, noise_sigma=None)
    lat, lon, p = np.array([0.2, -0.4]), np.array([1.0, 2.5]), np.array([0.7, 0.3])
    ref = synthesize(lat, lon, p, HorizonBeam(), planet, times, freqs)
    ref *= bare.power.sum() / ref.sum()
    rep = replicate_rows(bare, HorizonBeam(), planet, lat, lon, p, np.random.default_rng(1), noise_sigma=0.3 * rows.noise_sigma[0])
    assert np.std(rep.power - ref) == pytest.approx(0.3 * rows.noise_sigma[0], rel=0.05)
    with pytest.raises(ValueError, match="injections: .*no noise sigma"):
        replicate_rows(bare, HorizonBeam(), planet, lat, lon, p, np.random.default_rng(1))


def test_span_and_radius_lower_bounds_never_fall_below_the_edge():
    """Issue 25: b = e / cos(latitude) >= e at any tilt, so a widened span or radius interval may not
    reach below the edge's own bound (the default product at SNR 200 had a radius 95 % interval
    [0, 14083] km). Outside reference: R = c e P / 2 pi computed here."""
    from workers.inference.driver import _span_floor

    c = 299_792_458.0
    P = Estimate(86164.0, 10.0, (86150.0, 86170.0), (86140.0, 86180.0))
    e = Estimate(1.5e-6, 1e-9, (1.499e-6, 1.501e-6), (1.498e-6, 1.502e-6))
    b = Estimate(1.6e-6, 6e-7, (1.0e-6, 2.2e-6), (0.0, 3.0e-6))
    R = Estimate(6.5e6, 2.5e6, (4.0e6, 9.0e6), (0.0, 1.4e7))
    out = _span_floor({"rotation_period": P, "edge_offset": e, "doppler_span": b, "radius": R})
    assert out["doppler_span"].interval95[0] == pytest.approx(1.498e-6)
    assert out["doppler_span"].interval68 == (1.499e-6, 2.2e-6)
    assert out["radius"].interval95[0] == pytest.approx(c * 1.498e-6 * 86140.0 / (2 * math.pi))
    assert out["radius"].interval95[1] == 1.4e7 and out["radius"].value == 6.5e6
