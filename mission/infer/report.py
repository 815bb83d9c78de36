"""Inference results in the campaign spec's field names and units, as text, JSON and plots.

Estimates are reported as ``rotation_period`` [h], ``radius`` [km], ``tilt`` [deg],
``sub_observer_latitude`` [deg], ``doppler_span`` [1] (B/f0 = RΩ/c) and ``edge_offset`` [1]
(the largest observable offset, B cos β_obs), each with σ and 68 %/95 % intervals.
"""
from __future__ import annotations

import math
import os

import numpy as np

from workers.inference.driver import AUTO_TEMPERATURE, HIGH_TEMPERATURE, POLAR_LATITUDE

from .inputs import InferenceInputs

#: output field → (estimate key, unit, factor from SI/radians)
FIELDS = {
    "rotation_period": ("rotation_period", "h", 1.0 / 3600.0),
    "radius": ("radius", "km", 1e-3),
    "tilt": ("tilt", "deg", 180.0 / math.pi),
    "sub_observer_latitude": ("sub_observer_latitude", "deg", 180.0 / math.pi),
    "doppler_span": ("doppler_span", "1", 1.0),
    "edge_offset": ("edge_offset", "1", 1.0),
}


def estimates_dict(result, inp: InferenceInputs) -> dict:
    """Machine-readable estimates: each field with value, sigma, interval68, interval95, unit."""
    out = {}
    for name, (key, unit, fac) in FIELDS.items():
        e = result.estimates[key]
        out[name] = {"value": e.value * fac, "sigma": e.sigma * fac,
                     "interval68": [e.interval68[0] * fac, e.interval68[1] * fac],
                     "interval95": [e.interval95[0] * fac, e.interval95[1] * fac], "unit": unit}
        if e.fixed:
            out[name]["fixed"] = True
    if inp.f0_hz:
        e = result.estimates["edge_offset"]
        out["edge_offset_hz"] = {"value": e.value * inp.f0_hz, "sigma": e.sigma * inp.f0_hz,
                                 "interval68": [x * inp.f0_hz for x in e.interval68],
                                 "interval95": [x * inp.f0_hz for x in e.interval95], "unit": "Hz"}
    return out


