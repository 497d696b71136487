"""The ``mjrace`` command line.

Each command group lives beside the code it drives and exposes ``register(subparsers)``; this
module only assembles them. Errors from bad input (:class:`mjrace.errors.MjraceError`) are printed
as one line on stderr and exit with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

from mjrace import __version__
from mjrace.errors import MjraceError

#: Modules that add command groups. A module missing from an install is skipped.
COMMAND_MODULES: tuple[str, ...] = (
    "mjrace.tracks.cli",
    "mjrace.sim.cli",
    "mjrace.raceline.cli",
    "mjrace.eval.cli",
    "mjrace.train.cli",
    "mjrace.train.stats_cli",
)


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr and exit status 2 (argparse's
    own code), like every other error of the CLI; ``--help`` shows the usage."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mjrace", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mjrace {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except MjraceError as exc:
        print(f"mjrace: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mjrace: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
