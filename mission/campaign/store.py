"""The campaign store: its template, the spec-hash and integrity checks on resume, and status.

One zarr v3 store per campaign (layout in :mod:`workers.campaign_store`): ``power`` has one
aligned chunk per block, the per-sample geometry (ψ, θ, φ, β) is stored eagerly beside it, and
units are on every variable and coordinate. A store from another campaign (different spec
hash) is refused, never overwritten. On resume every done block is verified (its chunk's
CRC32C and its recorded content digest, :func:`workers.campaign_store.verify_blocks`); a
damaged block counts as not done, so it is recomputed rather than stacked.
"""
from __future__ import annotations

import json
import os

import numpy as np

from workers import campaign_store as cs

from .planner import CampaignPlan, plan_campaign
from .spec import CampaignSpec


class StoreMismatch(ValueError):
    """An existing store belongs to another campaign (different spec hash)."""


def _pad(rows, n, fill=np.nan):
    out = np.full(n, fill)
    out[: len(rows)] = rows
    return out


def template_dataset(plan: CampaignPlan):
    """The store template (coordinates eager, ``power`` lazy) with units on everything."""
    import dask.array as da
    import xarray as xr

    from workers import cf
    from workers.products import planet_attrs, software_version

    nb, nt, nc = plan.n_blocks, plan.n_time, plan.n_chan
    per_sample = {}
    for name, units, attr, long_name in (
            ("time", "s", "time_s", "time since the campaign start (sample centre)"),
            ("mjd", "d", "mjd", "modified Julian date (UTC) of the sample centre"),
            ("beta", "1", "beta", "total Doppler term beta, f_obs = f_emit (1 + beta)"),
            ("v_bary", "m/s", "v_bary", "observer barycentric velocity along the line of sight, receding positive "
                                          "(minus astropy's radial_velocity_correction)"),
            ("v_orbit", "m/s", "v_orbit", "planet Keplerian velocity (receding positive)"),
            ("v_moon", "m/s", "v_moon", "Earth-Moon velocity (receding positive)"),
            ("psi", "rad", "psi", "rotation phase of the prime meridian"),
            ("tilt", "rad", "tilt", "axis polar angle theta seen by the observer"),
            ("azimuth", "rad", "azimuth", "axis azimuth phi seen by the observer"),
            ("frame_rate", "rad/s", "frame_rate", "rotation rate of the observer frame about its z axis "
                                                  "(the Moon's orbital rate; 0: a fixed frame)"),
            ("fold_phase", "rad", "fold_phase", "phase of the fold period")):
        sign = -1.0 if name == "v_bary" else 1.0  # stored receding positive, like v_orbit and v_moon (planner: approaching)
        arr = np.stack([_pad(sign * np.asarray(getattr(b, attr)), nt) for b in plan.blocks])
        per_sample[name] = (("block", "sample"), arr, {"units": units, "long_name": long_name})
    if plan.blocks and plan.blocks[0].v_rx is not None:  # moon_reflection (mission.campaign.moon_reflection)
        for name, units, attr, long_name in (
                ("v_receiver", "m/s", "v_rx", "receiving leg: range rate Moon to telescope, receding positive "
                                             "(in beta)"),
                ("moon_distance_rx", "m", "d2_m", "Moon to receiving telescope distance"),
                ("moon_elevation", "deg", "elevation", "elevation of the Moon's centre at the telescope"),
                ("lunar_spread", "1", "spread", "lunar Doppler spread: half-width of the semicircle profile each "
                                               "line is convolved with, fractional offset (RMS = half-width / 2)")):
            arr = np.stack([_pad(np.asarray(getattr(b, attr)), nt) for b in plan.blocks])
            per_sample[name] = (("block", "sample"), arr, {"units": units, "long_name": long_name})
    freq = np.stack([b.freq_start + plan.rest.step * (np.arange(nc) + 0.5) for b in plan.blocks])
    spec = plan.spec
    unit = "population" if spec.transmitters.catalog == "cities" else "1"
    data = {
        "power": (("block", "sample", "channel"), da.full((nb, nt, nc), np.nan, dtype=np.float32, chunks=(1, nt, nc)),
                  {"units": unit, "long_name": "observed power per pixel (carries the orbital drift)"}),
        "done": (("block",), np.zeros(nb, np.int8), {"units": "1", "long_name": "1 when the block is written"}),
        "digest": (("block",), np.zeros(nb, np.uint64),
                   {"units": "1", "long_name": "BLAKE2b-64 digest of the block's float32 power chunk (0: none)"}),
        "noise_sigma": (("block",), np.array([b.noise_sigma for b in plan.blocks]),
                        {"units": unit, "long_name": "per-pixel noise sigma of the block"}),
        "start_mjd": (("block",), np.array([b.start_mjd for b in plan.blocks]),
                      {"units": "d", "long_name": "modified Julian date (UTC) of the block start"}),
        "freq_start": (("block",), np.array([b.freq_start for b in plan.blocks]),
                       {"units": "1", "long_name": "observed fractional offset of the first channel edge"}),
        "n_valid": (("block",), np.array([b.n_time for b in plan.blocks], np.int64),
                    {"units": "1", "long_name": "valid samples in the block (the rest is NaN padding)"}),
        **{k: v for k, v in per_sample.items() if k != "time"},
    }
    if plan.sites:  # ground: which site took each block, and its SEFD (the block's noise)
        data["site"] = (("block",), np.array([b.site for b in plan.blocks], np.int16),
                        {"units": "1", "long_name": "index of the block's observing site in the root attribute "
                                                    "'sites' (JSON, spec order)"})
        data["sefd"] = (("block",), np.array([plan.sites[b.site].sefd_jy for b in plan.blocks]),
                        {"units": "Jy", "long_name": "SEFD of the block's site in its receiver band"})
    coords = {"block": ("block", np.arange(nb), {"units": "1", "long_name": "block (observing window) index"}),
              "sample": ("sample", np.arange(nt), {"units": "1", "long_name": "sample index within the block"}),
              "channel": ("channel", np.arange(nc), {"units": "1", "long_name": "channel index"}),
              "time": per_sample["time"],
              "frequency": (("block", "channel"), freq, {"units": "1", "long_name": "observed fractional offset"})}
    model_params = plan.model.params()
    attrs = {
        **cf.global_attrs(f"technomap campaign {spec.name}: block spectrograms, stacks and map"),
        "technomap_product": cs.PRODUCT, "product_version": 2, "software_version": software_version(),
        "digest_binding": cs.DIGEST_BINDING,
        "spec": json.dumps(spec.model_dump(mode="json")), "spec_hash": plan.spec_hash, "name": spec.name,
        "observer": spec.observer.kind, "source_name": plan.target_name, "telescope": plan.telescope or "",
        "f0_hz": plan.f0_hz, "time_step_s": plan.time_step, "frequency_start": plan.rest.start,
        "channel_width": plan.rest.step, "n_channels": plan.rest.n, "obs_start_mjd": plan.blocks[0].start_mjd,
        "noise_convention": plan.noise_convention, "fold_period_s": plan.fold_period_s,
        **planet_attrs(plan.planet), **model_params,
    }
    if plan.sites:
        from .network import site_records

        attrs["sites"] = json.dumps(site_records(plan.sites))
    for key, val in (("ra_deg", plan.ra_deg), ("dec_deg", plan.dec_deg), ("distance_m", plan.distance_m),
                     ("sefd_jy", plan.sefd_jy), ("eirp_per_unit_w", plan.eirp_per_unit_w)):
        if val is not None:
            attrs[key] = float(val)
    return xr.Dataset(data, coords=coords, attrs=attrs)


