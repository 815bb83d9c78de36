"""``technomap study``: example, validate, plan, run and report trade studies.

Thin commands: parse, call :mod:`mission.study`, print. The two report figures are drawn
here (``_plot_*``), from the study store only.
"""
from __future__ import annotations

import itertools
import json
import math
import os

import click
import numpy as np

from .output import emit, format_option, note
from .params import friendly_errors, load_or_exit, progress_callback

#: report table columns: (metric, header, format)
TABLE = (("snr_peak", "SNR", "{:.3g}"), ("mode_correlation", "mode corr", "{:.3f}"),
         ("map_correlation", "map corr", "{:.3f}"), ("peaks_recovered", "peaks", "{:.2f}"),
         ("median_sigma", "median sigma", "{:.3g}"))
#: most panels a report figure draws (further facet values are left out, and said so)
MAX_PANELS = 16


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
def example(fmt):
    """Print a small study spec (108 campaigns; a few minutes on a laptop)."""
    from mission.campaign.spec import dump_spec
    from mission.study import example_study

    click.echo(dump_spec(example_study(), fmt))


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
@click.option("--out", default="study.zarr", show_default=True, type=click.Path(), help="Study zarr store.")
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

    s = _load(spec)
    p = plan_study(s)  # every point is checked before anything is submitted
    for line in p.describe():
        note(fmt, line)
    with dask_client(scheduler, n_workers) as client:
        note(fmt, f"dask dashboard: {client.dashboard_link}")
        with progress_callback(p.n_points, "campaigns") as progress:
            res = run_study(p, out, client, batch=batch, cache=cache, on_progress=progress)
    emit(fmt, {"store": out, "computed": len(res.computed), "skipped": len(res.skipped), "seconds": res.seconds,
               "campaigns_per_minute": res.campaigns_per_minute, "forward_computed": res.forward_computed,
               "forward_blocks": res.forward_blocks, "forward_shared": res.forward_shared,
               "forward_loaded": res.forward_loaded},
         [f"points: {len(res.computed)} computed, {len(res.skipped)} already done ({res.seconds:.1f} s, "
          f"{res.campaigns_per_minute:.0f} campaigns/min)",
          f"forward products: {res.forward_computed} computed ({res.forward_blocks} block tasks), "
          f"{res.forward_shared} points shared one computed in this run, {res.forward_loaded} read from the store",
          f"wrote {out}; next: technomap study report {out}"])


@study.command()
@click.argument("store", type=click.Path(exists=True, file_okay=False))
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), help="Also export one row per grid point.")
@click.option("--plots/--no-plots", default=True, show_default=True, help="Write the two PNGs beside the store.")
@click.option("--metric", type=click.Choice(["mode_correlation", "map_correlation", "peaks_recovered"]),
              default="map_correlation", show_default=True, help="Quality metric of the plots and the EIRP table.")
@click.option("--threshold", type=click.FloatRange(-1, 1), default=0.9, show_default=True,
              help="Quality the minimum-EIRP table asks for.")
@format_option
@friendly_errors
def report(store, csv_path, plots, metric, threshold, fmt):
    """Print the table of STORE (replicate mean ± std), the minimum EIRP for a quality, and plots."""
    from mission.study import eirp_axis, min_eirp, open_study, summary_rows, write_csv

    ds = open_study(store)
    rows = summary_rows(ds)
    lines, doc = [], {"store": store, "rows": rows, "written": []}
    dims = json.loads(ds.attrs["dims"])[:-1]
    lines += _table(rows, dims)

    def written(path, extra=""):
        doc["written"].append(path)
        lines.append(f"wrote {path}{extra}")

    n_rep = ds.sizes["replicate"]
    done = int(ds["done"].values.sum())
    lines.append(f"{done}/{ds['done'].size} campaigns done, {n_rep} replicate(s) per point; "
                 f"units: median sigma in {ds['median_sigma'].attrs.get('units')}")
    base = os.path.splitext(os.path.abspath(store.rstrip("/")))[0]
    if eirp_axis(ds) is not None:
        table = min_eirp(ds, metric, threshold)
        doc["min_eirp"] = {"metric": metric, "threshold": threshold, "dims": list(table.dims),
                           "values_w": table.values, "coords": {d: table[d].values for d in table.dims}}
        lines.append(f"minimum {eirp_axis(ds)} [W] for {metric} >= {threshold:g} (nan: not reached on the grid):")
        lines += _eirp_lines(table)
    if csv_path:
        n = write_csv(ds, csv_path)
        written(csv_path, f" ({n} rows)")
    if plots:
        if "nights" in ds.dims:
            written(_plot_vs_nights(ds, f"{base}_quality_vs_nights.png", metric))
        else:
            lines.append("no nights axis: quality-vs-nights plot skipped")
        if eirp_axis(ds) is not None:
            written(_plot_min_eirp(ds, f"{base}_min_eirp.png", metric, threshold))
        else:
            lines.append("no EIRP axis: minimum-EIRP plot skipped")
    doc.update(done=done, total=int(ds["done"].size), replicates=n_rep)
    emit(fmt, doc, lines)


# --- printing -------------------------------------------------------------------------------------

