"""The planner's answer from a study store: how many nights, how much EIRP, and the ceiling.

``technomap study answer STORE --threshold 0.9`` prints :func:`answer` (``--format json``
gives it as is) for the study's default quality, the **full-map correlation** (every mode
1 ≤ l ≤ lmax against the catalogue truth, so longitudes a site never sees count against it);
``--quality constrained`` asks for the old one (the correlation over the modes the coverage
constrains, which a site seeing two thirds of the planet can pass), ``--metric`` for any
stored quality. Every answer names the quality it used (``quality`` in the JSON, the first
line of the text). Per *group* — each combination of the
swept axes other than EIRP, nights and the replicate (a telescope, a distance, a tilt, …):

``min_nights``
    at each EIRP of the grid, the fewest nights whose replicate-mean quality reaches the
    threshold (interpolated in log nights), with the observing time it takes;
``min_eirp``
    at each night count, the smallest EIRP (interpolated in log EIRP);
``ceiling``
    the noise-free value of the metric (:func:`mission.study.forward.noise_free_ceiling`):
    the most any EIRP, SEFD or distance can reach with that geometry, coverage and lmax,
    and, when the threshold is above it, which settings would lift it.

Every requirement carries a bracket flag (:func:`workers.study_metrics.bracket_for_quality`):
``at_most`` "≤ X (met at the lowest grid value)", ``interpolated`` "≈ X (between A: q=… and
B: q=…)", ``more_than`` "> Y (not met on the grid)", or ``above_ceiling`` when it is not met
and the threshold exceeds the noise-free ceiling (no grid extension would meet it). Values
are in the units the spec used (``"10 lyr"`` is printed as 10 lyr; :meth:`StudyAxes.display`).
"""
from __future__ import annotations

import itertools
import json

import numpy as np

from workers.study_metrics import bracket_for_quality

from .forward import forward_ceilings
from .report import _spec, axis_display, eirp_axis, fmt_value

#: axes of a requirement (nights, EIRP); every other swept axis makes a group
_REQ_AXES = ("nights", "eirp_per_person", "eirp_total")
_BOUND_TEXT = {"at_most": "met at the lowest grid value", "more_than": "not met on the grid",
               "above_ceiling": "threshold above the noise-free ceiling"}


def requirement(x, mean, std, threshold: float, ceiling: float, unit: str, factor: float = 1.0,
                n_done=None) -> dict:
    """One bracketed requirement along x (stored units; printed × ``factor`` in ``unit``).

    ``mean``/``std``: replicate mean and sample std of the metric at each x. Returns a
    JSON-ready dict: ``value`` (NaN → None), ``bound`` (module notes), ``lo``/``hi`` (the
    bracketing grid points: ``x``, ``quality``, ``std``), ``text`` and ``unfinished``: how many
    grid points along x have no replicate done (``n_done``: replicates done at each x; an
    interrupted store's bracket is its finished points', and the text says so).
    """
    x = np.asarray(x, float)
    mean, std = np.asarray(mean, float), np.asarray(std, float)
    value, bound, lo, hi = bracket_for_quality(x, mean, threshold)

    def point(i):
        if i is None:
            return None
        s = float(std[i])
        return {"x": float(x[i] * factor), "quality": float(mean[i]), "std": s if np.isfinite(s) else None}

    lo_p, hi_p = point(lo), point(hi)
    if bound == "more_than" and np.isfinite(ceiling) and threshold > ceiling:
        bound = "above_ceiling"
    if bound == "at_most":
        text = f"≤ {fmt_value(hi_p['x'], unit)} (met at the lowest grid value, q={hi_p['quality']:.3f})"
    elif bound == "interpolated":
        text = (f"≈ {fmt_value(value * factor, unit)} (interpolated between {fmt_value(lo_p['x'], unit)}: "
                f"q={lo_p['quality']:.3f} and {fmt_value(hi_p['x'], unit)}: q={hi_p['quality']:.3f})")
    elif bound == "more_than":
        text = f"> {fmt_value(lo_p['x'], unit)} (not met on the grid; q={lo_p['quality']:.3f} there)"
    elif bound == "above_ceiling":
        text = (f"never (threshold {threshold:g} > noise-free ceiling {ceiling:.3f}; q={lo_p['quality']:.3f} "
                f"at {fmt_value(lo_p['x'], unit)})")
    else:
        # every point NaN: not run yet, or its metric is undefined (e.g. the geometry constrains no mode l >= 1)
        text = "unknown (no grid point has a defined quality: not yet run, or no constrained mode l >= 1)"
    unrun = int(np.sum(np.asarray(n_done) == 0)) if n_done is not None else 0
    if unrun and bound != "unknown":  # an interrupted store: the bracket is the finished points'
        text += f" [{unrun} of {mean.size} grid points not run yet]"
    return {"value": float(value * factor) if np.isfinite(value) else None, "unit": unit, "bound": bound,
            "lo": lo_p, "hi": hi_p, "text": text, "unfinished": unrun}