def check_owner(plan: CampaignPlan, store: str) -> bool:
    """False when nothing exists at ``store``; True when it holds this campaign; else
    :class:`StoreMismatch` (another campaign's store, or not a campaign store)."""
    store = cs.normalize_store(os.fspath(store))
    if not _remote_exists(store):
        return False
    if wiped_store(store):  # what `campaign status` calls "no store there": started over, not refused
        from workers.storage import remove

        remove(store, recursive=True)
        return False
    try:
        attrs = cs.store_attrs(store)
    except Exception:  # noqa: BLE001
        raise StoreMismatch(f"store: {store} exists and is not a campaign store; choose another --out") from None
    if attrs.get("technomap_product") != cs.PRODUCT:
        raise StoreMismatch(f"store: {store} exists and is not a campaign store; choose another --out")
    if attrs.get("spec_hash") != plan.spec_hash:
        raise StoreMismatch(f"store: {store} holds campaign {attrs.get('name')!r} with spec hash "
                            f"{str(attrs.get('spec_hash'))[:12]}, not {plan.spec_hash[:12]}; refusing to overwrite "
                            "(choose another --out or delete it)")
    if attrs.get("observer") == "moon" and not cs.has_variable(store, "frame_rate"):
        raise StoreMismatch(f"store: {store} was written before the Moon observer's Doppler included the frame's "
                            "rotation (the range rate, issue 25); its done blocks follow the old model: delete it "
                            "or choose another --out")
    return True


