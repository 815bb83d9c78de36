"""Phase-level progress of the long commands, on stderr.

``Progress`` tracks named phases (e.g. plan → blocks → stack → map → plots) and the items of
one phase (``advance(done, total)``, the ``on_progress`` callback of the pipelines). On a
terminal it redraws one status line; otherwise (a pipe, a log file, CI) it writes log lines:
each phase start and end with its duration, item counts at most every ``every`` seconds,
and a heartbeat while a phase is silent, so a long step never looks hung.

The ETA is the rate measured since the first item finished, shown once two updates exist:
the first item of a run carries the start-up (workers, caches), and extrapolating it is how
a 12-s study once showed "8:39" left.
"""
from __future__ import annotations

import sys
import threading
import time


def _dur(s: float) -> str:
    s = max(0.0, s)
    if s < 60:
        return f"{s:.1f} s"
    m, s = divmod(round(s), 60)
    return f"{m}:{s:02d} min" if m < 60 else f"{m // 60}:{m % 60:02d}:{s:02d} h"


class Progress:
    """Progress of one command; use as a context manager.

    Parameters
    ----------
    phases : sequence of str
        The phases in order (numbered ``[k/n]`` in the output; an unlisted phase is shown too).
    stream : file, optional
        Default ``sys.stderr``.
    tty : bool, optional
        Live line (True) or log lines (False); default: whether ``stream`` is a terminal.
    every : float
        Seconds between item log lines (log mode).
    heartbeat : float
        Seconds of silence after which log mode says the phase is still running; on a
        terminal, a phase without items shows its elapsed time each second (0: neither).
    clock : callable
        Monotonic seconds (tests pass a fake).
    """

    def __init__(self, phases=(), stream=None, tty=None, every: float = 2.0, heartbeat: float = 15.0,
                 clock=time.monotonic):
        self.phases = list(phases)
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.every, self.heartbeat, self.clock = every, heartbeat, clock
        self.t0 = clock()
        self.current: str | None = None
        self.t_phase = self.t0
        self.durations: dict[str, float] = {}
        self._lock = threading.Lock()
        self._last_out = self.t0
        self._items: tuple[int, int, float] | None = None  # (done, total, time) of the first update
        self._last_item_log = -1e18
        self._stop = threading.Event()
        self._beat = None

    # -- output ---------------------------------------------------------------------------------
    def _write(self, text: str, live: bool = False) -> None:
        with self._lock:
            if self.tty:
                self.stream.write("\r\033[K" + text + ("" if live else "\n"))
            else:
                self.stream.write(f"[{_dur(self.clock() - self.t0):>9}] {text}\n")
            self.stream.flush()
            self._last_out = self.clock()

    def _label(self, name: str) -> str:
        if name in self.phases:
            return f"[{self.phases.index(name) + 1}/{len(self.phases)}] {name}"
        return name

    # -- phases ------------------------------------------------------------------------------------
    def _end_phase(self) -> None:
        if self.current is not None:
            d = self.clock() - self.t_phase
            self.durations[self.current] = d
            self._write(f"{self._label(self.current)} done in {_dur(d)}")

    def phase(self, name: str) -> None:
        """Start phase ``name`` (ending the previous one); the pipelines' ``on_phase``."""
        self._end_phase()
        self.current, self.t_phase, self._items = name, self.clock(), None
        self._write(f"{self._label(name)} ...")

    def eta(self, done: int, total: int) -> float | None:
        """Seconds left from the rate since the first update, or None before two updates."""
        if self._items is None or done >= total:
            return None
        d0, _, t0 = self._items
        dt = self.clock() - t0
        if done <= d0 or dt <= 0:
            return None
        return (total - done) * dt / (done - d0)

    def advance(self, done: int, total: int, unit: str = "") -> None:
        """``done`` of ``total`` items of the current phase; the pipelines' ``on_progress``."""
        now = self.clock()
        if self._items is None:
            self._items = (done, total, now)
        eta = self.eta(done, total)
        frac = done / total if total else 1.0
        text = f"{self._label(self.current or '')} {done}/{total}{' ' + unit if unit else ''} ({frac:.0%})"
        if eta is not None:
            text += f", about {_dur(eta)} left"
        if self.tty:
            width = 24
            fill = round(width * frac)
            self._write(f"{text} |{'#' * fill}{'.' * (width - fill)}|", live=True)
        elif done >= total or now - self._last_item_log >= self.every:
            self._last_item_log = now
            self._write(text)

    # -- heartbeat ------------------------------------------------------------------------------------
    def _beating(self) -> None:
        while not self._stop.wait(1.0 if self.tty else min(1.0, self.heartbeat)):
            if self.current is None:
                continue
            elapsed = _dur(self.clock() - self.t_phase)
            if self.tty and self._items is None:  # a phase without items: show it is alive
                self._write(f"{self._label(self.current)} ... {elapsed}", live=True)
            elif not self.tty and self.clock() - self._last_out >= self.heartbeat:
                self._write(f"{self._label(self.current)} still running ({elapsed})")

    def __enter__(self):
        if self.heartbeat > 0:
            self._beat = threading.Thread(target=self._beating, name="progress-heartbeat", daemon=True)
            self._beat.start()
        return self

    def __exit__(self, exc_type, exc, tb):
        self._stop.set()
        if self._beat is not None:
            self._beat.join()
        if exc_type is None:
            self._end_phase()
            parts = ", ".join(f"{k} {_dur(v)}" for k, v in self.durations.items())
            self._write(f"finished in {_dur(self.clock() - self.t0)}" + (f" ({parts})" if parts else ""))
        elif self.current is not None:
            self._write(f"{self._label(self.current)} stopped after {_dur(self.clock() - self.t_phase)}")
        return False