def _fmt_label(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _table(rows, dims) -> list[str]:
    head = [*dims, "n"] + [h for _, h, _ in TABLE]
    body = []
    for r in rows:
        cells = [_fmt_label(r[d]) for d in dims] + [str(r["n_done"])]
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


def _item(v):
    return v.item() if hasattr(v, "item") else v


def _eirp_lines(table) -> list[str]:
    dims = list(table.dims)
    out = []
    for idx in itertools.product(*(range(table.sizes[d]) for d in dims)):
        labels = ", ".join(f"{d}={_fmt_label(_item(table[d].values[i]))}" for d, i in zip(dims, idx))
        out.append(f"  {labels or 'all'}: {float(table.values[idx]):.3g}")
    return out


# --- figures --------------------------------------------------------------------------------------------

def _label(ds, dim, i):
    v = _item(ds[dim].values[i])
    unit = ds[dim].attrs.get("units", "1")
    return f"{dim}={_fmt_label(v)}" + (f" {unit}" if unit not in ("1", "") else "")


def _facets(ds, skip):
    """(selection dict, title) of each panel: every combination of the dims not in ``skip``."""
    dims = [d for d in json.loads(ds.attrs["dims"])[:-1] if d not in skip]
    combos = list(itertools.product(*(range(ds.sizes[d]) for d in dims)))
    out = [({d: i for d, i in zip(dims, c)}, ", ".join(_label(ds, d, i) for d, i in zip(dims, c)))
           for c in combos[:MAX_PANELS]]
    return out, len(combos) - len(out)


def _grid(plt, n):
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(max(4.2 * cols, 7.5), 3.2 * rows + 0.5), dpi=110, squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()


def _plot_vs_nights(ds, path, metric):
    from workers.plots import _pyplot

    plt = _pyplot()
    panels, dropped = _facets(ds, {"telescope", "nights"})
    fig, axes = _grid(plt, len(panels))
    tels = range(ds.sizes["telescope"]) if "telescope" in ds.dims else [None]
    x = ds["nights"].values
    for ax, (sel, title) in zip(axes, panels):
        for t in tels:
            s = dict(sel, **({"telescope": t} if t is not None else {}))
            mean = ds[f"{metric}_mean"].isel(s).transpose("nights").values
            std = np.nan_to_num(ds[f"{metric}_std"].isel(s).transpose("nights").values)
            name = str(ds["telescope"].values[t]) if t is not None else "telescope (fixed)"
            if t is not None and "sefd" in ds:
                name += f" ({float(ds['sefd'].values[t]):g} Jy)"
            ax.errorbar(x, mean, yerr=std, marker="o", capsize=3, label=name)
        ax.set_xscale("log" if x.min() > 0 and x.max() / x.min() >= 4 else "linear")
        ax.set_xlabel("nights (blocks)")
        ax.set_ylabel(metric.replace("_", " "))
        ax.set_title(title or ds.attrs.get("name", ""), fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{ds.attrs.get('name')}: {metric.replace('_', ' ')} vs nights (mean ± std over replicates)"
                 + (f"\n{dropped} panels not shown" if dropped else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _plot_min_eirp(ds, path, metric, threshold):
    from mission.study import eirp_axis, min_eirp
    from workers.plots import _pyplot

    plt = _pyplot()
    table = min_eirp(ds, metric, threshold)
    dim = eirp_axis(ds)
    target = next((d for d in ("target", "distance") if d in table.dims), None)
    panels, dropped = _facets(ds, {"telescope", "nights", dim} | ({target} if target else set()))
    fig, axes = _grid(plt, len(panels))
    tels = list(range(ds.sizes["telescope"])) if "telescope" in ds.dims else [None]
    targets = list(range(ds.sizes[target])) if target else [None]
    for ax, (sel, title) in zip(axes, panels):
        for k, t in enumerate(tels):
            for g in targets:
                s = dict(sel, **({"telescope": t} if t is not None else {}), **({target: g} if g is not None else {}))
                vals = table.isel(s)
                name = " / ".join(n for n in ((str(ds["telescope"].values[t]) if t is not None else ""),
                                              (_label(ds, target, g) if g is not None else "")) if n)
                marker = "osd^v<>"[targets.index(g) % 7] if g is not None else "o"
                if "nights" in vals.dims:
                    ax.plot(ds["nights"].values, vals.transpose("nights").values, marker=marker, color=f"C{k}",
                            label=name or "min EIRP")
                else:
                    ax.plot([k], [float(vals.values)], marker=marker, color=f"C{k}", ls="none", label=name)
        if "nights" in table.dims:
            ax.set_xlabel("nights (blocks)")
        else:
            ax.set_xticks(range(len(tels)))
            ax.set_xticklabels([str(ds["telescope"].values[t]) if t is not None else "" for t in tels], fontsize=7)
        ax.set_yscale("log")
        ax.set_ylabel(f"min {dim} [W]")
        ax.set_title(title or ds.attrs.get("name", ""), fontsize=8)
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=6)
    fig.suptitle(f"{ds.attrs.get('name')}: minimum {dim} for {metric.replace('_', ' ')} >= {threshold:g}\n"
                 "(log-interpolated between grid EIRPs; missing: not reached)"
                 + (f"; {dropped} panels not shown" if dropped else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
