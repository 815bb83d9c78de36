"""Null space, effective rank and condition number against an SVD of the forward operator
built here column by column with the simulator (synthesize_catalog of each real basis map
on a grid), not with the inversion's kernels (issue 14)."""
import math

import numpy as np
import pytest

from workers.emission import HorizonBeam
from workers.geometry import Planet
from workers.grids import FrequencyGrid, TimeGrid
from workers.harmonics import lm_arrays
from workers.inversion import invert_regularized
from workers.inversion.conditioning import NEAR_NULL, phase_coverage
from workers.map_product import map_dataset
from workers.spectrogram import synthesize_catalog
from workers.transmitters import LatLonGrid, ylm_map


def simulator_operator(lmax, planet, times, freqs, grid=LatLonGrid(120, 240)):
    """Columns = simulated spectrograms of the real basis maps B_lm (kernels.py notes:
    B_l0 = Re Y_l0, B_{l,m} = 2 Re Y_lm, B_{l,-m} = -2 Im Y_lm)."""
    l, m = lm_arrays(lmax)
    cols = []
    for li, mi in zip(l, m):
        term = f"{li},0,re" if mi == 0 else (f"{li},{mi},re,2" if mi > 0 else f"{li},{-mi},im,-2")
        cols.append(synthesize_catalog(ylm_map(term, grid), HorizonBeam(), planet, times, freqs))
    return np.stack(cols, axis=-1)  # (n_t, n_chan, n)


def ours(lmax, planet, times, freqs, mask=None):
    d = np.ones((times.n, freqs.n))
    return invert_regularized(d, times, freqs, planet, HorizonBeam(), lmax, noise_sigma=1.0, fit_lmax=lmax,
                              noise_scale="known", mask=mask)


def _check(r, A):
    """Effective rank = count of relative singular values > NEAR_NULL; the grid lifts the
    near-null ones by ~1e-3, so directions within 2x of the threshold may fall either way."""
    s = np.linalg.svd(A.reshape(-1, A.shape[-1]), compute_uv=False)
    rel = s / s[0]
    assert int(np.sum(rel > 2 * NEAR_NULL)) <= r.info["effective_rank"] <= int(np.sum(rel > NEAR_NULL / 2))
    return s


@pytest.mark.parametrize("tilt", [0, 30, 60])
def test_rank_matches_simulator_svd(tilt):
    lmax = 4
    planet = Planet(tilt=math.radians(tilt))
    freqs, times = FrequencyGrid.symmetric(2e-6, 40), TimeGrid.rotations(planet.period, 48)
    A = simulator_operator(lmax, planet, times, freqs)
    r = ours(lmax, planet, times, freqs)
    s = _check(r, A)
    # the well-conditioned part of the spectrum agrees to the grid's discretisation (~1-2%)
    from workers.inversion.conditioning import conditioning
    from workers.inversion import design_matrix, response_kernel
    mine = conditioning(design_matrix(response_kernel(lmax, planet, HorizonBeam(), freqs), times).T
                        @ design_matrix(response_kernel(lmax, planet, HorizonBeam(), freqs), times))
    k = int(np.sum(s / s[0] > 0.05))  # the well-determined part of the spectrum
    assert np.allclose(mine["singular_values"][:k], s[:k], rtol=0.05)
    assert mine["effective_rank"] == r.info["effective_rank"]
    ds = map_dataset(r, n_lat=19, n_lon=36, tilt=planet.tilt)
    assert ds.attrs["effective_rank"] == r.info["effective_rank"] and ds.attrs["condition_number"] >= 1
    if tilt == 0:
        assert "odd l+m" in ds.attrs["null_space"]
    else:
        # both never-seen caps are named: south of s − 90° never rises, north of 90° + γ − s
        # never sets into the horizon beam (γ = 2.9°)
        assert f"south of -{90 - tilt:.1f} deg (they never rise)" in ds.attrs["null_space"]
        assert f"north of +{92.9 - tilt:.1f} deg (they always stay above the beam)" in ds.attrs["null_space"]


@pytest.mark.parametrize("case", ["quarter", "gaps"])
def test_rank_drops_with_partial_coverage(case):
    lmax = 4
    planet = Planet(tilt=math.radians(30))
    freqs, times = FrequencyGrid.symmetric(2e-6, 40), TimeGrid.rotations(planet.period, 48)
    ph = (times.centers % planet.period) / planet.period
    mask = ph < 0.25 if case == "quarter" else (ph * 4) % 1 >= 0.3  # 0.25 rotation, or 30% in 4 gaps
    A = simulator_operator(lmax, planet, times, freqs)
    full, part = ours(lmax, planet, times, freqs), ours(lmax, planet, times, freqs, mask)
    _check(part, A[mask])
    assert part.info["effective_rank"] <= full.info["effective_rank"]
    assert part.info["condition_number"] > full.info["condition_number"]
    assert part.info["phase_coverage"] == pytest.approx(mask.mean(), abs=1e-3)
    assert phase_coverage(times, planet.period) == 1.0
    assert np.count_nonzero(part.constrained) < np.count_nonzero(full.constrained)
    ds = map_dataset(part, n_lat=19, n_lon=36, tilt=planet.tilt)
    assert "of the rotation phase observed" in ds.attrs["null_space"]
