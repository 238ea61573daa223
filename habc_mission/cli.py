"""habc-mission: the command line. Each subcommand lives in habc_mission/commands/<name>.py and
exposes ``register(subparsers)``; errors of the HabcError hierarchy become one line and an exit code."""
from __future__ import annotations

import argparse
import importlib
import sys

from .errors import HabcError
from .validate import OneValueParser

# Order is the order in --help.
COMMANDS = ["scenarios", "plan", "reroute", "upload", "show", "fly", "campaign", "bench"]


class _Parser(OneValueParser):
    """argparse whose usage errors are one line and exit 2 (argparse alone prints the usage too)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or of the one ``argv`` runs (its first word naming a command):
    each command module imports what it needs (bench the planner, fly the link and the flight
    pipeline), so a command loads only its own part of the package."""
    parser = _Parser(prog="habc-mission", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in [argv[0]] if argv and argv[0] in COMMANDS else COMMANDS:
        importlib.import_module(f"habc_mission.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
    except HabcError as error:
        print(f"habc-mission: error: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print("habc-mission: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
