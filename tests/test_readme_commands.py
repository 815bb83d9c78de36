"""Every `technomap ...` command in README.md still parses as written (issue 17: the README's
examples went stale when options were renamed and units became required).

Each command in an inline code span or a ``bash`` block is resolved to its click command;
every option must be a listed (not hidden, not an old alias) option of that command, and
every value the README gives is converted by the option's own type, so a renamed option or
a bare number where a unit is required (``--tilt 20``) fails here. ``a\\|b`` alternatives are
expanded; ``[...]`` marks optional parts; ``DIR``-style placeholders are values as written.
"""
from __future__ import annotations

import itertools
import pathlib
import re
import shlex

import click
import pytest

from mission.cli import main

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def readme_commands() -> list[str]:
    text = README.read_text()
    found = [m.group(1) for m in re.finditer(r"`(technomap [^`]+)`", text)]
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.DOTALL):
        for line in block.splitlines():
            found += [part.strip() for part in line.split("&&") if part.strip().startswith("technomap ")]
    out = []
    for cmd in found:
        tokens = shlex.split(cmd.replace("\\|", "|").replace("[", " ").replace("]", " "), comments=True)
        out += [" ".join(map(shlex.quote, combo))
                for combo in itertools.product(*[t.split("|") if "|" in t else [t] for t in tokens])]
    return sorted(set(out))


def resolve(tokens: list[str]):
    """(command, its context, the tokens after the command path) for ``technomap ...`` tokens."""
    cmd, ctx, rest = main, click.Context(main), tokens[1:]
    while isinstance(cmd, click.Group) and rest and not rest[0].startswith("-"):
        sub = cmd.get_command(ctx, rest[0])
        assert sub is not None, f"no command {rest[0]!r} in {' '.join(tokens)}"
        cmd, rest = sub, rest[1:]
        ctx = click.Context(cmd, parent=ctx)
    return cmd, ctx, rest


COMMANDS = readme_commands()


def test_the_readme_lists_commands():
    assert any(c.startswith("technomap campaign run") for c in COMMANDS) and len(COMMANDS) > 20


@pytest.mark.parametrize("line", COMMANDS)
def test_readme_command_parses(line):
    cmd, ctx, rest = resolve(shlex.split(line))
    options = {o: p for p in cmd.params if isinstance(p, click.Option) and not p.hidden
               for o in p.opts + p.secondary_opts}
    aliases = {o for p in cmd.params for o in getattr(p, "aliases", ())}
    i = 0
    while i < len(rest):
        tok = rest[i]
        i += 1
        if not tok.startswith("--"):
            continue  # an argument (SPEC, STORE.zarr, ...)
        name, _, inline = tok.partition("=")
        assert name not in aliases, f"{line}: {name} is an old spelling; the README should use the listed one"
        assert name in options, f"{line}: {cmd.name} has no option {name}"
        opt = options[name]
        if opt.is_flag or opt.count:
            continue
        value = inline or rest[i]
        i += 0 if inline else 1
        opt.type.convert(value, opt, ctx)  # raises click.BadParameter (e.g. a bare number without its unit)
