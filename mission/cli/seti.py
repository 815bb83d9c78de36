"""``technomap export``, ``import`` and ``truth``: interoperate with the SETI pipeline.

* ``export`` writes a spectrogram product as FBH5 or sigproc ``.fil`` (blimpy, turboSETI and
  setigen read both), optionally split into turboSETI-sized files;
* ``import`` reads a filterbank file as a spectrogram product, so the inversion can run on
  pipeline data;
* ``truth`` lists every limb crossing of every transmitter (CSV) for injection–recovery.

The formats and their quirks are documented in :mod:`workers.filterbank`; the crossing
geometry in :mod:`workers.truth`.
"""
from __future__ import annotations

import csv
import os

import click

from .observation import pointing, resolve, site_of
from .output import emit, format_option
from .params import AZIMUTH, DEC, RA, TILT, MJDType, QuantityType, friendly_errors

_F0 = QuantityType("Hz", "frequency", "1.42GHz")

def _note(msg):
    click.echo(f"note: {msg}", err=True)


@click.command()
@click.argument("spectrogram", type=click.Path())
@click.option("--out", required=True, type=click.Path(),
              help="Output file (.h5 for FBH5, .fil for sigproc). With --split, files are "
                   "named OUT_0000.h5, OUT_0001.h5, ...")
@click.option("--block", type=int,
              help="Campaign store only: export this block (observing window), 0 to n_blocks - 1.")
@click.option("--time-range", nargs=2, type=QuantityType("h", "time", "2h", positive=False),
              help="Campaign store only: export the spectra between START and END, times with units since the "
                   "campaign's observation.start (e.g. --time-range 2h 8h); within one run of contiguous blocks.")
@click.option("--cadence-set", "cadence_index", type=click.IntRange(0),
              help="Campaign store with observation.cadence only: write complete repetition K (0-based) of the "
                   "cadence as one file per scan, in cadence order (ON scans = the campaign's blocks, OFF scans = "
                   "noise only), plus OUT_h5.lst and OUT_dat.lst for turboSETI's find_event_pipeline.")
@click.option("--file-format", "file_fmt", type=click.Choice(["fbh5", "fil"]),
              help="File format; default from the --out suffix (.h5/.hdf5 → fbh5, .fil → fil).")
@click.option("--f0", type=_F0, help="Rest frequency, e.g. 1.42GHz (default: the product's f0_hz).")
@click.option("--order", type=click.Choice(["descending", "ascending"]), default="descending",
              show_default=True, help="Channel order: descending (foff < 0, the usual filterbank order) or ascending.")
@click.option("--compression", type=click.Choice(["none", "bitshuffle"]), default="none", show_default=True,
              help="FBH5 compression: bitshuffle + LZ4 (HDF5 filter 32008, through the hdf5plugin dependency), "
                   "as Breakthrough Listen, setigen and fil2h5 write; readers need hdf5plugin too.")
@click.option("--variable", type=click.Choice(["power", "signal"]), default="power", show_default=True,
              help="Which product variable to export (signal = noise-free, when present).")
@click.option("--tstart", type=MJDType(),
              help="Start of the first bin, as an MJD (UTC) with its tag ('60310.25 MJD') or an ISO time, "
                   "if the product has no obs_start_mjd.")
@click.option("--source-name", help="Target name, if the product has no source_name.")
@click.option("--ra", type=RA, help="Target RA J2000 with angle units (150.5deg, 10.03hourangle), "
                                    "if the product has no ra_deg.")
@click.option("--dec", type=DEC, help="Target Dec J2000 with angle units (-12.5deg), if the product has no dec_deg.")
@click.option("--telescope", help="Telescope name (sigproc telescope_id; its catalogue site gives each file's "
                                   "az/za), if the product has no telescope; 'fake' writes sigproc's id 0.")
@click.option("--baseline", type=click.Choice(["auto", "radiometer", "floor", "none"]), default="auto",
              show_default=True,
              help="Constant added to every sample so SETI plotting tools (log10) show the data: radiometer = "
                   "the system-noise level sigma*sqrt(npol*dnu*dt) of the product's noise; floor = just "
                   "above the minimum; auto = radiometer when the noise is known, else floor; none = exact values.")
