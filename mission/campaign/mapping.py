"""The map stage: invert a campaign into its store's ``map`` group.

Fixed geometry: the Doppler-corrected stack is inverted as one rotation (paper Eqs. 13–16 for
the analytic method; the regularized least squares of :mod:`workers.inversion.regularized`
otherwise). Varying geometry (Earth seen from the Moon): per-block normal equations, each with
its own axis (θ, φ) and rotation phase, are built on the workers and reduced in a fixed tree,
so no averaging of the geometry is needed.
"""
from __future__ import annotations

import dataclasses
import math
import operator

import numpy as np

from workers import campaign_store as cs
from workers.storage import output_target

from mission.maps.report import draw_map_products

from .planner import CampaignPlan
from .plots import plot_base
from .stacking import stack_inputs, tree_reduce


def stack_data_count(n_data: int, plan) -> int:
    """The stack's count of independent data for a fitted noise scale: ``n_data`` times the mean
    :func:`workers.stacking.resampling_variance` of every row folded into it (the rows are
    Doppler-corrected by resampling, whose correlated noise would otherwise make the fitted σ
    ≈ 0.82 of the white σ; a trade-study point applies the same, ``mission.study.point``)."""
    from workers.stacking import effective_data_count, resampling_variance

    factors = [resampling_variance(b.freq_start, plan.rest.step, b.beta, plan.rest) for b in plan.blocks]
    return effective_data_count(n_data, np.concatenate(factors) if factors else [])


def varying_geometry(plan) -> bool:
    """True when the axis orientation changes through the campaign (e.g. Earth from the Moon)."""
    tilt = np.concatenate([b.tilt for b in plan.blocks])
    az = np.concatenate([b.azimuth for b in plan.blocks])
    return bool(np.ptp(tilt) > 1e-6 or np.ptp(az) > 1e-6)


def normal_equations_partial(store: str, block: int, lmax: int, rest_args: tuple, model_spec: tuple,
                             planet_args: tuple, distance: list, noise_known: bool):
    """Dask task: the normal equations AᵀWA, AᵀWd of one Doppler-corrected block.

    Every row gets its own kernel (:func:`workers.varying_geometry.varying_normal_equations`):
    the axis (θ, φ), rotation phase and observer distance ``distance`` [m per sample] of that
    row, the phase exactly and the rest interpolated from exact kernels an hour apart, so a
    geometry that changes through the campaign (Earth seen from the Moon) is modelled
    sample by sample rather than averaged into a stack (3-h segments were off by up to one
    row of power).
    """
    from workers.emission import make_model
    from workers.grids import FrequencyGrid
    from workers.stacking import correct_rows, effective_data_count, resampling_variance
    from workers.varying_geometry import varying_normal_equations

    rest = FrequencyGrid(*rest_args)
    model = make_model(model_spec[0], **model_spec[1])
    radius, period = planet_args
    blk = cs.read_block(store, block)
    rows = correct_rows(blk["power"], blk["freq_start"], rest.step, blk["beta"], rest)
    t = blk["time"]
    step = float(t[1] - t[0]) if t.size > 1 else period / 1200
    dist = np.asarray(distance, float)[:t.size]
    rho = np.where(np.isfinite(dist), radius / dist, 0.0)
    ne = varying_normal_equations(rows, t, step, lmax, model, rest, blk["psi"], blk["tilt"], blk["azimuth"], rho,
                                  radius, period, blk["noise_sigma"] if noise_known else None,
                                  frame_rate=blk["frame_rate"])
    # resampled rows: their per-channel noise is √(Σw²) of the white σ that sets the modes' errors
    ne.n_data = effective_data_count(ne.n_data, resampling_variance(blk["freq_start"], rest.step, blk["beta"], rest))
    return ne


def reduce_normal_equations(plan: CampaignPlan, store: str, client, fit_lmax: int | None = None):
    """Sum the per-block normal equations on Dask (pairwise on the workers), accumulated at
    degree ``fit_lmax`` (default: the reported lmax)."""
    spec = plan.spec
    em = spec.emission
    kw = {"beam_width": math.radians(em.beam_width), "line_sigma": em.line_width}
    if em.model == "horizon":
        kw["profile"] = em.beam_profile
    rest_args = (plan.rest.start, plan.rest.step, plan.rest.n)
    known = plan.noise_convention != "none"
    fit_lmax = spec.inversion.lmax if fit_lmax is None else fit_lmax
    futs = [client.submit(normal_equations_partial, store, b.index, fit_lmax, rest_args, (em.model, kw),
                          (plan.planet.radius, plan.planet.period), b.distance_m.tolist(), known, pure=False)
            for b in plan.blocks]
    return tree_reduce(client, futs, operator.add)


