"""The study report's figures: quality vs nights (threshold and ceiling), and the requirements plot.

Both are drawn from a loaded study dataset or its :func:`mission.study.answer.answer`,
never from a run; legends sit outside the axes, so no curve hides under them. Bounds are
drawn as bounds: a requirement met at the lowest grid value is a downward triangle (the
true value is at most there), one not met on the grid an upward triangle at the grid's
edge (at least there), one above the noise-free ceiling a cross at the top. Telescopes are
dodged by a few percent in EIRP so that equal requirements do not hide one another.
"""
from __future__ import annotations

import itertools
import json
import math

import numpy as np

from .answer import axis_display, fmt_value

#: most panels a figure draws (further facet values are left out, and said so)
MAX_PANELS = 16
#: marker of each bracket flag of a requirement
MARKERS = {"interpolated": "o", "at_most": "v", "more_than": "^", "above_ceiling": "x"}
_MEANING = {"interpolated": "interpolated between grid points", "at_most": "≤ (met at the lowest grid value)",
            "more_than": "> (not met on the grid)", "above_ceiling": "never (threshold above the ceiling)"}


def _label(ds, dim, i) -> str:
    v = ds[dim].values[i]
    v = v.item() if hasattr(v, "item") else v
    unit, factor = axis_display(ds, dim)
    return f"{dim}={fmt_value(v * factor, unit)}" if isinstance(v, float) else f"{dim}={v}"


def _facets(ds, skip):
    dims = [d for d in json.loads(ds.attrs["dims"])[:-1] if d not in skip]
    combos = list(itertools.product(*(range(ds.sizes[d]) for d in dims)))
    out = [({d: i for d, i in zip(dims, c)}, ", ".join(_label(ds, d, i) for d, i in zip(dims, c)))
           for c in combos[:MAX_PANELS]]
    return out, len(combos) - len(out)


def _grid(n, extra_right=2.6):
    """A figure of n panels (matplotlib's object API, not pyplot: safe in the service's threads)."""
    from matplotlib.figure import Figure

    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(4.2 * cols + extra_right, 3.2 * rows + 0.9), dpi=110)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()


def _finish(fig, path, title, handles, labels, extra_right=2.6):
    fig.suptitle(title, fontsize=9)
    w = fig.get_figwidth()
    fig.tight_layout(rect=(0, 0, 1 - extra_right / w, 0.95))
    fig.legend(handles, labels, loc="center left", bbox_to_anchor=(1 - extra_right / w + 0.01, 0.5), fontsize=7,
               frameon=False)
    from workers.storage import output_target

    with output_target(path) as target:  # a local file, or one object beside a remote store
        fig.savefig(target, format="png")
    return path


def plot_quality_vs_nights(ds, path, metric: str, threshold: float):
    """Quality (replicate mean ± std) vs nights per telescope, the threshold and the noise-free ceiling."""
    panels, dropped = _facets(ds, {"telescope", "nights"})
    fig, axes = _grid(len(panels))
    tels = range(ds.sizes["telescope"]) if "telescope" in ds.dims else [None]
    x = ds["nights"].values
    n_unit, _ = axis_display(ds, "nights")
    ceil = ds.get(f"{metric}_ceiling")
    for ax, (sel, title) in zip(axes, panels):
        for k, t in enumerate(tels):
            s = dict(sel, **({"telescope": t} if t is not None else {}))
            mean = ds[f"{metric}_mean"].isel(s).transpose("nights").values
            std = np.nan_to_num(ds[f"{metric}_std"].isel(s).transpose("nights").values)
            name = str(ds["telescope"].values[t]) if t is not None else "telescope (fixed)"
            if t is not None and "sefd" in ds:
                name += f" ({float(ds['sefd'].values[t]):g} Jy)"
            ax.errorbar(x, mean, yerr=std, marker="o", capsize=3, color=f"C{k}", label=name)
            if ceil is not None:
                ax.plot(x, ceil.isel(s).transpose("nights").values, ls=":", color=f"C{k}", lw=1,
                        label="noise-free ceiling" if k == 0 else None)
        ax.axhline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold:g}")
        ax.set_xscale("log" if x.min() > 0 and x.max() / x.min() >= 4 else "linear")
        ax.set_xlabel(f"nights [{n_unit}]")
        ax.set_ylabel(f"{metric.replace('_', ' ')} [1]")
        ax.set_title(title or ds.attrs.get("name", ""), fontsize=8)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    kind = _spec_observer(ds)
    sub = "SEFD only, continuous tracking" if kind != "ground" else "ground sites, real observing windows"
    title = (f"{ds.attrs.get('name')}: {metric.replace('_', ' ')} vs nights (mean ± std over replicates; {sub})"
             + (f"\n{dropped} panels not shown" if dropped else ""))
    return _finish(fig, path, title, handles, labels)


