"""Reproduce the paper end to end: its numbers, its figures and a report (``technomap paper``).

The pipeline has three layers, kept apart, one module per job:

* **Pure computation** — :mod:`~mission.paper.numbers`: :func:`quoted_numbers` recomputes
  every number the paper quotes (Secs. 1, 2, 4, Eq. 17 and the Fig. 3–4 captions) from the
  code's geometry, grids, beam and link budget, one row of a table per quote, and sets it
  beside the paper's value with a verdict and an explanation (the :class:`Quote` record and
  its verdict rule: :mod:`~mission.paper.quote`);
  :mod:`~mission.paper.simulate`: :func:`compute_products` synthesizes the spectrograms, adds
  the brightest-pixel noise and runs the inversions; :mod:`~mission.paper.scores`:
  :func:`accuracy_rows` and :func:`simulation_facts` score and describe them. None of these
  touch the disk. What to simulate is a :class:`PaperConfig` (:mod:`~mission.paper.config`).
* **Rendering** — :mod:`~mission.paper.markdown`: :func:`render_markdown` turns the report
  dictionary into Markdown (pure).
* **Writing** — :mod:`~mission.paper.figures`: :func:`write_figures` draws the figures with
  :mod:`workers.plots`; :mod:`~mission.paper.report`: :func:`run_paper` runs everything and
  writes ``report.md`` and ``report.json`` atomically.

The quoted numbers are always evaluated for the paper's configuration (Earth, sidereal
day, 1200 × 600 pixels over ±2e-6, γ = 2.9°), whatever grid the figures use; ``--quick``
only shrinks the simulations (240 × 120 pixels, lmax 8) so tests run in seconds.
"""
from .config import PaperConfig
from .figures import FIGURES, write_figures
from .markdown import render_markdown
from .numbers import quoted_numbers
from .quote import Quote
from .report import run_paper
from .scores import accuracy_rows, mode_masks, simulation_facts
from .simulate import Products, compute_products

__all__ = ["PaperConfig", "Quote", "Products", "quoted_numbers", "compute_products",
           "accuracy_rows", "mode_masks", "simulation_facts", "render_markdown", "write_figures", "run_paper",
           "FIGURES"]
