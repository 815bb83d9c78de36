"""What ``technomap export`` takes from a campaign store: one block, or a time range of its blocks.

A campaign store (:mod:`workers.campaign_store`) holds the observed spectra of every block
(observing window) in the observer's frame, each block on its own band of the rest-channel
lattice (the Doppler drift moves the band between blocks). :func:`campaign_span` selects

* one block (``--block N``): its valid samples and its whole band; or
* a time range (``--time-range START END``, seconds since the spec's ``observation.start``):
  the whole spectra inside [START, END] of one run of *contiguous* blocks (a filterbank file
  has one tstart and one tsamp, so a range may not cross a gap in the observation), on the
  channels that every selected block observed.

and the observation the store records for the file headers: the MJD (UTC) of the first
spectrum, the target's name and ICRS position, the telescope (none for a distant or Moon
observer: sigproc's telescope_id 0), f0 and the channel width (the spec's), tsamp (the
spec's time step). Bad selections raise :class:`SpanError` naming the option and the
allowed range; an incomplete store (no commit marker) is refused.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from workers import campaign_store as cs
from workers import storage
from workers.grids import FrequencyGrid, TimeGrid

#: tolerance on bin edges, in time steps (the stored times are float64 sums of steps)
_EPS = 1e-6


class SpanError(ValueError):
    """A selection the store cannot give; ``option`` names the CLI option at fault."""

    def __init__(self, option: str, message: str):
        self.option = option
        super().__init__(f"{option}: {message}")
        self.message = message


@dataclass
class CampaignSpan:
    """The selected spectra and what the file headers need from the store."""

    power: np.ndarray  # (time, channel ascending), float64
    times: TimeGrid  # [s since observation.start]
    freqs: FrequencyGrid  # observed fractional offsets u, f = f0 (1 + u)
    attrs: dict  # observation fields for mission.cli.observation.resolve, and f0_hz
    blocks: list  # (block, first row, end row) of each selected piece
    noise_sigma: float | None
    npol: int
    units: str
    observer: str
    spec: dict  # the campaign spec (JSON) recorded in the store
    notes: list = field(default_factory=list)

    @property
    def record_hint(self) -> str:
        return ("give them in the campaign spec (target.name, or target.ra/target.dec; observer.telescope) "
                "and run it again")

    @property
    def no_telescope(self) -> str:
        return (f"observer {self.observer}: the campaign has no telescope; writing sigproc's telescope_id = 0 (Fake)")

    def target_coord(self, ra_deg: float, dec_deg: float):
        """The campaign's target with its space motion (as planned), when (ra, dec) are the store's; else None."""
        if (ra_deg, dec_deg) != (self.attrs.get("ra_deg"), self.attrs.get("dec_deg")):
            return None  # the caller gave another position
        from .planner import _resolve_target, _target_coord
        from .spec import CampaignSpec

        spec = CampaignSpec.model_validate(self.spec)
        cat, _, ra, dec, dist = _resolve_target(spec)
        return _target_coord(spec, cat, ra, dec, dist)

    def file_attrs(self, i0: int, i1: int) -> dict:
        """technomap_* FBH5 root attributes of the file holding spectra [i0, i1) of the span."""
        return {"technomap_campaign_blocks": _blocks_text(self.pieces(i0, i1)), "technomap_observer": self.observer}

    def pieces(self, i0: int, i1: int) -> list:
        """(block, first row, end row) of the span's spectra [i0, i1)."""
        out, k = [], 0
        for b, r0, r1 in self.blocks:
            lo, hi = max(i0, k), min(i1, k + r1 - r0)
            if lo < hi:
                out.append((b, r0 + lo - k, r0 + hi - k))
            k += r1 - r0
        return out

    @property
    def summary(self) -> dict:
        return {"blocks": [{"block": b, "first_sample": r0, "end_sample": r1} for b, r0, r1 in self.blocks],
                "time_start_s": self.times.start, "time_end_s": self.times.end, "observer": self.observer}


def _blocks_text(pieces) -> str:
    return ", ".join(f"{b}[{r0}:{r1}]" for b, r0, r1 in pieces)


def is_campaign(path) -> bool:
    """True when ``path`` is a zarr store whose root says ``technomap_product = campaign``."""
    path = os.fspath(path)
    if not storage.is_remote(path) and not os.path.isdir(path):
        return False
    try:
        return cs.store_attrs(path).get("technomap_product") == cs.PRODUCT
    except Exception:  # noqa: BLE001 - not a zarr group: the product path reports it
        return False