#: swept settings that change the noise-free ceiling (besides nights)
CEILING_AXES = ("tilt", "lmax", "emission")


#: what each quality is, in the answer's words (its key in the JSON: ``quality``)
QUALITY_TEXT = {
    "full_map_correlation": ("full", "full-map correlation: every mode 1 <= l <= lmax against the catalogue truth, "
                                     "so longitudes never seen count against it"),
    "map_correlation": ("constrained", "constrained-mode correlation: only the modes this coverage constrains, so "
                                       "longitudes never seen are left out (a partial map can pass)"),
    "peaks_recovered": ("peaks", "fraction of the top-N true population centres recovered"),
}


def quality_of(metric: str) -> dict:
    """``{"metric", "name", "description"}`` of a quality metric (:data:`QUALITY_TEXT`)."""
    name, text = QUALITY_TEXT.get(metric, (metric, metric))
    return {"metric": metric, "name": name, "description": text}


def lift_advice(threshold: float, ceiling: float, diag: list[dict], lmax: int,
                metric: str = "full_map_correlation") -> list[str]:
    """What sets a ceiling below ``threshold`` (empty when the ceiling is above it).

    The ceiling is the noise-free fit's own error: the catalogue's structure above lmax
    aliases into the fitted modes, more so at larger sub-observer latitudes. It depends on
    lmax, the tilt and the emission model (and, for ground sites, on the phase coverage of
    the windows), never on the EIRP, SEFD or distance. :func:`answer` adds the swept
    settings that do lift it on the study's own grid.
    """
    if not np.isfinite(ceiling) or threshold <= ceiling:
        return []
    lost = max((d.get("unconstrained_power", 0.0) or 0.0) for d in diag) if diag else 0.0
    own = ("is the noise-free fit's own error" if metric != "full_map_correlation" or lost <= 0.05
           else "also carries the noise-free fit's own error")
    out = [f"lmax, tilt: the ceiling {ceiling:.3f} {own} at lmax {lmax} (structure above "
           "lmax aliases into the fitted modes, more at larger sub-observer latitudes); it does not depend on EIRP, "
           "SEFD or distance. Sweep axes.lmax (and axes.tilt) to find a setting that lifts it; for the Earth twin at "
           "tilt 20 deg, lmax 6/8/12/16 give 0.988/0.994/0.987/0.980 (README, 'trade study in five minutes')"]
    if any(d.get("mirror") for d in diag):
        out.append("tilt: the observer is in the planet's equatorial plane; the north-south mirror leaves the odd "
                   "l+m modes unconstrained, and the correlation covers only the others")
    elif lost > 0.05 and metric == "full_map_correlation":
        out.append(f"coverage: {100 * lost:.0f}% of the truth's power (1 <= l <= {lmax}) is in modes this phase "
                   "coverage leaves unconstrained, and this quality counts them; sites spread in longitude (a network), "
                   "or windows at other rotation phases, constrain them — more nights at one site of a planet turning "
                   "once a sidereal day add SNR but no new longitudes")
    elif lost > 0.05:
        out.append(f"nights: {100 * lost:.0f}% of the truth's power (1 <= l <= {lmax}) is in modes this phase coverage "
                   "leaves unconstrained (left out of the correlation); more nights or longer windows constrain them")
    return out


