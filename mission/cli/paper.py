"""``technomap paper``: regenerate every figure of the paper and a report of its numbers."""
from __future__ import annotations

import os
import time

import click

from .output import emit, format_option
from .params import friendly_errors
from .progress import Progress

#: phases of `technomap paper` (``run_paper``'s ``on_phase``), in order
PAPER_PHASES = ("simulate", "invert", "numbers", "figures", "report")


@click.command(short_help="Regenerate the paper's figures and a report of its numbers.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Output directory for the figures, report.md and report.json (created if missing).")
@click.option("--quick", is_flag=True,
              help="Reduced run for tests: 240 x 120 pixels, lmax 8 (the quoted numbers are unchanged).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0), help="Noise seed (>= 0).")
@format_option
@friendly_errors
def paper(out_dir, quick, seed, fmt):
    """Reproduce the paper end to end: Figs. 1-7, two figures beyond it (8a, 8b) and a report.

    The report (DIR/report.md, with the same numbers in DIR/report.json) sets every number
    the paper quotes beside technomap's value, flags and explains the disagreements, and
    gives the reconstructions' correlations with the catalogue truth.
    """
    from mission.paper import PaperConfig, run_paper

    config = PaperConfig.quick_run(seed=seed) if quick else PaperConfig(seed=seed)
    t = time.perf_counter()
    with Progress(PAPER_PHASES) as progress:
        report = run_paper(out_dir, config, log=lambda line: click.echo(line, err=True), on_phase=progress.phase)
    seconds = time.perf_counter() - t
    emit(fmt, {"out": out_dir, "report": os.path.join(out_dir, "report.md"),
               "report_json": os.path.join(out_dir, "report.json"), "figures": report["figures"], "seconds": seconds,
               "flagged": [q["key"] for q in report["quotes"] if q.get("status") == "differs"]},
         [f"wrote {os.path.join(out_dir, 'report.md')}", f"done in {seconds:.1f} s"])
