"""Judge and draw a map product: correlation with the catalogue truth, map and power-spectrum PNGs.

The truth a_lm come from the stored transmitter list (:func:`workers.harmonics.alm_from_sources`,
paper Eq. 7 with real, Condon–Shortley-phased Y_lm); scores are taken over the modes the
inversion constrains (:func:`workers.inversion.score`).
"""
from __future__ import annotations

import numpy as np
import xarray as xr


def truth_metrics(result, store, lines, attrs):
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


def draw_map_products(ds, plot, spectrum_plot, lines, title):
    if plot:
        from workers.plots.maps import plot_map

        sig = ds["intensity_sigma"].values
        plot_map(ds.lat.values, ds.lon.values, ds["intensity"].values, plot, title=title,
                 units=ds["intensity"].attrs["units"], sigma=sig if np.nanmax(sig) > 0 else None,
                 sigma_note=f"σ is prior-dominated in the null space ({ds.attrs.get('null_space', 'unconstrained modes')}): "
                            f"there it is the prior's σ, not a measurement")
        lines.append(f"wrote {plot}")
    if spectrum_plot:
        from workers.plots.power_spectrum import plot_power_spectrum

        plot_power_spectrum(ds.power_spectrum.values, ds.harmonic.values, ds.frequency.values, spectrum_plot)
        lines.append(f"wrote {spectrum_plot}")
