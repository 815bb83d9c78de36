"""The paper's figures (I/O): :func:`write_figures` draws Figs. 1–8b with :mod:`workers.plots`.

Forward model: Fig. 1 (the city catalogue), Fig. 2 (visibility segments on the globe),
Fig. 3 (spectrogram, axis ⟂ line of sight), Fig. 4 (axis tilted: geometry and spectrogram),
Fig. 5 (power spectrum |P̃(mΩ, Δf)|²), Fig. 6 (noisy spectrogram at brightest-pixel SNR 5 and
its power spectrum). Reconstructions: Fig. 7 (analytic recipe, paper Eqs. 13–16) and, beyond
the paper, Figs. 8a and 8b (regularized solver, tilt 0 and tilted). The two-panel paper
figures (4 and 6) are also composed into one image. :data:`FIGURES` lists every file with
what it shows.
"""
from __future__ import annotations

import os
import time

import numpy as np

from .config import PaperConfig
from .scores import mode_masks
from .simulate import Products

__all__ = ["FIGURES", "write_figures"]

TV_TRANSMITTER_EIRP_W = 1e6
#: Figure files written by :func:`write_figures`, with what each shows.
FIGURES = {
    "fig1_cities.png": "Fig. 1: cities with population >= 100,000, marker area proportional to population",
    "fig2_visibility_segments.png": "Fig. 2: visibility segments, central meridians 0, 30 W, 60 W, schematic beam 20 deg",
    "fig3_spectrogram.png": "Fig. 3: spectrogram, axis perpendicular to the line of sight, cities, horizon beam 2.9 deg",
    "fig4a_tilt30_geometry.png": "Fig. 4 left: visibility segments with the axis tilted 30 deg toward the observer (20 deg beam)",
    "fig4b_tilt30_spectrogram.png": "Fig. 4 right: spectrogram with the axis tilted 30 deg",
    "fig4_tilt30.png": "Fig. 4: both panels side by side",
    "fig5_power_spectrum.png": "Fig. 5: power spectrum |P~(m Omega, df)|^2 of the Fig. 3 spectrogram",
    "fig6a_noisy_spectrogram.png": "Fig. 6 left: Fig. 3 plus Gaussian noise, brightest pixel SNR 5 (linear scale)",
    "fig6b_noisy_power_spectrum.png": "Fig. 6 right: power spectrum of the noisy spectrogram",
    "fig6_noise.png": "Fig. 6: both panels side by side",
    "fig7_map_analytic.png": "Fig. 7: map reconstructed from the noisy data, analytic recipe (paper Eqs. 13-16)",
    "fig8a_map_regularized_vs_truth.png": "Fig. 8a (beyond the paper): truth (even l+m modes) vs the regularized reconstruction of the same noisy data",
    "fig8b_tilt30_odd_modes.png": "Fig. 8b (beyond the paper): axis tilted 30 deg, SNR 5: odd l+m (m != 0) modes of the truth vs the regularized reconstruction",
    "fig8b_tilt30_full_map.png": "Fig. 8b (beyond the paper): axis tilted 30 deg, SNR 5: truth (all modes) vs the regularized map",
}



def _compose(paths, out, title=None):
    """Place PNG panels side by side at equal height in one PNG (for two-panel paper figures)."""
    import matplotlib.image as mpimg
    from workers.plots import _pyplot

    plt = _pyplot()
    imgs = [mpimg.imread(p) for p in paths]
    widths = [im.shape[1] / im.shape[0] for im in imgs]
    h = 5.5
    fig, axes = plt.subplots(1, len(imgs), figsize=(h * sum(widths), h + (0.4 if title else 0)), dpi=110,
                             gridspec_kw={"width_ratios": widths})
    for ax, im in zip(np.atleast_1d(axes), imgs):
        ax.imshow(im, interpolation="lanczos")
        ax.set_axis_off()
    if title:
        fig.suptitle(title, fontsize=11)
    fig.subplots_adjust(left=0.005, right=0.995, bottom=0.005, top=0.93 if title else 0.995, wspace=0.01)
    fig.savefig(out)
    plt.close(fig)
    return out