def _h(seconds: float) -> str:
    return f"{seconds / 3600.0:.6g} h"


def _runs(table: dict) -> list[list[int]]:
    """Blocks grouped into runs of contiguous time (each block starts where the last ended)."""
    step, runs = table["time_step"], []
    for b in range(table["n_valid"].size):
        if runs:
            prev = runs[-1][-1]
            end = table["time_start"][prev] + table["n_valid"][prev] * step
            if abs(table["time_start"][b] - end) <= _EPS * step:
                runs[-1].append(b)
                continue
        runs.append([b])
    return runs


def _select(table: dict, block: int | None, time_range) -> list[tuple[int, int, int]]:
    """(block, first row, end row) of the selection, or :class:`SpanError`."""
    nb, step = table["n_valid"].size, table["time_step"]
    ts, nv = table["time_start"], table["n_valid"]
    if block is not None and time_range is not None:
        raise SpanError("--time-range", "give --block or --time-range, not both")
    if block is None and time_range is None:
        raise SpanError("--block", f"a campaign store needs --block N (0 to {nb - 1}) or --time-range START END "
                                   f"(within {_h(ts[0])} to {_h(ts[-1] + nv[-1] * step)} since observation.start)")
    if block is not None:
        if not 0 <= block < nb:
            raise SpanError("--block", f"{block} is out of range: the store has blocks 0 to {nb - 1}")
        return [(int(block), 0, int(nv[block]))]
    a, b = (float(t) for t in time_range)
    lo, hi = float(ts[0]), float(ts[-1] + nv[-1] * step)
    eps = _EPS * step
    if not a < b:
        raise SpanError("--time-range", f"START must be before END, got {_h(a)} to {_h(b)}")
    if a < lo - eps or b > hi + eps:
        raise SpanError("--time-range", f"{_h(a)} to {_h(b)} is outside the data: the store holds {_h(lo)} to "
                                        f"{_h(hi)} since observation.start")
    runs = _runs(table)
    spans = [(float(ts[r[0]]), float(ts[r[-1]] + nv[r[-1]] * step), r) for r in runs]
    inside = [r for s, e, r in spans if s - eps <= a and b <= e + eps]
    if not inside:
        listed = "; ".join(f"{_h(s)} to {_h(e)} (block{'s' if len(r) > 1 else ''} "
                           f"{cs.block_ranges(r)})" for s, e, r in spans)
        raise SpanError("--time-range", f"{_h(a)} to {_h(b)} crosses a gap in the observation; choose a range "
                                        f"within one of: {listed}")
    out = []
    for blk in inside[0]:
        starts = ts[blk] + step * np.arange(nv[blk])
        rows = np.flatnonzero((starts >= a - eps) & (starts + step <= b + eps))
        if rows.size:
            out.append((int(blk), int(rows[0]), int(rows[-1]) + 1))
    if not out:
        raise SpanError("--time-range", f"{_h(a)} to {_h(b)} holds no whole spectrum (time step {step:g} s)")
    return out


def _shared_band(table: dict, blocks: list, width: float, option: str):
    """The channels every one of ``blocks`` observed, on the rest-channel lattice.

    Block b's band starts shift[b] channels above the first block's (``fs0``); the shared
    channels are [lo, hi) of the first block's. Returns (fs0, shift, lo, hi, notes)."""
    n_chan = table["n_channels"]
    fs0 = table["freq_start"][blocks[0]]
    shift = {b: int(round((table["freq_start"][b] - fs0) / width)) for b in blocks}
    lo, hi = max(shift.values()), min(shift.values()) + n_chan
    notes = []
    if hi - lo < 2:
        raise SpanError(option, f"blocks {cs.block_ranges(list(shift))} share {max(hi - lo, 0)} channels "
                                "(their bands moved apart with the Doppler drift); choose a shorter range")
    if len(set(shift.values())) > 1:
        notes.append(f"blocks {cs.block_ranges(list(shift))} observe bands shifted by up to "
                     f"{max(shift.values()) - min(shift.values())} channels (the Doppler drift between them); "
                     f"exporting the {hi - lo} of {n_chan} channels all of them cover")
    return fs0, shift, lo, hi, notes