def result_json(result, inp: InferenceInputs, path=None) -> dict:
    """The ``--json`` document: estimates, method settings, periodogram summary, truth (if recorded)."""
    doc = {"product": inp.kind, "observer": inp.observer}
    if path is not None:
        doc["store"] = os.path.abspath(os.fspath(path))
    doc.update(estimates_dict(result, inp))
    info = dict(result.info)
    doc["method"] = {"lmax": info["lmax"], "prior_slope": info["prior_slope"], "noise_known": info["noise_known"],
                     "noise_scale": info["noise_scale"], "evaluations": info["n_evaluations"],
                     "rows": info["n_rows"], "channels": info["n_channels"], "span_h": info["span_s"] / 3600.0,
                     "axis": info["axis"], "blocks": inp.n_blocks, "skipped_blocks": inp.skipped_blocks,
                     "intervals": ("shortest (highest-density) intervals, containing the estimate, of the evidence "
                                   "posterior with flat priors, each curve divided by its temperature (the residual's "
                                   "sandwich ratio: structure above lmax, workers/inference/calibration.py) and "
                                   "turned into a Student t of the temperature's effective degrees of freedom; "
                                   "the emission edge (and through it the span and radius) carries a systematic "
                                   "sigma of half a channel, its position within its channel"),
                     "edge_systematic_sigma": info.get("edge_systematic"),
                     "temperatures": dict(info.get("temperatures", {})),
                     # null: infinite (no calibration: the Gaussian limit); JSON has no infinity
                     "degrees_of_freedom": {k: (v if math.isfinite(v) else None)
                                            for k, v in info.get("degrees_of_freedom", {}).items()}}
    # the edge and the tilt are where the structure above lmax biases the estimate (the period covers)
    t_geo = max((v for k, v in doc["method"]["temperatures"].items() if k in ("edge_offset", "tilt")), default=1.0)
    inj = info.get("injections")
    skipped = inj.get("skipped") if inj else None
    inj = inj if inj and inj.get("n") else None
    if inj:
        deg = {"tilt", "sub_observer_latitude"}
        doc["method"]["injections"] = {
            "n": inj["n"], "used": inj["n_used"], "period_held": inj["period_held"],
            "map_family": "GeoNames cities >= 100,000 under random rotations (workers/inference/injections.py)",
            "rms_error": {k: (math.degrees(v) if k in deg else v) for k, v in inj["rms_error"].items()},
            "rms_error_units": {k: ("deg" if k in deg else "relative") for k in inj["rms_error"]}}
        doc["method"]["intervals"] += ("; the edge, span, radius and tilt intervals then widened to cover the "
                                       "estimator's spread over the injections (Student-t prediction intervals)")
    elif skipped:  # auto: why none ran
        doc["method"]["injections"] = {"n": 0, "skipped": skipped.removeprefix("injections: ")}
    if inj:
        doc["method"]["note_injections"] = (
            f"calibration temperature {t_geo:.3g} (injections run above {AUTO_TEMPERATURE:g}, or where the tilt's 95% "
            f"interval reaches {math.degrees(POLAR_LATITUDE):g} deg): the edge, span, radius and tilt intervals come "
            f"from {inj['n_used']} injections at the estimate; they assume a map as clumpy as Earth's cities "
            "(measured on 24 city-map injections at SNR 10, lmax 5: the 68% intervals held the truth in 21-23 of 24, "
            "conservative, and the 95% ones in 24 of 24)")
    elif t_geo > AUTO_TEMPERATURE and not skipped:  # injections off by request: state the measured coverage
        doc["method"]["note_coverage"] = (
            f"calibration temperature {t_geo:.3g} > {AUTO_TEMPERATURE:g} (edge/tilt) and no injections: on city maps "
            "the tilt's 95% interval held the truth in 9 of 12 injections at SNR 10 (T 2-7, rms pull 1.33); "
            "--injections 16 (the default, auto) widens it to the estimator's spread (12 of 12)")
    if t_geo > HIGH_TEMPERATURE and not inj:
        doc["method"]["warning"] = (
            f"calibration temperature {t_geo:.3g} > {HIGH_TEMPERATURE:g} (edge/tilt): the structure above lmax "
            "dominates the residual; it biases the emission edge inward (measured 0.3-0.8 channel on city maps at "
            "SNR 100) and the tilt, so the doppler_span, radius, edge_offset and tilt intervals under-cover (95% "
            "intervals held the truth in 16-18 of 24 injections); read them as lower bounds on the uncertainty"
            + (f" (no injections: {skipped.removeprefix('injections: ')})" if skipped else "; --injections K >= 4 widens them to the estimator's "
               "spread on city-like maps") + " (README: What the intervals mean)")
    geometry = geometry_warning(doc["tilt"])
    if geometry:
        doc["method"]["warning_geometry"] = geometry
    if not info["noise_known"]:
        doc["method"]["note"] = ("no noise sigma recorded: the evidence fits one white-noise scale to the residual, "
                                 "which for noise-free data is the structure above lmax; intervals are then lower "
                                 "bounds")
    if result.periodogram is not None:
        pg = result.periodogram
        doc["periodogram"] = {"period": pg.period / 3600.0, "unit": "h", "significance_sigma": pg.significance,
                              "harmonics": pg.n_harmonics}
    if inp.truth:
        doc["truth"] = {"note": "recorded in the store; not used by the inference", **inp.truth}
    return doc


