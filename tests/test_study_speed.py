"""Issue 28, ground study speed: the eigen-decompositions a study point's solve needs are shared
by every point of one forward product, and the covariance is formed only for the reported modes.

The point of partial rotational-phase coverage (a ground site; here a 12-h block of a 24-h
rotation) has a dense normal matrix — the gaps couple the azimuthal orders — so each of its
solves used to eigen-decompose (fit_lmax + 1)² × (fit_lmax + 1)² matrices for every prior
slope and candidate degree. The checks: the shared path gives the old path's metrics, and the
posterior it returns is the closed-form Gaussian posterior computed here with ``numpy.linalg``.
"""
import dataclasses
import math

import numpy as np
import pytest

from mission.study import StudySpec, example_study, plan_study, point_task
from mission.study.run import _point_payload, compute_forward


def partial_coverage_study() -> StudySpec:
    """The distant Earth twin seen for 12 h of each 24-h rotation, two EIRPs (one forward product)."""
    base = example_study().base.model_dump(mode="json")
    base["target"]["distance"] = 10.0
    base["observation"].update(block_duration="12 h", channels=24, time_step=SIDEREAL_S / 48)
    base["inversion"]["lmax"] = 4
    return StudySpec.model_validate({"name": "partial", "base": base, "replicates": 1,
                                     "axes": {"eirp_per_person": ["300 W", "30000 W"]}})


SIDEREAL_S = 23.9344696 * 3600


@pytest.fixture(scope="module")
def partial():
    plan = plan_study(partial_coverage_study())
    assert len(plan.forward_keys) == 1
    fp = compute_forward(plan, plan.forward_keys[0])
    return plan, fp


def test_partial_coverage_couples_every_order(partial):
    """The case the shared path is for: H is one dense block (else the test would not exercise it)."""
    from workers.inversion.posterior import coupling_blocks

    _, fp = partial
    assert len(coupling_blocks(fp.H, fp.fit_lmax)) == 1
    assert fp.fit_lmax > fp.lmax  # the covariance's leading block is a strict subset


def test_shared_decompositions_give_the_old_paths_metrics(partial, monkeypatch):
    """Every point's metrics with the forward product's decompositions equal those of the old
    path (each solve decomposing its own H, no shared dict) to rounding; the shared path keeps
    every decomposition it makes (a degree the noise-free solve did not need is made once), so
    solving the point again decomposes nothing above the reported block."""
    plan, fp = partial
    assert fp.eigen, "the forward task's noise-free solve fills the shared decompositions"
    calls = []
    eigh = np.linalg.eigh
    monkeypatch.setattr(np.linalg, "eigh", lambda a, *k, **kw: calls.append(a.shape) or eigh(a, *k, **kw))
    old_fp = dataclasses.replace(fp, eigen=None)
    for p in plan.points:
        payload = _point_payload(plan, p)
        point_task("unused", payload, fp)
        calls.clear()
        _, new = point_task("unused", payload, fp)
        big = [s for s in calls if s[0] > (fp.lmax + 1) ** 2]
        assert not big, f"shared path decomposed {big} again"
        _, old = point_task("unused", payload, old_fp)
        assert [s for s in calls if s[0] > (fp.lmax + 1) ** 2], "the old path decomposes its own H"
        for k, v in old.items():
            if isinstance(v, float) and math.isfinite(v):
                assert new[k] == pytest.approx(v, rel=1e-7, abs=1e-10), k
            elif isinstance(v, np.ndarray):
                np.testing.assert_allclose(new[k], v, rtol=1e-7, atol=1e-10 * (np.abs(v).max() or 1))
            else:
                assert new[k] == v or (v != v and new[k] != new[k]), k


def test_reported_block_equals_the_closed_form_posterior(partial):
    """The posterior of l ≤ lmax from a dense H equals, at the same hyperparameters, the Gaussian
    posterior written here: mean (βH + Λ⁻¹)⁻¹ β r and covariance (βH + Λ⁻¹)⁻¹ (its leading block),
    Λ = τ² diag((l + 1)^(−p) × (1 for m = 0, ½ else)); with a scaled H (a point at another σ)
    through the shared decompositions as well."""
    from workers.harmonics import lm_arrays, n_coeffs
    from workers.inversion.posterior import ne_blocks, solve_one

    _, fp = partial
    for scale in (1.0, 1e-3):
        ne = dataclasses.replace(fp.normal_equations(), H=fp.H * scale, rhs=fp.rhs * scale, dWd=fp.dWd * scale,
                                 eigen_scale=scale)
        post = solve_one(ne, 2.0, ne_blocks(ne), 0.5, True, bound_tau2=True, lmax_out=fp.lmax)
        l, m = lm_arrays(fp.fit_lmax)
        lam_inv = 1.0 / (post.tau2 * (l + 1.0) ** -2.0 * np.where(m == 0, 1.0, 0.5))
        beta = 1.0 / post.noise_scale ** 2
        prec = beta * ne.H + np.diag(lam_inv)
        cov = np.linalg.inv(prec)
        mean = np.linalg.solve(prec, beta * ne.rhs)
        n = n_coeffs(fp.lmax)
        assert post.lmax == fp.lmax and post.cov.shape == (n, n)
        np.testing.assert_allclose(post.mean, mean[:n], rtol=1e-6, atol=1e-9 * np.abs(mean[:n]).max())
        np.testing.assert_allclose(post.cov, cov[:n, :n], rtol=1e-6, atol=1e-9 * np.abs(np.diag(cov[:n, :n])).max())
