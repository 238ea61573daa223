"""The mission on a vehicle rerouted in place (what the MAVProxy module's ``habc reroute`` runs).

    reroute_on_vehicle(client, zone_files, *, margin_m, ...) -> Reroute

Download the vehicle's mission (``client.download``), reroute it around the zones
(airspace.reroute), upload it and read it back item by item (``client.upload_verified``, the
link's one verified upload), the zones as the vehicle's fence only when asked. The items come
from this vehicle, so they are already laid out for its autopilot. Nothing is uploaded when no
leg crosses a zone.
"""
from __future__ import annotations

from ..errors import InputError
from ..link.items import FENCE
from ..mission.items import Mission
from ..missionfiles.common import first_speed_m_s
from ..planning.plan import PlannerSettings
from .reroute import Reroute, reroute_mission
from .route import DEFAULT_MARGIN_M
from .sources import read_zone_files


def reroute_on_vehicle(client, zone_files, *, margin_m: float = DEFAULT_MARGIN_M, bbox_deg=None,
                       settings: PlannerSettings = PlannerSettings(), seed: int | None = None,
                       move_inside: bool = False, fence: bool = False, say=print) -> Reroute:
    """Download, reroute, upload and read back the vehicle's mission (see the module docstring)."""
    items = client.download()
    if not items:
        raise InputError("the vehicle has no mission to reroute")
    original = Mission(items=items, autopilot=client.autopilot, home=client.home(),
                       cruise_speed_m_s=first_speed_m_s(items))
    found = read_zone_files(zone_files, bbox_deg)
    result = reroute_mission(original, list(found.zones), margin_m=margin_m, settings=settings, seed=seed,
                             move_inside=move_inside, source=", ".join(str(f) for f in zone_files))
    say(result.summary(len(items)))
    if not result.legs and not result.moved:
        say("no leg crosses a zone: the mission on the vehicle is left as it is")
        return result
    say(client.upload_verified(list(result.mission.items)))
    if fence and result.mission.fence_items:
        say(client.upload_verified(list(result.mission.fence_items), mission_type=FENCE))
        if client.enable_fence():
            say("fence enabled")
    return result