def geometry_warning(tilt: dict) -> str | None:
    """The near-pole-on warning, from the *estimated* tilt (report units, deg): None unless the
    tilt is inferred and its 95 % interval reaches :data:`~workers.inference.driver.POLAR_LATITUDE`."""
    lo, hi = tilt["interval95"]
    polar = math.degrees(POLAR_LATITUDE)
    if tilt.get("fixed") or hi < polar:
        return None
    band = 90.0 - max(lo, 0.0)
    return (f"sub-observer latitude >= {polar:g} deg is inside the tilt's 95% interval [{lo:.3g}, {hi:.3g}] deg: "
            f"the limb crossings then sample only latitudes within ~{band:.0f} deg of the equator and their tracks "
            "barely change with the tilt, so the tilt, doppler_span and radius (R = c e/(Omega cos tilt)) are "
            "nearly degenerate and point-like sources can pin a biased tilt (measured at truth 75 deg, SNR 20: "
            "68.6 +- 0.35 deg, radius 4519 km for 6371 km before the injections); the edge_offset and "
            "rotation_period are still measured (README: Inferring the host planet)")


def report_lines(doc: dict) -> list[str]:
    """Human-readable lines of a :func:`result_json` document."""
    def fmt(v, unit):
        if unit == "1":
            return f"{v:.6g}"
        return f"{v:.6g} {unit}"

    lines = [f"{doc['product']} ({doc['observer']}), lmax {doc['method']['lmax']}, "
             f"{doc['method']['rows']} rows x {doc['method']['channels']} channels over "
             f"{doc['method']['span_h']:.4g} h"]
    if "periodogram" in doc:
        p = doc["periodogram"]
        lines.append(f"periodogram: {p['period']:.6g} h at {p['significance_sigma']:.1f} sigma "
                     f"({p['harmonics']} harmonics)")
    temps = doc["method"].get("temperatures") or {}
    dof = doc["method"].get("degrees_of_freedom") or {}
    if temps:
        lines.append("calibration (structure above lmax): temperature " + ", ".join(
            f"{k} {v:.3g}" + (f" (t, {dof[k]:.0f} dof)" if dof.get(k) else "") for k, v in temps.items())
            + ("  (above 10: intervals may under-cover, see the warning)" if "warning" in doc["method"] else ""))
    for key in ("warning", "warning_geometry"):
        if key in doc["method"]:
            lines.append(f"warning: {doc['method'][key]}")
    j = doc["method"].get("injections")
    if j and not j["n"]:
        lines.append(f"injections: none ({j['skipped']})")
    elif j:
        lines.append(f"injections: {j['used']}/{j['n']} at the estimate (period held); rms error "
                     + ", ".join(f"{k} {v:.3g}{' deg' if j['rms_error_units'][k] == 'deg' else ''}"
                                 for k, v in j["rms_error"].items()))
    for key in ("note_injections", "note_coverage"):
        if key in doc["method"]:
            lines.append(f"note: {doc['method'][key]}")
    if "note" in doc["method"]:
        lines.append(f"note: {doc['method']['note']}")
    truth = doc.get("truth", {})
    for name in FIELDS:
        e = doc[name]
        u = e["unit"]
        lo68, hi68 = e["interval68"]
        lo95, hi95 = e["interval95"]
        s = (f"{name}: {fmt(e['value'], u)} +- {e['sigma']:.3g}  68% [{lo68:.6g}, {hi68:.6g}]  "
             f"95% [{lo95:.6g}, {hi95:.6g}]")
        if e.get("fixed"):
            s = f"{name}: {fmt(e['value'], u)} (given, not inferred)"
        if name in truth and not e.get("fixed"):
            t = truth[name]
            where = "in 68%" if lo68 <= t <= hi68 else "in 95%" if lo95 <= t <= hi95 else "outside 95%"
            s += f"  | truth {t:.6g} ({where})"
        lines.append(s)
    return lines


#: lowest harmonic sum a periodogram axis shows [σ]: the statistic is ~N(0, 1) off the peak, so
#: values far below are a trial period's noise sum cancelling, not information
PERIODOGRAM_FLOOR_SIGMA = -5.0


