"""One output convention for every command that prints results, and one way to rename options.

``@format_option`` gives a command ``--format text|json`` (passed as ``fmt``); ``emit``
prints either the human lines or one JSON document on stdout. In JSON mode, notes and
progress belong on stderr (:func:`note`), so stdout stays one parseable document.
``AliasedOption`` keeps an old option spelling working without showing it in ``--help``.
"""
from __future__ import annotations

import functools
import json
import math

import click

FORMATS = ("text", "json")


def _default(x):
    """JSON for what commands hold: numpy scalars/arrays, quantities, paths."""
    if hasattr(x, "unit") and hasattr(x, "value"):
        return {"value": _default(x.value) if hasattr(x.value, "tolist") else x.value, "unit": str(x.unit)}
    if hasattr(x, "tolist"):
        return x.tolist()
    if hasattr(x, "__fspath__"):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _finite(x):
    """NaN/inf are not JSON: they become null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def to_json(doc) -> str:
    return json.dumps(_finite(json.loads(json.dumps(doc, default=_default))), indent=2, allow_nan=False)


class _FormatChoice(click.Choice):
    """``text|json``; a value that meant something else before (``moved``) says where it went."""

    def __init__(self, moved: dict[str, str]):
        super().__init__(FORMATS)
        self.moved = moved

    def convert(self, value, param, ctx):
        if value in self.moved:
            self.fail(f"{value!r} is not an output format; {self.moved[value]}", param, ctx)
        return super().convert(value, param, ctx)


def format_option(func=None, *, moved: dict[str, str] | None = None):
    """Add ``--format text|json`` (as ``fmt``) and the hidden, deprecated ``--json`` flag.

    ``moved`` maps old ``--format`` values of a command to a hint, e.g. ``export``'s file
    formats: ``{"fil": "the file format is --file-format fil"}``.
    """
    if func is None:
        return functools.partial(format_option, moved=moved)

    @functools.wraps(func)
    def wrapper(*args, fmt="text", legacy_json=False, **kwargs):
        return func(*args, fmt="json" if legacy_json else fmt, **kwargs)

    wrapper.__click_params__ = list(getattr(func, "__click_params__", []))
    wrapper = click.option("--json", "legacy_json", is_flag=True, hidden=True,
                           help="Deprecated spelling of --format json.")(wrapper)
    return click.option("--format", "fmt", type=_FormatChoice(moved or {}), default="text", show_default=True,
                        help="text: lines for people; json: one JSON document on stdout (notes go to stderr).")(wrapper)


def emit(fmt: str, doc, lines=()) -> None:
    """Print ``lines`` (text) or ``doc`` as one JSON document (json)."""
    if fmt == "json":
        click.echo(to_json(doc))
        return
    for line in lines:
        click.echo(line)


def note(fmt: str, line: str) -> None:
    """A line that is not the result: stdout in text mode, stderr in JSON mode."""
    click.echo(line, err=fmt == "json")


class AliasedOption(click.Option):
    """An option whose ``aliases`` (old spellings) still parse but are left out of ``--help``."""

    def __init__(self, *args, aliases: tuple[str, ...] = (), **kwargs):
        decls = list(args[0]) if args else list(kwargs.pop("param_decls", []))
        self.aliases = tuple(aliases)
        super().__init__(decls + list(self.aliases), *args[1:], **kwargs)

    def get_help_record(self, ctx):
        shown = [o for o in self.opts if o not in self.aliases]
        opts, self.opts = self.opts, shown
        try:
            return super().get_help_record(ctx)
        finally:
            self.opts = opts