def _lifted_on_grid(groups: list[dict], threshold: float) -> None:
    """Add to each group below the threshold the swept settings (tilt, lmax, emission) whose ceiling reaches it."""
    for g in groups:
        if g["ceiling"] is None or g["ceiling"] >= threshold:
            continue
        same = {k: v for k, v in g["labels"].items() if k not in CEILING_AXES}
        better = [h for h in groups if h["ceiling"] is not None and h["ceiling"] >= threshold
                  and {k: v for k, v in h["labels"].items() if k not in CEILING_AXES} == same]
        if better:
            g["lift"].insert(0, "on this grid: " + "; ".join(
                ", ".join(f"{k}={h['labels'][k]}" for k in CEILING_AXES if k in h["labels"]
                          and h["labels"][k] != g["labels"][k]) + f" (ceiling {h['ceiling']:.3f})" for h in better))


def _group_label(ds, dims, sel) -> dict:
    out = {}
    for d in dims:
        v = ds[d].values[sel[d]]
        v = v.item() if hasattr(v, "item") else v
        unit, factor = axis_display(ds, d)
        out[d] = fmt_value(v * factor, unit) if isinstance(v, float) else str(v)
        if d == "telescope" and "sefd" in ds:
            out["sefd"] = fmt_value(float(ds["sefd"].values[sel[d]]), "Jy")
    return out


def _ceiling_is_bound(mean, std, ceil) -> bool:
    """False when a noisy point beats its own noise-free value beyond 3 replicate σ + 0.01.

    Noise should only lower the quality; when it does not (the regularized inversion of poor
    phase coverage overfits at high SNR, issue 14), the noise-free value bounds nothing and
    the answer says so instead of claiming "no EIRP reaches it".
    """
    if ceil is None:
        return True
    excess = (mean - ceil - 3 * std.fillna(0.0)).values
    return not bool(np.nanmax(excess, initial=-np.inf) > 0.01)


def _along(mean, std, ceil, sel: dict, dim: str):
    """(mean, std) along ``dim`` at ``sel``, and the highest ceiling there (NaN without one)."""
    m, sd = mean.isel(sel).transpose(dim).values, std.isel(sel).transpose(dim).values
    c = ceil.isel(sel).values if ceil is not None else np.array([np.nan])
    return m, sd, float(np.nanmax(c)) if np.isfinite(c).any() else float("nan")


