"""``technomap budget``, ``technomap telescopes`` and ``technomap targets``.

Thin commands: parse Quantity options with astropy, call :mod:`workers.linkbudget` in SI
floats, print. Physics lives in ``workers/linkbudget.py`` (paper Eq. 17).
"""
from __future__ import annotations

import json
import math

import astropy.units as u
import click
import numpy as np

from mission.catalogs import Telescope, UnknownNameError, get_telescope, targets as catalog_targets
from mission.catalogs import telescopes as catalog_telescopes
from mission.catalogs.bands import describe_bands
from workers import linkbudget as lb

from .output import AliasedOption, format_option
from .params import QuantityType

POWER = QuantityType(u.W, "power", "1e10W")
LENGTH = QuantityType(u.m, "distance", "10ly or 3pc")
FLUXDENSITY = QuantityType(u.Jy, "flux density", "1.7Jy")
TIME = QuantityType(u.s, "time", "300s")
FREQ = QuantityType(u.Hz, "frequency", "10Hz")


def _positive_float(ctx, param, value):
    if value is not None and not (math.isfinite(value) and value > 0):
        raise click.BadParameter(f"must be a positive finite number, got {value!r}", ctx=ctx, param=param)
    return value


def _fmt(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}"


def _resolve_sefd(telescope: str | None, sefd: u.Quantity | None, f0: u.Quantity | None = None
                  ) -> tuple[float, Telescope | None]:
    """(SEFD in Jy, telescope or None): the explicit ``--sefd``, or the SEFD of the telescope's
    receiver band holding ``--f0`` (without ``--f0``: the catalogue SEFD at ``sefd_freq``)."""
    if telescope is not None and sefd is not None:
        raise click.UsageError("--telescope and --sefd are alternatives; give one")
    if sefd is not None:
        return float(sefd.to_value(u.Jy)), None
    try:
        tel = get_telescope(telescope)
    except UnknownNameError as e:
        raise click.BadParameter(str(e), param_hint="'--telescope'") from None
    if f0 is None:
        return float(tel.sefd.to_value(u.Jy)), tel
    try:
        return float(tel.sefd_at(f0, field="--f0").to_value(u.Jy)), tel
    except ValueError as e:
        raise click.UsageError(str(e)) from None


def _n_pol(convention: str, npol: int | None) -> int:
    if convention == "paper":
        if npol is not None:
            raise click.UsageError("--npol: applies only to --convention enriquez2017 (paper Eq. 17 is n_pol = 1)")
        return 1
    return 2 if npol is None else npol


def _convention_text(convention: str, n_pol: int) -> str:
    if convention == "paper":
        return "convention paper (Eq. 17 as written, n_pol = 1)"
    return f"convention enriquez2017 (n_pol = {n_pol})"


@click.command(short_help="Link budgets: d_max, minimum EIRP or SNR from paper Eq. 17.")
@click.option("--eirp", type=POWER, help="Transmitter EIRP within the channel, with power units (e.g. 1e10W). "
              "Alone: print d_max. With --distance: print the SNR.")
@click.option("--distance", type=LENGTH, help="Distance with length units (e.g. 10lyr, 3.2pc). "
              "Alone: print the minimum EIRP.")
@click.option("--telescope", help="Catalog telescope (see `technomap telescopes`); default SKA1-Mid.")
@click.option("--sefd", type=FLUXDENSITY, help="Explicit SEFD with flux-density units (e.g. 1.7Jy), instead of --telescope.")
@click.option("--f0", type=QuantityType(u.GHz, "frequency", "1.42GHz"),
              help="Observing frequency: the telescope's SEFD is that of the receiver band holding it "
                   "(refused outside every band); default the catalogue SEFD at its quoted frequency.")
@click.option("--snr", type=float, callback=_positive_float,
              help="Required signal-to-noise ratio for d_max or EIRP_min (dimensionless) [default: 10].")
@click.option("--dt", type=TIME, default="300s", show_default=True, help="Integration time per pixel, time units.")
@click.option("--channel-width", "dnu", type=FREQ, default="10Hz", show_default=True, cls=AliasedOption,
              aliases=("--dnu",), help="Channel width dnu, frequency units.")
@click.option("--convention", type=click.Choice(["paper", "enriquez2017"]), default="paper", show_default=True,
              help="paper: Eq. 17 as written; enriquez2017: radiometer noise SEFD/sqrt(n_pol dnu dt).")
