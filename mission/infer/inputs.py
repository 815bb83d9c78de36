"""Store → host-planet inference inputs, results in the spec's field names, and plots (issue 8).

Two kinds of input are read (:func:`load_inputs`):

* a **campaign store** (``technomap campaign run``): every finished block is Doppler-corrected
  to the rest frame with its own β(t) (:func:`workers.stacking.correct_rows`, flux
  conserving) and keeps its absolute times, so the rotation phase runs on across blocks and
  gaps. For a Moon observer the planner's per-sample geometry stored with the blocks is
  used: the axis azimuth φ(t), the known rotation-phase terms ψ(t) − Ω_planner t (the
  Moon's motion) and the frame's rotation rate ω_f(t) (the Doppler is the range rate); the
  spin period, Doppler span and radius are then inferred.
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
    power, time, sigma, known, az, tilt, frame = [], [], [], [], [], [], []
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
        frame.append(blk["frame_rate"][ok] / omega_plan)  # ε = ω_f/Ω (0 in stores from before it)
    sig = np.concatenate(sigma)
    noise = sig if np.all(sig > 0) else None
    rows = RestFrameRows(np.concatenate(power), np.concatenate(time), step, rest, noise,
                         known_phase=np.concatenate(known) if moon else None,
                         azimuth=np.concatenate(az) if moon else None,
                         tilt=np.concatenate(tilt) if moon else None,
                         frame_ratio=np.concatenate(frame) if moon else None)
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
    gain = 1.0
    if moon:  # the largest offset of a row is bG cos(lat) in the rotating frame (workers.inference.evidence)
        from workers.inversion.kernels import frame_gain_phase

        gain = frame_gain_phase(tilt_all, az_all, rows.frame_ratio)[0]
    truth["edge_offset"] = truth["doppler_span"] * float(np.mean(gain * np.cos(np.radians(sub))))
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