def answer(ds, metric: str = "full_map_correlation", threshold: float = 0.9, store: str | None = None) -> dict:
    """The requirements table (module notes) of a loaded study dataset, JSON-ready.

    ``metric``: the quality (default the full-map correlation, module notes); the answer's
    ``quality`` says which it is. ``store`` (the study store path) adds each forward
    product's ceiling diagnosis.
    """
    if f"{metric}_mean" not in ds:
        old = " (a store written before issue 28 has no full-map quality: use --quality constrained)" \
            if metric == "full_map_correlation" else ""
        raise ValueError(f"metric: {metric!r} is not in the store; one of "
                         f"{sorted(k[:-5] for k in ds.data_vars if k.endswith('_mean'))}{old}")
    dims = json.loads(ds.attrs["dims"])[:-1]
    e_dim = eirp_axis(ds)
    n_dim = "nights" if "nights" in dims else None
    groups = [d for d in dims if d not in _REQ_AXES]
    spec = _spec(ds)
    lmax = spec.base.inversion.lmax
    diag_by_key = forward_ceilings(store) if store else {}
    keys = json.loads(ds.attrs["forward_keys"])
    mean, std = ds[f"{metric}_mean"], ds[f"{metric}_std"]
    ceil = ds[f"{metric}_ceiling"] if f"{metric}_ceiling" in ds else None
    hours = ds["observing_time"] if "observing_time" in ds else None
    n_unit, _ = axis_display(ds, "nights") if n_dim else ("", 1.0)
    e_unit, e_fac = axis_display(ds, e_dim) if e_dim else ("W", 1.0)
    out = {"study": ds.attrs.get("name"), "metric": metric, "quality": quality_of(metric), "threshold": threshold,
           "lmax": lmax,
           "observer": spec.base.observer.kind,
           "nights_unit": n_unit, "eirp_axis": e_dim, "eirp_unit": e_unit,
           "replicates": int(ds.sizes["replicate"]), "campaigns_done": int(ds["done"].values.sum()),
           "campaigns": int(ds["done"].size),
           "nights_values": [float(v) for v in ds["nights"].values] if n_dim else [], "groups": []}
    for combo in itertools.product(*(range(ds.sizes[d]) for d in groups)):
        sel = dict(zip(groups, combo))
        g_mean, g_std = mean.isel(sel), std.isel(sel)
        g_ceil = ceil.isel(sel) if ceil is not None else None
        c_val = float(np.nanmax(g_ceil.values)) if g_ceil is not None and np.isfinite(g_ceil.values).any() \
            else float("nan")
        fid = np.unique(ds["forward_id"].isel(sel).values)
        diag = [diag_by_key.get(keys[i], {}) for i in fid if i >= 0]
        bound = _ceiling_is_bound(g_mean, g_std, g_ceil)
        entry = {"labels": _group_label(ds, groups, sel), "ceiling": c_val if np.isfinite(c_val) else None,
                 "lift": lift_advice(threshold, c_val, diag, lmax, metric) if bound else [], "min_nights": [],
                 "min_eirp": [], "ceiling_is_bound": bound}
        if not bound:
            g_ceil = None  # a value noise beats is no ceiling: requirements fall back to "not met on the grid"
        if n_dim:
            x_n = ds[n_dim].values.astype(float)
            for j in (range(ds.sizes[e_dim]) if e_dim else [None]):
                s = {e_dim: j} if e_dim else {}
                m, sd, c = _along(g_mean, g_std, g_ceil, s, n_dim)
                req = requirement(x_n, m, sd, threshold, c, n_unit,
                                  n_done=ds["n_done"].isel(sel).isel(s).transpose(n_dim).values)
                row = {"requirement": req}
                if e_dim:
                    row["eirp"] = float(ds[e_dim].values[j] * e_fac)
                if hours is not None and req["value"] is not None:
                    h = hours.isel(sel).isel(s).transpose(n_dim).values if e_dim else hours.isel(sel).values
                    row["observing_hours"] = float(np.interp(np.log(req["value"]), np.log(x_n), h))
                entry["min_nights"].append(row)
        if e_dim:
            x_e = ds[e_dim].values.astype(float)
            for k in (range(ds.sizes[n_dim]) if n_dim else [None]):
                s = {n_dim: k} if n_dim else {}
                m, sd, c = _along(g_mean, g_std, g_ceil, s, e_dim)
                row = {"requirement": requirement(x_e, m, sd, threshold, c, e_unit, e_fac,
                                                  n_done=ds["n_done"].isel(sel).isel(s).transpose(e_dim).values)}
                if n_dim:
                    row["nights"] = int(ds[n_dim].values[k])
                    if hours is not None:
                        row["observing_hours"] = float(hours.isel(sel).isel({n_dim: k}).values.ravel()[0])
                    row["ceiling"] = c if np.isfinite(c) else None
                entry["min_eirp"].append(row)
        out["groups"].append(entry)
    _lifted_on_grid(out["groups"], threshold)
    out["reaching"] = [reaching(g) for g in out["groups"]]
    return out


