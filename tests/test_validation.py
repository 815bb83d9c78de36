"""The reduced validation matrix (issue 25), one test per cell, under ``-m slow``.

``benchmarks/validate.py`` defines the cells, runs the real commands and judges them against
references from outside the project (``scipy.special.sph_harm_y`` catalogue truth, astropy's
range rate to the Moon); ``python benchmarks/validate.py`` prints the full table. The rule
each cell enforces: right within its stated σ, or flagged (README "Validation matrix").
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "validate.py"
_spec = importlib.util.spec_from_file_location("technomap_validate", _PATH)
validate = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = validate  # dataclasses look their module up there
_spec.loader.exec_module(validate)

_TRUTH: dict = {}


def test_map_scores_judge_against_an_outside_truth():
    """The harness itself: a perfect map scores 1 and full coverage; a wrong one fails (fast)."""
    import numpy as np

    truth = validate.catalogue_truth(4)
    sigma = np.full(truth.shape, 1e3)
    lmax = 4
    m = np.arange(-lmax, lmax + 1)[None, :] * np.ones((lmax + 1, 1), int)
    l = np.arange(lmax + 1)[:, None] * np.ones((1, 2 * lmax + 1), int)
    mask = np.where(np.abs(m) <= l, ((l >= 1) & (np.abs(m) <= l)).astype(int), -1)
    good = validate.map_scores(truth, sigma, mask, truth)
    assert good["correlation"] > 0.999999 and good["coverage1"] == 1.0
    bad = validate.map_scores(-truth, sigma * 1e-6, mask, truth)
    assert bad["correlation"] < -0.99 and bad["coverage2"] == 0.0
    none = validate.map_scores(truth, sigma, np.zeros_like(mask), truth)
    assert none["n_constrained"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("cell", validate.cells(quick=True), ids=lambda c: c.name)
def test_cell_is_right_or_flagged(cell):
    rec = validate.run_cell(cell, _TRUTH)
    assert rec.verdict in ("ok", "flagged"), f"{cell.name}: {rec.reason} {rec.figures}"
