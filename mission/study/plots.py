"""The study report's figures: quality vs nights (threshold and ceiling), and the requirements plot.

Both are drawn from a loaded study dataset or its :func:`mission.study.answer.answer`,
never from a run; legends sit outside the axes, so no curve hides under them. Bounds are
drawn as bounds: a requirement met at the lowest grid value is a downward triangle (the
true value is at most there), one not met on the grid an upward triangle at the grid's
edge (at least there), one above the noise-free ceiling a cross at the top. Telescopes are
dodged sideways by a marker width on the page so that equal requirements do not hide one
another. Log axes are ticked at the grid's own values (nights 1, 3, 9). A store whose run was
interrupted is drawn from its finished points only, and the title says how many those are.
"""
from __future__ import annotations

import itertools
import json
import math

import numpy as np

from .answer import axis_display
from .report import point_label

#: most panels a figure draws (further facet values are left out, and said so)
MAX_PANELS = 16
#: most labelled ticks on a grid-valued axis (the others are ticked, unlabelled)
MAX_TICK_LABELS = 6
#: marker of each bracket flag of a requirement
MARKERS = {"interpolated": "o", "at_most": "v", "more_than": "^", "above_ceiling": "x"}
_MEANING = {"interpolated": "interpolated between grid points", "at_most": "≤ (met at the lowest grid value)",
            "more_than": "> (not met on the grid)", "above_ceiling": "never (threshold above the ceiling)"}


