"""``technomap infer``: host-planet rotation period, Doppler span, inclination and radius (issue 8)."""
from __future__ import annotations

import click

from .output import AliasedOption, emit, format_option
from .params import QuantityType, friendly_errors
from .progress import Progress


class InjectionsType(click.ParamType):
    """``auto``, 0 or an integer K >= 4."""

    name = "auto|K"

    def convert(self, value, param, ctx):
        if isinstance(value, int) or str(value).strip().lower() == "auto":
            return value if isinstance(value, int) else "auto"
        try:
            k = int(str(value).strip())
        except ValueError:
            k = None
        if k is None or not (k == 0 or k >= 4):
            self.fail(f"must be 'auto', 0 or an integer >= 4, got {value!r}", param, ctx)
        return k


@click.command()
@click.argument("store", type=click.Path())
@format_option
@click.option("--plot-prefix", "plot_prefix", type=click.Path(), cls=AliasedOption, aliases=("--plot",),
              help="Write PREFIX_periodogram.png and PREFIX_likelihood.png.")
@click.option("--rotation-period", "period", cls=AliasedOption, aliases=("--period",), type=QuantityType("h"),
              help="Rotation period if known (e.g. 23.93h); required when the data span < 2 rotations.")
@click.option("--lmax", type=click.IntRange(1, 60),
              help="Degree of the marginalised map [default: 20, capped by the sampling].")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0),
              help="Seed of the Monte Carlo draws behind sigma and the intervals.")
@click.option("--injections", default="auto", show_default=True, type=InjectionsType(),
              help="K >= 4: widen the edge, span, radius and tilt intervals to the estimator's spread over K "
                   "injections of a city-like map at the estimate (costs K replicate fits); auto: 16 where an "
                   "edge/tilt calibration temperature exceeds 2 or the tilt's 95% interval reaches 60 deg "
                   "(where the plain intervals under-cover); 0: off.")
@friendly_errors
def infer(store, fmt, plot_prefix, period, lmax, seed, injections):
    """Infer the host planet from STORE: a campaign store, or a `technomap simulate` product
    spanning >= 2 rotations (e.g. `technomap simulate --rotations 6`).

    Estimates, each with sigma and 68%/95% intervals: rotation_period [h] (periodogram of
    the dynamic spectrum, refined by the inversion's Bayesian evidence), edge_offset e (the
    largest offset of the emission, fractional; in Hz too when f0 is known), tilt [deg]
    (= |sub-observer latitude| for an unknown axis; profile evidence, possibly one-sided),
    doppler_span B/f0 = R Omega/c = e/cos(sub-observer latitude) and radius
    R = c e/(Omega cos(sub-observer latitude)) [km]. Campaign stores are Doppler-corrected
    block by block; Moon stores take the axis from the planner's geometry.
    """
    from mission.infer import infer_product, plot_inference, report_lines, result_json

    period_s = period.to_value("s") if period is not None else None
    explicit = injections not in ("auto", 0)  # auto runs the phase only where needed (shown unnumbered)
    phases = ("read", "infer", *(("injections",) if explicit else ()), *(("plots",) if plot_prefix else ()))

    def injected(done, total):
        if done == 0:
            progress.phase("injections")
        progress.advance(done, total, "injections")

    from workers.inference import UnresolvedBand

    with Progress(phases) as progress:
        try:
            result, inp = infer_product(store, period_s=period_s, lmax=lmax, seed=seed, injections=injections,
                                        on_phase=progress.phase, on_progress=injected)
        except UnresolvedBand as exc:  # the product's channels, not the method: a usage error (exit 2)
            raise click.BadParameter(str(exc), param_hint="STORE") from None
        doc = result_json(result, inp, store)
        if plot_prefix:
            progress.phase("plots")
            doc["plots"] = plot_inference(result, plot_prefix, truth=inp.truth, observer=inp.observer)
    emit(fmt, doc, [*report_lines(doc), *(f"wrote {path}" for path in doc.get("plots", []))])
