"""One trade-study grid point (a Dask task): its noise, its posterior and its map-quality metrics.

Block noise is drawn exactly as a campaign block's (``SeedSequence([seed, block])``,
:func:`workers.blocks.block_noise`), corrected and folded like the signal, and enters
the cached normal equations linearly (:func:`workers.study_metrics.noisy_normal_equations`);
the map is solved exactly as the campaign's (:func:`workers.inversion.regularized.solve_map`,
as :func:`mission.campaign.mapping.invert_to_store`: fitted at the campaign's internal
degree ``fit_lmax`` of the forward product, the modes above lmax integrated out) and scored
(:func:`workers.study_metrics.point_metrics`) over the modes the geometry constrains (the
noise-free inversion's constrained set, kept in the forward product). The noise scale
follows the campaign's rule: ``StudySpec.noise_scale = "estimated"`` (default) is a campaign
with ``inversion.noise_scale = "estimated"`` (σ sets the relative weights, the evidence
fits the scale, so structure the model cannot represent at high SNR is not over-fitted);
``"known"`` is ``inversion.noise_scale = "known"`` (σ taken as exact). Either way a point is
its campaign's map for the same seed (tested). Drawing a block's noise costs less than a
task, so noise is drawn inside the point task; the expensive per-block work (synthesis) is
one task per block.

The forward product comes from :mod:`mission.study.forward`; the optional maps are written
to the point's own chunk of the store (:func:`mission.study.store._write_maps`).
"""
from __future__ import annotations

import numpy as np

from .forward import ForwardProduct, load_forward, truth_of
from .store import _write_maps


def stacked_noise(fp: ForwardProduct, sigma: float, seed: int, kind: str = "gaussian", dof=None) -> np.ndarray:
    """Σ of the corrected, folded noise rows per phase bin, each weighted by its block's relative
    weight (:func:`mission.study.forward.block_weights`) — each block's noise drawn exactly as
    :func:`workers.blocks.compute_block` draws it (``SeedSequence([seed, block])``, σ_b = σ/√w_b)."""
    from workers.blocks import block_noise
    from workers.grids import FrequencyGrid
    from workers.stacking import correct_rows, fold

    rest = FrequencyGrid(*fp.rest)
    b = fp.blocks
    weight = b.get("weight", np.ones(len(b["index"])))  # a network's blocks: σ_b = σ/√w_b, folded with w_b
    out = np.zeros_like(fp.signal_sum)
    for j in range(len(b["index"])):
        n, w = int(b["n_time"][j]), float(weight[j])
        noise = block_noise((n, fp.n_chan), sigma / np.sqrt(w), seed, int(b["index"][j]), kind, dof)
        rows = correct_rows(noise, float(b["freq_start"][j]), rest.step, b["beta"][j, :n], rest)
        out += fold(rows, b["fold_phase"][j, :n], w, fp.n_phase)[0]
    return out


def _resampling_factors(fp: ForwardProduct) -> np.ndarray:
    """:func:`workers.stacking.resampling_variance` of every row of the campaign's blocks."""
    from workers.grids import FrequencyGrid
    from workers.stacking import resampling_variance

    rest = FrequencyGrid(*fp.rest)
    b = fp.blocks
    return np.concatenate([resampling_variance(float(b["freq_start"][j]), rest.step,
                                               b["beta"][j, :int(b["n_time"][j])], rest)
                           for j in range(len(b["index"]))] or [np.ones(0)])


def solve_point(fp: ForwardProduct, sigma: float, seed: int, kind: str = "gaussian", dof=None, *,
                known_noise: bool = False):
    """Map of one grid point, l ≤ ``fp.lmax``: (InversionResult, noise-free stack, row counts).

    ``known_noise``: σ taken as exact (a campaign's ``inversion.noise_scale = "known"``); else
    the evidence fits the noise scale (``"estimated"``), as the campaign's map does."""
    from workers.inversion.regularized import solve_map
    from workers.stacking import effective_data_count
    from workers.study_metrics import noisy_normal_equations

    count = fp.count
    good = count > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        noise = np.where(good[:, None], stacked_noise(fp, sigma, seed, kind, dof) / np.where(good, count, 1.0)[:, None], 0.0)
    signal = fp.signal
    kernel = fp.kernel()
    ne = noisy_normal_equations(fp.normal_equations(), signal, noise, fp.times(), kernel, count, sigma,
                                known=known_noise)
    ne.n_data = effective_data_count(ne.n_data, _resampling_factors(fp))  # as mission.campaign.mapping does
    result = solve_map(ne, kernel, fp.lmax)  # the campaign's solve (mission.campaign.mapping.invert_to_store)
    return result, signal, count


def point_task(store: str, p: dict, fwd) -> tuple[int, dict]:
    """Dask task: one grid point's metrics (and, optionally, its maps written to the store)."""
    from workers.study_metrics import point_metrics

    fp = fwd if isinstance(fwd, ForwardProduct) else load_forward(store, fwd)
    result, signal, count = solve_point(fp, p["sigma"], p["seed"], p["kind"], p["dof"],
                                        known_noise=p["noise_scale"] == "known")
    m = point_metrics(result, truth_of(fp.catalog, fp.min_population, fp.lmax), signal=signal, row_weight=count,
                      sigma=p["sigma"], modes=fp.modes, top_n=p["top_n"], radius=p["radius"], mirror=fp.mirror,
                      significance=p["significance"], n_lat=p["grid_lat"])
    if p["map_lat"]:
        _write_maps(store, tuple(p["index"]), result, p["map_lat"])
    return p["flat"], m
