"""ON–OFF cadences inside observing windows (``observation.cadence``, issue 28).

A cadence such as Breakthrough Listen's ``ABACAD`` alternates the target (``A``, ON) with
OFF positions (every other letter). Inside each observing window [a, b) (seconds since
``observation.start``) the scans are laid from the window start:

    scan k: [a + k (dwell + slew), a + k (dwell + slew) + dwell),   letter pattern[k mod len]

and a scan that would end after b is not taken (no partial scans: the edge of the window is
truncated to whole scans). So a window holds ``n_scans = floor((b − a + slew) / (dwell + slew))``
scans and ``n_scans − 1`` slews, ``n_on`` of the scans are ON, and

    on-source fraction = Σ n_on · dwell / Σ (n_scans · dwell + (n_scans − 1) · slew)

over the windows: the share of the time the cadence runs that is spent on the target. The
window time after the last whole scan (less than dwell + slew per window) is reported
separately as ``unused_s``. Only ON scans give target data: each is one block of the
campaign; OFF scans hold no target emission (radiometer noise only, written by
``technomap export --cadence-set``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Scan:
    """One scan of a cadence. Times in seconds since ``observation.start`` (UTC)."""

    window: int  # index of the observing window holding it
    index: int  # scan number within its window (0 = the window's first scan)
    letter: str  # 'A' = the target (ON); any other letter an OFF position
    start_s: float
    end_s: float
    block: int | None = None  # the campaign block of an ON scan

    @property
    def on(self) -> bool:
        return self.letter == "A"


@dataclass
class CadencePlan:
    """What a cadence does to a campaign: the scans, the on-source time and the coverage cost."""

    pattern: str
    dwell_s: float
    slew_s: float
    off_offset_arcmin: float
    scans: list = field(default_factory=list)
    window_s: float = 0.0  # total observing-window time
    scheduled_s: float = 0.0  # Σ over windows of n_scans·dwell + (n_scans − 1)·slew
    on_s: float = 0.0  # Σ n_on·dwell
    sampled_on_s: float = 0.0  # ON time held by whole time bins (the blocks' samples × time_step)
    coverage_with: float = 0.0  # fraction of 5-degree rotation-phase bins the ON samples reach
    coverage_without: float = 0.0  # the same for the whole windows without the cadence
    stack_bins: int = 0  # phase bins of the stack (rotation period / time_step, mission.campaign.stacking)
    stack_coverage_with: float = 0.0  # fraction of those bins the ON samples reach
    stack_coverage_without: float = 0.0  # the same for the whole windows

    @property
    def on_source_fraction(self) -> float:
        """n_on·dwell / (n_scans·dwell + n_slews·slew), summed over the windows [1]."""
        return self.on_s / self.scheduled_s if self.scheduled_s else 0.0

    @property
    def unused_s(self) -> float:
        """Window time after each window's last whole scan [s]."""
        return self.window_s - self.scheduled_s

    @property
    def coverage_cost(self) -> float:
        """Rotation-phase bins lost to the OFF scans and slews, as a fraction of all bins [1]."""
        return self.coverage_without - self.coverage_with

    def sets(self) -> list[list[Scan]]:
        """Complete repetitions of the pattern, in time order (a window's partial last one is left out)."""
        n = len(self.pattern)
        out = []
        for w in sorted({s.window for s in self.scans}):
            scans = [s for s in self.scans if s.window == w]
            out += [scans[i:i + n] for i in range(0, len(scans) - n + 1, n)]
        return out

    def summary(self) -> dict:
        return {"pattern": self.pattern, "dwell_s": self.dwell_s, "slew_s": self.slew_s,
                "off_offset_arcmin": self.off_offset_arcmin, "n_scans": len(self.scans),
                "n_on_scans": sum(s.on for s in self.scans), "complete_sets": len(self.sets()),
                "window_s": self.window_s, "scheduled_s": self.scheduled_s, "unused_s": self.unused_s,
                "on_source_s": self.on_s, "sampled_on_source_s": self.sampled_on_s,
                "on_source_fraction": self.on_source_fraction, "phase_coverage_with": self.coverage_with,
                "phase_coverage_without": self.coverage_without, "phase_coverage_cost": self.coverage_cost,
                "stack_phase_bins": self.stack_bins, "stack_phase_coverage_with": self.stack_coverage_with,
                "stack_phase_coverage_without": self.stack_coverage_without}

    def describe(self) -> list[str]:
        return [f"cadence {self.pattern}: {self.dwell_s:g} s scans, {self.slew_s:g} s slews; "
                f"{sum(s.on for s in self.scans)} ON of {len(self.scans)} scans ({len(self.sets())} complete sets), "
                f"on-source fraction {self.on_source_fraction:.4f} "
                f"({self.on_s / 3600:.3f} h of {self.scheduled_s / 3600:.3f} h scheduled; {self.unused_s / 3600:.3f} h "
                "of window after the last whole scans unused)",
                f"cadence cost in rotational-phase coverage: {self.coverage_with:.1%} of 5-degree bins with the "
                f"cadence, {self.coverage_without:.1%} without ({self.coverage_cost:+.1%} lost); of the stack's "
                f"{self.stack_bins} phase bins {self.stack_coverage_with:.1%} with, {self.stack_coverage_without:.1%} "
                "without (the pattern restarts at each window's start: windows a whole rotation apart repeat "
                "their ON phases)"]


