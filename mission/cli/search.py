"""``technomap search``: a rotating population of narrowband emitters in FBH5/filterbank files (issue 29)."""
from __future__ import annotations

import click

from .output import emit, format_option
from .params import QuantityType, friendly_errors
from .progress import Progress


class PeriodRangeType(click.ParamType):
    """``24h`` (searched within ±5 %) or ``10min..2h`` (a range), with time units."""

    name = "RANGE|VALUE"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        q = QuantityType("s", "time", "24h")
        parts = str(value).split("..")
        if len(parts) > 2:
            self.fail(f"must be a time (24h) or a range START..END (10min..2h), got {value!r}", param, ctx)
        lo, hi = (q.convert(p.strip(), param, ctx).to_value("s") for p in (parts if len(parts) == 2 else parts * 2))
        if len(parts) == 1:
            return (0.95 * lo, 1.05 * hi, lo)
        if not lo < hi:
            self.fail(f"the range must run from the shorter to the longer period, got {value!r}", param, ctx)
        return (lo, hi, (lo * hi) ** 0.5)


@click.command()
@click.argument("files", nargs=-1, required=True, type=click.Path())
@click.option("--rotation-period", "period", type=PeriodRangeType(),
              help="Trial rotation period: a value (24h, searched within +-5 %) or a range (10min..2h); "
                   "default: every period the data allow (4 time steps to twice the data span).")
@click.option("--center-frequency", "center", type=QuantityType("MHz", "frequency", "1420.4MHz"),
              help="Doppler centre of the population in the files' frame (the rest frequency); default: the band "
                   "centre.")
@click.option("--target", help="Catalogue target (e.g. 'Proxima Cen b'): its distance sets the EIRP limit.")
@click.option("--distance", type=QuantityType("pc", "length", "1.3pc"), help="Distance, overriding --target's.")
@click.option("--telescope", help="Catalogue telescope for the SEFD (default: the files' telescope_id).")
@click.option("--sefd", type=QuantityType("Jy", "spectral flux density", "10Jy"), help="SEFD, overriding the telescope's.")
@click.option("--nulls", "n_nulls", default=99, show_default=True, type=click.IntRange(1, 10000),
              help="Null realisations (per-channel circular time shifts).")
@click.option("--fap", default=0.01, show_default=True, type=click.FloatRange(0, 1, min_open=True, max_open=True),
              help="False-alarm probability of a detection and of the limit; needs --nulls >= 1/FAP - 1.")
@click.option("--limit/--no-limit", default=True, show_default=True,
              help="Inject the population at a ladder of EIRP and report the 90 %-detection EIRP "
                   "(needs a distance and an SEFD).")
@click.option("--eirp", "eirp_range", help="EIRP ladder per transmitter, LO..HI with power units (e.g. 1e9W..1e12W; "
              "9 geometric steps); default: 0.05-5 x the EIRP that gives one transmitter's pixel SNR 1.")
@click.option("--trials", default=10, show_default=True, type=click.IntRange(1, 1000),
              help="Injected populations per EIRP step.")
@click.option("--transmitters", default=1000, show_default=True, type=click.IntRange(1, 10**7),
              help="Transmitters in the injected population (equal EIRP, uniform on the sphere).")
@click.option("--radius", type=QuantityType("km", "length", "6371km"), default="6371km", show_default=True,
              help="Radius of the injected population's planet.")
@click.option("--beam-width", type=QuantityType("deg", "angle", "5deg"), default="5deg", show_default=True,
              help="Horizon-beam width of the injected transmitters.")
@click.option("--npol", default=2, show_default=True, type=click.IntRange(1, 2), help="Polarisations summed in the files.")
@click.option("--plot", "plot_path", type=click.Path(), help="Write the statistic vs period and span (PNG).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0), help="Seed of nulls and injections.")
@click.option("--block", default=4096, show_default=True, type=click.IntRange(256),
              help="Channel pairs per Dask task (memory: 2 x BLOCK channels x every spectrum, per worker).")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(1, 64), help="Dask threads.")
