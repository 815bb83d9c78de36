"""Run the paper end to end (I/O): :func:`run_paper` simulates, scores, draws and writes the report.

Steps: :func:`~mission.paper.simulate.compute_products` (spectrograms, noise, inversions),
:func:`~mission.paper.scores.simulation_facts` and :func:`~mission.paper.scores.accuracy_rows`,
:func:`~mission.paper.numbers.quoted_numbers` (always for the paper's configuration),
:func:`~mission.paper.figures.write_figures` (Figs. 1–8b), then ``report.json`` and
``report.md`` (:func:`~mission.paper.markdown.render_markdown`), each written atomically.
"""
from __future__ import annotations

import json
import math
import os
import time
import uuid
from dataclasses import asdict

import numpy as np

from .config import PaperConfig
from .figures import write_figures
from .markdown import render_markdown
from .numbers import quoted_numbers
from .scores import accuracy_rows, simulation_facts
from .simulate import compute_products

__all__ = ["run_paper"]


def _atomic_write(path, text):
    tmp = f"{path}.tmp-{uuid.uuid4().hex[:8]}"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.generic,)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def run_paper(out_dir, config: PaperConfig | None = None, *, log=None, on_phase=None) -> dict:
    """Regenerate every figure and write ``report.md`` and ``report.json`` into ``out_dir``.

    Parameters
    ----------
    out_dir : str or path-like
        Directory (created if missing; must not be a file).
    config : PaperConfig, optional
        Default: the paper's configuration.
    log : callable, optional
        Called with one progress line per step and per figure.
    on_phase : callable, optional
        Called with "simulate", "invert", "numbers", "figures" and "report" as each starts.

    Returns
    -------
    dict
        The report (what report.json holds).
    """
    from workers.products import software_version

    config = config or PaperConfig()
    out_dir = os.fspath(out_dir)
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ValueError(f"out: {out_dir!r} exists and is not a directory; give a directory path")
    os.makedirs(out_dir, exist_ok=True)
    say = log or (lambda s: None)
    phase = on_phase or (lambda name: None)
    t0 = time.perf_counter()
    phase("simulate")
    products = compute_products(config, on_phase=phase)
    say(f"simulated and inverted in {time.perf_counter() - t0:.1f} s "
        f"({products.times.n} x {products.freqs.n} pixels, lmax {config.lmax})")
    t = time.perf_counter()
    phase("numbers")
    sim = simulation_facts(products, config)
    quotes = quoted_numbers(beam_width_deg=config.beam_width_deg, tilt_deg=config.tilt_deg,
                            observed_max_offset=sim["observed_max_offset"])
    acc = accuracy_rows(products, config)
    t_numbers = time.perf_counter() - t
    t = time.perf_counter()
    phase("figures")
    figures = write_figures(out_dir, products, config, acc, log=say)
    t_fig = time.perf_counter() - t
    say(f"wrote {len(figures)} figures in {t_fig:.1f} s")
    timings = dict(products.timings)
    timings["numbers_and_scores"] = t_numbers
    timings["figures"] = t_fig
    report = {
        "config": asdict(config),
        "catalogue": dict(products.tx.provenance, n_sources=len(products.tx)),
        "quotes": [dict(asdict(q), ratio=q.ratio) for q in quotes],
        "simulation": sim,
        "accuracy": acc,
        "figures": figures,
        "run": {"software_version": software_version(), "timings_s": timings,
                "total_s": time.perf_counter() - t0},
    }
    report = _jsonable(report)
    phase("report")
    _atomic_write(os.path.join(out_dir, "report.json"), json.dumps(report, indent=2, ensure_ascii=False) + "\n")
    _atomic_write(os.path.join(out_dir, "report.md"), render_markdown(report))
    flagged = [q.key for q in quotes if q.status == "differs"]
    say(f"wrote {os.path.join(out_dir, 'report.md')} and report.json: {len(quotes)} quoted numbers, "
        f"{len(flagged)} flagged ({', '.join(flagged)})")
    return report
