"""The wire-level mission item both the planner side and the link side speak.

Planning code produces these (habc_mission/mission/items.py); link code uploads, downloads and compares
them. Neither side needs the other's internals: they meet here. The record itself lives in the
neutral package ``mavwire`` (items.py), which the emulator shares.
INTERFACE (fixed by the lead).
"""
from mavwire.items import FENCE, MISSION, RALLY, MissionItem

__all__ = ["FENCE", "MISSION", "RALLY", "MissionItem"]
