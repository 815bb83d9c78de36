"""``technomap study``: example, validate, plan, run and report trade studies.

Thin commands: parse, call :mod:`mission.study`, print. The report's figures are
:mod:`mission.study.plots`'.
"""
from __future__ import annotations

import json
import math
import os

import click

from .params import friendly_errors, load_or_exit, progress_callback

#: report table columns: (metric, header, format)
TABLE = (("snr_peak", "SNR [1]", "{:.3g}"), ("map_correlation", "map corr [1]", "{:.3f}"),
         ("peaks_recovered", "peaks [fraction]", "{:.2f}"), ("median_sigma", "median sigma", "{:.3g}"))
#: quality metrics a requirement can be asked for
QUALITY = click.Choice(["map_correlation", "peaks_recovered"])


@click.group()
def study():
    """Trade studies: sweep campaigns over telescopes, targets, nights, EIRP and geometry."""


def _load(spec_path):
    from mission.study import example_study, load_study

    if spec_path in (None, "example"):
        return example_study()
    return load_or_exit(load_study, spec_path)


@study.command()
@click.option("--format", "fmt", type=click.Choice(["yaml", "json"]), default="yaml", show_default=True)
@click.option("--observer", type=click.Choice(["distant", "ground"]), default="distant", show_default=True,
              help="distant: SEFD only, continuous tracking (108 campaigns); ground: SKA1-Mid, FAST and GBT at their "
                   "sites with real observing windows on Ross 128 b (54 campaigns).")
def example(fmt, observer):
    """Print a small study spec (a few minutes on a laptop)."""
    from mission.campaign.spec import dump_spec
    from mission.study import example_study

    click.echo(dump_spec(example_study(observer), fmt))


@study.command()
@click.argument("spec", type=click.Path(dir_okay=False))
def validate(spec):
    """Check SPEC (YAML or JSON); print every error with its field path."""
    s = _load(spec)
    dims = ", ".join(f"{n} ({len(v)})" for n, v in s.dims())
    click.echo(f"{spec}: valid study {s.name!r}: {s.n_points} campaigns over {dims} (hash {s.spec_hash()[:12]})")


@study.command()
@click.argument("spec", required=False)
@friendly_errors
def plan(spec):
    """Plan every grid point of SPEC (default: the example) and print the shared forward products."""
    from mission.study import plan_study

    for line in plan_study(_load(spec)).describe():
        click.echo(line)


@study.command()
@click.argument("spec", required=False)
@click.option("--out", default="study.zarr", show_default=True, type=click.Path(), help="Study zarr store.")
@click.option("--scheduler", envvar="DASK_SCHEDULER_ADDRESS", help="tcp://HOST:8786 (default: embedded LocalCluster).")
@click.option("--workers", "n_workers", default=2, show_default=True, type=click.IntRange(1, 64), help="LocalCluster workers.")
@click.option("--batch", default=64, show_default=True, type=click.IntRange(1, 100_000),
              help="Most grid points in flight (bounds the scheduler's memory).")
@click.option("--cache/--no-cache", default=True, show_default=True,
              help="Share noise-free forward products between points (--no-cache: every point from scratch).")
@friendly_errors
def run(spec, out, scheduler, n_workers, batch, cache):
    """Run SPEC (default: the example) into one zarr store; re-running resumes."""
    from mission.cluster import dask_client
    from mission.study import plan_study, run_study

    s = _load(spec)
    p = plan_study(s)  # every point is checked before anything is submitted
    for line in p.describe():
        click.echo(line)
    with dask_client(scheduler, n_workers) as client:
        click.echo(f"dask dashboard: {client.dashboard_link}")
        with progress_callback(p.n_points, "campaigns") as progress:
            res = run_study(p, out, client, batch=batch, cache=cache, on_progress=progress)
    click.echo(f"points: {len(res.computed)} computed, {len(res.skipped)} already done ({res.seconds:.1f} s, "
               f"{res.campaigns_per_minute:.0f} campaigns/min)")
    click.echo(f"forward products: {res.forward_computed} computed ({res.forward_blocks} block tasks), "
               f"{res.forward_shared} points shared one computed in this run, {res.forward_loaded} read from the store")
    click.echo(f"wrote {out}; next: technomap study report {out}")


