"""Shared click parameter types and error handling for the technomap commands."""
from __future__ import annotations

import contextlib
import functools
import math

import click


class QuantityType(click.ParamType):
    """A physical quantity parsed by astropy (``10lyr``, ``1.7 Jy``, ``300s``).

    A bare number takes ``default_unit``. Wrong dimensions, zero/negative (when
    ``positive``) and NaN values are rejected with a one-line error naming the option.
    """

    name = "quantity"

    def __init__(self, unit: str, positive: bool = True, default_unit: str | None = None):
        self.unit = unit
        self.positive = positive
        self.default_unit = default_unit or unit

    def convert(self, value, param, ctx):
        import astropy.units as u

        if isinstance(value, u.Quantity):
            q = value
        else:
            text = str(value).strip()
            try:
                q = u.Quantity(float(text), self.default_unit)
            except ValueError:
                try:
                    q = u.Quantity(text)
                except (TypeError, ValueError):
                    self.fail(f"{value!r} is not a quantity (e.g. '10 {self.unit}')", param, ctx)
        try:
            q = q.to(self.unit)
        except u.UnitConversionError:
            self.fail(f"{value!r} has units of {q.unit.physical_type}, expected "
                      f"{u.Unit(self.unit).physical_type} (e.g. '{self.unit}')", param, ctx)
        v = float(q.value)
        if not math.isfinite(v) or (self.positive and v <= 0):
            self.fail(f"must be a positive finite value in {self.unit}, got {value!r}", param, ctx)
        return q


def range_float(lo: float, hi: float, name: str = "float", closed: bool = True):
    """A float option restricted to [lo, hi] whose error states the range."""
    return click.FloatRange(lo, hi, min_open=not closed, max_open=not closed)


def friendly_errors(func):
    """Turn ValueError/KeyError raised below a command into a one-line click error."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except (ValueError, KeyError) as exc:
            msg = exc.args[0] if exc.args else str(exc)
            raise click.ClickException(str(msg).splitlines()[0] if msg else type(exc).__name__) from None

    return wrapper


def load_or_exit(loader, path):
    """``loader(path)``; a :class:`mission.campaign.spec.SpecError` prints one ``path: field: message``
    line per error on stderr and exits with status 2 (no traceback)."""
    from mission.campaign.spec import SpecError

    try:
        return loader(path)
    except SpecError as exc:
        ctx = click.get_current_context(silent=True)
        if ctx is not None and (ctx.params.get("fmt") == "json" or ctx.params.get("legacy_json")):
            from .output import to_json

            click.echo(to_json({"spec": str(path), "valid": False, "errors": exc.lines}))
        for line in exc.lines:
            click.echo(f"{path}: {line}", err=True)
        raise click.exceptions.Exit(2)


@contextlib.contextmanager
def progress_callback(length: int, label: str):
    """Progress of one phase ``label`` on stderr (:class:`mission.cli.progress.Progress`: a live
    line on a terminal, log lines otherwise), exposed as an ``on_progress(done, total)`` callback."""
    from .progress import Progress

    with Progress((label,)) as progress:
        progress.phase(label)
        yield lambda done, total: progress.advance(done, total, label)