def _network_site(store: str, attrs: dict, blocks: list) -> str:
    """The telescope of the selected blocks of a network store (``site`` per block, the ``sites``
    attribute); a selection across sites is refused (one file is one telescope's)."""
    sites = json.loads(attrs["sites"])
    site = np.asarray(cs._open(store, "site")[:])
    chosen = sorted({int(site[b]) for b in blocks})
    if len(chosen) > 1:
        raise SpanError("--time-range", f"the selection spans blocks of {len(chosen)} sites "
                        f"({', '.join(sites[k]['name'] for k in chosen)}); export one site's blocks at a time "
                        "(--block N)")
    return sites[chosen[0]]["name"].split(" #")[0]


def campaign_span(store, *, block: int | None = None, time_range=None) -> CampaignSpan:
    """The spectra of one block or of a time range ([start, end] seconds since observation.start).

    Every block read is verified (:func:`workers.campaign_store.read_block`: checksums and
    content digest). Raises :class:`SpanError` for a selection outside the data and
    :class:`workers.storage.StoreIncomplete` for a store without its commit marker.
    """
    store = storage.normalize(os.fspath(store))
    storage.require_committed(store)
    attrs = cs.store_attrs(store)
    table = cs.block_table(store)
    pieces = _select(table, block, time_range)
    step, width = table["time_step"], float(attrs["channel_width"])
    # bands on one lattice of rest channels: block b starts d_b channels above the first selected block
    fs0, shift, lo, hi, notes = _shared_band(table, [b for b, _, _ in pieces], width, "--time-range")
    rows = []
    for b, r0, r1 in pieces:
        data = cs.read_block(store, b)["power"]
        rows.append(data[r0:r1, lo - shift[b]:hi - shift[b]])
    power = np.concatenate(rows, axis=0)
    if not np.all(np.isfinite(power)):
        raise ValueError(f"store: the selected spectra of {store} hold non-finite values (a damaged store?)")
    b0, r0, _ = pieces[0]
    times = TimeGrid(float(table["time_start"][b0] + r0 * step), step, power.shape[0])
    freqs = FrequencyGrid(float(fs0 + lo * width), width, hi - lo)
    spec = json.loads(attrs["spec"])
    observer = str(attrs.get("observer", spec["observer"]["kind"]))
    obs = {"f0_hz": float(attrs["f0_hz"]),
           "obs_start_mjd": float(table["start_mjd"][b0] + r0 * step / 86400.0),
           "source_name": attrs.get("source_name") or None,
           "ra_deg": attrs.get("ra_deg"), "dec_deg": attrs.get("dec_deg"),
           "telescope": attrs.get("telescope") or ("fake" if observer != "ground" else None)}
    if len(json.loads(attrs.get("sites", "[]"))) > 1:  # a network: the selected blocks' own site
        obs["telescope"] = _network_site(store, attrs, [b for b, _, _ in pieces])
    sig = np.array([table["noise_sigma"][b] for b, _, _ in pieces])
    sigma = None
    if np.all(np.isfinite(sig) & (sig > 0)):
        sigma = float(np.mean(sig))
        if np.ptp(sig) > 1e-9 * sigma:
            notes.append(f"the blocks' noise sigma differs ({sig.min():.6g} to {sig.max():.6g}); the radiometer "
                         f"baseline uses their mean")
    return CampaignSpan(power=np.asarray(power, float), times=times, freqs=freqs, attrs=obs, blocks=pieces,
                        noise_sigma=sigma, npol=int(spec.get("noise", {}).get("npol", 1)), units=table["units"],
                        observer=observer, spec=spec, notes=notes)


@dataclass
class CadenceScanData:
    """One file of a cadence set: an ON scan (a campaign block) or an OFF scan (noise only)."""

    letter: str  # 'A' = the target (ON), other letters OFF positions
    times: TimeGrid  # [s since observation.start]
    tstart_mjd: float  # MJD (UTC) of the scan's first spectrum
    power: np.ndarray  # (time, channel ascending)
    block: int | None = None  # the store's block (ON scans)

    @property
    def on(self) -> bool:
        return self.letter == "A"