@click.option("--split-seconds", type=QuantityType("s", "time", "600s"),
              help="Split into files of at most this duration, with time units (e.g. 600s or 10min; "
                   "power-of-two spectra each, for turboSETI).")
@click.option("--split", "split_n", type=click.IntRange(1),
              help="Split into files of N spectra each (N a power of two).")
@format_option(moved={k: f"the file format is --file-format {k}" for k in ("fbh5", "fil")})
@friendly_errors
def export(spectrogram, out, block, time_range, cadence_index, file_fmt, f0, order, compression, variable, tstart,
           source_name, ra, dec, telescope, baseline, split_seconds, split_n, fmt):
    """Export SPECTROGRAM (a technomap spectrogram product or campaign store) as FBH5 or sigproc filterbank.

    A campaign store (`technomap campaign run`, complete) exports one block (--block N) or a
    time range (--time-range START END) of its observed spectra, with the observation the
    store records: each file's tstart is the MJD of its first spectrum, the source name,
    RA/Dec and telescope are the campaign's, tsamp its time step, and channel j is at
    f0 (1 + u_j) with u_j the block's observed (Doppler-shifted) offsets. A distant or Moon
    observer has no telescope (telescope_id 0) and no sky position: pass --ra/--dec.

    Channel j is written at f0 (1 + u_j), u the product's fractional offsets. tstart, the
    source name and coordinates must be real values: they come from the product
    (obs_start_mjd, source_name, ra_deg, dec_deg, telescope, f0_hz) or from the options.
    turboSETI searches straight drifts over a whole file, while a limb crossing lasts
    γ/Ω (≈ 12 min for Earth): split long products with --split-seconds; each file's az/za is
    computed for its own start. Products are background-subtracted, so a positive baseline is
    added by default (--baseline) for SETI plotting tools, which take log10; FBH5 files record
    it and `technomap import` subtracts it again.
    """
    import numpy as np

    from workers import filterbank as fb
    from workers.grids import TimeGrid
    from workers.products import decode_grids, open_product

    if file_fmt is None:
        ext = os.path.splitext(out)[1].lower()
        file_fmt = {".h5": "fbh5", ".hdf5": "fbh5", ".fil": "fil"}.get(ext)
        if file_fmt is None:
            raise click.BadParameter(f"cannot tell the file format from {out!r}; use a .h5 or .fil "
                                     f"name or pass --file-format", param_hint="--file-format")
    if file_fmt == "fil" and compression != "none":
        raise click.BadParameter("compression applies to FBH5 only", param_hint="--compression")
    if split_seconds is not None and split_n is not None:
        raise click.UsageError("give --split-seconds or --split, not both")
    from mission.campaign.export import SpanError, campaign_span, is_campaign

    campaign = is_campaign(spectrogram)
    if cadence_index is not None:
        if not campaign:
            raise click.BadParameter(f"applies to a campaign store; {spectrogram} is not one", param_hint="--cadence-set")
        for opt, val in (("--block", block), ("--time-range", time_range), ("--split", split_n),
                         ("--split-seconds", split_seconds), ("--tstart", tstart)):
            if val is not None:
                raise click.BadParameter("a cadence set is written one file per scan, at the scans' own times; "
                                         "give --cadence-set alone", param_hint=opt)
        if variable != "power":
            raise click.BadParameter("a campaign store holds only the observed 'power'", param_hint="--variable")
        return _export_cadence(spectrogram, cadence_index, out, file_fmt, f0, order, compression, baseline,
                               source_name, ra, dec, telescope, fmt)
    if campaign:
        if tstart is not None:
            raise click.BadParameter("a campaign store records when each block was observed; --tstart applies to "
                                     "spectrogram products only", param_hint="--tstart")
        if variable != "power":
            raise click.BadParameter("a campaign store holds only the observed 'power'", param_hint="--variable")
        try:
            span = campaign_span(spectrogram, block=block,
                                 time_range=None if time_range is None else [t.to_value("s") for t in time_range])
        except SpanError as exc:
            raise click.BadParameter(exc.message, param_hint=exc.option) from None
        for line in span.notes:
            _note(line)
        a, times, freqs, power, units = span.attrs, span.times, span.freqs, span.power, span.units
        noise = {"noise_sigma": span.noise_sigma, "noise_npol": span.npol}
    else:
        for opt, val in (("--block", block), ("--time-range", time_range)):
            if val is not None:
                raise click.BadParameter(f"applies to a campaign store; {spectrogram} is not one", param_hint=opt)
        ds = open_product(spectrogram, "spectrogram")
        a = ds.attrs
        if variable not in ds:
            raise click.BadParameter(f"the product has no {variable!r} variable", param_hint="--variable")
        times, freqs = decode_grids(ds)
        power = np.asarray(ds[variable].values, dtype=float)
        units = ds[variable].attrs.get("units", "")
        noise = a
    if f0 is not None:
        f0_hz = f0.to_value("Hz")
    elif "f0_hz" in a:
        f0_hz = float(a["f0_hz"])
    else:
        raise click.UsageError("f0: the product has no 'f0_hz' attribute; pass --f0 (e.g. 1.42GHz)")
    obs = resolve(a, {"obs_start_mjd": tstart, "source_name": source_name,
                      "ra_deg": None if ra is None else ra.to_value("deg"),
                      "dec_deg": None if dec is None else dec.to_value("deg"), "telescope": telescope},
                  record=span.record_hint if campaign else None)
    tstart_mjd, name, ra_deg, dec_deg = obs.tstart_mjd, obs.source_name, obs.ra_deg, obs.dec_deg
    tid, known = fb.telescope_id(obs.telescope)
    if obs.telescope is None:
        _note(span.no_telescope if campaign and telescope is None else
              "--telescope fake: writing sigproc's telescope_id = 0 (Fake) as asked")
    elif not known:
        _note(f"telescope {obs.telescope!r} has no sigproc telescope_id; writing telescope_id = 0 (sigproc's Fake id), "
              f"the name goes in the FBH5 root attribute technomap_telescope")
    site = site_of(obs.telescope)
    dnu_hz = float(noise.get("noise_dnu_hz") or abs(freqs.step) * f0_hz)
    base, base_kind = fb.export_baseline(baseline, power, noise_sigma=noise.get("noise_sigma"),
                                         npol=int(noise.get("noise_npol", 1) or 1), dnu_hz=dnu_hz, dt_s=times.step)
    if base:
        _note(f"baseline {base_kind}: adding {base:.6g} {units} to every sample "
              f"(SETI plotting tools take log10; --baseline none exports the product's values)")
    descending = order == "descending"
    block = fb.to_file_order(power + base, descending)
    if base and file_fmt == "fil":
        _note("a .fil has no field for the baseline: `technomap import` of it keeps the baseline "
              "(export with --baseline none for the product's exact values)")
    if base and np.any(block <= 0):
        _note(f"{np.count_nonzero(block <= 0)} samples are still <= 0 after the baseline")

    if split_seconds is None and split_n is None:
        pieces, left = [(0, times.n, out)], 0
    else:
        per = split_n if split_n is not None else fb.power_of_two_floor(split_seconds.to_value("s") / times.step)
        bounds = fb.split_bounds(times.n, per)
        stem, ext = os.path.splitext(out)
        ext = ext or (".h5" if file_fmt == "fbh5" else ".fil")
        pieces = [(i0, i1, f"{stem}_{k:04d}{ext}") for k, (i0, i1) in enumerate(bounds)]
        left = times.n - bounds[-1][1]
        if left:
            _note(f"writing {len(pieces)} files of {per} spectra; the last {left} spectra "
                  f"({left * times.step:.6g} s) do not fill a file and are not exported "
                  f"(use --split with a smaller power of two to keep more)")
    if site is None:
        _note("az_start/za_start unknown (no catalogue site for the telescope); writing 0")
    coord = span.target_coord(ra_deg, dec_deg) if campaign and site is not None else None
    files, lines = [], []
    for i0, i1, path in pieces:
        sub = TimeGrid(times.start + i0 * times.step, times.step, i1 - i0)
        t_file = tstart_mjd + i0 * times.step / 86400.0
        az, za = pointing(site, ra_deg, dec_deg, t_file, coord) if site is not None else (0.0, 0.0)  # per file
        hdr = fb.make_header(f0_hz, freqs, sub, tstart_mjd=t_file,
                             source_name=name, ra_deg=ra_deg, dec_deg=dec_deg, telescope_id=tid,
                             descending=descending, nfpc=a.get("nfpc"), az_deg=az, za_deg=za,
                             rawdatafile=os.path.basename(os.path.normpath(spectrogram)))
        if file_fmt == "fbh5":
            extra = {"technomap_f0_hz": f0_hz, "technomap_frequency_start": freqs.start,
                     "technomap_channel_width": freqs.step, "technomap_time_start_s": sub.start,
                     "technomap_variable": variable, "technomap_baseline": base,
                     "technomap_baseline_kind": base_kind, "technomap_telescope": obs.telescope or "fake"}
            if campaign:
                extra.update(span.file_attrs(i0, i1))
            fb.write_fbh5(path, hdr, block[i0:i1], compression=None if compression == "none" else compression,
                          extra=extra)
        else:
            fb.write_fil(path, hdr, block[i0:i1])
        files.append({"path": path, "n_spectra": i1 - i0, "n_channels": freqs.n, "tstart_mjd": t_file,
                      "fch1_mhz": hdr["fch1"], "foff_hz": hdr["foff"] * 1e6, "tsamp_s": hdr["tsamp"],
                      "az_deg": az, "za_deg": za})
        lines.append(f"wrote {path}: {file_fmt}, {i1 - i0} spectra x {freqs.n} channels, "
                     f"fch1 = {hdr['fch1']:.9f} MHz, foff = {hdr['foff'] * 1e6:.6g} Hz, "
                     f"tsamp = {hdr['tsamp']:.6g} s")
    emit(fmt, {"spectrogram": spectrogram, **({"campaign": span.summary} if campaign else {}), "file_format": file_fmt, "variable": variable, "order": order,
               "compression": compression, "telescope_id": tid, "baseline": {"kind": base_kind, "value": base},
               "dropped_spectra": left, "files": files}, lines)


