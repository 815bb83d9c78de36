"""Shared click parameter types and error handling for the technomap commands."""
from __future__ import annotations

import functools
import math

import click


class QuantityType(click.ParamType):
    """A physical quantity parsed by astropy (``10ly``, ``1.7 Jy``, ``300s``, ``20deg``).

    The one CLI quantity parser (``budget`` introduced it; every command uses it). The value
    must carry units convertible to ``unit``: a bare number is refused with a one-line error
    naming the unit, never read in a default unit. ``ly`` is accepted as ``lyr``
    (:mod:`workers.units`). NaN/inf are refused; ``positive`` refuses zero and negative
    values, and ``lo``/``hi`` (in ``unit``, closed) bound the value.
    """

    def __init__(self, unit, kind: str | None = None, example: str | None = None, *,
                 positive: bool = True, lo: float | None = None, hi: float | None = None):
        import astropy.units as u

        self.unit = u.Unit(unit)
        self.kind = kind or str(self.unit.physical_type)
        self.example = example or f"1{self.unit}"
        self.positive = positive
        self.lo, self.hi = lo, hi
        self.name = self.kind.upper().replace(" ", "_")

    def convert(self, value, param, ctx):
        import astropy.units as u

        from workers.units import to_value

        what = f"{'an' if self.kind[0] in 'aeiou' else 'a'} {self.kind}"
        try:
            v = to_value(value, self.unit.to_string(), what=what, example=self.example)
        except ValueError as exc:
            self.fail(str(exc), param, ctx)
        rng = self._range_text()
        if not math.isfinite(v) or (self.positive and v <= 0) or (self.lo is not None and v < self.lo) \
                or (self.hi is not None and v > self.hi):
            self.fail(f"must be {rng}, got {value!r}", param, ctx)
        return u.Quantity(v, self.unit)

    def _range_text(self) -> str:
        if self.lo is not None or self.hi is not None:
            lo = "-inf" if self.lo is None else f"{self.lo:g}"
            hi = "inf" if self.hi is None else f"{self.hi:g}"
            return f"{'an' if self.kind[0] in 'aeiou' else 'a'} {self.kind} in [{lo}, {hi}] {self.unit}"
        return f"a positive finite {self.kind}" if self.positive else f"a finite {self.kind}"


class MJDType(click.ParamType):
    """An instant as an MJD (UTC): ``"60310.25 MJD"`` / ``"mjd 60310.25"``, or an ISO time
    (``2024-01-01T06:00``). A bare number is refused: it names no time scale or format."""

    name = "TIME"

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            return value
        text = str(value).strip()
        low = text.lower()
        if low.endswith("mjd") or low.startswith("mjd"):
            try:
                mjd = float(low.removesuffix("mjd").removeprefix("mjd").strip(" :="))
            except ValueError:
                mjd = math.nan
            if math.isfinite(mjd):
                return mjd
        try:
            float(text)
        except ValueError:
            pass
        else:
            self.fail(f"{value!r} has no unit: give an MJD (UTC) as '{text} MJD' or an ISO time "
                      f"such as 2024-01-01T06:00", param, ctx)
        from astropy.time import Time

        try:
            return float(Time(text, scale="utc").mjd)
        except ValueError:
            self.fail(f"{value!r} is not a time: give an MJD (UTC) such as '60310.25 MJD' or an ISO "
                      f"time such as 2024-01-01T06:00", param, ctx)


#: the angles of the CLI, each a quantity with angle units and its range
TILT = QuantityType("deg", "angle", "20deg", positive=False, lo=0, hi=180)
AZIMUTH = QuantityType("deg", "angle", "0deg", positive=False, lo=-360, hi=360)
RA = QuantityType("deg", "angle", "150.5deg or 10.03hourangle", positive=False, lo=0, hi=360)
DEC = QuantityType("deg", "angle", "-12.5deg", positive=False, lo=-90, hi=90)


def check_band(freqs, doppler_span: float, note=None):
    """Derived sanity of a fractional band (u = Δf/f0, paper Sec. 2).

    A half-span |u| ≥ 1 puts channels at zero or negative frequency: a one-line error. A
    Doppler half-width B/f0 narrower than one channel puts every signal in one channel:
    ``note`` (a callable) is told.
    """
    half = max(abs(freqs.start), abs(freqs.start + freqs.n * freqs.step))
    if not half < 1:
        raise click.BadParameter(f"the band reaches |Δf/f0| = {half:.3g} >= 1 (zero or negative frequency); "
                                 f"use --span < 1, or a narrower --channel-width or fewer --channels with --f0",
                                 param_hint="--span/--channel-width")
    if note is not None and doppler_span < freqs.step:
        note(f"the Doppler half-width B/f0 = {doppler_span:.3g} is narrower than one channel "
             f"({freqs.step:.3g}): every signal lands in one channel")


def range_float(lo: float, hi: float, name: str = "float", closed: bool = True):
    """A float option restricted to [lo, hi] whose error states the range."""
    return click.FloatRange(lo, hi, min_open=not closed, max_open=not closed)


def friendly_errors(func):
    """Turn bad input and damaged files raised below a command into a one-line click error.

    ValueError/KeyError (bad values; damaged campaign blocks are a ValueError), OSError (a
    file that cannot be read or written), UnicodeError and RecursionError (a file that is not
    UTF-8 text, or is nested too deeply to parse), and an object store that fails mid-run
    (:func:`workers.storage.storage_failure`) — never a traceback.
    """

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except RecursionError:
            raise click.ClickException("input nested too deeply to read (recursion limit)") from None
        except (ValueError, KeyError, OSError) as exc:  # UnicodeError is a ValueError
            if isinstance(exc, OSError) and exc.strerror:
                msg = f"{exc.filename or ''}: {exc.strerror}".lstrip(": ")
            else:
                msg = exc.args[0] if exc.args else str(exc)
            raise click.ClickException(str(msg).splitlines()[0] if msg else type(exc).__name__) from None
        except Exception as exc:  # the object store failing mid-run (botocore, aiohttp ...): one line, else re-raised
            from workers.storage import storage_failure

            ctx = click.get_current_context(silent=True)
            params = ctx.params if ctx is not None else {}
            line = storage_failure(exc, str(params.get("out") or params.get("store") or "the object store"))
            if line is None:
                raise
            raise click.ClickException(line) from None

    return wrapper


def load_or_exit(loader, path):
    """``loader(path)``; a :class:`mission.campaign.spec.SpecError` prints one ``path: field: message``
    line per error on stderr and exits with status 2 (no traceback). So do a file that is not
    UTF-8 (e.g. UTF-16) and one nested too deeply for the YAML parser."""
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
        raise click.exceptions.Exit(2) from None
    except UnicodeError as exc:
        where = f" at byte {exc.start}" if isinstance(exc, UnicodeDecodeError) else ""
        click.echo(f"{path}: <file>: not UTF-8 text{where}; save the spec as UTF-8 YAML or JSON", err=True)
        raise click.exceptions.Exit(2) from None
    except RecursionError:
        click.echo(f"{path}: <file>: nested too deeply to parse; a campaign spec is a few levels deep", err=True)
        raise click.exceptions.Exit(2) from None