@click.option("--npol", type=click.IntRange(1, 2), help="Polarisations for --convention enriquez2017 [default: 2].")
@click.option("--grid", is_flag=True, help="Trade study: d_max per telescope over an EIRP range, and the "
              "brightest-pixel SNR per target and telescope at --eirp (default 1e10W).")
@click.option("--eirp-min", type=POWER, default="1e6W", show_default=True, help="Lowest EIRP of the --grid.")
@click.option("--eirp-max", type=POWER, default="1e14W", show_default=True, help="Highest EIRP of the --grid.")
@click.option("--plot", type=click.Path(dir_okay=False, writable=True), help="With --grid: draw it to this PNG file.")
@click.option("--paper-quotes", is_flag=True, help="Recompute the paper's quoted Eq. 17 figures and exit.")
@click.option("--moon-bounce", is_flag=True, help="Earth's leakage reflected by the Moon into --telescope at --f0: "
              "the brightest pixel's SNR from the two-leg radar equation (needs --eirp-per-person).")
@click.option("--eirp-per-person", type=POWER, help="With --moon-bounce: EIRP per person of the city catalogue "
              "(e.g. 0.1W).")
@click.option("--start", default="2027-01-20T00:00:00", show_default=True,
              help="With --moon-bounce: UTC from which the Moon's first pass above the telescope is taken.")
@format_option
def budget(eirp, distance, telescope, sefd, f0, snr, dt, dnu, convention, npol, grid, eirp_min, eirp_max, plot,
           paper_quotes, moon_bounce, eirp_per_person, start, fmt):
    """Narrowband link budget (paper Eq. 17): d_max, minimum EIRP, or SNR.

    \b
    d = sqrt( EIRP / (4 pi SNR SEFD) * sqrt(dt / dnu) )          (paper Eq. 17)
    Units: EIRP in W (any power unit), distance in lyr/pc/m, SEFD in Jy,
    dt in s, dnu in Hz; every quantity needs its unit, e.g. --dt 300s.

    \b
    technomap budget --eirp 1e10W --telescope SKA1-Mid --snr 10 --dt 300s --channel-width 10Hz
    technomap budget --distance 10lyr --sefd 1.7Jy --snr 5 --dt 72s
    technomap budget --grid --eirp 7e8W --dt 72s --plot grid.png

    Note: the paper's printed prefactor (38.0 ly) is 2.245x what Eq. 17 gives (16.9 ly);
    this command always uses the formula (see --paper-quotes). JSON (--format json) is in SI
    units plus lyr/pc.
    """
    as_json = fmt == "json"
    n_pol = _n_pol(convention, npol)
    if paper_quotes:
        _print_quotes(as_json)
        return
    if moon_bounce or eirp_per_person is not None:
        _moon_bounce(telescope, f0, eirp_per_person, dt, dnu, n_pol, start, as_json,
                     unused=[n for n, v in (("--eirp", eirp), ("--distance", distance), ("--sefd", sefd),
                                            ("--snr", snr), ("--grid", grid or None)) if v is not None])
        return
    if plot and not grid:
        raise click.UsageError("--plot: only used with --grid")
    if grid:
        if distance is not None:
            raise click.UsageError("--distance: not used with --grid (targets come from the catalog)")
        _grid(eirp, telescope, sefd, snr, dt, dnu, convention, n_pol, eirp_min, eirp_max, plot, as_json)
        return
    if eirp is None and distance is None:
        raise click.UsageError("give --eirp (prints d_max), --distance (prints the minimum EIRP), or both (prints the SNR)")
    if telescope is None and sefd is None:
        telescope = "SKA1-Mid"
    sefd_jy, tel = _resolve_sefd(telescope, sefd, f0)
    band = tel.band_at(f0) if tel is not None and f0 is not None else None
    dt_s, dnu_hz = float(dt.to_value(u.s)), float(dnu.to_value(u.Hz))
    inputs = {"sefd_jy": sefd_jy, "telescope": tel.name if tel else None,
              "sefd_freq_ghz": float(tel.sefd_freq.to_value(u.GHz)) if tel else None,
              "band": band.name if band else None, "f0_ghz": float(f0.to_value(u.GHz)) if f0 is not None else None,
              "dt_s": dt_s, "dnu_hz": dnu_hz}
    try:
        if eirp is not None and distance is not None:
            if snr is not None:
                raise click.UsageError("--snr: not used when both --eirp and --distance are given (the SNR is the output)")
            e_w, d_m = float(eirp.to_value(u.W)), float(distance.to_value(u.m))
            value = float(lb.snr(e_w, d_m, sefd_jy, dt_s, dnu_hz, n_pol, convention=convention))
            mode, result = "snr", {"snr": value}
            inputs.update(eirp_w=e_w, distance_m=d_m)
            line = f"SNR = {_fmt(value)}"
        elif eirp is not None:
            snr = 10.0 if snr is None else snr
            e_w = float(eirp.to_value(u.W))
            d_m = float(lb.max_distance(e_w, sefd_jy, snr, dt_s, dnu_hz, n_pol, convention=convention))
            mode = "max_distance"
            result = {"d_max_m": d_m, "d_max_lyr": d_m / lb.LIGHT_YEAR_M, "d_max_pc": (d_m * u.m).to_value(u.pc)}
            inputs.update(eirp_w=e_w, snr=snr)
            line = (f"d_max = {_fmt(result['d_max_lyr'])} lyr = {_fmt(result['d_max_pc'])} pc "
                    f"= {d_m:.4e} m")
        else:
            snr = 10.0 if snr is None else snr
            d_m = float(distance.to_value(u.m))
            e_w = float(lb.min_eirp(d_m, sefd_jy, snr, dt_s, dnu_hz, n_pol, convention=convention))
            mode, result = "min_eirp", {"eirp_min_w": e_w}
            inputs.update(distance_m=d_m, snr=snr)
            line = f"EIRP_min = {e_w:.4e} W"
    except ValueError as e:
        raise click.UsageError(str(e)) from None
    if as_json:
        click.echo(json.dumps({"mode": mode, "convention": convention, "n_pol": n_pol, "inputs": inputs,
                               "result": result}, indent=2))
        return
    where = (f"{tel.name}, {band.name} band {band.f_lo_ghz:g}-{band.f_hi_ghz:g} GHz" if band else
             f"{tel.name}, quoted at {_fmt(inputs['sefd_freq_ghz'])} GHz" if tel else "explicit")
    parts = []
    if "eirp_w" in inputs:
        parts.append(f"EIRP {inputs['eirp_w']:.4g} W")
    if "distance_m" in inputs:
        parts.append(f"d {_fmt(inputs['distance_m'] / lb.LIGHT_YEAR_M)} lyr")
    parts.append(f"SEFD {_fmt(sefd_jy)} Jy ({where})")
    if "snr" in inputs:
        parts.append(f"SNR {_fmt(inputs['snr'])}")
    parts += [f"dt {_fmt(dt_s)} s", f"dnu {_fmt(dnu_hz)} Hz", _convention_text(convention, n_pol)]
    click.echo(line)
    click.echo("  for " + ", ".join(parts))


