"""technomap command line.

The group loads each subcommand lazily (click's documented ``LazyGroup`` pattern), so
``technomap --help`` stays fast and every command lives in its own small module under
``mission/cli/``. Commands parse their options, call ``mission``/``workers`` functions and
print; they hold no physics.
"""
from __future__ import annotations

import importlib
import importlib.util

import click

#: command name -> "module:attribute" of the click command implementing it
COMMANDS: dict[str, str] = {
    "simulate": "mission.cli.simulate:simulate",
    "invert": "mission.cli.invert:invert",
    "budget": "mission.cli.budget:budget",
    "telescopes": "mission.cli.budget:telescopes",
    "targets": "mission.cli.budget:targets",
    "export": "mission.cli.seti:export",
    "import": "mission.cli.seti:import_",
    "truth": "mission.cli.seti:truth",
    "campaign": "mission.cli.campaign:campaign",
    "serve": "mission.cli.serve:serve",
    "paper": "mission.cli.paper:paper",
    "infer": "mission.cli.infer:infer",
    "study": "mission.cli.study:study",
    "search": "mission.cli.search:search",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported only when invoked."""

    def __init__(self, *args, lazy_subcommands: dict[str, str] | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy_subcommands = dict(lazy_subcommands or {})

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(self._available()))

    def _available(self):
        out = []
        for name, target in self.lazy_subcommands.items():
            modname = target.split(":")[0]
            if importlib.util.find_spec(modname) is not None:
                out.append(name)
        return out

    def main(self, args=None, *a, **kw):
        """Run the command with its command line recorded for the products' CF ``history``."""
        import sys

        from workers.cf import running_command

        argv = list(sys.argv[1:] if args is None else args)
        with running_command(["technomap", *map(str, argv)]):
            return super().main(args, *a, **kw)

    def get_command(self, ctx, cmd_name):
        if cmd_name in self.lazy_subcommands and cmd_name in self._available():
            modname, attr = self.lazy_subcommands[cmd_name].split(":")
            return getattr(importlib.import_module(modname), attr)
        return super().get_command(ctx, cmd_name)


@click.group(cls=LazyGroup, lazy_subcommands=COMMANDS)
@click.version_option(package_name="technomap")
def main():
    """technomap: rotational Doppler cartography of narrowband technosignatures.

    Conventions: frequency offsets are fractional (Δf/f0, positive = blueshift = approaching),
    times are seconds since the prime meridian faced the observer, angles in degrees.
    """
