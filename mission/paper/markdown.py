"""The paper report as Markdown (pure): :func:`render_markdown` of the dictionary written to report.json.

Sections: 1. the numbers the paper quotes (Secs. 1, 2, 4 and the Fig. 3–4 captions) beside
technomap's, with verdicts and the explanation of each disagreement; 2. facts read off the
simulated spectrograms (Figs. 3, 6); 3. reconstruction accuracy (Figs. 7, 8a, 8b); 4. the
figures; 5. timings.
"""
from __future__ import annotations

import math

__all__ = ["render_markdown"]

_STATUS = {"agrees": "✅ agrees", "differs": "⚠ differs", "info": "ℹ info"}


def _fmt(v, unit="") -> str:
    """Compact human formatting for the report tables."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    v = float(v)
    a = abs(v)
    if a != 0 and (a < 1e-2 or a >= 1e6):
        s = f"{v:.4g}"
        mant, _, exp = s.partition("e")
        return f"{mant}e{int(exp)}" if exp else s
    if a >= 1000:
        return f"{v:,.0f}"
    if a >= 100:
        return f"{v:.1f}"
    return f"{v:.4g}" if a >= 1 else f"{v:.3f}"


def _corr(v) -> str:
    """A correlation or relative error to 3 decimals; "—" for an empty mode set (None)."""
    return "—" if v is None or not math.isfinite(v) else f"{v:.3f}"


def _cell(text) -> str:
    """A Markdown table cell: pipes escaped, newlines flattened."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def render_markdown(report: dict) -> str:
    """The report dictionary (as written to report.json) as Markdown (pure)."""
    cfg, sim = report["config"], report["simulation"]
    L = []
    L.append("# technomap paper: numbers and figures reproduced")
    L.append("")
    L.append("Paper: *Rotational Doppler Cartography of Technosignatures on Unresolved Planets* "
             "(Takahashi). Every number below is computed by technomap and set beside the paper's.")
    L.append("")
    run = report["run"]
    L.append(f"Run: {'**reduced (--quick)**, ' if cfg['quick'] else ''}{cfg['n_times']} × {cfg['n_channels']} "
             f"pixels over ±{cfg['half_span']:g}, lmax {cfg['lmax']}, SNR {cfg['snr']:g}, seed {cfg['seed']}, "
             f"{report['catalogue']['n_sources']:,} cities ≥ {cfg['min_population']:,}; "
             f"technomap {run['software_version']}; total {run['total_s']:.1f} s.")
    L.append("")
    L.append("## 1. Numbers the paper quotes")
    L.append("")
    L.append("Evaluated for the paper's configuration (Earth R = 6371 km, sidereal day, 1200 × 600 "
             "pixels over ±2e-6, horizon beam γ = 2.9°, tilt 30° for Fig. 4), independently of the "
             "run's grid. ✅: the code's value rounds to the paper's at the precision the paper prints; "
             "⚠: it does not (explained below the table).")
    L.append("")
    L.append("| # | quantity | where | paper | technomap | unit | paper/technomap | verdict |")
    L.append("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for i, q in enumerate(report["quotes"], 1):
        L.append(f"| {i} | {_cell(q['quantity'])} `{q['key']}` | {_cell(q['where'])} | {_cell(q['paper_text'])} | "
                 f"{_fmt(q['computed'])} | {_cell(q['unit'])} | {_fmt(q['ratio'])} | {_STATUS[q['status']]} |")
    L.append("")
    L.append("### How each number was computed, and the disagreements")
    L.append("")
    for i, q in enumerate(report["quotes"], 1):
        flag = "⚠ " if q["status"] == "differs" else ""
        L.append(f"{i}. {flag}**{q['quantity']}** — {q['method']}." + (f" {q['note']}" if q["note"] else ""))
    L.append("")
    L.append("## 2. Read off the simulated spectrograms")
    L.append("")
    bp = sim["brightest_pixel"]
    g = sim["grid"]
    L.append(f"* Grid of this run: {g['n_times']} × {g['n_channels']}, time bin {g['time_bin_s']:.2f} s, "
             f"channel width Δu = {g['channel_width']:.4g}.")
    L.append(f"* Outermost channel with signal (Fig. 3): [{sim['observed_max_channel'][0]:.5g}, "
             f"{sim['observed_max_channel'][1]:.5g}], containing B = {sim['doppler_span']:.5g}.")
    cities_txt = ", ".join(f"{c['name']} ({100 * c['share']:.0f}%)" for c in bp["top_cities"])
    L.append(f"* Brightest pixel (Fig. 3): {bp['value']:.4g} people at t = {bp['time_h']:.2f} h, "
             f"u = {bp['offset']:.4g} (|latitude| ≈ {bp['abs_latitude_deg']:.0f}°, limb longitude "
             f"{bp['limb_longitude_deg']:.0f}°); largest contributions: {cities_txt}.")
    L.append(f"* Noise (Fig. 6): Gaussian, σ = brightest pixel / {sim['snr']:g} = {sim['noise_sigma']:.4g} "
             f"people per pixel; tilted case (Fig. 8b) σ = {sim['noise_sigma_tilt']:.4g}.")
    con = sim.get("spectrum_signal_to_noise") or {}
    if con:
        txt = ", ".join(f"m = {k[1:]}: {v:.3g}" for k, v in con.items())
        L.append(f"* Power spectrum contrast (Fig. 6 right): median signal |P̃_m|² over 0.8e-6 < |u| < B "
                 f"divided by the noise floor: {txt}. Per (m, channel) pixel the signal is below the noise "
                 "at SNR 5; it emerges only after the Legendre projection sums over channels (Figs. 7, 8).")
    L.append("")
    L.append("## 3. Reconstruction accuracy (correlation with the catalogue truth)")
    L.append("")
    L.append("Truth a_lm = Σ p_i conj(Y_lm(city_i)) straight from the catalogue, l ≤ lmax. *mode corr.*: "
             "Re Σ a t* / √(Σ|a|² Σ|t|²) over the mode set (l ≥ 1); *map corr.*: area-weighted Pearson "
             "correlation of the maps built from that set; *full-map corr.*: the recovered map against the "
             "complete truth map (all modes, what the figure shows against Fig. 1).")
    L.append("")
    L.append("| figure | data | method | modes scored | n modes | mode corr. | map corr. | rms rel. error | full-map corr. |")
    L.append("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for a in report["accuracy"]:
        L.append(f"| {a['figure']} `{a['key']}` | {_cell(a['data'])} | {_cell(a['method'])} | {_cell(a['modes'])} | {a['n_modes']} | "
                 f"{_corr(a['mode_correlation'])} | {_corr(a['map_correlation'])} | {_corr(a['rms_rel_error'])} | "
                 f"{_corr(a['full_map_correlation'])} |")
    L.append("")
    L.append("At tilt 0 no method can see odd l + m (the two equal-Doppler limb points are mirror images "
             "in the equator: the paper's north–south degeneracy), so the maps of Figs. 7 and 8a are "
             "symmetric about the equator. With the axis tilted the degeneracy is lifted except for the "
             "odd zonal modes (m = 0, l odd), and the regularized solver recovers odd l + m, m ≠ 0 modes "
             "(Fig. 8b).")
    L.append("")
    L.append("## 4. Figures")
    L.append("")
    L.append("| file | shows | seconds |")
    L.append("| --- | --- | --- |")
    for name, info in report["figures"].items():
        L.append(f"| [{name}]({name}) | {_cell(info['caption'])} | {info['seconds']:.2f} |")
    L.append("")
    L.append("## 5. Timings")
    L.append("")
    L.append("| step | seconds |")
    L.append("| --- | --- |")
    for k, v in run["timings_s"].items():
        L.append(f"| {k} | {v:.2f} |")
    L.append(f"| **total** | **{run['total_s']:.2f}** |")
    L.append("")
    return "\n".join(L)