def _moon_bounce(telescope, f0, eirp_pp, dt, dnu, n_pol, start, as_json, unused) -> None:
    """``--moon-bounce``: plan one Moon pass (``moon_reflection`` observer) and print its per-pixel SNR.

    The noise is the two-leg radar equation (``workers.moon_bounce``: paper Eq. 17 at
    d_eff² = 4π d₁² d₂²/σ_Moon, the Moon's thermal emission in the SEFD); the signal is the
    brightest noise-free pixel of the city catalogue in one rotation at the pass's geometry.
    """
    from mission.campaign.planner import PlanError, plan_campaign
    from mission.campaign.spec import SpecError, parse_spec

    if unused:
        raise click.UsageError(f"{unused[0]}: not used with --moon-bounce (give --eirp-per-person, --telescope, "
                               "--f0, --dt, --channel-width)")
    if eirp_pp is None or telescope is None or f0 is None:
        raise click.UsageError("--moon-bounce needs --eirp-per-person, --telescope and --f0 (e.g. --eirp-per-person "
                               "0.1W --telescope MWA --f0 100MHz)")
    dt_s, dnu_hz, f_ghz = float(dt.to_value(u.s)), float(dnu.to_value(u.Hz)), float(f0.to_value(u.GHz))
    spec = {"name": "moon-bounce-budget", "target": {"orbit": "none"},
            "observer": {"kind": "moon_reflection", "telescope": telescope},
            "observation": {"start": start, "nights": 1, "time_step": dt_s, "channel_width": dnu_hz,
                            "channels": 2 * max(2, int(math.ceil(1.6e-6 * f_ghz * 1e9 / dnu_hz))), "f0": f_ghz},
            "noise": {"kind": "link_budget", "eirp_per_person": float(eirp_pp.to_value(u.W)), "npol": n_pol}}
    try:
        plan = plan_campaign(parse_spec(spec, "--moon-bounce"))
    except (SpecError, PlanError) as e:
        raise click.UsageError(str(e).replace("--moon-bounce: 1 error(s): ", "")) from None
    from mission.campaign.moon_reflection import block_sefd_jy

    b = plan.blocks[0]
    d1, d2 = float(np.mean(b.distance_m)), float(np.mean(b.d2_m))
    per_million = 1e6 / b.noise_sigma
    result = {"snr_brightest_pixel": plan.peak_power / b.noise_sigma, "brightest_pixel_population": plan.peak_power,
              "snr_per_million_people_in_a_pixel": per_million, "sefd_with_moon_jy": block_sefd_jy(plan, b),
              "d1_m": d1, "d2_m": d2, "pass_start_mjd": b.start_mjd, "pass_hours": b.n_time * dt_s / 3600.0,
              "lunar_spread_rms_hz": float(0.5 * np.mean(b.spread) * plan.f0_hz)}
    inputs = {"telescope": plan.telescope, "band": plan.band, "f0_ghz": f_ghz, "sefd_jy": plan.sefd_jy,
              "eirp_per_person_w": float(eirp_pp.to_value(u.W)), "dt_s": dt_s, "dnu_hz": dnu_hz, "n_pol": n_pol}
    if as_json:
        click.echo(json.dumps({"mode": "moon_bounce", "inputs": inputs, "result": result}, indent=2))
        return
    click.echo(f"SNR per pixel = {_fmt(result['snr_brightest_pixel'])} (brightest pixel, "
               f"{_fmt(plan.peak_power)} people); {_fmt(per_million)} per million people in one pixel")
    click.echo(f"  for EIRP {inputs['eirp_per_person_w']:.4g} W per person, {plan.telescope} {plan.band} band at "
               f"{_fmt(f_ghz)} GHz, SEFD {_fmt(plan.sefd_jy)} Jy + Moon {_fmt(result['sefd_with_moon_jy'] - plan.sefd_jy)}"
               f" Jy, d1 {d1 / 1e3:.0f} km, d2 {d2 / 1e3:.0f} km, sigma_Moon = 0.07 pi R_Moon^2, dt {_fmt(dt_s)} s, "
               f"dnu {_fmt(dnu_hz)} Hz, n_pol {n_pol}")
    click.echo(f"  Moon pass from MJD {b.start_mjd:.4f} for {result['pass_hours']:.2f} h above "
               f"{plan.spec.observer.resolved_telescope().min_elevation.to_value(u.deg):g} deg; lunar spread rms "
               f"{_fmt(result['lunar_spread_rms_hz'], 3)} Hz")


