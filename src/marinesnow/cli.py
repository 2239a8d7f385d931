"""The ``marinesnow`` command line: one subcommand per pipeline stage.

Each stage's ``cli`` module registers its own subcommands with ``add_parser(subparsers)`` and
sets ``func``; this module only assembles them. Errors a user can cause print one line and
exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__, logs
from .errors import exit_on_user_error

#: the stages' CLI modules, in the pipeline's order
STAGE_CLIS = ("marinesnow.sim.cli", "marinesnow.clips.cli", "marinesnow.masks.cli", "marinesnow.dataset.cli",
              "marinesnow.train.cli", "marinesnow.enhance.cli", "marinesnow.metrics.cli")


class _OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``marinesnow extract: error: ...``), exit 2;
    ``--help`` still shows the usage. Subcommand parsers inherit the class."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _OneLineParser(prog="marinesnow", description="Marine snow removal pipeline: one subcommand per stage.")
    p.add_argument("--version", action="version", version=f"marinesnow {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in STAGE_CLIS:
        importlib.import_module(name).add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    logs.setup()
    with exit_on_user_error():
        args = build_parser().parse_args(argv)
        args.func(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