def prepare_store(plan: CampaignPlan, store: str) -> tuple[np.ndarray, dict]:
    """Create the template or check an existing store.

    Returns ``(done, damaged)``: the flags of the blocks that are done *and verified*, and
    ``{block: reason}`` for done blocks that failed verification (to be recomputed).
    """
    store = cs.normalize_store(os.fspath(store))
    if check_owner(plan, store):
        done = cs.read_done(store)
        damaged = cs.verify_blocks(store, done)
        done[list(damaged)] = False
        # chunks of blocks that are not done (damaged, or a task killed before its done flag)
        # are deleted, so the recomputed block is written once (workers.storage, write-once keys)
        stale = sorted(b for b in cs.written_blocks(store) if b < done.size and not done[b])
        if stale:
            cs.discard_blocks(store, stale)
        return done, damaged
    cs.create_template(store, template_dataset(plan), plan.n_time, plan.n_chan)
    return np.zeros(plan.n_blocks, bool), {}


def wiped_store(store: str) -> bool:
    """True when ``store`` holds only leftovers of a zarr store and no root ``zarr.json``: a store
    whose objects were deleted while a run still wrote to it (issue 26), or one interrupted before
    its template landed. Nothing in it can be trusted (no metadata names its campaign), so a run
    starts it over; any other content (a key that is not zarr metadata or a chunk) is refused."""
    from workers.storage import exists, join, list_keys

    if exists(join(store, "zarr.json")):
        return False
    keys = list_keys(store)
    return bool(keys) and all(k.endswith("zarr.json") or "/c/" in f"/{k}" for k in keys)


def _remote_exists(url: str) -> bool:
    """True when anything exists at the store path or URL."""
    from workers.storage import exists

    return exists(url)


def store_status(store: str) -> tuple[int, int]:
    """(blocks done and verified, blocks total) of a campaign store."""
    done, total, _ = store_report(store)
    return done, total


def store_report(store: str) -> tuple[int, int, dict]:
    """(blocks done and verified, blocks total, ``{block: reason}`` of damaged done blocks)."""
    try:
        attrs = cs.store_attrs(store)
    except Exception:  # noqa: BLE001 - unreadable metadata: not a store we can report on
        raise ValueError(f"store: {store} is not a readable campaign store") from None
    if attrs.get("technomap_product") != cs.PRODUCT:
        raise ValueError(f"store: {store} is not a campaign store")
    done = cs.read_done(store)
    damaged = cs.verify_blocks(store, done)
    return int(done.sum()) - len(damaged), int(done.size), damaged


def plan_from_store(store: str) -> CampaignPlan:
    """Re-plan the campaign recorded in a store (planning is deterministic)."""
    from workers.campaign_store import PRODUCT, store_attrs

    attrs = store_attrs(store)
    if attrs.get("technomap_product") != PRODUCT:
        raise ValueError(f"store: {store} is not a campaign store")
    return plan_campaign(CampaignSpec.model_validate(json.loads(attrs["spec"])))