def _print_quotes(as_json: bool) -> None:
    quotes = lb.paper_quotes()
    if as_json:
        click.echo(json.dumps([q.__dict__ for q in quotes], indent=2))
        return
    for q in quotes:
        click.echo(f"{q.description}:")
        click.echo(f"  paper {q.paper_value:.4g} {q.unit}, Eq. 17 gives {q.formula_value:.4g} {q.unit}, "
                   f"paper/formula = {q.ratio:.4g}")


def _grid(eirp, telescope, sefd, snr, dt, dnu, convention, n_pol, eirp_min, eirp_max, plot, as_json):
    dt_s, dnu_hz = float(dt.to_value(u.s)), float(dnu.to_value(u.Hz))
    lo, hi = float(eirp_min.to_value(u.W)), float(eirp_max.to_value(u.W))
    if not hi > lo:
        raise click.UsageError(f"--eirp-max: must exceed --eirp-min ({lo:.3g} W), got {hi:.3g} W")
    if telescope is not None or sefd is not None:
        sefd_jy, tel = _resolve_sefd(telescope, sefd)
        tels = [tel] if tel else [Telescope.from_dict(dict(name="explicit SEFD", sefd_jy=sefd_jy, sefd_freq_ghz=1.4,
                                                           lat_deg=0, lon_deg=0, height_m=0, min_elevation_deg=0))]
    else:
        tels = list(catalog_telescopes())
    eirps = np.logspace(math.log10(lo), math.log10(hi), int(round(math.log10(hi / lo))) + 1 if hi / lo >= 10 else 2)
    snr_d = 10.0 if snr is None else snr
    snr_target_eirp = 1e10 if eirp is None else float(eirp.to_value(u.W))
    tgts = list(catalog_targets())
    sefds = np.array([t.sefd.to_value(u.Jy) for t in tels])
    try:
        dmax = lb.max_distance(eirps[None, :], sefds[:, None], snr_d, dt_s, dnu_hz, n_pol, convention=convention)
        dists = np.array([t.distance.to_value(u.m) for t in tgts])
        snrs = lb.snr(snr_target_eirp, dists[:, None], sefds[None, :], dt_s, dnu_hz, n_pol, convention=convention)
    except ValueError as e:
        raise click.UsageError(str(e)) from None
    explicit = telescope is None and sefd is not None
    visible = np.array([[explicit or tel.can_observe(tg.dec) for tel in tels] for tg in tgts])
    if as_json:
        click.echo(json.dumps({
            "mode": "grid", "convention": convention, "n_pol": n_pol, "dt_s": dt_s, "dnu_hz": dnu_hz,
            "snr_for_d_max": snr_d, "eirp_w": eirps.tolist(), "telescopes": [t.name for t in tels],
            "sefd_jy": sefds.tolist(), "d_max_lyr": (dmax / lb.LIGHT_YEAR_M).tolist(),
            "targets": [t.name for t in tgts], "target_distance_lyr": (dists / lb.LIGHT_YEAR_M).tolist(),
            "target_eirp_w": snr_target_eirp, "brightest_pixel_snr": snrs.tolist(), "visible": visible.tolist(),
        }, indent=2))
    else:
        click.echo(f"d_max [lyr] at SNR {_fmt(snr_d)}, dt {_fmt(dt_s)} s, dnu {_fmt(dnu_hz)} Hz, "
                   f"{_convention_text(convention, n_pol)}")
        w = max(len(t.name) for t in tels) + 2
        click.echo("telescope".ljust(w) + "SEFD/Jy " + "".join(f"{e:>9.0e}" for e in eirps) + "  (EIRP/W)")
        for i, t in enumerate(tels):
            click.echo(t.name.ljust(w) + f"{sefds[i]:>7.3g} " + "".join(f"{x:>9.3g}" for x in dmax[i] / lb.LIGHT_YEAR_M))
        click.echo("")
        click.echo(f"Brightest-pixel SNR for EIRP {snr_target_eirp:.3g} W per pixel "
                   f"(dt {_fmt(dt_s)} s, dnu {_fmt(dnu_hz)} Hz); '-' = never above the telescope's minimum elevation")
        tw = max(len(t.name) for t in tgts) + 2
        cw = max(9, max(len(t.name) for t in tels) + 1)
        click.echo("target".ljust(tw) + "d/lyr " + "".join(t.name.rjust(cw) for t in tels))
        for j, tg in enumerate(tgts):
            cells = "".join((f"{snrs[j, i]:.3g}" if visible[j, i] else "-").rjust(cw) for i in range(len(tels)))
            click.echo(tg.name.ljust(tw) + f"{dists[j] / lb.LIGHT_YEAR_M:>5.2f} " + cells)
    if plot:
        _plot_grid(plot, eirps, tels, dmax, tgts, dists, snrs, visible, snr_d, snr_target_eirp)
        if not as_json:
            click.echo(f"wrote {plot}")