@dataclass
class CadenceSet:
    """A complete repetition of the campaign's cadence pattern, scan by scan in time order."""

    index: int
    pattern: str
    scans: list
    freqs: FrequencyGrid
    attrs: dict  # as CampaignSpan.attrs (the ON target's observation)
    off_offset_deg: float
    noise_sigma: float | None
    npol: int
    units: str
    observer: str
    spec: dict
    notes: list = field(default_factory=list)


def cadence_set(store, index: int) -> CadenceSet:
    """The ``index``-th complete repetition of the campaign's ``observation.cadence`` (0-based).

    ON scans are the store's blocks (verified reads), OFF scans the same shape of radiometer
    noise only: the OFF positions hold no target emission. Their noise has the ON blocks' σ
    and statistics, from ``SeedSequence([seed, 2**40 + scan])`` (deterministic, never a
    block's stream). Every file is on the channels all the set's ON blocks observed. The
    scan times come from planning the store's spec again (:mod:`mission.campaign.cadence`).
    """
    from astropy.time import Time

    from workers.blocks import block_noise

    from .planner import plan_campaign
    from .spec import CampaignSpec

    store = storage.normalize(os.fspath(store))
    storage.require_committed(store)
    attrs = cs.store_attrs(store)
    spec_doc = json.loads(attrs["spec"])
    spec = CampaignSpec.model_validate(spec_doc)
    if spec.observation.cadence is None:
        raise SpanError("--cadence-set", "the campaign has no observation.cadence; export --block or --time-range")
    plan = plan_campaign(spec)
    sets = plan.cadence.sets()
    if not sets:
        raise SpanError("--cadence-set", f"no window holds a whole {spec.observation.cadence.pattern} set")
    if not 0 <= index < len(sets):
        raise SpanError("--cadence-set", f"{index} is out of range: the campaign has sets 0 to {len(sets) - 1}")
    scans = sets[index]
    table = cs.block_table(store)
    step, width = table["time_step"], float(attrs["channel_width"])
    on_blocks = [s.block for s in scans if s.on]
    fs0, shift, lo, hi, notes = _shared_band(table, on_blocks, width, "--cadence-set")
    n_rows = int(table["n_valid"][on_blocks[0]])
    sig = np.array([table["noise_sigma"][b] for b in on_blocks])
    sigma = float(np.mean(sig)) if np.all(np.isfinite(sig) & (sig > 0)) else None
    n = spec.noise
    dof = 2 * n.npol * width * float(attrs["f0_hz"]) * step
    t0_mjd = Time(spec.observation.start, scale="utc").mjd
    out = []
    for k, s in enumerate(scans):
        if s.on:
            power = cs.read_block(store, s.block)["power"][:n_rows, lo - shift[s.block]:hi - shift[s.block]]
            mjd = float(table["start_mjd"][s.block])
        else:
            power = (block_noise((n_rows, hi - lo), sigma, spec.seed, 2**40 + index * len(scans) + k,
                                 n.statistics, dof) if sigma else np.zeros((n_rows, hi - lo)))
            mjd = t0_mjd + s.start_s / 86400.0
        out.append(CadenceScanData(s.letter, TimeGrid(s.start_s, step, n_rows), mjd, np.asarray(power, float),
                                   s.block))
    if sigma is None:
        notes.append("the campaign has no noise: the OFF scans are written as zeros")
    observer = str(attrs.get("observer", spec_doc["observer"]["kind"]))
    obs = {"f0_hz": float(attrs["f0_hz"]), "obs_start_mjd": out[0].tstart_mjd,
           "source_name": attrs.get("source_name") or None, "ra_deg": attrs.get("ra_deg"),
           "dec_deg": attrs.get("dec_deg"),
           "telescope": attrs.get("telescope") or ("fake" if observer != "ground" else None)}
    return CadenceSet(index, spec.observation.cadence.pattern, out, FrequencyGrid(float(fs0 + lo * width), width,
                      hi - lo), obs, spec.observation.cadence.off_offset / 60.0, sigma, int(n.npol),
                      table["units"], observer, spec_doc, notes)


def off_position(ra_deg: float, dec_deg: float, offset_deg: float) -> tuple[float, float]:
    """An OFF pointing ``offset_deg`` from (ra, dec) along declination (towards the equator
    when the pole would be passed) [deg]."""
    dec = dec_deg + offset_deg if dec_deg + offset_deg <= 90.0 else dec_deg - offset_deg
    return ra_deg, dec


