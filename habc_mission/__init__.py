"""habc-mission: HABC waypoint planning, MAVLink missions, flight and clearance proof."""

__version__ = "0.1.0"

# The Python API for scripted planning and test flights (habc_mission/api.py, campaign.py).
from .api import fly_case, load, plan_case  # noqa: E402,F401
from .campaign import Campaign, CampaignReport, CampaignSettings, CaseResult  # noqa: E402,F401