def _plot_grid(path, eirps, tels, dmax, tgts, dists, snrs, visible, snr_d, target_eirp):
    from matplotlib.figure import Figure  # Agg canvas, no pyplot global state

    fig = Figure(figsize=(12, 5), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    for i, t in enumerate(tels):
        ax1.loglog(eirps, dmax[i] / lb.LIGHT_YEAR_M, color=f"C{i % 10}", ls="-" if i < 10 else "--",
                   label=f"{t.name} ({t.sefd.to_value(u.Jy):.3g} Jy)")
    for tg, d in zip(tgts, dists):
        ax1.axhline(d / lb.LIGHT_YEAR_M, color="0.8", lw=0.6, zorder=0)
    ax1.set_xlabel("EIRP [W]")
    ax1.set_ylabel(f"d_max at SNR {snr_d:g} [lyr]")
    ax1.set_title("Paper Eq. 17 (grey: target distances)")
    ax1.legend(fontsize=7)
    x = np.arange(len(tgts))
    for i, t in enumerate(tels):
        s = np.where(visible[:, i], snrs[:, i], np.nan)
        ax2.semilogy(x, s, "o" if i < 10 else "s", color=f"C{i % 10}", ms=4, label=t.name)
    ax2.set_xticks(x, [t.name for t in tgts], rotation=60, ha="right", fontsize=7)
    ax2.set_ylabel("brightest-pixel SNR")
    ax2.set_title(f"EIRP {target_eirp:.3g} W per pixel (visible targets)")
    ax2.axhline(snr_d, color="k", ls=":", lw=0.8, label=f"SNR {snr_d:g} (the d_max threshold)")
    ax2.legend(fontsize=6, ncol=2)
    fig.savefig(path, dpi=120)


def _stars(value: str, estimate: bool) -> str:
    return value + ("*" if estimate else "")


@click.command()
@format_option
def telescopes(fmt):
    """List the telescope catalog (SEFD in Jy at the quoted GHz; site lat/lon in deg, height in m;
    minimum elevation in deg; narrowest SETI channel in Hz; receiver bands as name f_lo-f_hi GHz (SEFD),
    the SEFD the planner and budgets use for an f0 inside that band). '*' marks estimates."""
    tels = catalog_telescopes()
    if fmt == "json":  # with per-value sources
        click.echo(json.dumps([t.to_dict() for t in tels], indent=2))
        return
    hdr = f"{'name':<12}{'SEFD/Jy':>9}{'f/GHz':>7}{'lat':>10}{'lon':>11}{'h/m':>7}{'el_min':>8}{'chan/Hz':>9}  notes"
    click.echo(hdr)
    for t in tels:
        e = t.is_estimate
        chan = "-" if t.channel is None else _stars(f"{t.channel.to_value(u.Hz):.3g}", e("channel_hz"))
        click.echo(
            f"{t.name:<12}"
            f"{_stars(f'{t.sefd.to_value(u.Jy):.3g}', e('sefd_jy')):>9}"
            f"{_stars(f'{t.sefd_freq.to_value(u.GHz):.3g}', e('sefd_freq_ghz')):>7}"
            f"{_stars(f'{t.lat.to_value(u.deg):.4f}', e('lat_deg')):>10}"
            f"{_stars(f'{t.lon.to_value(u.deg):.4f}', e('lon_deg')):>11}"
            f"{_stars(f'{t.height.to_value(u.m):.0f}', e('height_m')):>7}"
            f"{_stars(f'{t.min_elevation.to_value(u.deg):.3g}', e('min_elevation_deg')):>8}"
            f"{chan:>9}  {'historical; ' if t.historical else ''}{t.notes}")
        click.echo(f"{'':<12}bands: {_stars(describe_bands(t.bands), e('bands'))}")
    click.echo("* estimate. Sources: technomap telescopes --format json")


@click.command()
@format_option
def targets(fmt):
    """List the target catalog (ICRS RA/Dec in deg at J2000; distance in pc and lyr; systemic RV in
    km/s; period in d; K in m/s; planet m sin i in Earth masses; a in AU; M* in solar masses). '*' marks estimates."""
    tgts = catalog_targets()
    if fmt == "json":  # with per-value sources
        click.echo(json.dumps([t.to_dict() for t in tgts], indent=2))
        return

    def q(x, unit, fmt, key, t):
        return "-" if x is None else _stars(format(x.to_value(unit), fmt), t.is_estimate(key))

    click.echo(f"{'name':<20}{'RA/deg':>11}{'Dec/deg':>10}{'d/pc':>8}{'d/lyr':>7}{'RV':>8}{'P/d':>10}"
               f"{'K':>7}{'Mp':>7}{'a/AU':>8}{'M*':>7}  status")
    for t in tgts:
        click.echo(
            f"{t.name:<20}{q(t.ra, u.deg, '.5f', 'ra_deg', t):>11}{q(t.dec, u.deg, '.5f', 'dec_deg', t):>10}"
            f"{q(t.distance, u.pc, '.4g', 'distance_pc', t):>8}{t.distance.to_value(u.lyr):>7.2f}"
            f"{q(t.rv, u.km / u.s, '.1f', 'rv_kms', t):>8}{q(t.period, u.day, '.6g', 'period_d', t):>10}"
            f"{q(t.k, u.m / u.s, '.3g', 'k_ms', t):>7}{q(t.mp, u.earthMass, '.3g', 'mp_mearth', t):>7}"
            f"{q(t.a, u.AU, '.4g', 'a_au', t):>8}{q(t.mstar, u.solMass, '.3g', 'mstar_msun', t):>7}  {t.status}")
    click.echo("* estimate. Sources: technomap targets --format json")