def lay_scans(windows, cadence) -> CadencePlan:
    """The scans of ``cadence`` (a :class:`~mission.campaign.spec.CadenceSpec`) in ``windows``
    ((start, end) seconds since ``observation.start``), whole scans only (module docstring)."""
    plan = CadencePlan(cadence.pattern, float(cadence.dwell), float(cadence.slew), float(cadence.off_offset))
    dwell, slew, pat = plan.dwell_s, plan.slew_s, cadence.pattern
    for w, (a, b) in enumerate(windows):
        length = float(b) - float(a)
        plan.window_s += length
        n = max(0, int(math.floor((length + slew) / (dwell + slew) + 1e-9)))
        if n == 0:
            continue
        plan.scheduled_s += n * dwell + (n - 1) * slew
        for k in range(n):
            s0 = float(a) + k * (dwell + slew)
            plan.scans.append(Scan(w, k, pat[k % len(pat)], s0, s0 + dwell))
        plan.on_s += sum(pat[k % len(pat)] == "A" for k in range(n)) * dwell
    return plan


def on_windows(plan: CadencePlan) -> list[tuple[float, float]]:
    """(start, end) of every ON scan: the windows the campaign's blocks are made of."""
    return [(s.start_s, s.end_s) for s in plan.scans if s.on]


def full_window_phases(windows, step: float, blocks, cad: CadencePlan) -> np.ndarray:
    """Fold phase [rad] of every time bin of the whole windows, had there been no cadence.

    Each window's bins are placed by :func:`~mission.campaign.planner.plan_campaign`'s rule
    (bin centres a + (i + ½) step) and their phase read off the window's ON samples: linear
    interpolation of the unwrapped fold phase in time, extended linearly beyond the first
    and last ON sample with the end slopes. The fold phase is linear in time to within the
    light-time's diurnal term (≤ 21 ms of rotation for a ground site), far inside a 5° bin.
    """
    out = []
    by_window = {}
    for s in cad.scans:
        if s.block is not None:
            by_window.setdefault(s.window, []).append(blocks[s.block])
    for w, (a, b) in enumerate(windows):
        n = int(math.floor((b - a) / step + 1e-9))
        blks = by_window.get(w)
        if n < 1 or not blks:
            continue
        t = np.concatenate([x.time_s for x in blks])
        ph = np.unwrap(np.concatenate([x.fold_phase for x in blks]))
        tt = a + step * (np.arange(n) + 0.5)
        if t.size == 1:
            out.append(np.full(n, ph[0]))
            continue
        inner = np.interp(tt, t, ph)
        lo_rate = (ph[1] - ph[0]) / (t[1] - t[0])
        hi_rate = (ph[-1] - ph[-2]) / (t[-1] - t[-2])
        inner = np.where(tt < t[0], ph[0] + lo_rate * (tt - t[0]), inner)
        inner = np.where(tt > t[-1], ph[-1] + hi_rate * (tt - t[-1]), inner)
        out.append(inner)
    return np.concatenate(out) if out else np.zeros(0)

