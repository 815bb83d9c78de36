"""Glue between products and the inversion: spectrogram/campaign store → map product (+ plots)."""
from __future__ import annotations

import math
import os

import numpy as np
import xarray as xr


def _truth_metrics(result, store, lines, attrs):
    try:
        truth = xr.open_zarr(store, group="truth", consolidated=False).load()
    except Exception:  # noqa: BLE001 - no truth group: nothing to compare with
        return
    from workers.harmonics import alm_from_sources
    from workers.inversion import score

    t = alm_from_sources(np.radians(truth.lat.values), np.radians(truth.lon.values), truth.power.values, result.lmax)
    s = score(result, t)
    attrs.update(truth_mode_correlation=s.mode_correlation, truth_map_correlation=s.map_correlation,
                 truth_rms_rel_error=s.rms_rel_error, truth_n_modes=s.n_modes)
    lines.append(f"truth: mode correlation {s.mode_correlation:.4f}, map correlation {s.map_correlation:.4f} "
                 f"over {s.n_modes} constrained modes")


def _plots(ds, plot, spectrum_plot, lines, title):
    if plot:
        from workers.plots.maps import plot_map

        sig = ds["map_sigma"].values
        plot_map(ds.lat.values, ds.lon.values, ds["map"].values, plot, title=title,
                 units=ds["map"].attrs["units"], sigma=sig if np.nanmax(sig) > 0 else None)
        lines.append(f"wrote {plot}")
    if spectrum_plot:
        from workers.plots.power_spectrum import plot_power_spectrum

        plot_power_spectrum(ds.power_spectrum.values, ds.harmonic.values, ds.frequency.values, spectrum_plot)
        lines.append(f"wrote {spectrum_plot}")


def invert_spectrogram_product(path, *, lmax=20, method="regularized", out="map.zarr", plot=None,
                               spectrum_plot=None, n_lat=181, n_lon=360) -> list[str]:
    """Invert a spectrogram product into a map product; return report lines."""
    from workers.inversion import invert
    from workers.map_product import map_dataset
    from workers.products import decode_grids, decode_model, decode_planet, open_product, write_product

    ds = open_product(path, "spectrogram")
    if ds.attrs.get("model") == "observed":
        raise ValueError("model: the product was imported from a file without an emission model; the inversion "
                         "assumes the horizon beam: re-import with a model, or simulate")
    times, freqs = decode_grids(ds)
    planet, model = decode_planet(ds), decode_model(ds)
    power = np.asarray(ds["power"].values, float)
    sigma = ds.attrs.get("noise_sigma")
    kw = {"noise_sigma": sigma} if sigma else {}
    result = invert(power, times, freqs, planet, model, lmax, method=method, **kw)
    lines = [f"{method} inversion, lmax {lmax}: {int(np.count_nonzero(result.constrained))} constrained modes, "
             f"regularization {result.regularization:.4g} ({result.regularization_name})"]
    attrs = {"source_product": os.path.abspath(path), "tilt_deg": math.degrees(planet.tilt)}
    _truth_metrics(result, path, lines, attrs)
    mds = map_dataset(result, n_lat=n_lat, n_lon=n_lon, freqs=freqs, tilt=planet.tilt,
                      power_unit=ds["power"].attrs.get("units", "1"), attrs=attrs)
    write_product(mds, out)
    lines.append(f"wrote {out}")
    _plots(mds, plot, spectrum_plot, lines, f"{method} map, l <= {lmax}")
    return lines


def varying_geometry(plan) -> bool:
    """True when the axis orientation changes through the campaign (e.g. Earth from the Moon)."""
    tilt = np.concatenate([b.tilt for b in plan.blocks])
    az = np.concatenate([b.azimuth for b in plan.blocks])
    return bool(np.ptp(tilt) > 1e-6 or np.ptp(az) > 1e-6)


def invert_to_store(plan, store, client=None) -> list[str]:
    """Invert a campaign into the store's ``map`` group (+ PNG).

    Fixed geometry: the Doppler-corrected stack is inverted. Varying geometry (Moon): the
    per-block normal equations, each with its own axis and phase, are reduced on Dask
    (``client``) and solved, so no averaging of the geometry is needed.
    """
    from workers.inversion import invert
    from workers.inversion.regularized import result_from_posterior
    from workers.map_product import map_dataset

    from .campaign_products import stack_inputs

    power, times, freqs, planet, sigma, phase0 = stack_inputs(plan, store)
    lmax = plan.spec.inversion.lmax
    method = plan.spec.inversion.method
    good = np.all(np.isfinite(power), axis=1)
    if method == "analytic" and (not good.all() or abs(planet.tilt) > 1e-9):
        method = "regularized"
    known = plan.spec.inversion.noise_scale == "known" and plan.noise_convention != "none"
    if varying_geometry(plan) and client is not None:
        from workers.inversion import response_kernel

        from .runner import reduce_normal_equations

        ne = reduce_normal_equations(plan, store, client)
        ne.noise_known = known  # block σ set the relative weights; 'estimated' fits their scale
        kernel = response_kernel(lmax, planet, plan.model, freqs, phase0=phase0)
        result = result_from_posterior(ne.solve(), kernel)
        method = "regularized (per-block geometry)"
    elif method == "regularized":
        from workers.inversion import NormalEquations, response_kernel

        kernel = response_kernel(lmax, planet, plan.model, freqs, phase0=phase0)
        data = np.where(good[:, None], power, np.nan)
        rows_sigma = np.where(good, sigma, 1.0) if plan.noise_convention != "none" else None  # masked rows: any σ
        ne = NormalEquations(lmax).add_block(data, times, kernel, noise_sigma=rows_sigma, mask=good)
        ne.noise_known = known
        result = result_from_posterior(ne.solve(), kernel, data, times, planet, plan.model, mask=good)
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
        from workers.inversion import score

        tx = cached_catalog(plan.spec.transmitters.catalog_spec(), plan.spec.transmitters.min_population)
        s = score(result, alm_from_sources(tx.lat, tx.lon, tx.power, lmax))
        mds.attrs.update(truth_mode_correlation=s.mode_correlation, truth_map_correlation=s.map_correlation)
        lines.append(f"map: correlation with the catalogue truth {s.mode_correlation:.3f} (modes), "
                     f"{s.map_correlation:.3f} (map)")
    except ValueError:
        pass
    mds.to_zarr(store, group="map", mode="w", zarr_format=3, consolidated=False)
    from .campaign_products import plot_base

    base = plot_base(store)
    _plots(mds, f"{base}_map.png", None, lines, f"{plan.spec.name}: {method} map, l <= {lmax}")
    return lines
