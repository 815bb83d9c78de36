"""The map stage: invert a campaign into its store's ``map`` group.

Fixed geometry: the Doppler-corrected stack is inverted as one rotation (paper Eqs. 13–16 for
the analytic method; the regularized least squares of :mod:`workers.inversion.regularized`
otherwise). Varying geometry (Earth seen from the Moon): per-block normal equations, each with
its own axis (θ, φ) and rotation phase, are built on the workers and reduced in a fixed tree,
so no averaging of the geometry is needed.
"""
from __future__ import annotations

import math
import operator

import numpy as np

from workers import campaign_store as cs

from mission.maps.report import draw_map_products

from .planner import CampaignPlan
from .plots import plot_base
from .stacking import stack_inputs, tree_reduce


def varying_geometry(plan) -> bool:
    """True when the axis orientation changes through the campaign (e.g. Earth from the Moon)."""
    tilt = np.concatenate([b.tilt for b in plan.blocks])
    az = np.concatenate([b.azimuth for b in plan.blocks])
    return bool(np.ptp(tilt) > 1e-6 or np.ptp(az) > 1e-6)


def normal_equations_partial(store: str, block: int, lmax: int, rest_args: tuple, model_spec: tuple,
                             planet_args: tuple, segment_s: float, noise_known: bool):
    """Dask task: the normal equations AᵀWA, AᵀWd of one Doppler-corrected block.

    The block is cut into segments of at most ``segment_s`` with their own axis (θ, φ) and
    rotation phase, so a geometry that changes through the campaign (Earth seen from the
    Moon) is modelled sample by sample rather than averaged into a stack.
    """
    from workers.emission import make_model
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.inversion import NormalEquations, response_kernel
    from workers.stacking import correct_rows

    rest = FrequencyGrid(*rest_args)
    model = make_model(model_spec[0], **model_spec[1])
    radius, period = planet_args
    omega = 2 * math.pi / period
    blk = cs.read_block(store, block)
    rows = correct_rows(blk["power"], blk["freq_start"], rest.step, blk["beta"], rest)
    t = blk["time"]
    step = float(t[1] - t[0]) if t.size > 1 else period / 1200
    n_seg = max(1, int(segment_s // step))
    ne = NormalEquations(lmax)
    for i in range(0, t.size, n_seg):
        sl = slice(i, min(t.size, i + n_seg))
        mid = (sl.start + sl.stop - 1) // 2
        planet = Planet(radius, period, float(blk["tilt"][mid]), float(blk["azimuth"][mid]))
        phase0 = float(blk["psi"][mid] - omega * t[mid])
        kernel = response_kernel(lmax, planet, model, rest, phase0=phase0)
        times = TimeGrid(float(t[sl.start] - step / 2), step, sl.stop - sl.start)
        sigma = blk["noise_sigma"] if noise_known else None
        ne.add_block(rows[sl], times, kernel, noise_sigma=sigma)
    return ne


def reduce_normal_equations(plan: CampaignPlan, store: str, client, segment_s: float = 3 * 3600.0):
    """Sum the per-block normal equations on Dask (pairwise on the workers)."""
    spec = plan.spec
    em = spec.emission
    kw = {"beam_width": math.radians(em.beam_width), "line_sigma": em.line_width}
    if em.model == "horizon":
        kw["profile"] = em.beam_profile
    rest_args = (plan.rest.start, plan.rest.step, plan.rest.n)
    known = plan.noise_convention != "none"
    futs = [client.submit(normal_equations_partial, store, b.index, spec.inversion.lmax, rest_args, (em.model, kw),
                          (plan.planet.radius, plan.planet.period), segment_s, known, pure=False)
            for b in plan.blocks]
    return tree_reduce(client, futs, operator.add)


def invert_to_store(plan, store, client=None) -> list[str]:
    """Invert a campaign into the store's ``map`` group (+ PNG).

    Fixed geometry: the Doppler-corrected stack is inverted. Varying geometry (Moon): the
    per-block normal equations, each with its own axis and phase, are reduced on Dask
    (``client``) and solved, so no averaging of the geometry is needed.
    """
    from workers.inversion import invert
    from workers.inversion.regularized import result_from_posterior
    from workers.map_product import map_dataset

    power, times, freqs, planet, sigma, phase0 = stack_inputs(plan, store)
    lmax = plan.spec.inversion.lmax
    method = plan.spec.inversion.method
    good = np.all(np.isfinite(power), axis=1)
    if method == "analytic" and (not good.all() or abs(planet.tilt) > 1e-9):
        method = "regularized"
    known = plan.spec.inversion.noise_scale == "known" and plan.noise_convention != "none"
    if varying_geometry(plan) and client is not None:
        from workers.inversion import response_kernel

        ne = reduce_normal_equations(plan, store, client)
        ne.noise_known = known  # block σ set the relative weights; 'estimated' fits their scale
        kernel = response_kernel(lmax, planet, plan.model, freqs, phase0=phase0)
        result = result_from_posterior(ne.solve(), kernel)
        method = "regularized (per-block geometry)"
    elif method == "regularized":
        from workers.inversion import NormalEquations, response_kernel
        from workers.inversion.regularized import default_fit_lmax, sub_kernel

        # fit above lmax and integrate those modes out (workers.inversion.regularized.default_fit_lmax)
        fit_lmax = default_fit_lmax(lmax, times, freqs, planet)
        kernel = response_kernel(fit_lmax, planet, plan.model, freqs, phase0=phase0)
        data = np.where(good[:, None], power, np.nan)
        rows_sigma = np.where(good, sigma, 1.0) if plan.noise_convention != "none" else None  # masked rows: any σ
        ne = NormalEquations(fit_lmax).add_block(data, times, kernel, noise_sigma=rows_sigma, mask=good)
        ne.noise_known = known
        post = ne.solve().truncate(lmax)
        result = result_from_posterior(post, sub_kernel(kernel, lmax), data, times, planet, plan.model, mask=good)
    else:
        result = invert(power, times, freqs, planet, plan.model, lmax, method=method, phase0=phase0)
    mds = map_dataset(result, freqs=freqs, tilt=planet.tilt,
                      power_unit="population" if plan.spec.transmitters.catalog == "cities" else "1",
                      attrs={"tilt_deg": math.degrees(planet.tilt), "n_blocks": plan.n_blocks})
    source = "per-block normal equations" if method.endswith("geometry)") else "the stack"
    lines = [f"map: {method} inversion of {source}, lmax {lmax}, {mds.attrs['n_constrained']} constrained modes, "
             f"null space: {mds.attrs['null_space']}"]
    try:
        from workers.blocks import cached_catalog
        from workers.harmonics import alm_from_sources
        from mission.maps.report import score_lines

        tx = cached_catalog(plan.spec.transmitters.catalog_spec(), plan.spec.transmitters.min_population)
        lines.extend(score_lines(result, alm_from_sources(tx.lat, tx.lon, tx.power, lmax), mds.attrs,
                                 prefix="map: correlation with the catalogue truth"))
    except ValueError:
        pass
    mds.to_zarr(store, group="map", mode="w", zarr_format=3, consolidated=False)
    base = plot_base(store)
    draw_map_products(mds, f"{base}_map.png", None, lines, f"{plan.spec.name}: {method} map, l <= {lmax}")
    return lines
