"""The search's JSON document, text lines and plot (issue 29)."""
from __future__ import annotations

import numpy as np

from workers.search import METHOD

ASSUMPTIONS = ("the files are in the frame where the population's Doppler centre is fixed (observer drift removed); "
               "the planet is seen close to equator-on, so each transmitter's rising limb crossing at +v mirrors "
               "its setting crossing at -v half a rotation later; spectra half a period apart (or an odd "
               "multiple of it) are in the data")


def search_doc(obs, res, *, fap_level, target=None, limit=None) -> dict:
    """JSON-ready result: candidate, FAP and its method, grid, assumptions, optional limit."""
    b = res.best
    g = res.grid
    dnu = abs(obs.foff_mhz) * 1e6
    f_c = res.pairs.center_mhz * 1e6
    doc = {
        "files": [str(p) for p in obs.paths],
        "n_spectra": obs.n_spectra, "n_channels": obs.n_chan, "time_step_s": obs.tsamp_s, "channel_width_hz": dnu,
        "center_frequency_mhz": res.pairs.center_mhz,
        "grid": {"periods_s": [float(g.periods.min()), float(g.periods.max())], "n_periods": int(g.lags.size),
                 "boxcar_widths_s": (g.widths * g.step).tolist(),
                 "half_spans_hz": (g.half_spans * dnu).tolist(), "n_cells": int(np.prod(g.shape))},
        "candidate": {"period_s": b["period_s"], "period_h": b["period_s"] / 3600.0,
                      "period_interval_s": b["period_interval_s"], "z": b["z"],
                      "crossing_duration_s": b["width_steps"] * g.step,
                      "half_span_hz": b["half_span_channels"] * dnu,
                      "doppler_span": b["half_span_channels"] * dnu / f_c},
        "false_alarm_probability": res.fap, "n_nulls": int(res.maxima.size - 1),
        "fap_level": float(fap_level), "detected": bool(res.fap <= fap_level),
        "null_method": METHOD, "assumptions": ASSUMPTIONS,
        "units": {"period_s": "s", "half_span_hz": "Hz", "doppler_span": "1 (B/f0 = R Omega/c)",
                  "z": "standard deviations of the nulls", "eirp": "W"},
    }
    if target is not None:
        doc["target"] = target
    if limit is not None:
        doc["upper_limit"] = limit
    return doc


def report_lines(doc) -> list[str]:
    c = doc["candidate"]
    lo, hi = c["period_interval_s"]
    out = [f"searched {doc['n_spectra']} spectra x {doc['n_channels']} channels ({doc['grid']['n_cells']} cells: "
           f"periods {doc['grid']['periods_s'][0]:g}-{doc['grid']['periods_s'][1]:g} s)",
           f"best candidate: period {c['period_s']:g} s [{lo:g}, {hi:g}], half-span {c['half_span_hz']:g} Hz "
           f"(B/f0 = {c['doppler_span']:.3g}), crossing {c['crossing_duration_s']:g} s, z = {c['z']:.2f}",
           f"false-alarm probability {doc['false_alarm_probability']:.3g} from {doc['n_nulls']} nulls: "
           + ("DETECTION" if doc["detected"] else "no detection") + f" at FAP {doc['fap_level']:g}",
           f"nulls: {doc['null_method']}", f"assumes: {doc['assumptions']}"]
    lim = doc.get("upper_limit")
    if lim:
        if lim["eirp_90_w"] is None:
            out.append(f"upper limit: detection probability stays below 90 % up to {lim['eirp_ladder_w'][-1]:.3g} W "
                       f"per transmitter")
        else:
            out.append(f"upper limit (90 % detection at FAP {lim['fap']:g}, {lim['trials']} injections per EIRP): "
                       f"{lim['eirp_90_w']:.3g} W per transmitter, {lim['total_eirp_90_w']:.3g} W total")
        out.append(f"population model: {lim['population']} (SEFD {lim['sefd_jy']:g} Jy, distance "
                   f"{lim['distance_m'] / 3.0857e16:.4g} pc)")
    return out


def plot_search(res, path, dnu_hz) -> str:
    """Two panels: z (max over width and span) vs period, with the nulls' 95 % envelope; the best
    period's z vs half-span."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = res.grid
    z = np.where(np.isfinite(res.z), res.z, -np.inf)
    prof = z.max(axis=(1, 2))  # (n_real, n_lags)
    prof = np.where(np.isfinite(prof), prof, np.nan)
    iw, isp, ik = res.best["index"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    P = g.periods
    ax[0].plot(P, prof[0], color="k", lw=1, label="data")
    if prof.shape[0] > 2:
        ax[0].fill_between(P, np.nanpercentile(prof[1:], 2.5, axis=0), np.nanpercentile(prof[1:], 97.5, axis=0),
                           color="0.8", label="nulls, 95 %")
    ax[0].axvline(P[ik], color="C3", ls=":", lw=1)
    ax[0].set_xlabel("trial rotation period [s]")
    ax[0].set_ylabel("z (max over width, span) [σ of nulls]")
    ax[0].legend(frameon=False, fontsize=8)
    ax[1].plot(g.half_spans * dnu_hz, z[0, iw, :, ik], "o-", color="k", ms=3)
    ax[1].set_xscale("log")
    ax[1].set_xlabel("trial Doppler half-span [Hz]")
    ax[1].set_ylabel(f"z at P = {P[ik]:g} s [σ]")
    ax[0].set_title(f"FAP {res.fap:.3g} (look-elsewhere over {np.prod(g.shape)} cells)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