def _export_cadence(store, index, out, file_fmt, f0, order, compression, baseline, source_name, ra, dec, telescope,
                    fmt):
    """``export --cadence-set K``: :func:`mission.campaign.export.cadence_set` written by
    :func:`~mission.campaign.export.write_cadence_files` (each file's az/za from astropy AltAz
    at its own start and position, when the telescope has a catalogue site)."""
    import numpy as np

    from mission.campaign.export import SpanError, cadence_set, write_cadence_files
    from workers import filterbank as fb

    try:
        cad = cadence_set(store, index)
    except SpanError as exc:
        raise click.BadParameter(exc.message, param_hint=exc.option) from None
    for line in cad.notes:
        _note(line)
    f0_hz = f0.to_value("Hz") if f0 is not None else float(cad.attrs["f0_hz"])
    obs = resolve(cad.attrs, {"obs_start_mjd": None, "source_name": source_name,
                              "ra_deg": None if ra is None else ra.to_value("deg"),
                              "dec_deg": None if dec is None else dec.to_value("deg"), "telescope": telescope},
                  record="give them in the campaign spec (target.name, or target.ra/target.dec; observer.telescope) "
                         "and run it again")
    tid, known = fb.telescope_id(obs.telescope)
    if not known and obs.telescope is not None:
        _note(f"telescope {obs.telescope!r} has no sigproc telescope_id; writing telescope_id = 0 (sigproc's Fake id)")
    site = site_of(obs.telescope)
    step = cad.scans[0].times.step
    base, base_kind = fb.export_baseline(baseline, np.concatenate([s.power for s in cad.scans]),
                                         noise_sigma=cad.noise_sigma, npol=cad.npol,
                                         dnu_hz=abs(cad.freqs.step) * f0_hz, dt_s=step)
    if base:
        _note(f"baseline {base_kind}: adding {base:.6g} {cad.units} to every sample of every scan")
    if file_fmt == "fil":
        _note("find_event_pipeline opens each .dat's FBH5 twin (OUT.h5) for its header: export the set as .h5 "
              "to run it")
    doc = write_cadence_files(out, cad.scans, cad.freqs, f0_hz, source_name=obs.source_name, ra_deg=obs.ra_deg,
                              dec_deg=obs.dec_deg, off_offset_deg=cad.off_offset_deg, file_fmt=file_fmt,
                              telescope_id=tid, descending=order == "descending", baseline=base,
                              compression=None if compression == "none" else compression,
                              pointing=(lambda r, d, mjd: pointing(site, r, d, mjd)) if site is not None else None,
                              extra={"technomap_observer": cad.observer, "technomap_telescope": obs.telescope or "fake",
                                     "technomap_baseline_kind": base_kind})
    lines = [f"wrote {f['path']}: {'ON ' if f['on'] else 'OFF'} {f['letter']} {f['source_name']!r}, "
             f"{f['n_spectra']} spectra x {f['n_channels']} channels from MJD {f['tstart_mjd']:.6f}" for f in doc["files"]]
    kw = doc["find_event_pipeline"]
    lines += [f"wrote {doc['lists']['h5']} and {doc['lists']['dat']} (FindDoppler writes the .dat files beside "
              "the data files)",
              "find_event_pipeline(" + repr(doc["lists"]["dat"]) + ", " + repr(doc["lists"]["h5"]) + ", "
              + ", ".join(f"{k}={v!r}" for k, v in kw.items()) + ", filter_threshold=3)"]
    emit(fmt, {"spectrogram": store, "cadence_set": index, "pattern": cad.pattern, "file_format": file_fmt,
               "order": order, "telescope_id": tid, "baseline": {"kind": base_kind, "value": base}, **doc}, lines)