def _spec_observer(ds) -> str:
    return json.loads(ds.attrs["study"])["base"]["observer"]["kind"]


def plot_requirements(ans: dict, path):
    """Nights needed vs EIRP per telescope (one panel per other group), bounds marked as bounds."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter

    panels: dict[str, list] = {}
    for g in ans["groups"]:
        rest = ", ".join(f"{k}={v}" for k, v in g["labels"].items() if k not in ("telescope", "sefd"))
        panels.setdefault(rest, []).append(g)
    keys = list(panels)[:MAX_PANELS]
    fig, axes = _grid(len(keys))
    names: list[str] = []
    n_tel = max(len(v) for v in panels.values()) if panels else 1
    for ax, key in zip(axes, keys):
        top = 1.0
        for g in panels[key]:
            for r in g["min_nights"]:
                for p in (r["requirement"]["lo"], r["requirement"]["hi"]):
                    if p:
                        top = max(top, p["x"])
        for g in panels[key]:
            name = g["labels"].get("telescope", "")
            if "sefd" in g["labels"]:
                name += f" ({g['labels']['sefd']})"
            if name not in names:
                names.append(name)
            color = f"C{names.index(name) % 10}"
            dodge = 1.0 + 0.07 * (panels[key].index(g) - (n_tel - 1) / 2)  # so no telescope hides another
            xs, ys = [], []
            for r in g["min_nights"]:
                q = r["requirement"]
                if q["bound"] == "interpolated":
                    y = q["value"]
                elif q["bound"] == "at_most":
                    y = q["hi"]["x"]
                elif q["bound"] in ("more_than", "above_ceiling"):
                    y = q["lo"]["x"] if q["lo"] else top
                else:
                    continue
                ax.plot([r["eirp"] * dodge], [y], marker=MARKERS[q["bound"]], color=color, ls="none", ms=7,
                        mfc=color if q["bound"] == "interpolated" else "none")
                xs.append(r["eirp"] * dodge)
                ys.append(y if q["bound"] in ("interpolated", "at_most") else np.nan)
            ax.plot(xs, ys, color=color, lw=1.2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))  # nights read as numbers, not 2x10^0
        ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: f"{v:g}" if v in (2, 3, 5, 20, 30, 50) else ""))
        ax.set_xlabel(f"{ans['eirp_axis']} [{ans['eirp_unit']}]")
        ax.set_ylabel(f"nights needed [{ans['nights_unit']}]")
        ax.set_title(key or ans["study"], fontsize=8)
        ax.grid(alpha=0.3, which="both")
    handles = [Line2D([], [], color=f"C{i % 10}", lw=1.5) for i in range(len(names))]
    handles += [Line2D([], [], color="k", marker=m, ls="none", mfc="k" if b == "interpolated" else "none")
                for b, m in MARKERS.items()]
    labels = names + [_MEANING[b] for b in MARKERS]
    sub = "SEFD only, continuous tracking" if ans["observer"] != "ground" else "ground sites, real observing windows"
    title = (f"{ans['study']}: nights needed for {ans['metric'].replace('_', ' ')} >= {ans['threshold']:g} ({sub})"
             + (f"; {len(panels) - len(keys)} panels not shown" if len(panels) > len(keys) else ""))
    return _finish(fig, path, title, handles, labels)
