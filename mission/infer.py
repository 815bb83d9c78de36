"""Store → host-planet inference inputs, results in the spec's field names, and plots (issue 8).

Two kinds of input are read (:func:`load_inputs`):

* a **campaign store** (``technomap campaign run``): every finished block is Doppler-corrected
  to the rest frame with its own β(t) (:func:`workers.stacking.correct_rows`, flux
  conserving) and keeps its absolute times, so the rotation phase runs on across blocks and
  gaps. For a Moon observer the planner's per-sample geometry stored with the blocks is
  used: the axis azimuth φ(t) and the known rotation-phase terms ψ(t) − Ω_planner t (the
  Moon's motion); the spin period and the axis polar angle θ are then inferred.
* a **spectrogram product** (``technomap simulate``; rest frame, one uniform grid).

The physics is in :mod:`workers.inference` (no store access there). Results are reported
under the campaign spec's field names and units (``target.planet.rotation_period`` [h],
``radius`` [km], ``tilt`` [deg]) plus ``sub_observer_latitude`` [deg], ``doppler_span`` [1]
(B/f0 = RΩ/c, the store attribute of the same name) and ``edge_offset`` [1] (the largest
observable offset, B cos β_obs).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

#: default map degree of the inference (capped by the time-bin Nyquist limit and the channels)
DEFAULT_LMAX = 20

#: output field → (estimate key, unit, factor from SI/radians)
FIELDS = {
    "rotation_period": ("rotation_period", "h", 1.0 / 3600.0),
    "radius": ("radius", "km", 1e-3),
    "tilt": ("tilt", "deg", 180.0 / math.pi),
    "sub_observer_latitude": ("sub_observer_latitude", "deg", 180.0 / math.pi),
    "doppler_span": ("doppler_span", "1", 1.0),
    "edge_offset": ("edge_offset", "1", 1.0),
}


@dataclass
class InferenceInputs:
    """What :func:`load_inputs` returns: rows for the kernels plus what is needed to report."""

    rows: object  # workers.inference.RestFrameRows
    model: object
    kind: str  # "campaign" or "spectrogram"
    observer: str  # "distant", "ground", "moon" or "simulated"
    f0_hz: float | None
    lmax_hint: int | None
    n_blocks: int = 1
    skipped_blocks: list = field(default_factory=list)
    truth: dict = field(default_factory=dict)


def _model_from_attrs(attrs):
    from workers.products import decode_model

    return decode_model(SimpleNamespace(attrs=attrs))


def _product_kind(path) -> str:
    import zarr

    if not os.path.exists(path):
        raise ValueError(f"store: {path} does not exist")
    try:
        attrs = dict(zarr.open_group(path, mode="r", zarr_format=3).attrs)
    except Exception:  # noqa: BLE001 - anything that is not a zarr v3 group
        raise ValueError(f"store: {path} is not a zarr v3 store") from None
    kind = attrs.get("technomap_product")
    if kind not in ("campaign", "spectrogram"):
        raise ValueError(f"store: {path} is neither a campaign store nor a spectrogram product "
                         f"(technomap_product = {kind!r})")
    return kind


def load_inputs(path) -> InferenceInputs:
    """Read a campaign store or a spectrogram product into :class:`InferenceInputs`."""
    path = os.fspath(path)
    if _product_kind(path) == "campaign":
        return _campaign_inputs(path)
    return _spectrogram_inputs(path)


def _campaign_inputs(store) -> InferenceInputs:
    from workers.campaign_store import read_block, read_done, store_attrs
    from workers.grids import FrequencyGrid
    from workers.inference import RestFrameRows
    from workers.stacking import correct_rows

    attrs = store_attrs(store)
    rest = FrequencyGrid(float(attrs["frequency_start"]), float(attrs["channel_width"]), int(attrs["n_channels"]))
    step = float(attrs["time_step_s"])
    moon = attrs.get("observer") == "moon"
    omega_plan = 2 * math.pi / float(attrs["rotation_period_s"])
    done = read_done(store)
    if not done.any():
        raise ValueError(f"store: {store} has no finished block yet (see `technomap campaign status`)")
    power, time, sigma, known, az, tilt = [], [], [], [], [], []
    for b in np.flatnonzero(done):
        blk = read_block(store, int(b))
        rows = correct_rows(blk["power"], blk["freq_start"], rest.step, blk["beta"], rest)
        ok = np.all(np.isfinite(rows), axis=1)
        power.append(rows[ok])
        time.append(blk["time"][ok])
        sigma.append(np.full(int(ok.sum()), blk["noise_sigma"]))
        known.append((blk["psi"] - omega_plan * blk["time"])[ok])
        az.append(blk["azimuth"][ok])
        tilt.append(blk["tilt"][ok])
    sig = np.concatenate(sigma)
    noise = sig if np.all(sig > 0) else None
    rows = RestFrameRows(np.concatenate(power), np.concatenate(time), step, rest, noise,
                         known_phase=np.concatenate(known) if moon else None,
                         azimuth=np.concatenate(az) if moon else None,
                         tilt=np.concatenate(tilt) if moon else None)
    spec = json.loads(attrs["spec"]) if "spec" in attrs else {}
    planet = spec.get("target", {}).get("planet", {})
    tilt_all = np.concatenate(tilt)
    az_all = np.concatenate(az)
    sub = np.degrees(np.arcsin(np.sin(tilt_all) * np.cos(az_all)))
    truth = {"rotation_period": float(attrs["rotation_period_s"]) / 3600.0,
             "radius": float(attrs["planet_radius_m"]) / 1e3,
             "tilt": float(np.degrees(np.mean(tilt_all))),
             "sub_observer_latitude": float(np.mean(np.abs(sub))) if not moon else float(np.mean(sub)),
             "doppler_span": float(attrs["doppler_span"])}
    truth["edge_offset"] = truth["doppler_span"] * float(np.mean(np.cos(np.radians(sub))))
    if not moon and planet:
        truth["tilt"] = abs(float(np.degrees(np.arcsin(np.sin(math.radians(planet["tilt"]))
                                                       * np.cos(math.radians(planet["azimuth"]))))))
    return InferenceInputs(rows, _model_from_attrs(attrs), "campaign", str(attrs.get("observer", "distant")),
                           float(attrs.get("f0_hz")) if attrs.get("f0_hz") else None,
                           spec.get("inversion", {}).get("lmax"), int(done.sum()),
                           [int(b) for b in np.flatnonzero(~done)], truth)


def _spectrogram_inputs(path) -> InferenceInputs:
    from workers.inference import RestFrameRows
    from workers.products import decode_grids, decode_planet, open_product

    ds = open_product(path, "spectrogram")
    if ds.attrs.get("model") == "observed":
        raise ValueError("model: the product was imported without an emission model; the inference needs the beam "
                         "and line width: re-import with a model, or simulate")
    times, freqs = decode_grids(ds)
    power = np.asarray(ds["power"].values, float)
    ok = np.all(np.isfinite(power), axis=1)
    sigma = ds.attrs.get("noise_sigma")
    noise = np.full(int(ok.sum()), float(sigma)) if sigma else None
    rows = RestFrameRows(power[ok], times.centers[ok], times.step, freqs, noise)
    planet = decode_planet(ds)
    sub = abs(math.degrees(math.asin(math.sin(planet.tilt) * math.cos(planet.azimuth))))
    truth = {"rotation_period": planet.period / 3600.0, "radius": planet.radius / 1e3, "tilt": sub,
             "sub_observer_latitude": sub, "doppler_span": planet.doppler_span,
             "edge_offset": planet.doppler_span * math.cos(math.radians(sub))}
    return InferenceInputs(rows, _model_from_attrs(ds.attrs), "spectrogram", "simulated",
                           float(ds.attrs["f0_hz"]) if ds.attrs.get("f0_hz") else None, None, 1, [], truth)


def infer_product(path, *, period_s: float | None = None, lmax: int | None = None, seed: int = 0):
    """Infer the host planet from a store: (PlanetInference, InferenceInputs).

    ``period_s`` [s] fixes the rotation period (needed for data spanning < 2 rotations);
    ``lmax`` defaults to :data:`DEFAULT_LMAX` (Moon stores: the spec's inversion degree, as each
    geometry node costs a kernel), capped by what the sampling resolves.
    """
    from workers.inference import infer_planet

    inp = load_inputs(path)
    default = DEFAULT_LMAX
    if inp.rows.axis_known and inp.lmax_hint:  # one kernel per geometry node: keep the spec's degree
        default = int(inp.lmax_hint)
    result = infer_planet(inp.rows, inp.model, lmax, period=period_s, seed=seed, default_lmax=default)
    return result, inp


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
                     "intervals": "shortest (highest-density) intervals of the evidence posterior with flat priors"}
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


def plot_inference(result, prefix) -> list[str]:
    """``PREFIX_periodogram.png`` and ``PREFIX_likelihood.png``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    prefix = os.fspath(prefix)
    if result.periodogram is not None:
        pg = result.periodogram
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(pg.period_grid / 3600.0, pg.statistic, lw=0.8)
        ax.axvline(pg.period / 3600.0, color="C3", ls="--", lw=1, label=f"P = {pg.period / 3600:.5g} h")
        ax.set_xscale("log")
        from matplotlib.ticker import NullFormatter, ScalarFormatter

        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("trial period [h]")
        ax.set_ylabel(f"harmonic sum ({pg.n_harmonics} harmonics) [σ]")
        ax.set_title("periodogram of the dynamic spectrum")
        ax.legend()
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