def plot_inference(result, prefix, truth: dict | None = None, observer: str | None = None) -> list[str]:
    """``PREFIX_periodogram.png`` and ``PREFIX_likelihood.png``; returns the paths written.

    ``truth`` (the values the CLI prints, in the report's units: h, fractional, deg) is
    marked on each likelihood panel and on the periodogram when given. For a Moon observer
    (``observer="moon"``) the periodogram's peak is the *apparent* period — the same meridian
    faces the Moon once a lunar day, 2π/(Ω − 2π/P_sid) ≈ 24.84 h for Earth — not the
    sidereal rotation the truth records; the plot says so and marks the expected apparent
    period beside the truth.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    prefix = os.fspath(prefix)
    if result.periodogram is not None:
        pg = result.periodogram
        moon = observer == "moon"
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(pg.period_grid / 3600.0, pg.statistic, lw=0.8)
        ax.axvline(pg.period / 3600.0, color="C3", ls="--", lw=1,
                   label=f"P = {pg.period / 3600:.5g} h" + (" (apparent, seen from the Moon)" if moon else ""))
        if truth and "rotation_period" in truth:
            ax.axvline(truth["rotation_period"], color="k", ls=":", lw=1,
                       label=f"truth {truth['rotation_period']:.5g} h" + (" (sidereal rotation)" if moon else ""))
            if moon:
                from workers.geometry import SIDEREAL_MONTH

                apparent = 1.0 / (1.0 / truth["rotation_period"] - 3600.0 / SIDEREAL_MONTH)
                ax.axvline(apparent, color="0.5", ls="-.", lw=1,
                           label=f"expected apparent {apparent:.5g} h = 1/(1/P_sid - 1/27.32 d): the lunar day")
        finite = pg.statistic[np.isfinite(pg.statistic)]
        if finite.size and finite.min() < PERIODOGRAM_FLOOR_SIGMA:
            ax.set_ylim(bottom=PERIODOGRAM_FLOOR_SIGMA)  # the peak is what reads; a deep trough is noise
        ax.set_xscale("log")
        from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

        # enough labelled ticks per decade that a range within one decade still reads (not only "10")
        decades = math.log10(float(pg.period_grid.max()) / float(pg.period_grid.min()))
        subs = (1.0, 2.0, 5.0) if decades > 1.5 else (1.0, 1.2, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)
        ax.xaxis.set_major_locator(LogLocator(base=10, subs=subs))
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("trial period [h]")
        ax.set_ylabel(f"harmonic sum ({pg.n_harmonics} harmonics) [σ]")
        ax.set_title("periodogram of the dynamic spectrum"
                     + ("\n(Moon observer: the pattern repeats on the apparent period, not the sidereal one)"
                        if moon else ""), fontsize=10)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = f"{prefix}_periodogram.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        out.append(path)
    names = [n for n in ("rotation_period", "edge_offset", "tilt") if n in result.curves]
    fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.5))
    axes = np.atleast_1d(axes)
    conv = {"rotation_period": (1 / 3600.0, "rotation period [h]"), "edge_offset": (1e6, "edge offset e [1e-6]"),
            "tilt": (180 / math.pi, "tilt = |sub-observer latitude| [deg]")}
    for ax, name in zip(axes, names):
        c = result.curves[name]
        f, label = conv[name]
        ax.plot(c.x * f, c.log_evidence, "o-", ms=3)
        est = result.estimates[name]
        ax.axvspan(est.interval95[0] * f, est.interval95[1] * f, color="C0", alpha=0.12, label="95%")
        ax.axvspan(est.interval68[0] * f, est.interval68[1] * f, color="C0", alpha=0.25, label="68%")
        ax.axvline(est.value * f, color="C3", lw=1)
        if truth and name in truth:
            scale = {"edge_offset": 1e6}.get(name, 1.0)  # truth is in h, fractional, deg
            ax.axvline(truth[name] * scale, color="k", ls=":", lw=1.2, label=f"truth {truth[name] * scale:.4g}")
        ax.set_xlabel(label)
        ax.set_ylabel(f"Δ log evidence ({c.kind})")
        ax.set_ylim(max(-20.0, float(np.min(c.log_evidence))) - 1, 1)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = f"{prefix}_likelihood.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    out.append(path)
    return out
