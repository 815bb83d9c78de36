"""After the blocks: invert the stack into the store's ``map`` group and draw the plots."""
from __future__ import annotations

import json
import math
import os

import numpy as np

from .planner import CampaignPlan, plan_campaign
from .spec import CampaignSpec


def plan_from_store(store: str) -> CampaignPlan:
    """Re-plan the campaign recorded in a store (planning is deterministic)."""
    from workers.campaign_store import PRODUCT, store_attrs

    attrs = store_attrs(store)
    if attrs.get("technomap_product") != PRODUCT:
        raise ValueError(f"store: {store} is not a campaign store")
    return plan_campaign(CampaignSpec.model_validate(json.loads(attrs["spec"])))


def stack_inputs(plan: CampaignPlan, store: str, group: str = "stack"):
    """The stack as a one-rotation spectrogram: (power, TimeGrid, FrequencyGrid, planet, σ per row)."""
    import xarray as xr

    from workers.geometry import Planet
    from workers.grids import TimeGrid

    ds = xr.open_zarr(store, group=group, consolidated=False)
    stack = np.asarray(ds["stack"].values, float)
    weight = np.asarray(ds.weight.values, float)
    n_phase = stack.shape[0]
    times = TimeGrid(0.0, plan.planet.period / n_phase, n_phase)
    b0 = plan.blocks[0]
    tilt = float(np.mean(np.concatenate([b.tilt for b in plan.blocks])))
    az = float(np.mean(np.concatenate([b.azimuth for b in plan.blocks])))
    planet = Planet(plan.planet.radius, plan.planet.period, tilt, az)
    with np.errstate(divide="ignore"):
        sigma = np.where(weight > 0, 1.0 / np.sqrt(weight), np.inf)
    if plan.noise_convention == "none":
        sigma = np.where(weight > 0, 1.0, np.inf)
    phase0 = float(b0.psi[0] - plan.planet.omega * b0.time_s[0]) if plan.spec.observer.kind != "moon" else 0.0
    return stack, times, plan.rest, planet, sigma, phase0


def finish_products(plan: CampaignPlan, store: str, plots: bool = True, client=None) -> list[str]:
    """Invert (stack, or per-block normal equations on ``client``) and write plots; report lines."""
    from workers.campaign_store import normalize_store

    store = normalize_store(store)
    lines = []
    try:
        from .mapping import invert_to_store
    except ImportError:  # inversion not built in this checkout
        invert_to_store = None
    if invert_to_store is not None:
        lines += invert_to_store(plan, store, client)
    if plots:
        lines += write_plots(plan, store)
    lines.append(f"products: {store if '://' in store else os.path.abspath(store)} (groups: stack, stack_uncorrected"
                 f"{', map' if invert_to_store else ''})")
    return lines


def plot_base(store: str) -> str:
    """PNGs go beside a local store, or into the working directory for a remote URL."""
    store = store.rstrip("/")
    if "://" in store:
        return os.path.abspath(os.path.splitext(store.rsplit("/", 1)[-1])[0])
    return os.path.splitext(os.path.abspath(store))[0]


def write_plots(plan: CampaignPlan, store: str) -> list[str]:
    import xarray as xr

    from workers.plots.spectrogram import plot_spectrogram

    base = plot_base(store)
    out = []
    from workers.campaign_store import read_block

    blk = read_block(store, 0)  # one observed block, with its orbital drift, as recorded
    freq = blk["freq_start"] + plan.rest.step * (np.arange(blk["power"].shape[1]) + 0.5)
    unit = "population" if plan.spec.transmitters.catalog == "cities" else "1"
    view = xr.Dataset({"power": (("time", "frequency"), blk["power"], {"units": unit})},
                      coords={"time": blk["time"] - blk["time"][0] + plan.time_step / 2, "frequency": freq},
                      attrs={"model": plan.spec.emission.model, "tilt_deg": math.degrees(plan.planet.tilt)})
    path = f"{base}_spectrogram.png"
    drift = "with its Doppler drift" if np.any(blk["beta"]) else "no orbital drift for this observer"
    plot_spectrogram(view, path, title=f"{plan.spec.name}: block 0 as observed ({drift})",
                     log=plan.noise_convention == "none")
    out.append(f"wrote {path}")
    for group in ("stack", "stack_uncorrected"):
        ds = xr.open_zarr(store, group=group, consolidated=False).load()
        hours = ds.phase.values / plan.planet.omega / 3600.0
        view = xr.Dataset({"power": (("time", "frequency"), np.nan_to_num(ds["stack"].values),
                                     {"units": ds["stack"].attrs.get("units", "")})},
                          coords={"time": hours * 3600.0, "frequency": ds.frequency.values},
                          attrs={"model": plan.spec.emission.model, "tilt_deg": math.degrees(plan.planet.tilt)})
        path = f"{base}_{group}.png"
        plot_spectrogram(view, path, title=f"{plan.spec.name}: {group.replace('_', ' ')} of {plan.n_blocks} blocks",
                         log=plan.noise_convention == "none")
        out.append(f"wrote {path}")
    return out
