"""``technomap study``: example, validate, plan, run and report trade studies.

Thin commands: parse, call :mod:`mission.study`, print. The report's figures are
:mod:`mission.study.plots`'.
"""
from __future__ import annotations

import json
import math

import click
import numpy as np

from .campaign import STORE, incomplete_note
from .output import emit, format_option, note
from .params import friendly_errors, load_or_exit
from .progress import Progress

#: report table columns: (metric, header, format)
TABLE = (("snr_peak", "SNR [1]", "{:.3g}"), ("full_map_correlation", "full corr [1]", "{:.3f}"),
         ("map_correlation", "constrained corr [1]", "{:.3f}"),
         ("peaks_recovered", "peaks [fraction]", "{:.2f}"), ("median_sigma", "median sigma", "{:.3g}"))
#: quality metrics a requirement can be asked for
QUALITY = click.Choice(["full_map_correlation", "map_correlation", "peaks_recovered"])


def quality_options(f):
    """``--quality full|constrained`` (the two correlations by name) and ``--metric`` (any quality)."""
    f = click.option("--metric", type=QUALITY, default=None,
                     help="Quality metric by its stored name (default: the one --quality names).")(f)
    return click.option("--quality", type=click.Choice(["full", "constrained"]), default=None,
                        help="full (default): the full-map correlation, unseen longitudes count; constrained: the "
                             "correlation over the modes the coverage constrains only (the pre-issue-28 quality).")(f)


def _metric(quality, metric) -> str:
    from mission.study.store import DEFAULT_QUALITY, QUALITIES

    if quality is not None and metric is not None and QUALITIES[quality] != metric:
        raise click.UsageError(f"--quality {quality} is --metric {QUALITIES[quality]}, not {metric}; give one")
    return metric or QUALITIES[quality or DEFAULT_QUALITY]
#: phases of `study run`, in order (the last two are mission.study.run.PHASES)
RUN_PHASES = ("plan", "cluster", "campaigns", "summary")


@click.group()
def study():
    """Trade studies: sweep campaigns over telescopes, targets, nights, EIRP and geometry."""


def _load(spec_path):
    from mission.study import example_study, load_study

    if spec_path in (None, "example"):
        return example_study()
    return load_or_exit(load_study, spec_path)


@study.command()
@click.option("--format", "fmt", type=click.Choice(["yaml", "json"]), default="yaml", show_default=True,
              help="Spec syntax to print (both load with `study validate`).")
@click.option("--observer", type=click.Choice(["distant", "ground", "network"]), default="distant", show_default=True,
              help="distant: SEFD only, continuous tracking (108 campaigns); ground: SKA1-Mid, FAST and GBT at their "
                   "sites with real observing windows on Ross 128 b (54 campaigns); network: the ground study over "
                   "networks SKA1-Mid, +GBT, +GBT+FAST (18 campaigns).")
def example(fmt, observer):
    """Print a small study spec (a few minutes on a laptop)."""
    from mission.campaign.spec import dump_spec
    from mission.study import example_study

    click.echo(dump_spec(example_study(observer), fmt))


@study.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@format_option
def validate(spec, fmt):
    """Check SPEC (YAML or JSON); print every error with its field path."""
    s = _load(spec)
    dims = ", ".join(f"{n} ({len(v)})" for n, v in s.dims())
    emit(fmt, {"spec": spec, "valid": True, "name": s.name, "n_points": s.n_points,
               "dims": {n: len(v) for n, v in s.dims()}, "spec_hash": s.spec_hash()},
         [f"{spec}: valid study {s.name!r}: {s.n_points} campaigns over {dims} (hash {s.spec_hash()[:12]})"])


@study.command()
@click.argument("spec", required=False)
@format_option
@friendly_errors
def plan(spec, fmt):
    """Plan every grid point of SPEC (default: the example) and print the shared forward products."""
    from mission.study import plan_study

    p = plan_study(_load(spec))
    sig = np.array([q.sigma for q in p.points])
    emit(fmt, {"name": p.study.name, "study_hash": p.study_hash, "n_points": p.n_points,
               "dims": {n: len(v) for n, v in p.study.dims()},
               "forward_products": [{"key": g.key, "n_blocks": g.n_blocks, "n_phase": g.n_phase, "lmax": g.lmax,
                                     "mirror": bool(g.mirror)} for g in p.geometries.values()],
               "noise_sigma_min": float(sig.min()), "noise_sigma_max": float(sig.max())}, p.describe())


