"""Judge and draw a map product: correlation with the catalogue truth, map and power-spectrum PNGs.

The truth a_lm come from the stored transmitter list (:func:`workers.harmonics.alm_from_sources`,
paper Eq. 7 with real, Condon–Shortley-phased Y_lm); scores are taken over the modes the
inversion constrains (:func:`workers.inversion.score`).
"""
from __future__ import annotations

import numpy as np
import xarray as xr


MIRROR_NOTE = ("note: the axis is perpendicular to the line of sight, so the two limb points with the same "
               "Doppler shift are north-south mirror images: the odd l+m modes are invisible and the map shows "
               "every feature twice, once mirrored across the equator (e.g. China onto Australia). The mode "
               "correlation covers only the visible (even) modes; the full-map correlation counts the mirror.")


def score_lines(result, truth, attrs, prefix="truth") -> list[str]:
    """Correlations with the truth a_lm: on the constrained modes (mode and map) and of the
    full map against the full truth map (every mode ≤ lmax, null space included), plus a
    plain-words note when the north–south mirror (odd l+m null space) is in play."""
    from workers.inversion import map_correlation, score

    from workers.harmonics import lm_arrays

    s = score(result, truth)
    full = map_correlation(np.where(np.isfinite(result.alm), result.alm, 0), truth, None, lmax=result.lmax)
    l, _ = lm_arrays(result.lmax)
    n_struct = int(np.count_nonzero(result.constrained & (l >= 1) & np.isfinite(result.alm)))
    attrs.update(truth_full_map_correlation=full, truth_n_modes=s.n_modes)
    if n_struct == 0:  # no correlation exists over no modes: say so, never "nan"
        mean = (f"; the mean a_00 is {result.alm[0].real / truth[0].real:.3f} x the truth"
                if result.constrained[0] and truth[0].real != 0 else "")
        attrs["truth_note"] = "no mode with l >= 1 is constrained: no mode correlation to score"
        lines = [f"{prefix}: no mode with l >= 1 is constrained, so there is no mode correlation to score{mean}; "
                 f"full-map correlation {full:.4f} (every mode <= lmax, prior-dominated)"]
    else:
        attrs.update(truth_mode_correlation=s.mode_correlation, truth_map_correlation=s.map_correlation,
                     truth_rms_rel_error=s.rms_rel_error)
        lines = [f"{prefix}: mode correlation {s.mode_correlation:.4f}, map correlation {s.map_correlation:.4f} "
                 f"over {s.n_modes} constrained modes; full-map correlation {full:.4f} (every mode <= lmax)"]
    info = result.info or {}
    if result.method == "analytic" or abs(float(info.get("tilt", 1.0))) < 1e-9:
        lines.append(MIRROR_NOTE)
    return lines


def truth_metrics(result, store, lines, attrs):
    try:
        truth = xr.open_zarr(store, group="truth", consolidated=False).load()
    except Exception:  # noqa: BLE001 - no truth group: nothing to compare with
        return
    from workers.harmonics import alm_from_sources

    t = alm_from_sources(np.radians(truth.lat.values), np.radians(truth.lon.values), truth.power.values, result.lmax)
    lines.extend(score_lines(result, t, attrs))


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
