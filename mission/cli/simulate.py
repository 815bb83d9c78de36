"""``technomap simulate``: one spectrogram of a rotating planet's transmitters."""
from __future__ import annotations

import click

from .output import AliasedOption, emit, format_option
from .params import AZIMUTH, TILT, MJDType, QuantityType, check_band, friendly_errors

_BEAM = QuantityType("deg", "angle", "2.9deg", lo=0, hi=90)


@click.command()
@click.option("--out", default="spectrogram.zarr", show_default=True, type=click.Path(),
              help="Output zarr v3 store.")
@click.option("--plot", "plot_path", type=click.Path(), help="Also write a Fig. 3-style PNG.")
@click.option("--sources", default="cities", show_default=True,
              help="'cities', 'ylm:L,M[,re|im][,coeff][+...]', or a CSV path with lat,lon,power (deg).")
@click.option("--min-population", default=100_000, show_default=True, type=click.IntRange(15_000),
              help="City threshold (people); power = population.")
@click.option("--model", type=click.Choice(["horizon", "gaussian", "delta"]), default="horizon",
              show_default=True, help="Emission model (horizon = physically honest default).")
@click.option("--tilt", default="0deg", show_default=True, type=TILT,
              help="Axis polar angle θ with angle units (e.g. 20deg), 0 = perpendicular to the line of "
                   "sight; range [0, 180] deg.")
@click.option("--azimuth", default="0deg", show_default=True, type=AZIMUTH,
              help="Axis azimuth φ with angle units (e.g. 0deg); range [-360, 360] deg.")
@click.option("--beam-width", default="2.9deg", show_default=True, type=_BEAM,
              help="Vertical beam width γ with angle units; range (0, 90] deg.")
@click.option("--beam-profile", type=click.Choice(["box", "gaussian"]), default="box", show_default=True,
              help="Horizon beam: box in elevation, or Gaussian truncated at the horizon.")
@click.option("--line-width", default=0.0, show_default=True, type=click.FloatRange(0.0),
              help="Gaussian line σ as a fractional offset (0 = monochromatic); must be >= 0.")
@click.option("--times", "n_times", default=1200, show_default=True, type=click.IntRange(1),
              help="Time bins (>= 1).")
@click.option("--rotations", default=1.0, show_default=True, type=click.FloatRange(0, min_open=True),
              help="Time span in rotation periods.")
@click.option("--channels", default=600, show_default=True, type=click.IntRange(2),
              help="Frequency channels (>= 2).")
@click.option("--span", default=2e-6, show_default=True, type=click.FloatRange(0, min_open=True),
              help="Half-span of the band as a fractional offset Δf/f0 (band = ±span); must be < 1.")
@click.option("--f0", type=QuantityType("Hz", "frequency", "1.42GHz"),
              help="Rest frequency with units (e.g. 1.42GHz); enables --channel-width.")
@click.option("--channel-width", type=QuantityType("Hz", "frequency", "10Hz"), cls=AliasedOption, aliases=("--dnu",),
              help="Channel width (e.g. 10Hz). With --f0 it sets the grid (overrides --span); it is also the "
                   "link budget's channel width [default there: --f0 x the grid's fractional step].")
@click.option("--radius", type=QuantityType("km", "length", "6371km"), default="6371km", show_default=True, help="Planet radius.")
@click.option("--rotation-period", "period", cls=AliasedOption, aliases=("--period",),
              type=QuantityType("h", "time", "23.93h"), default="23.9344696h", show_default=True,
              help="Sidereal rotation period.")
@click.option("--snr", type=click.FloatRange(0, min_open=True),
              help="Add noise so the brightest pixel has this SNR (paper convention).")
@click.option("--telescope", help="Add link-budget noise for this catalogue telescope (see `technomap telescopes`).")
@click.option("--sefd", type=QuantityType("Jy", "flux density", "1.7Jy"), help="Link-budget noise with an explicit SEFD instead of --telescope.")
@click.option("--distance", type=QuantityType("lyr", "distance", "10ly"),
              help="Distance to the planet (link budget) with units, e.g. 10ly or 3pc.")