def write_cadence_files(out: str, scans: list, freqs: FrequencyGrid, f0_hz: float, *, source_name: str,
                        ra_deg: float, dec_deg: float, off_offset_deg: float, file_fmt: str = "fbh5",
                        telescope_id: int = 0, descending: bool = True, baseline: float = 0.0,
                        compression: str | None = None, pointing=None, extra: dict | None = None) -> dict:
    """Write one cadence set as turboSETI's ``find_event_pipeline`` reads it, and its list files.

    ``scans``: :class:`CadenceScanData` in cadence order (increasing tstart: the pipeline
    sorts by the header's tstart). Every file has the same fch1, foff and nchans (the
    pipeline refuses a set whose frequency ranges differ). ON files carry ``source_name``,
    OFF files ``{source_name}_OFF_{letter}`` at :func:`off_position`, so the pipeline tells
    them apart by name in a complex (non-alternating) cadence. Files are
    ``{stem}_{k}{letter}_{ON|OFF}{ext}`` with k the scan's place in the set; the lists are
    ``{stem}_h5.lst`` (the data files) and ``{stem}_dat.lst`` (the .dat files FindDoppler
    writes beside them, ``out_dir`` = the files' directory). ``pointing(ra, dec, mjd)`` →
    (az, za) [deg] per file (0, 0 without). ``baseline`` is added to every sample.

    Returns the files written and the ``find_event_pipeline`` arguments for this set.
    """
    from workers import filterbank as fb

    stem, ext = os.path.splitext(out)
    ext = ext or (".h5" if file_fmt == "fbh5" else ".fil")
    files = []
    for k, sc in enumerate(scans):
        name = source_name if sc.on else f"{source_name}_OFF_{sc.letter}"
        ra, dec = (ra_deg, dec_deg) if sc.on else off_position(ra_deg, dec_deg, off_offset_deg)
        az, za = pointing(ra, dec, sc.tstart_mjd) if pointing is not None else (0.0, 0.0)
        path = f"{stem}_{k}{sc.letter}_{'ON' if sc.on else 'OFF'}{ext}"
        hdr = fb.make_header(f0_hz, freqs, sc.times, tstart_mjd=sc.tstart_mjd, source_name=name, ra_deg=ra,
                             dec_deg=dec, telescope_id=telescope_id, descending=descending, az_deg=az, za_deg=za)
        data = fb.to_file_order(sc.power + baseline, descending)
        if file_fmt == "fbh5":
            fb.write_fbh5(path, hdr, data, compression=compression,
                          extra={**(extra or {}), "technomap_f0_hz": f0_hz, "technomap_frequency_start": freqs.start,
                                 "technomap_channel_width": freqs.step, "technomap_time_start_s": sc.times.start,
                                 "technomap_baseline": baseline, "technomap_cadence_scan": f"{k}{sc.letter}",
                                 "technomap_campaign_blocks": "" if sc.block is None else str(sc.block)})
        else:
            fb.write_fil(path, hdr, data)
        files.append({"path": path, "letter": sc.letter, "on": sc.on, "source_name": name, "block": sc.block,
                      "n_spectra": sc.times.n, "n_channels": freqs.n, "tstart_mjd": sc.tstart_mjd,
                      "time_start_s": sc.times.start, "ra_deg": ra, "dec_deg": dec, "az_deg": az, "za_deg": za,
                      "fch1_mhz": hdr["fch1"], "foff_hz": hdr["foff"] * 1e6, "tsamp_s": hdr["tsamp"]})
    lists = {"h5": f"{stem}_h5.lst", "dat": f"{stem}_dat.lst"}
    for kind, suffix in (("h5", None), ("dat", ".dat")):
        text = "".join((os.path.abspath(f["path"]) if suffix is None else
                        os.path.splitext(os.path.abspath(f["path"]))[0] + suffix) + "\n" for f in files)
        with open(lists[kind], "w") as fh:
            fh.write(text)
    pattern = "".join(sc.letter for sc in scans)
    on = [c == "A" for c in pattern]
    alternating = all(a != b for a, b in zip(on, on[1:]))
    kwargs = {"number_in_cadence": len(scans), "on_off_first": "ON" if on[0] else "OFF",
              "on_source_complex_cadence": False if alternating else source_name}
    return {"files": files, "lists": lists, "find_event_pipeline": kwargs}