@click.command("import")
@click.argument("file", type=click.Path())
@click.option("--out", required=True, type=click.Path(), help="Output zarr v3 spectrogram product.")
@click.option("--f0", type=_F0,
              help="Reference frequency (default: the file's technomap f0, else the band centre).")
@click.option("--rotation-period", type=QuantityType("h", "time", "24.84h"), default="23.9344696h", show_default=True,
              help="Sidereal rotation period of the observed planet.")
@click.option("--radius", type=QuantityType("km", "length", "6371km"), default="6371km", show_default=True, help="Planet radius.")
@click.option("--tilt", type=TILT, default="0deg", show_default=True,
              help="Axis polar angle θ with angle units (e.g. 20deg); range [0, 180] deg.")
@click.option("--azimuth", type=AZIMUTH, default="0deg", show_default=True,
              help="Axis azimuth φ with angle units; range [-360, 360] deg.")
@click.option("--phase-origin", type=MJDType(),
              help="MJD (UTC, e.g. '60310.25 MJD') or ISO time at which the prime meridian faced the observer (sets the time axis); "
                   "default: the file's technomap value, else the file start (t = 0).")
@format_option
@friendly_errors
def import_(file, out, f0, rotation_period, radius, tilt, azimuth, phase_origin, fmt):
    """Import FILE (FBH5 .h5 or sigproc .fil) as a technomap spectrogram product.

    Frequencies become fractional offsets u = f/f0 − 1 (ascending, channel centres); power
    keeps the file's units. The planet is given by the options (Earth by default) and the
    emission model is recorded as "observed".
    """
    import h5py
    import numpy as np

    from workers import filterbank as fb
    from workers.geometry import Planet
    from workers.products import spectrogram_dataset, write_product

    if not os.path.isfile(file):
        raise click.BadParameter(f"{file} does not exist", param_hint="FILE")
    if h5py.is_hdf5(file):
        notes = []
        header, data, extra = fb.read_fbh5(file, notes=notes)
        for n in notes:
            _note(n)
        kind = "fbh5"
        base = float(extra.get("technomap_baseline", 0.0) or 0.0)
        if base:  # our own export: undo its baseline (see `export --baseline`)
            data = np.asarray(data, float) - base
            _note(f"subtracting the export baseline {base:.6g} ({extra.get('technomap_baseline_kind')})")
    else:
        header, data = fb.read_fil(file)
        extra, kind = {}, "fil"
    f0_hz = f0.to_value("Hz") if f0 is not None else None
    if f0_hz is None and "technomap_f0_hz" not in extra:
        _note("the file carries no f0; using the band centre (pass --f0 to choose)")
    if phase_origin is not None:
        if "tstart" not in header:
            raise click.UsageError("tstart: the file has no tstart, so --phase-origin cannot be used")
        t0 = (header["tstart"] - phase_origin) * 86400.0
    elif "technomap_time_start_s" in extra:
        t0 = float(extra["technomap_time_start_s"])
    else:
        t0 = 0.0
        _note("time axis starts at 0 s (file start); pass --phase-origin MJD to align it with the rotation")
    power, times, freqs, f0_used = fb.spectrogram_from_file(header, data, f0_hz, time_start_s=t0, extra=extra)
    planet = Planet(radius.to_value("m"), rotation_period.to_value("s"), tilt.to_value("rad"), azimuth.to_value("rad"))
    obs = {"f0_hz": f0_used, "import_format": kind, "import_file": os.path.basename(file)}
    if "tstart" in header:
        obs["obs_start_mjd"] = header["tstart"]
    if header.get("source_name"):
        obs["source_name"] = header["source_name"]
    if "src_raj" in header:
        obs["ra_deg"] = header["src_raj"] * 15.0
    if "src_dej" in header:
        obs["dec_deg"] = header["src_dej"]
    if "telescope_id" in header:
        obs["telescope_id"] = header["telescope_id"]
        tname = fb.telescope_name(header["telescope_id"])
        if tname and header["telescope_id"] != 0:
            obs["telescope"] = tname
    for k in ("machine_id", "nfpc", "az_start", "za_start", "rawdatafile"):
        if k in header and header[k] != "":
            obs[f"fb_{k}"] = header[k]
    ds = spectrogram_dataset(power, times, freqs, planet=planet, model=fb.ObservedModel(),
                             power_unit="1", extra=obs)
    path = write_product(ds, out)
    emit(fmt, {"store": path, "file": file, "file_format": kind, "n_time": times.n, "n_frequency": freqs.n,
               "f0_hz": f0_used, "channel_width_hz": freqs.step * f0_used, "time_start_s": times.start,
               "tsamp_s": times.step},
         [f"wrote {path}: power(time={times.n}, frequency={freqs.n}) from {kind} {file}, "
          f"f0 = {f0_used:.9g} Hz, channel width = {freqs.step * f0_used:.6g} Hz"])