@study.command()
@click.argument("spec", required=False)
@click.option("--out", default="study.zarr", show_default=True, type=click.Path(),
              help="Study zarr store: a path, file:// or s3://bucket/prefix/x.zarr (settings from the environment).")
@click.option("--scheduler", envvar="DASK_SCHEDULER_ADDRESS", help="tcp://HOST:8786 (default: embedded LocalCluster).")
@click.option("--workers", "n_workers", default=2, show_default=True, type=click.IntRange(1, 64), help="LocalCluster workers.")
@click.option("--batch", default=64, show_default=True, type=click.IntRange(1, 100_000),
              help="Most grid points in flight (bounds the scheduler's memory).")
@click.option("--cache/--no-cache", default=True, show_default=True,
              help="Share noise-free forward products between points (--no-cache: every point from scratch).")
@format_option
@friendly_errors
def run(spec, out, scheduler, n_workers, batch, cache, fmt):
    """Run SPEC (default: the example) into one zarr store; re-running resumes."""
    from mission.cluster import dask_client
    from mission.study import plan_study, run_study

    with Progress(RUN_PHASES) as progress:
        progress.phase("plan")
        s = _load(spec)
        p = plan_study(s)  # every point is checked before anything is submitted
        from workers.storage import check_storage

        check_storage(out)  # the store location too, before a cluster is started or a key written
        for line in p.describe():
            note(fmt, line)
        progress.phase("cluster")
        with dask_client(scheduler, n_workers) as client:
            note(fmt, f"dask dashboard: {client.dashboard_link}")
            res = run_study(p, out, client, batch=batch, cache=cache, on_phase=progress.phase,
                            on_progress=lambda done, total: progress.advance(done, total, "campaigns"))
    emit(fmt, {"store": out, "computed": len(res.computed), "skipped": len(res.skipped), "seconds": res.seconds,
               "campaigns_per_minute": res.campaigns_per_minute, "forward_computed": res.forward_computed,
               "forward_blocks": res.forward_blocks, "forward_shared": res.forward_shared,
               "forward_loaded": res.forward_loaded, "repaired": res.repaired, "phase_seconds": progress.durations},
         [f"points: {len(res.computed)} computed, {len(res.skipped)} already done ({res.seconds:.1f} s, "
          f"{res.campaigns_per_minute:.0f} campaigns/min)",
          f"forward products: {res.forward_computed} computed ({res.forward_blocks} block tasks), "
          f"{res.forward_shared} points shared one computed in this run, {res.forward_loaded} read from the store",
          *([f"recomputed damaged array(s) {', '.join(sorted(res.repaired))} (every point of a damaged point "
             "array again)"] if res.repaired else []),
          f"wrote {out}; next: technomap study report {out}"])


@study.command()
@click.argument("store", type=STORE)
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), help="Also export one row per grid point.")
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write the two PNGs beside the store.")
@quality_options
@click.option("--threshold", type=click.FloatRange(-1, 1), default=0.9, show_default=True,
              help="Quality the requirements ask for.")
