"""Campaign figures: phase coverage of a plan, an observed block and the stacks.

The PNGs go beside the store, in the same directory or object prefix: ``x.zarr`` gets
``x_spectrogram.png``, ``x_stack.png``, ``x_stack_uncorrected.png`` and ``x_map.png``
(``s3://bucket/p/x.zarr`` → ``s3://bucket/p/x_map.png``, one object each), never a file in
the working directory (:func:`workers.storage.sibling`).
"""
from __future__ import annotations

import math

import numpy as np

from workers.storage import output_target, sibling, zarr_store

from .planner import CampaignPlan


def plot_coverage(plan, path, n_phase: int = 72):
    """Rotational-phase coverage of a plan (PNG): the phase of every sample per block, coloured by
    site; below it (a real plan), the co-added SNR per sub-observer longitude of each site and of
    all sites together (:func:`mission.campaign.network.longitude_coverage`)."""
    from workers.plots import _pyplot

    plt = _pyplot()
    sites = getattr(plan, "sites", None) or []
    fig, axes = plt.subplots(2 if hasattr(plan, "fold_period_s") else 1, 1, squeeze=False,
                             figsize=(7, 6.5 if hasattr(plan, "fold_period_s") else 3.5), dpi=110)
    ax = axes[0, 0]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labelled = set()
    for b in plan.blocks:
        ph = np.degrees(b.fold_phase % (2 * np.pi))
        s = getattr(b, "site", 0)
        label = sites[s].name if len(sites) > 1 and s not in labelled else None
        labelled.add(s)
        ax.plot(ph, np.full(ph.size, b.index), ".", ms=1.5, color=colours[s % len(colours)] if len(sites) > 1
                else None, label=label)
    ax.set_xlabel("rotation phase [deg]")
    ax.set_ylabel("block")
    if len(sites) > 1:
        ax.legend(loc="upper right", fontsize=7, markerscale=6)
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # blocks are whole numbers
    cov = plan.coverage(n_phase)
    ax.set_title(f"{plan.spec.name}: {np.count_nonzero(cov) / cov.size:.0%} of phase covered")
    ax.set_xlim(0, 360)
    if axes.shape[0] > 1:
        from .network import longitude_coverage

        lc = longitude_coverage(plan, n_phase)
        ax2 = axes[1, 0]
        finite = lambda x: np.where(np.isfinite(x), x, 1.0)  # noqa: E731 - a noise-free plan: 1 where seen
        rows = [(n, lc.snr[k], colours[k % len(colours)]) for k, n in enumerate(lc.sites)]
        if len(lc.sites) > 1:
            rows.append(("combined", lc.combined, "k"))
        for name, snr, colour in rows:
            frac = float(np.count_nonzero(snr > 0) / snr.size)
            ax2.stairs(finite(snr), lc.lon_edges, color=colour, label=f"{name} ({frac:.0%})")
        ax2.set_xlim(-180, 180)
        ax2.set_xlabel("sub-observer longitude [deg east]")
        noise_free = not np.isfinite(lc.combined[lc.combined > 0]).any()
        ax2.set_ylabel("seen (1) / not seen (0)" if noise_free else "co-added peak SNR per bin")
        if not noise_free and np.any(lc.combined > 0):
            ax2.set_yscale("symlog", linthresh=max(1e-3, float(np.min(lc.combined[lc.combined > 0]))))
        ax2.set_title(f"longitudes at the rotation period {lc.period_s / 3600:.4g} h; never seen "
                      f"{1 - lc.fraction():.0%}")
        ax2.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_base(store: str) -> str:
    """The store's path or URL without ``.zarr``: PNGs are ``{base}_{name}.png`` beside it."""
    return sibling(store, "")


def stack_observed(plan: CampaignPlan, n_phase: int, coverage, corrected: bool) -> np.ndarray:
    """(n_phase, rest channels) bool: which pixels of a stack hold observed power.

    A phase bin no row fell in (``coverage`` 0: the ground stack's hours below the horizon)
    is unobserved, and so is a rest channel no observed channel of the bin's rows reached
    (:func:`workers.stacking.observed_channels`; without the Doppler correction a drifting
    band leaves a strip at the edge)."""
    from workers.stacking import observed_channels

    obs = np.zeros((n_phase, plan.rest.n), bool)
    for b in plan.blocks:
        beta = b.beta if corrected else np.zeros_like(b.beta)
        rows = observed_channels(b.freq_start, plan.rest.step, plan.n_chan, beta, plan.rest)
        k = np.floor((b.fold_phase % (2 * np.pi)) / (2 * np.pi) * n_phase).astype(int) % n_phase
        np.logical_or.at(obs, k, rows)
    return obs & (np.asarray(coverage) > 0)[:, None]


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
    noiseless = plan.noise_convention == "none"
    with output_target(path) as target:
        plot_spectrogram(view, target, title=f"{plan.spec.name}: block 0 as observed ({drift})",
                         norm="log" if noiseless else "asinh", noise_sigma=blk["noise_sigma"])
    out.append(f"wrote {path}")
    no_doppler = all(not np.any(b.beta) for b in plan.blocks)
    for group in ("stack", "stack_uncorrected"):
        ds = xr.open_zarr(zarr_store(store, read_only=True), group=group, consolidated=False).load()
        hours = ds.phase.values / plan.planet.omega / 3600.0
        observed = stack_observed(plan, ds.sizes["phase"], ds["coverage"].values, corrected=group == "stack")
        view = xr.Dataset({"power": (("time", "frequency"), ds["folded_power"].values,
                                     {"units": ds["folded_power"].attrs.get("units", "")})},
                          coords={"time": hours * 3600.0, "frequency": ds.frequency.values},
                          attrs={"model": plan.spec.emission.model, "tilt_deg": math.degrees(plan.planet.tilt)})
        path = f"{base}_{group}.png"
        title = f"{plan.spec.name}: {group.replace('_', ' ')} of {plan.n_blocks} blocks"
        if no_doppler:
            title += " (identical: this observer has no Doppler terms, β = 0, so nothing is corrected)"
        with output_target(path) as target:
            plot_spectrogram(view, target, title=title, norm="log" if noiseless else "asinh", observed=observed)
        out.append(f"wrote {path}" + (" (same as the stack: β = 0 for this observer)"
                                      if no_doppler and group == "stack_uncorrected" else ""))
    return out