@study.command()
@click.argument("store", type=click.Path(exists=True, file_okay=False))
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), help="Also export one row per grid point.")
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write the two PNGs beside the store.")
@click.option("--metric", type=QUALITY, default="map_correlation", show_default=True,
              help="Quality metric of the plots and the requirements.")
@click.option("--threshold", type=click.FloatRange(-1, 1), default=0.9, show_default=True,
              help="Quality the requirements ask for.")
@friendly_errors
def report(store, csv_path, plots, metric, threshold):
    """Print the table of STORE (replicate mean ± std), the requirements for a quality, and plots."""
    from mission.study import answer, answer_lines, open_study, summary_rows, write_csv
    from mission.study.plots import plot_quality_vs_nights, plot_requirements

    ds = open_study(store)
    rows = summary_rows(ds)
    dims = json.loads(ds.attrs["dims"])[:-1]
    for line in _table(ds, rows, dims):
        click.echo(line)
    n_rep = ds.sizes["replicate"]
    done = int(ds["done"].values.sum())
    click.echo(f"{done}/{ds['done'].size} campaigns done, {n_rep} replicate(s) per point")
    base = os.path.splitext(os.path.abspath(store.rstrip("/")))[0]
    ans = answer(ds, metric, threshold, store)
    for line in answer_lines(ans):
        click.echo(line)
    if csv_path:
        n = write_csv(ds, csv_path)
        click.echo(f"wrote {csv_path} ({n} rows)")
    if plots:
        if "nights" in ds.dims:
            click.echo(f"wrote {plot_quality_vs_nights(ds, f'{base}_quality_vs_nights.png', metric, threshold)}")
        else:
            click.echo("no nights axis: quality-vs-nights plot skipped")
        if "nights" in ds.dims and ans["eirp_axis"]:
            click.echo(f"wrote {plot_requirements(ans, f'{base}_requirements.png')}")
        else:
            click.echo("no nights and EIRP axes: requirements plot skipped")


@study.command()
@click.argument("store", type=click.Path(exists=True, file_okay=False))
@click.option("--metric", type=QUALITY, default="map_correlation", show_default=True, help="Quality metric.")
@click.option("--threshold", type=click.FloatRange(-1, 1), default=0.9, show_default=True,
              help="Quality the requirements ask for (replicate mean >= threshold).")
@click.option("--format", "fmt", type=click.Choice(["text", "json"]), default="text", show_default=True)
@friendly_errors
def answer(store, metric, threshold, fmt):
    """Minimum nights at each EIRP, minimum EIRP at each nights value and the quality ceiling, per telescope.

    Every entry says how the grid brackets it: met at the lowest grid value (an upper bound),
    interpolated between two grid points (both shown), not met on the grid (a lower bound),
    or never (the threshold is above the noise-free ceiling).
    """
    from mission.study import answer as study_answer, answer_lines, open_study

    ans = study_answer(open_study(store), metric, threshold, store)
    if fmt == "json":
        click.echo(json.dumps(ans, indent=2))
        return
    for line in answer_lines(ans):
        click.echo(line)


# --- printing -------------------------------------------------------------------------------------

def _fmt_label(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _table(ds, rows, dims) -> list[str]:
    """The per-point table: every header with its unit, axis values in the units the spec used."""
    from mission.study import axis_display

    disp = {d: axis_display(ds, d) for d in dims}
    head = [d if d in ("telescope", "target", "emission") else f"{d} [{disp[d][0]}]" for d in dims]
    head += ["n [replicates]"]
    head += [h if name != "median_sigma" else f"{h} [{ds['median_sigma'].attrs.get('units')}]" for name, h, _ in TABLE]
    body = []
    for r in rows:
        cells = [_fmt_label(r[d] * disp[d][1]) if isinstance(r[d], float) else _fmt_label(r[d]) for d in dims]
        cells += [str(r["n_done"])]
        for name, _, fmt in TABLE:
            m, s = r[f"{name}_mean"], r[f"{name}_std"]
            cell = fmt.format(m) if math.isfinite(m) else "-"
            if math.isfinite(s) and name != "snr_peak":
                cell += " ± " + fmt.format(s)
            cells.append(cell)
        body.append(cells)
    width = [max(len(h), *(len(c[i]) for c in body)) if body else len(h) for i, h in enumerate(head)]
    line = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, width))  # noqa: E731
    return [line(head), line(["-" * w for w in width])] + [line(c) for c in body]