def _facets(ds, skip):
    dims = [d for d in json.loads(ds.attrs["dims"])[:-1] if d not in skip]
    combos = list(itertools.product(*(range(ds.sizes[d]) for d in dims)))
    out = [({d: i for d, i in zip(dims, c)}, ", ".join(point_label(ds, d, i) for d, i in zip(dims, c)))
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


def _grid_ticks(ax, which: str, values, log: bool) -> None:
    """Ticks at the grid's own values on axis ``which`` ("x"/"y"), labelled as plain numbers
    (nights 1, 3, 9 read 1, 3, 9, not 10^0 and 10^1), and limits a little beyond them, so the
    axis is set even when no point of the panel has run yet."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    v = np.unique(np.asarray(values, float))
    v = v[np.isfinite(v) & (v > 0)] if log else v[np.isfinite(v)]
    if not v.size:
        return
    lo, hi = v.min(), v.max()
    pad = 0.08 * (hi - lo) or 0.5
    getattr(ax, f"set_{which}scale")("log" if log else "linear")
    getattr(ax, f"set_{which}lim")(*((lo / 1.3, hi * 1.3) if log else (lo - pad, hi + pad)))
    axis = getattr(ax, f"{which}axis")
    axis.set_major_locator(FixedLocator(v))
    step = math.ceil(v.size / MAX_TICK_LABELS)  # a long grid: every value ticked, every step-th labelled
    shown = set(v[::step].tolist()) | {float(v[-1])} if step > 1 else set(v.tolist())
    if step > 1 and v.size >= 2 and (v.size - 1) % step:
        shown.discard(float(v[(v.size - 1) // step * step]))  # not right beside the last one
    axis.set_major_formatter(FuncFormatter(lambda t, _: _tick_text(t) if float(t) in shown else ""))
    axis.set_minor_locator(NullLocator())


def _tick_text(t: float) -> str:
    """A grid value as a tick label: 3, 46.4, 1000, 2×10⁴ (short, no mathtext)."""
    from workers.plots.spectrogram import sci_label

    if float(t).is_integer() and abs(t) < 1e4:
        return str(int(t))
    return f"{t:.3g}" if 1e-2 <= abs(t) < 1e4 else sci_label(float(f"{t:.2g}"))


def _partial_note(done: int, total: int) -> str:
    return (f"\npartial: {done}/{total} campaigns done; points not yet run are not drawn" if done < total else "")


def plot_quality_vs_nights(ds, path, metric: str, threshold: float):
    """Quality (replicate mean ± std) vs nights per telescope, the threshold and the noise-free ceiling.

    Only finished points are drawn (an interrupted store: the others are NaN, and a panel with
    none says so)."""
    panels, dropped = _facets(ds, {"telescope", "nights"})
    fig, axes = _grid(len(panels))
    tels = range(ds.sizes["telescope"]) if "telescope" in ds.dims else [None]
    x = ds["nights"].values
    n_unit, _ = axis_display(ds, "nights")
    ceil = ds.get(f"{metric}_ceiling")
    for ax, (sel, title) in zip(axes, panels):
        drawn = False
        for k, t in enumerate(tels):
            s = dict(sel, **({"telescope": t} if t is not None else {}))
            mean = ds[f"{metric}_mean"].isel(s).transpose("nights").values
            std = np.nan_to_num(ds[f"{metric}_std"].isel(s).transpose("nights").values)
            drawn |= bool(np.isfinite(mean).any())
            name = str(ds["telescope"].values[t]) if t is not None else "telescope (fixed)"
            if t is not None and "sefd" in ds:
                name += f" ({float(ds['sefd'].values[t]):g} Jy)"
            ax.errorbar(x, mean, yerr=std, marker="o", capsize=3, color=f"C{k}", label=name)
            if ceil is not None:
                ax.plot(x, ceil.isel(s).transpose("nights").values, ls=":", color=f"C{k}", lw=1,
                        label="noise-free ceiling" if k == 0 else None)
        ax.axhline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold:g}")
        _grid_ticks(ax, "x", x, log=bool(x.min() > 0 and x.max() / x.min() >= 4))
        if not drawn:
            ax.text(0.5, 0.5, "no point finished yet", transform=ax.transAxes, ha="center", va="center",
                    fontsize=8, color="0.4")
        ax.set_xlabel(f"nights [{n_unit}]")
        ax.set_ylabel(f"{metric.replace('_', ' ')} [1]")
        ax.set_title(title or ds.attrs.get("name", ""), fontsize=8)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    kind = _spec_observer(ds)
    sub = "SEFD only, continuous tracking" if kind != "ground" else "ground sites, real observing windows"
    title = (f"{ds.attrs.get('name')}: {metric.replace('_', ' ')} vs nights (mean ± std over replicates; {sub})"
             + (f"\n{dropped} panels not shown" if dropped else "")
             + _partial_note(int(ds["done"].values.sum()), int(ds["done"].size)))
    return _finish(fig, path, title, handles, labels)


def _spec_observer(ds) -> str:
    return json.loads(ds.attrs["study"])["base"]["observer"]["kind"]


#: marker size [points] of a requirement, and the gap between telescopes' markers at one EIRP
MARKER_SIZE, DODGE_GAP = 7.0, 2.0


def plot_requirements(ans: dict, path):
    """Nights needed vs EIRP per telescope (one panel per other group), bounds marked as bounds.

    Telescopes at one EIRP are dodged sideways by a fixed distance on the page (a marker width
    plus a gap, whatever the axis' span), so equal requirements never hide one another."""
    from matplotlib.lines import Line2D
    from matplotlib.transforms import ScaledTranslation

    panels: dict[str, list] = {}
    for g in ans["groups"]:
        rest = ", ".join(f"{k}={v}" for k, v in g["labels"].items() if k not in ("telescope", "sefd"))
        panels.setdefault(rest, []).append(g)
    keys = list(panels)[:MAX_PANELS]
    fig, axes = _grid(len(keys))
    names: list[str] = []
    n_tel = max(len(v) for v in panels.values()) if panels else 1
    nights = ans.get("nights_values") or []
    for ax, key in zip(axes, keys):
        top = max(nights or [1.0])
        for g in panels[key]:
            for r in g["min_nights"]:
                for p in (r["requirement"]["lo"], r["requirement"]["hi"]):
                    if p:
                        top = max(top, p["x"])
        drawn = False
        for g in panels[key]:
            name = g["labels"].get("telescope", "")
            if "sefd" in g["labels"]:
                name += f" ({g['labels']['sefd']})"
            if name not in names:
                names.append(name)
            color = f"C{names.index(name) % 10}"
            shift = (MARKER_SIZE + DODGE_GAP) * (panels[key].index(g) - (n_tel - 1) / 2) / 72.0  # inches
            dodged = ax.transData + ScaledTranslation(shift, 0, fig.dpi_scale_trans)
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
                    continue  # unknown: nothing finished along this line yet
                drawn = True
                ax.plot([r["eirp"]], [y], marker=MARKERS[q["bound"]], color=color, ls="none", ms=MARKER_SIZE,
                        mfc=color if q["bound"] == "interpolated" else "none", transform=dodged)
                xs.append(r["eirp"])
                ys.append(y if q["bound"] in ("interpolated", "at_most") else np.nan)
            ax.plot(xs, ys, color=color, lw=1.2, transform=dodged)
        _grid_ticks(ax, "y", nights or [1.0, top], log=True)  # nights read as the grid's numbers
        eirps = [r["eirp"] for g in panels[key] for r in g["min_nights"]]
        _grid_ticks(ax, "x", eirps, log=True)
        if not drawn:
            ax.text(0.5, 0.5, "no point finished yet", transform=ax.transAxes, ha="center", va="center",
                    fontsize=8, color="0.4")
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
             + (f"; {len(panels) - len(keys)} panels not shown" if len(panels) > len(keys) else "")
             + _partial_note(ans.get("campaigns_done", 0), ans.get("campaigns", 0)))
    return _finish(fig, path, title, handles, labels)
