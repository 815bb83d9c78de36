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
    n_chan = table["n_channels"]
    # bands on one lattice of rest channels: block b starts d_b channels above the first selected block
    fs0 = table["freq_start"][pieces[0][0]]
    shift = {b: int(round((table["freq_start"][b] - fs0) / width)) for b, _, _ in pieces}
    lo, hi = max(shift.values()), min(shift.values()) + n_chan
    notes = []
    if hi - lo < 2:
        raise SpanError("--time-range", f"blocks {cs.block_ranges(list(shift))} share {max(hi - lo, 0)} channels "
                                        "(their bands moved apart with the Doppler drift); choose a shorter range")
    if len(set(shift.values())) > 1:
        notes.append(f"blocks {cs.block_ranges(list(shift))} observe bands shifted by up to "
                     f"{max(shift.values()) - min(shift.values())} channels (the Doppler drift between them); "
                     f"exporting the {hi - lo} of {n_chan} channels all of them cover")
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