@format_option
@friendly_errors
def report(store, csv_path, plots, quality, metric, threshold, fmt):
    """Print the table of STORE (replicate mean ± std), the requirements for a quality, and plots."""
    metric = _metric(quality, metric)
    from mission.study import answer, answer_lines, open_study, summary_rows, write_csv
    from mission.study.report import missing_summary
    from mission.study.plots import plot_quality_vs_nights, plot_requirements

    ds = open_study(store)
    incomplete_note(store)
    rows = summary_rows(ds)
    lines, doc = [], {"store": store, "rows": rows, "written": []}
    dims = json.loads(ds.attrs["dims"])[:-1]
    lines += _table(ds, rows, dims)

    def written(path, extra=""):
        doc["written"].append(str(path))
        lines.append(f"wrote {path}{extra}")

    n_rep = ds.sizes["replicate"]
    done = int(ds["done"].values.sum())
    lines.append(f"{done}/{ds['done'].size} campaigns done, {n_rep} replicate(s) per point")
    missing = missing_summary(ds)
    if missing:
        lines.append(missing["text"])
        doc["missing"] = missing
    from workers.storage import sibling

    base = sibling(store, "")
    ans = answer(ds, metric, threshold, store)
    doc["requirements"] = ans
    lines += answer_lines(ans)
    if csv_path:
        n = write_csv(ds, csv_path)
        written(csv_path, f" ({n} rows)")
    if plots:
        if "nights" in ds.dims:
            written(plot_quality_vs_nights(ds, f'{base}_quality_vs_nights.png', metric, threshold))
        else:
            lines.append("no nights axis: quality-vs-nights plot skipped")
        if "nights" in ds.dims and ans["eirp_axis"]:
            written(plot_requirements(ans, f'{base}_requirements.png'))
        else:
            lines.append("no nights and EIRP axes: requirements plot skipped")
    doc.update(done=done, total=int(ds["done"].size), replicates=n_rep)
    emit(fmt, doc, lines)


@study.command()
@click.argument("store", type=STORE)
@quality_options
@click.option("--threshold", type=click.FloatRange(-1, 1), default=0.9, show_default=True,
              help="Quality the requirements ask for (replicate mean >= threshold).")
@format_option
@friendly_errors
def answer(store, quality, metric, threshold, fmt):
    """Minimum nights at each EIRP, minimum EIRP at each nights value and the quality ceiling, per telescope.

    The quality is the full-map correlation unless --quality constrained (or --metric) says
    otherwise; the answer names the one it used. Every entry says how the grid brackets it:
    met at the lowest grid value (an upper bound), interpolated between two grid points (both
    shown), not met on the grid (a lower bound), or never (the threshold is above the
    noise-free ceiling).
    """
    from mission.study import answer as study_answer, answer_lines, open_study

    metric = _metric(quality, metric)

    ans = study_answer(open_study(store), metric, threshold, store)
    emit(fmt, ans, answer_lines(ans))


@study.command()
@click.argument("store", type=STORE)
@format_option
@friendly_errors
def verify(store, fmt):
    """Check every array of STORE (metrics, ``done``, summaries, coordinates, maps and the
    forward products) against its chunk checksums and its digest bound to the study hash.

    Exit status 0 when everything verifies, 1 when an array is damaged (one line each). A store
    written before digests existed only decodes: that is said, never "verified".
    """
    from mission.study.store import DIGEST_BINDING, PRODUCT, _root, verify_study

    attrs = dict(_root(store).attrs)
    if attrs.get("technomap_product") != PRODUCT:
        raise click.ClickException(f"store: {store} is not a study store (technomap_product "
                                   f"{attrs.get('technomap_product')!r})")
    bad, unchecked = verify_study(store)
    incomplete_note(store)
    for name, reason in sorted(bad.items()):
        click.echo(f"{store}: array {name}: {reason}", err=True)
    if bad:
        raise click.ClickException(f"{store}: {len(bad)} damaged array(s): {', '.join(sorted(bad))}; "
                                   "`technomap study run` on the same spec recomputes them")
    if attrs.get("digest_binding") != DIGEST_BINDING:
        line = (f"{store}: every chunk decodes, but the store records no digests (written before them): "
                "content not checked")
    elif unchecked:
        line = (f"{store}: all verified except {', '.join(unchecked)}, which decode but record no digest yet "
                "(an interrupted run): content not checked")
    else:
        line = f"{store}: all verified"
    emit(fmt, {"store": store, "damaged_arrays": {}, "unchecked_arrays": unchecked,
               "digests": attrs.get("digest_binding") == DIGEST_BINDING}, [line])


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
            m, s = r.get(f"{name}_mean", math.nan), r.get(f"{name}_std", math.nan)  # (older stores lack some)
            cell = fmt.format(m) if math.isfinite(m) else "-"
            if math.isfinite(s) and name != "snr_peak":
                cell += " ± " + fmt.format(s)
            cells.append(cell)
        body.append(cells)
    width = [max(len(h), *(len(c[i]) for c in body)) if body else len(h) for i, h in enumerate(head)]
    line = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, width))  # noqa: E731
    return [line(head), line(["-" * w for w in width])] + [line(c) for c in body]
