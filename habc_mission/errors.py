"""One error hierarchy for habc-mission; the CLI maps each class to a one-line message and exit code.

Exit codes (documented in the README): 0 success, 2 bad input, 3 no collision-free path,
4 clearance violated in flight, 5 link or vehicle error.
"""
from __future__ import annotations


class HabcError(Exception):
    """Base of every error habc-mission raises on purpose."""

    exit_code = 1


class InputError(HabcError):
    """A user mistake: a bad option, file, connection string or saved mission."""

    exit_code = 2


class ScenarioError(InputError):
    """A scenario file or a case that cannot be used; the message names the file and the field."""


class NoPathError(HabcError):
    """The planner found no path that exact geometry shows clear of every inflated obstacle."""

    exit_code = 3


class ClearanceViolation(HabcError):
    """The flown track entered an obstacle inflated by the verify margin."""

    exit_code = 4


class LinkError(HabcError):
    """The vehicle could not be reached, stopped answering, or the link failed."""

    exit_code = 5


class LinkTimeout(LinkError):
    """No answer from the vehicle within the timeout."""


class MissionRejected(LinkError):
    """The vehicle refused a mission transfer; carries the MAV_MISSION_RESULT name."""

    def __init__(self, message: str, result_name: str = ""):
        super().__init__(message)
        self.result_name = result_name


class CommandRejected(LinkError):
    """The vehicle refused a command; carries the MAV_RESULT name."""

    def __init__(self, message: str, result_name: str = ""):
        super().__init__(message)
        self.result_name = result_name


class VehicleFailsafe(LinkError):
    """The vehicle announced a failsafe (link loss, fence breach, low battery) during the flight."""