@click.option("--eirp-per-person", type=QuantityType("W", "power", "1W"), help="EIRP per unit source power (link budget), e.g. 1W.")
@click.option("--eirp-total", type=QuantityType("W", "power", "1e12W"), help="Total EIRP of all transmitters (alternative scale).")
@click.option("--npol", default=1, show_default=True, type=click.IntRange(1, 2), help="Polarisations summed.")
@click.option("--noise", "noise_kind", type=click.Choice(["gaussian", "chi2"]), default="gaussian", show_default=True,
              help="Noise statistics: gaussian, or chi2 with 2 npol dnu dt degrees of freedom (link budget).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0), help="Noise seed (>= 0).")
@click.option("--target", help="Record the observation's target: a catalogue name (see `technomap targets`), "
                               "giving source_name, RA and Dec for `technomap export`.")
@click.option("--start", type=MJDType(), help="Record the observation's start: an ISO time (2027-01-15T00:00) "
                                               "or an MJD ('60310.25 MJD'), for `technomap export`.")
@format_option
@friendly_errors
def simulate(out, plot_path, sources, min_population, model, tilt, azimuth, beam_width, beam_profile,
             line_width, n_times, rotations, channels, span, f0, channel_width, radius, period, snr,
             telescope, sefd, distance, eirp_per_person, eirp_total, npol, noise_kind, seed, target, start, fmt):
    """Simulate the time-resolved spectrum P(t, Δf) of a rotating planet (paper Section 2).

    Defaults reproduce the paper's Fig. 3: Earth with its axis perpendicular to the line of
    sight, cities >= 100,000 people, γ = 2.9°, 1200 × 600 pixels over one sidereal day,
    ±2e-6 fractional offset. Frequencies are fractional offsets Δf/f0 (positive =
    blueshift); times are seconds since the prime meridian faced the observer.
    """
    from workers.emission import make_model
    from workers.geometry import Planet
    from workers.grids import FrequencyGrid, TimeGrid
    from workers.products import write_product
    from workers.simulate import simulate_product
    from workers.transmitters import catalog_from_spec

    planet = Planet(radius.to_value("m"), period.to_value("s"), tilt.to_value("rad"), azimuth.to_value("rad"))
    kw = {"beam_width": beam_width.to_value("rad"), "line_sigma": line_width}
    if model == "horizon":
        kw["profile"] = beam_profile
    emission = make_model(model, **kw)
    times = TimeGrid.rotations(planet.period, n_times, rotations)
    budget = any(v is not None for v in (telescope, sefd, distance, eirp_per_person, eirp_total))
    if channel_width is not None and f0 is None and not budget:
        raise click.BadParameter("needs --f0 to convert Hz to a fractional offset", param_hint="--channel-width")
    if channel_width is not None and f0 is not None:
        step = (channel_width / f0).decompose().value
        freqs = FrequencyGrid(-channels * step / 2, step, channels)
    else:
        freqs = FrequencyGrid.symmetric(span, channels)
    check_band(freqs, planet.doppler_span, note=lambda m: click.echo(f"note: {m}", err=True))
    tx = catalog_from_spec(sources, min_population)
    from mission.cli.noise_options import make_noise

    noise = make_noise(snr=snr, telescope=telescope, sefd=sefd, distance=distance,
                       eirp_per_unit=eirp_per_person, eirp_total=eirp_total, dnu=channel_width, f0=f0,
                       freqs=freqs, times=times, total_power=tx.total_power, npol=npol,
                       kind=noise_kind, seed=seed)
    extra = {"seed": seed, **_observation(target, start, telescope)}
    if f0 is not None:
        extra["f0_hz"] = f0.to_value("Hz")
    ds, truth = simulate_product(tx, emission, planet, times, freqs, noise=noise, extra=extra)
    path = write_product(ds, out, groups={"truth": truth})
    lines = [f"wrote {path}: power(time={times.n}, frequency={freqs.n}), {len(tx)} sources, "
             f"model={model}, B/f0={planet.doppler_span:.4g}"]
    doc = {"out": str(path), "n_time": times.n, "n_frequency": freqs.n, "n_sources": len(tx), "model": model,
           "doppler_span": planet.doppler_span, "noise": ds.attrs.get("noise_convention")}
    if plot_path:
        from workers.plots.spectrogram import plot_spectrogram

        plot_spectrogram(ds, plot_path)
        doc["plot"] = plot_path
        lines.append(f"wrote {plot_path}")
    emit(fmt, doc, lines)


def _observation(target, start, telescope) -> dict:
    """The observation ``technomap export`` needs, as product attributes (catalogue values only)."""
    out = {}
    if target is not None:
        from mission.catalogs import get_target

        t = get_target(target)
        out.update(source_name=t.name, ra_deg=float(t.ra.to_value("deg")), dec_deg=float(t.dec.to_value("deg")))
    if start is not None:
        out["obs_start_mjd"] = float(start)
    if telescope is not None:
        out["telescope"] = telescope
    return out
