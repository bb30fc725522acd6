"""The command line: ``python -m derive COMMAND`` (one module per command in :mod:`derive.commands`).

Loads the geometry, fills in the default output folder, runs the command and turns every
:class:`derive.errors.UsageError` (a bad geometry, option or output path) into one line on stderr
and exit status 2.
"""
from __future__ import annotations

import argparse
import sys

from .commands import COMMANDS
from .commands.common import default_out
from .errors import EXIT_BAD_INPUT, UsageError
from .geometry import load

# options whose value is a comma list of numbers: '--q -5,1,2' must not be read as an option
NUMBER_LISTS = ("--q", "--p0", "--stroke", "--side-bounds", "--grid", "--target")


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (exit 2), as every other bad input; the subcommands'
    parsers are of the same class."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="python -m derive",
        description="Derive the Tricept kinematics from a geometry file, check them against the paper, "
                    "and generate verified C and Python kernels.",
        epilog="Exit status: 0 success, 1 a check failed, 2 bad input (the message names it).")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.parser(sub).set_defaults(run=command.run)
    return ap


def joined_number_lists(argv: list[str]) -> list[str]:
    """'--q', '-5,1500,1500' -> '--q=-5,1500,1500' (argparse takes a leading '-' for an option)."""
    out, i = [], 0
    while i < len(argv):
        if (argv[i] in NUMBER_LISTS and i + 1 < len(argv)
                and argv[i + 1][:1] == "-" and argv[i + 1][1:2] in ".0123456789"):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def main(argv=None) -> int:
    args = parser().parse_args(joined_number_lists(list(sys.argv[1:] if argv is None else argv)))
    try:
        geo = load(args.geometry)
        if getattr(args, "out", False) is None:
            args.out = default_out(args.geometry)
        return args.run(args, geo)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
