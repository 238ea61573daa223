"""What ``habc-sitl`` accepts on its command line, checked while argparse parses it.

Every float option goes through :func:`finite_float` and every connection option through
:func:`endpoint`, so a bad value (``nan``, ``inf``, out of range, ``udpout:256.1.1.1:14550``) ends
as argparse's one line ``habc-sitl: error: argument --wind: ...`` with exit status 2, never as a
traceback or a NaN inside the simulation. The emulator stands in for an autopilot and does not
import habc_mission, so these checks are its own (habc_mission.validate has the planner's).
"""
from __future__ import annotations

import argparse
import math
from typing import Callable

from sitl.transport import parse_endpoint

_SHOWN_CHARS = 40  # of a refused value: enough to recognise it, short enough for one line


def _show(text: str) -> str:
    shown = repr(text)  # repr: a newline or a control character cannot break the line
    return shown if len(shown) <= _SHOWN_CHARS else shown[:_SHOWN_CHARS] + "..."


def finite_float(low: float, high: float, *, above: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite number in [low, high] (in (low, high] with ``above``)."""
    interval = f"{'(' if above else '['}{low:g}, {high:g}]"

    def check(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and (value > low if above else value >= low) and value <= high):
            raise argparse.ArgumentTypeError(f"must be a finite number in {interval}, got {_show(text)}")
        return value

    check.bounds = (low, high, above)  # type: ignore[attr-defined]  # for tests and --help readers
    return check


def endpoint(*kinds: str) -> Callable[[str], str]:
    """An argparse ``type``: a connection string of one of ``kinds`` ("tcp", "udpout") whose host is
    an IPv4 or IPv6 address or a host name and whose port is in range (sitl.transport.parse_endpoint)."""

    def check(text: str) -> str:
        if text == "" and "tcp" in kinds:
            return text  # --listen '': no TCP server
        try:
            parsed = parse_endpoint(text)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None
        if parsed.kind not in kinds:
            raise argparse.ArgumentTypeError(f"connection string {_show(text)}: expected "
                                             f"{' or '.join(k + ':HOST:PORT' for k in kinds)}")
        return text

    return check


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose usage errors are one line with exit status 2 (argparse alone prints the usage
    too), and that refuses ``--wind=--``: argparse drops the "--" and hands the option [] without
    calling its type, so the value would bypass every check above."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def _get_values(self, action, arg_strings):
        value = super()._get_values(action, arg_strings)
        if action.nargs is None and action.option_strings and isinstance(value, list):
            self.error(f"argument {'/'.join(action.option_strings)}: expected one value, not '--'")
        return value