@format_option
@friendly_errors
def search(files, period, center, target, distance, telescope, sefd, n_nulls, fap, limit, eirp_range, trials, transmitters,
           radius, beam_width, npol, plot_path, seed, block, workers, fmt):
    """Search FILES (FBH5 .h5 or sigproc .fil; one file, split files, several nights) for a rotating
    population of narrowband transmitters.

    The statistic correlates channel c+v with channel c-v half a rotation later (the rising and
    setting limbs of an equator-on planet), summed over every channel pair inside a trial
    Doppler span and over every odd multiple of the half-period in the data, on a grid of
    periods, crossing durations and spans. Its false-alarm probability comes from nulls made
    from the data (each channel shifted circularly in time), ranking the data's maximum over
    the whole grid among the nulls' maxima (look-elsewhere included). With --limit, the
    simulator's population is injected at a ladder of EIRP per transmitter (link budget with
    the files' channel width and time step, the SEFD and the distance) and the EIRP of 90 %
    detection at --fap is reported, per transmitter and in total.
    """
    import math

    from mission.search.data import open_observation
    from mission.search.report import plot_search, report_lines, search_doc
    from mission.search.run import PopulationModel, search as run_search, upper_limit

    if fap * (n_nulls + 1) < 1:
        raise click.BadParameter(f"{n_nulls} nulls cannot reach a false-alarm probability of {fap:g}; "
                                 f"use --nulls {math.ceil(1 / fap) - 1} or more", param_hint="--fap")
    obs = open_observation(list(files), chunk=max(int(block), 1024))
    tgt, dist_m, sefd_jy = None, None, None
    if target:
        from mission.catalogs import get_target

        t = get_target(target)
        tgt = {"name": t.name, "distance_pc": float(t.distance.to_value("pc"))}
        dist_m = float(t.distance.to_value("m"))
    if distance is not None:
        dist_m = float(distance.to_value("m"))
    if sefd is not None:
        sefd_jy = float(sefd.to_value("Jy"))
    else:
        import astropy.units as u

        from mission.catalogs import get_telescope
        from workers.filterbank import telescope_name

        name = telescope or telescope_name(int(obs.header.get("telescope_id", 0)))
        if name and name != "Fake":
            tel = get_telescope(name)
            sefd_jy = float(tel.sefd_at(abs(obs.fch1_mhz) * u.MHz).to_value("Jy"))
    if limit and (dist_m is None or sefd_jy is None):
        raise click.UsageError("--limit needs a distance (--target or --distance) and an SEFD (--telescope, --sefd or "
                               "a telescope_id in the files); or pass --no-limit")
    ladder = None
    if eirp_range is not None:
        import numpy as np

        w = QuantityType("W", "power", "1e10W")
        parts = str(eirp_range).split("..")
        if len(parts) != 2:
            raise click.BadParameter(f"must be LO..HI with power units (1e9W..1e12W), got {eirp_range!r}",
                                     param_hint="--eirp")
        try:
            lo, hi = (w.convert(x.strip(), None, None).to_value("W") for x in parts)
        except click.BadParameter as exc:
            raise click.BadParameter(exc.message, param_hint="--eirp") from None
        if not lo < hi:
            raise click.BadParameter(f"LO must be below HI, got {eirp_range!r}", param_hint="--eirp")
        ladder = np.geomspace(lo, hi, 9)
    p_range = None if period is None else period[:2]
    phases = ("search", *(("limit",) if limit else ()), *(("plot",) if plot_path else ()))
    with Progress(phases) as progress:
        progress.phase("search")
        res = run_search(obs, period_range_s=p_range, center_mhz=None if center is None else center.to_value("MHz"),
                         n_nulls=n_nulls, seed=seed, block=block, workers=workers,
                         on_progress=lambda d, n: progress.advance(d, n, "blocks"),
                         keep_band=10**12 if limit else None)
        lim = None
        if limit:
            progress.phase("limit")
            p_model = period[2] if period is not None else None
            if p_model is None:
                p_model = 86164.0905
                if not res.grid.periods.min() <= p_model <= res.grid.periods.max():
                    raise click.UsageError("--limit needs the population's period: give --rotation-period (the "
                                           "data cannot hold half of Earth's sidereal day)")
            model = PopulationModel(transmitters, p_model, float(radius.to_value("m")),
                                    float(beam_width.to_value("deg")), npol)
            lim = upper_limit(obs, res, model, sefd_jy=sefd_jy, distance_m=dist_m, fap=fap, trials=trials, seed=seed,
                              eirp_ladder=ladder,
                              block=block, workers=workers, on_progress=lambda d, n: progress.advance(d, n, "injections"))
        doc = search_doc(obs, res, fap_level=fap, target=tgt, limit=lim)
        if plot_path:
            progress.phase("plot")
            doc["plot"] = plot_search(res, plot_path, abs(obs.foff_mhz) * 1e6)
    emit(fmt, doc, [*report_lines(doc), *([f"wrote {doc['plot']}"] if plot_path else [])])
