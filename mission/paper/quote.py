"""One quoted number of the paper beside technomap's value: the :class:`Quote` record and its verdict.

The table of the paper's quotes (Secs. 1, 2, 4, Eq. 17 and the Fig. 3–4 captions) is
:mod:`mission.paper.numbers`; this module says what one row holds and how it is judged.

Verdicts
--------
``agrees``   the code's value rounds to the paper's at the precision the paper prints
             (half a unit of its last digit, one unit for values given as "about"/"~");
``differs``  it does not: the row is flagged (⚠) and its note says why;
``info``     a derived figure the paper states without a number to compare.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Quote", "make_quote"]


@dataclass(frozen=True)
class Quote:
    """One number the paper quotes, recomputed by technomap.

    Attributes
    ----------
    key : str
        Stable identifier (report.json, tests).
    quantity : str
        What it is.
    where : str
        Where the paper quotes it.
    paper_text : str
        The value as printed.
    paper : float or None
        The printed value in ``unit`` (None: nothing numeric to compare).
    computed : float
        technomap's value in ``unit``.
    unit : str
    status : str
        ``"agrees"``, ``"differs"`` or ``"info"`` (module notes).
    method : str
        How technomap computed it (which code path).
    note : str
        Explanation; for ``differs`` rows, why.
    tolerance : float
        Relative tolerance of the verdict (the paper's printed precision).
    abs_tolerance : float or None
        Absolute tolerance used instead, when set (e.g. "60° + O(γ)").
    """

    key: str
    quantity: str
    where: str
    paper_text: str
    paper: float | None
    computed: float
    unit: str
    status: str
    method: str
    note: str = ""
    tolerance: float = float("nan")
    abs_tolerance: float | None = None

    @property
    def ratio(self) -> float:
        """paper / computed (NaN without a paper value)."""
        if self.paper is None or self.computed == 0:
            return float("nan")
        return float(self.paper) / float(self.computed)


def make_quote(key, quantity, where, paper_text, paper, computed, unit, tol, method, note="", *,
               abs_tol=None, status=None) -> Quote:
    """Build a :class:`Quote`; the verdict compares computed with paper within ``tol`` (relative)."""
    computed = float(computed)
    if status is None:
        if paper is None:
            status = "info"
        elif abs_tol is not None:
            status = "agrees" if abs(computed - paper) <= abs_tol else "differs"
        else:
            status = "agrees" if abs(computed / paper - 1.0) <= tol * (1 + 1e-9) else "differs"
    return Quote(key, quantity, where, paper_text, None if paper is None else float(paper), computed,
                 unit, status, method, note, float(tol), None if abs_tol is None else float(abs_tol))
