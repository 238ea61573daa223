"""What every mission-file reader shares: frames as files store them, degE7 positions, reading a
file's text, and the facts a Mission carries besides its items (outbound waypoints, cruise speed).

Ground stations store lat/lon as float degrees and frames without the _INT suffix
(MAV_FRAME_GLOBAL_RELATIVE_ALT = 3); on the wire they are MISSION_ITEM_INT with the _INT frames
(3 -> 6, 0 -> 5, 10 -> 11) and integer degE7.
"""
from __future__ import annotations

from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from ..errors import InputError
from ..link.items import MissionItem

_TO_FLOAT_FRAME = {mavlink2.MAV_FRAME_GLOBAL_INT: mavlink2.MAV_FRAME_GLOBAL,
                   mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                   mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT}
_TO_INT_FRAME = {v: k for k, v in _TO_FLOAT_FRAME.items()}
GLOBAL_FRAMES = frozenset(_TO_FLOAT_FRAME) | frozenset(_TO_INT_FRAME)



def frame_to_float(frame: int) -> int:
    """MAV_FRAME_*_INT to the frame files store (6 -> 3, 5 -> 0, 11 -> 10); others unchanged."""
    return _TO_FLOAT_FRAME.get(frame, frame)


def frame_to_int(frame: int) -> int:
    """The inverse of frame_to_float (3 -> 6, 0 -> 5, 10 -> 11); others unchanged."""
    return _TO_INT_FRAME.get(frame, frame)


def deg_to_e7(deg: float) -> int:
    """Degrees to the wire's integer degE7 (rounded to nearest)."""
    return int(round(deg * 1e7))


def xy_to_file(item: MissionItem) -> tuple[float, float]:
    """An item's x/y as a file stores them: degrees for global frames, else as they are."""
    if item.frame in GLOBAL_FRAMES:
        return item.x / 1e7, item.y / 1e7
    return float(item.x), float(item.y)


def xy_from_file(frame: int, a: float, b: float) -> tuple[int, int]:
    """The inverse of xy_to_file (frame already the _INT variant)."""
    if frame in GLOBAL_FRAMES:
        return deg_to_e7(a), deg_to_e7(b)
    return int(round(a)), int(round(b))


MAX_FILE_BYTES = 64 * 1024 * 1024  # 65535 items of an indented .plan take about 25 MB


def read_text(path: Path) -> str:
    """A mission file's text, or an InputError naming the file."""
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise InputError(f"{path}: larger than {MAX_FILE_BYTES // 2 ** 20} MiB: not a mission file")
        return path.read_text(encoding="utf-8")
    except OSError as error:
        raise InputError(f"{path}: cannot read: {error.strerror or error}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file") from None
    except ValueError:  # a NUL byte in the name
        raise InputError(f"{str(path)!r}: not a file name") from None


def waypoint_seqs(items) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(outbound, return) NAV_WAYPOINT seqs. A mission made with ``--end rtl`` flies its path back
    to the takeoff point before NAV_RETURN_TO_LAUNCH: its second half of waypoints is the first half
    reversed (without the goal) plus the takeoff point; anything else is all outbound."""
    seqs = [it.seq for it in items if it.command == mavlink2.MAV_CMD_NAV_WAYPOINT]
    where = {it.seq: (it.x, it.y) for it in items}
    takeoff = next(((it.x, it.y) for it in items if it.command == mavlink2.MAV_CMD_NAV_TAKEOFF), None)
    half = len(seqs) // 2
    if (items and items[-1].command == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH and half and len(seqs) == 2 * half
            and takeoff is not None):
        out, back = seqs[:half], seqs[half:]
        if [where[q] for q in back] == [where[q] for q in out[:-1]][::-1] + [takeoff]:
            return tuple(out), tuple(back)
    return tuple(seqs), ()


def first_speed_m_s(items) -> float:
    """The speed of the first DO_CHANGE_SPEED with a positive speed, else 0."""
    for it in items:
        if it.command == mavlink2.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
            return float(it.param2)
    return 0.0
