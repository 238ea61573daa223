"""habc-mission: HABC waypoint planning, MAVLink missions, flight and clearance proof."""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

# The Python API for scripted planning and test flights (habc_mission/api.py, campaign.py), as
# ``habc_mission.load``, ``habc_mission.fly_case``, ... The names resolve on first use (PEP 562,
# as numpy and scipy expose their subpackages): importing the package for one part, as
# ``habc-mission bench`` does, then costs no import of the flight pipeline, the link and the
# emulator that the API's flying needs (~1 s).
API = {"fly_case": "api", "load": "api", "plan_case": "api", "Campaign": "campaign",
       "CampaignReport": "campaign", "CampaignSettings": "campaign", "CaseResult": "campaign"}
__all__ = ["__version__", *API]


def __getattr__(name: str):
    if name in API:
        return getattr(importlib.import_module(f".{API[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *API])
