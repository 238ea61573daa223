"""Output files written after the work is done (a flight, a campaign): checked writable before it
starts (habc_mission.validate.writable_file / writable_dir), so only a late failure is left here."""
from __future__ import annotations

import sys

from ..errors import InputError


def write_late(option: str, path, write, *, say=None) -> None:
    """Call ``write()``; a failure now (a device that filled up) is one error line on stderr and the
    work's verdict keeps its exit code. ``say`` gets "wrote ..." (the paths ``write`` returns)."""
    try:
        written = write()
    except InputError as error:  # it names the option and the path itself
        print(f"habc-mission: error: {error}", file=sys.stderr)
        return
    except OSError as error:
        print(f"habc-mission: error: {option} {path}: cannot write: {error.strerror or error}", file=sys.stderr)
        return
    if say is not None:
        paths = written if isinstance(written, (list, tuple)) else [path]
        say("wrote " + ", ".join(str(p) for p in paths))