def reaching(group: dict) -> dict:
    """Whether a group (a telescope, a network, ...) reaches the threshold on the grid, and how
    cheaply: the fewest nights of any EIRP that meet it (``min_nights``), at the lowest such
    EIRP. JSON-ready: ``labels``, ``reached``, ``nights`` (value, bound, text), ``eirp``, ``quality``
    (the grid point's replicate mean), ``ceiling``."""
    best = None
    for row in group["min_nights"]:
        req = row["requirement"]
        if req["bound"] not in ("at_most", "interpolated"):
            continue
        key = (req["value"], row.get("eirp", 0.0))
        if best is None or key < best[0]:
            best = (key, row)
    out = {"labels": group["labels"], "reached": best is not None, "ceiling": group["ceiling"]}
    if best is not None:
        row = best[1]
        out.update(nights=row["requirement"]["value"], nights_bound=row["requirement"]["bound"],
                   eirp=row.get("eirp"), quality=row["requirement"]["hi"]["quality"])
    return out


def answer_lines(ans: dict) -> list[str]:
    """The answer as text: one block per group, a unit on every column."""
    n_unit, e_unit = ans["nights_unit"], ans["eirp_unit"]
    lines = [f"{ans['study']}: what reaches {ans['metric']} >= {ans['threshold']:g} "
             f"(mean of {ans['replicates']} replicate(s); lmax {ans['lmax']}; observer {ans['observer']})"]
    q = ans.get("quality") or quality_of(ans["metric"])
    lines.append(f"  quality '{q['name']}' = {q['description']}")
    if ans["observer"] != "ground":
        lines.append("  (SEFD only, continuous tracking: a 'night' is one block of continuous observation, "
                     "no site or elevation limit)")
    for g in ans["groups"]:
        head = ", ".join(f"{k}={v}" for k, v in g["labels"].items()) or "all points"
        c = g["ceiling"]
        lines.append(f"{head}: ceiling {ans['metric']} = {c:.3f} (noise-free)" if c is not None else f"{head}:")
        if not g["ceiling_is_bound"]:
            lines.append("  WARNING: noisy points beat this noise-free value beyond their scatter: the inversion is not "
                         "monotone in SNR here (poor phase coverage), so the ceiling is not a bound")
        if g["lift"]:
            lines.append(f"  threshold {ans['threshold']:g} is ABOVE the ceiling: no EIRP, SEFD or distance reaches "
                         "it. What would lift the ceiling:")
            lines += [f"    - {t}" for t in g["lift"]]
        if g["min_nights"]:
            lines.append(f"  {'EIRP [' + e_unit + ']':>16}  minimum nights [{n_unit}]" if ans["eirp_axis"]
                         else f"  minimum nights [{n_unit}]")
            for r in g["min_nights"]:
                hrs = f"  = {r['observing_hours']:.1f} h on target" if "observing_hours" in r else ""
                lead = f"{fmt_value(r['eirp']):>16}  " if "eirp" in r else ""
                lines.append(f"  {lead}{r['requirement']['text']}{hrs}")
        if g["min_eirp"]:
            lines.append(f"  {'nights [' + n_unit + ']':>16}  {'time [h]':>9}  minimum EIRP [{e_unit}]")
            for r in g["min_eirp"]:
                lead = f"{r['nights']:>16d}  " if "nights" in r else " " * 18
                hrs = f"{r['observing_hours']:9.1f}  " if "observing_hours" in r else " " * 11
                lines.append(f"  {lead}{hrs}{r['requirement']['text']}")
    if len(ans.get("reaching", [])) > 1:
        lines.append(f"which reaches {ans['metric']} >= {ans['threshold']:g} (fewest nights, then lowest EIRP):")
        for r in ans["reaching"]:
            head = ", ".join(f"{k}={v}" for k, v in r["labels"].items() if k != "sefd") or "all points"
            if r["reached"]:
                sign = "≤ " if r["nights_bound"] == "at_most" else "≈ "
                at = f" at {fmt_value(r['eirp'], e_unit)}" if r.get("eirp") is not None else ""
                lines.append(f"  yes  {head}: {sign}{fmt_value(r['nights'], n_unit)}{at} (q={r['quality']:.3f})")
            else:
                c = f" (noise-free ceiling {r['ceiling']:.3f})" if r["ceiling"] is not None else ""
                lines.append(f"  no   {head}: not on this grid{c}")
    return lines