@click.command()
@click.argument("spectrogram", type=click.Path())
@click.option("--out", required=True, type=click.Path(), help="Output CSV, one row per limb crossing.")
@click.option("--f0", type=_F0, help="Rest frequency for the Hz columns (default: the product's f0_hz).")
@format_option
@friendly_errors
def truth(spectrogram, out, f0, fmt):
    """List every limb crossing of every transmitter in SPECTROGRAM's truth group (CSV).

    Columns: name (if any), source index, lat_deg, lon_deg, power, crossing (rising =
    blueshifted, setting = redshifted), start/end times [s since the phase origin], the
    offsets (start, end, mean, range; fractional), drift rate [1/s], and with f0 the same in
    Hz and Hz/s. Crossings are computed analytically from the product's planet, model and
    grids.
    """
    import numpy as np
    import xarray as xr

    from workers.products import decode_grids, decode_model, decode_planet, open_product
    from workers.truth import truth_table

    ds = open_product(spectrogram, "spectrogram")
    try:
        tg = xr.open_zarr(spectrogram, group="truth", consolidated=False)
    except Exception:  # noqa: BLE001 - any failure means the group is absent
        raise click.UsageError(f"truth: {spectrogram} has no 'truth' group (imported or "
                               f"observed products carry no transmitters)") from None
    if ds.attrs.get("model") == "observed":
        raise click.UsageError("model: the product is observed data; it has no emission model")
    times, freqs = decode_grids(ds)
    f0_hz = f0.to_value("Hz") if f0 is not None else ds.attrs.get("f0_hz")
    tr = {k: np.asarray(tg[k].values) for k in ("lat", "lon", "power", "name") if k in tg}
    rows = truth_table(tr, decode_model(ds), decode_planet(ds), times,
                       f0_hz=None if f0_hz is None else float(f0_hz), band=(freqs.start, freqs.end),
                       phase0=float(ds.attrs.get("phase0_rad", 0.0)))
    if not rows:
        raise click.ClickException("no transmitter is visible inside the product's time span")
    fields = list(rows[0])
    parent = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(parent):
        raise click.BadParameter(f"directory {parent} does not exist", param_hint="--out")
    tmp = f"{out}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=fields)
            w.writeheader()
            for r in rows:
                w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    n_src = len({r["source"] for r in rows})
    emit(fmt, {"spectrogram": spectrogram, "csv": out, "crossings": len(rows), "transmitters": n_src,
               "hz_columns": f0_hz is not None, "columns": fields},
         [f"wrote {out}: {len(rows)} crossings of {n_src} transmitters"
          + ("" if f0_hz is not None else " (no f0: Hz columns omitted; pass --f0)")])