def invert_to_store(plan, store, client=None, plot: bool = True) -> list[str]:
    """Invert a campaign into the store's ``map`` group (+ PNG unless ``plot`` is False).

    Fixed geometry: the Doppler-corrected stack is inverted. Varying geometry (Moon): the
    per-block normal equations, each with its own axis and phase, are reduced on Dask
    (``client``) and solved, so no averaging of the geometry is needed.
    """
    from workers.inversion import invert
    from workers.inversion.regularized import solve_map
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
        from workers.varying_geometry import varying_fit_lmax

        # fitted above lmax, the internal degree chosen by the evidence (workers.inversion.fit_degree)
        ne = reduce_normal_equations(plan, store, client, varying_fit_lmax(lmax, times, freqs, planet))
        ne.noise_known = known  # block σ set the relative weights; 'estimated' fits their scale
        kernel = response_kernel(lmax, planet, plan.model, freqs, phase0=phase0)  # packaging only (l ≤ lmax)
        result = solve_map(ne, kernel, lmax)
        method = "regularized (per-block geometry)"
        info = dict(result.info or {})
        info["rotating_frame"] = any(b.frame_rate is not None and np.any(b.frame_rate != 0) for b in plan.blocks)
        result = dataclasses.replace(result, info=info)
    elif method == "regularized":
        from workers.inversion import NormalEquations, response_kernel
        from workers.inversion.regularized import default_fit_lmax

        # fit above lmax and integrate those modes out (workers.inversion.regularized.default_fit_lmax)
        fit_lmax = default_fit_lmax(lmax, times, freqs, planet)
        kernel = response_kernel(fit_lmax, planet, plan.model, freqs, phase0=phase0)
        data = np.where(good[:, None], power, np.nan)
        rows_sigma = np.where(good, sigma, 1.0) if plan.noise_convention != "none" else None  # masked rows: any σ
        ne = NormalEquations(fit_lmax).add_block(data, times, kernel, noise_sigma=rows_sigma, mask=good)
        ne.noise_known = known  # the rule a trade-study point follows too (mission.study.point.solve_point)
        ne.n_data = stack_data_count(ne.n_data, plan)
        result = solve_map(ne, kernel, lmax, power=data, times=times, planet=planet, model=plan.model, mask=good)
    else:
        result = invert(power, times, freqs, planet, plan.model, lmax, method=method, phase0=phase0)
    mds = map_dataset(result, freqs=freqs, tilt=planet.tilt,
                      power_unit="population" if plan.spec.transmitters.catalog == "cities" else "1",
                      attrs={"tilt_deg": math.degrees(planet.tilt), "n_blocks": plan.n_blocks,
                             "seed": plan.spec.seed, "spec_hash": plan.spec_hash})  # provenance; spec: root attrs
    source = "per-block normal equations" if method.endswith("geometry)") else "the stack"
    lines = [f"map: {method} inversion of {source}, lmax {lmax}, {mds.attrs['n_constrained']} constrained modes, "
             f"null space: {mds.attrs['null_space']}"]
    lines += [f"map: warning: {w}" for w in (result.info or {}).get("warnings", [])]
    try:
        from workers.blocks import cached_catalog
        from workers.harmonics import alm_from_sources
        from mission.maps.report import score_lines

        tx = cached_catalog(plan.spec.transmitters.catalog_spec(), plan.spec.transmitters.min_population)
        lines.extend(score_lines(result, alm_from_sources(tx.lat, tx.lon, tx.power, lmax), mds.attrs,
                                 prefix="map: correlation with the catalogue truth"))
    except ValueError:
        pass
    from .network import longitude_coverage, unseen_attrs

    unseen = unseen_attrs(longitude_coverage(plan))  # beside the full-map correlation: what was never looked at
    mds.attrs.update(unseen)
    lines.append(f"map: sub-observer longitudes never seen: {unseen['unseen_longitude_fraction']:.0%} "
                 f"({unseen['unseen_longitudes_deg']} deg east, {unseen['longitude_bin_deg']:g}-degree bins)")
    cs.write_group(mds, store, "map", plan.spec_hash)
    if plot:
        path = f"{plot_base(store)}_map.png"
        with output_target(path) as target:
            draw_map_products(mds, target, None, lines, f"{plan.spec.name}: {method} map, ℓ ≤ {lmax}")
        lines[-1] = f"wrote {path}"
    return lines