def _map_grid(grid):
    n_lat, n_lon = grid
    lat = -90.0 + 180.0 * (np.arange(n_lat) + 0.5) / n_lat
    lon = -180.0 + 360.0 * (np.arange(n_lon) + 0.5) / n_lon
    return lat, lon


def write_figures(out_dir, products: Products, config: PaperConfig, accuracy: list[dict], log=None) -> dict:
    """Draw every figure into ``out_dir``; returns {file: {"caption", "seconds"}}.

    ``log`` (optional) is called with one line per figure as it is written.

    Uses :mod:`workers.plots` for every panel; two-panel paper figures (4 and 6) are also
    composed into one image.
    """
    from workers.harmonics import synthesize_map
    from workers.plots.globe import plot_visibility_globe
    from workers.plots.maps import plot_city_map, plot_map, plot_map_comparison
    from workers.plots.power_spectrum import plot_power_spectrum
    from workers.plots.spectrogram import plot_spectrogram
    from workers.products import spectrogram_dataset

    out = {}
    acc = {a["key"]: a for a in accuracy}
    P = lambda name: os.path.join(out_dir, name)  # noqa: E731

    def timed(name, fn):
        t = time.perf_counter()
        fn(P(name))
        out[name] = {"caption": FIGURES[name], "seconds": time.perf_counter() - t}
        if log is not None:
            log(f"wrote {name} ({out[name]['seconds']:.1f} s)")

    tx, times, freqs, model = products.tx, products.times, products.freqs, products.model
    units = tx.power_unit

    def ds(power, planet, signal=None):
        return spectrogram_dataset(power, times, freqs, planet=planet, model=model, power_unit=units,
                                   signal=signal)

    timed("fig1_cities.png", lambda p: plot_city_map(np.degrees(tx.lat), np.degrees(tx.lon), tx.power, p,
                                                     min_population=config.min_population))
    timed("fig2_visibility_segments.png", lambda p: plot_visibility_globe(
        p, central_meridians=config.central_meridians, beam_width_deg=config.schematic_beam_deg, tilt_deg=0.0))
    timed("fig3_spectrogram.png", lambda p: plot_spectrogram(
        ds(products.signal, products.planet), p,
        title=f"Fig. 3: axis perpendicular to the line of sight, γ = {config.beam_width_deg:g}°"))
    timed("fig4a_tilt30_geometry.png", lambda p: plot_visibility_globe(
        p, central_meridians=(0.0,), beam_width_deg=config.schematic_beam_deg, tilt_deg=config.tilt_deg))
    timed("fig4b_tilt30_spectrogram.png", lambda p: plot_spectrogram(
        ds(products.signal_tilt, products.planet_tilt), p,
        title=f"Fig. 4 (right): axis tilted {config.tilt_deg:g}° toward the observer"))
    timed("fig4_tilt30.png", lambda p: _compose([P("fig4a_tilt30_geometry.png"), P("fig4b_tilt30_spectrogram.png")],
                                                p, f"Fig. 4: rotation axis tilted {config.tilt_deg:g}°"))
    m = np.arange(products.spectrum.shape[0])
    timed("fig5_power_spectrum.png", lambda p: plot_power_spectrum(
        products.spectrum, m, freqs.centers, p, units=f"{units}²",
        title="Fig. 5: power spectrum |P̃(mΩ, Δf)|² of the Fig. 3 spectrogram"))
    timed("fig6a_noisy_spectrogram.png", lambda p: plot_spectrogram(
        ds(products.noisy, products.planet, signal=products.signal), p, log=False,
        title=f"Fig. 6 (left): Fig. 3 + noise, brightest pixel SNR {config.snr:g}"))
    timed("fig6b_noisy_power_spectrum.png", lambda p: plot_power_spectrum(
        products.spectrum_noisy, m, freqs.centers, p, units=f"{units}²",
        title=f"Fig. 6 (right): power spectrum of the noisy spectrogram (SNR {config.snr:g})"))
    timed("fig6_noise.png", lambda p: _compose([P("fig6a_noisy_spectrogram.png"), P("fig6b_noisy_power_spectrum.png")],
                                               p, f"Fig. 6: noisy spectrogram (SNR {config.snr:g}) and its power spectrum"))
    lat, lon = _map_grid(config.map_grid)
    latr, lonr = np.radians(lat), np.radians(lon)
    lmax = config.lmax
    r = products.results
    map_units = f"{units} sr⁻¹"
    masks = mode_masks(lmax)
    truth = products.truth

    def tmap(mask):
        return synthesize_map(np.where(mask, truth, 0.0), lmax, latr, lonr).real

    def rmap(res, mask=None):
        a = np.where(np.isfinite(res.alm), res.alm, 0.0)
        if mask is not None:
            a = np.where(mask, a, 0.0)
        return synthesize_map(a, lmax, latr, lonr).real

    a7 = acc["fig7_analytic_even"]
    timed("fig7_map_analytic.png", lambda p: plot_map(
        lat, lon, rmap(r["analytic_noisy"]), p, units=map_units,
        title=(f"Fig. 7: analytic reconstruction, ℓ ≤ {lmax}, SNR {config.snr:g} "
               f"(corr. with truth on l+m even: {a7['mode_correlation']:.3f})")))
    def compare(name, truth_mask, result, result_mask, titles, suptitle):
        timed(name, lambda p: plot_map_comparison(
            tmap(truth_mask), rmap(result, result_mask), lat, lon, p, units=map_units, titles=titles,
            suptitle=suptitle))

    a8 = acc["fig8a_regularized_even"]
    compare("fig8a_map_regularized_vs_truth.png", masks["even"], r["regularized_noisy"], None,
            (f"truth, ℓ ≤ {lmax}, l+m even modes", f"regularized reconstruction, SNR {config.snr:g}"),
            f"Fig. 8a: tilt 0, regularized vs truth on l+m even: mode corr. {a8['mode_correlation']:.3f}, "
            f"map corr. {a8['map_correlation']:.3f} (analytic, Fig. 7: {a7['mode_correlation']:.3f})")
    ao, aoc = acc["fig8b_tilt_odd"], acc["fig8b_tilt_odd_constrained"]
    compare("fig8b_tilt30_odd_modes.png", masks["odd_m"], r["regularized_tilt_noisy"], masks["odd_m"],
            (f"truth, ℓ ≤ {lmax}, odd l+m, m ≠ 0 (invisible at tilt 0)",
             f"regularized, tilt {config.tilt_deg:g}°, SNR {config.snr:g}: same modes"),
            f"Fig. 8b: odd l+m (m ≠ 0) modes recovered with the axis tilted {config.tilt_deg:g}°: "
            f"mode corr. {ao['mode_correlation']:.3f} over all {ao['n_modes']} such modes, "
            + (f"{aoc['mode_correlation']:.3f} over the {aoc['n_modes']} constrained ones" if aoc["n_modes"]
               else "none of them constrained (posterior variance above half the prior's)"))
    af = acc["fig8b_tilt_even"]
    compare("fig8b_tilt30_full_map.png", masks["all"], r["regularized_tilt_noisy"], None,
            (f"truth, ℓ ≤ {lmax}, all modes", f"regularized, tilt {config.tilt_deg:g}°, SNR {config.snr:g}"),
            f"Fig. 8b: full map, tilt {config.tilt_deg:g}°: corr. with the full truth map "
            f"{af['full_map_correlation']:.3f} (tilt 0, Fig. 8a: {a8['full_map_correlation']:.3f})")
    return out
