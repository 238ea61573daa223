"""fly_mission's monitoring (landing, live guard, failsafes, timeout) over a scripted client."""
from __future__ import annotations

import numpy as np
import pytest

from habc_mission.errors import ClearanceViolation, LinkTimeout, VehicleFailsafe
from habc_mission.link import flight
from habc_mission.link.flight import FlightEvent, Guard
from habc_mission.link.items import MissionItem
from habc_mission.link.protocol import EventStream

pytestmark = pytest.mark.timeout(30)

ITEMS = [MissionItem(seq=i, frame=6, command=16, x=i * 10_000_000, y=0) for i in range(4)]


def identity(lat_deg, lon_deg):
    return lat_deg, lon_deg


class ScriptedLink:
    """The part of a VehicleClient the monitor uses; ``start`` plays the script."""

    autopilot = "ardupilot"
    mission_mode = "AUTO"

    def __init__(self, script: list[FlightEvent]):
        self.script = script
        self.actions: list[str] = []
        self.events = EventStream(lambda: self.actions.append("closed"))
        self.later: list[FlightEvent] = []  # queued at the flight loop's next turn (after a directive)

    def open_events(self):
        self.events.put(FlightEvent("state", armed=False, mode="GUIDED"))
        return self.events

    def start(self, *, altitude_m):
        self.actions.append(f"start {altitude_m:g}")
        for event in self.script:
            self.events.put(event)

    def brake(self):
        self.actions.append("brake")

    def return_to_launch(self):
        self.actions.append("rtl")

    def land(self):
        self.actions.append("land")

    def seconds_since_heartbeat(self):  # the flight loop asks once a turn, before its next event
        while self.later:
            self.events.put(self.later.pop(0))
        return 0.0


def fly_mission(link: ScriptedLink, **options):
    return flight.fly_mission(link, start=lambda client, altitude_m: client.start(altitude_m=altitude_m),
                              **options)


def pos(t, x, y=0.0):
    return FlightEvent("position", t_s=t, lat_deg=x, lon_deg=y, rel_alt_m=2.0)


ARMED_AUTO = FlightEvent("state", armed=True, mode="AUTO")


def test_flight_ends_at_disarm_with_a_sorted_deduplicated_track():
    script = [ARMED_AUTO, FlightEvent("current", seq=1), pos(0.0, 0.0), pos(0.2, 0.5), pos(0.1, 0.25),
              pos(0.2, 0.5), FlightEvent("reached", seq=1), FlightEvent("current", seq=2), pos(0.3, 1.0),
              FlightEvent("state", armed=False, mode="AUTO")]
    link = ScriptedLink(script)
    seen = []
    result = fly_mission(link, items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5,
                         on_progress=seen.append)
    assert result.ended == "landed"
    assert np.allclose(result.t_s, [0.0, 0.1, 0.2, 0.3])
    assert np.allclose(result.x_m, [0.0, 0.25, 0.5, 1.0])
    assert result.reached == (1,)
    assert [p.seq for p in seen][:1] == [1] and seen[-1].seq == 2
    assert link.actions[0] == "start 2" and link.actions[-1] == "closed"


def test_guard_brakes_then_rtl_and_keeps_the_partial_track():
    script = [ARMED_AUTO, pos(0.0, 0.0), pos(0.1, 1.0), pos(0.2, 1.9), pos(0.3, 2.5)]
    link = ScriptedLink(script)
    guard = Guard(lambda x, y: ("wall", abs(2.0 - x)), threshold_m=0.2)
    with pytest.raises(ClearanceViolation, match=r"within 0.10 m of obstacle 'wall'") as info:
        fly_mission(link, items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5, guard=guard)
    assert link.actions[1:3] == ["brake", "rtl"]
    assert len(info.value.flight.t_s) == 3


def test_failsafe_text_fails_the_flight():
    link = ScriptedLink([ARMED_AUTO, pos(0.0, 0.0), FlightEvent("text", text="GCS Failsafe - RTL")])
    with pytest.raises(VehicleFailsafe, match="GCS Failsafe"):
        fly_mission(link, items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5)


def test_uncommanded_mode_change_fails_unless_it_is_the_planned_rtl():
    change = [ARMED_AUTO, pos(0.0, 0.0), FlightEvent("current", seq=1), FlightEvent("state", armed=True, mode="RTL")]
    with pytest.raises(VehicleFailsafe, match="left AUTO for RTL"):
        fly_mission(ScriptedLink(change), items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5)
    planned = [ARMED_AUTO, pos(0.0, 0.0), FlightEvent("current", seq=3), FlightEvent("state", armed=True, mode="RTL"),
               pos(1.0, 0.0), FlightEvent("state", armed=False, mode="RTL")]
    result = fly_mission(ScriptedLink(planned), items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5,
                         end="rtl")
    assert result.ended == "landed" and len(result.t_s) == 2


def test_no_landing_is_a_timeout():
    with pytest.raises(LinkTimeout, match="did not finish within 0.5 s"):
        fly_mission(ScriptedLink([ARMED_AUTO, pos(0.0, 0.0)]), items=ITEMS, to_local=identity,
                    altitude_m=2.0, timeout_s=0.5)


def test_loiter_ending_stops_at_the_last_item():
    script = [ARMED_AUTO, pos(0.0, 0.0), FlightEvent("reached", seq=3)]
    result = fly_mission(ScriptedLink(script), items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5,
                         end="loiter")
    assert result.ended == "loitering"


def test_guard_lands_instead_of_returning_when_it_trips_on_the_way_home():
    script = [ARMED_AUTO, pos(0.0, 0.0), FlightEvent("current", seq=3), FlightEvent("state", armed=True, mode="RTL"),
              pos(0.1, 1.95)]
    link = ScriptedLink(script)
    guard = Guard(lambda x, y: ("wall", abs(2.0 - x)), threshold_m=0.2)
    with pytest.raises(ClearanceViolation, match="then land"):
        fly_mission(link, items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5, guard=guard, end="rtl")
    assert link.actions[1:3] == ["brake", "land"]


class Observer:
    """Answers scripted directives at given sample numbers and records what it saw."""

    def __init__(self, answers: dict):
        self.answers, self.seen = answers, []
        self.answered: dict = {}  # sample number -> called as it answers (the vehicle's response)

    def __call__(self, sample):
        self.seen.append(sample)
        self.answered.get(len(self.seen), lambda: None)()
        return self.answers.get(len(self.seen), [])


NEW_ITEMS = tuple(MissionItem(seq=i, frame=6, command=16, x=(i + 5) * 10_000_000, y=0) for i in range(3))


def test_the_observer_sees_positions_with_velocity_once_the_mission_runs():
    script = [pos(0.0, 9.0), ARMED_AUTO] + [pos(0.1 * k, 0.1 * k) for k in range(1, 6)] + \
        [FlightEvent("state", armed=False, mode="AUTO")]
    observer = Observer({})
    fly_mission(ScriptedLink(script), items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5, observer=observer)
    assert len(observer.seen) == 5  # not the sample before AUTO
    last = observer.seen[-1]
    assert last.t_s == pytest.approx(0.5) and last.boot_s == pytest.approx(0.5)
    assert last.vx_m_s == pytest.approx(1.0) and last.vy_m_s == pytest.approx(0.0)


BRAKE = FlightEvent("state", armed=True, mode="BRAKE")
RESUMED = flight.NewMission(NEW_ITEMS, current=1, resumed=True)


def test_a_pause_is_no_failsafe_and_the_mission_mode_again_resumes_the_watch():
    script = [ARMED_AUTO, pos(0.0, 0.0), BRAKE, pos(0.1, 0.0), BRAKE]
    link = ScriptedLink(script)
    # what the vehicle sends once the resume is done: AUTO, then a mode change nobody asked for
    after = [ARMED_AUTO, pos(0.2, 0.0), FlightEvent("state", armed=True, mode="RTL"), pos(0.3, 0.0)]
    observer = Observer({1: [flight.Paused("zone")], 2: [RESUMED]})
    observer.answered = {2: lambda: link.later.extend(after)}
    with pytest.raises(VehicleFailsafe, match="left AUTO for RTL"):  # a mode change after the resume is one
        fly_mission(link, items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5, observer=observer)
    assert len(observer.seen) >= 3


def test_a_state_queued_before_the_resume_does_not_end_the_pause():
    # Under load the flight loop falls behind: when the observer braked (sample 1), the vehicle's
    # AUTO heartbeat from before the brake and its BRAKE heartbeat were still queued behind the next
    # sample, at which the observer resumed with a new mission. That stale AUTO ended the pause, and
    # the BRAKE behind it was called "left AUTO for BRAKE without being told to" (exit 5; issue 14,
    # test_inflight's two zones in quick succession under load).
    script = [ARMED_AUTO, pos(0.0, 0.0), pos(0.1, 0.0), ARMED_AUTO, BRAKE, pos(0.2, 0.0)]
    link = ScriptedLink(script)
    after = [ARMED_AUTO, pos(0.3, 1.0), FlightEvent("state", armed=False, mode="AUTO")]
    observer = Observer({1: [flight.Paused("zone")], 2: [RESUMED]})
    observer.answered = {2: lambda: link.later.extend(after)}
    result = fly_mission(link, items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5, observer=observer)
    assert result.ended == "landed"


def test_a_new_mission_replaces_the_items_progress_and_ending_follow():
    # The old mission's MISSION_CURRENT 3 is still queued after the swap: ignored until the new current shows.
    script = [ARMED_AUTO, pos(0.0, 0.0), FlightEvent("current", seq=3), FlightEvent("current", seq=1),
              FlightEvent("current", seq=2), pos(0.1, 7.0)]
    observer = Observer({1: [flight.NewMission(NEW_ITEMS, current=1)]})
    result = fly_mission(ScriptedLink(script), items=ITEMS, to_local=identity, altitude_m=2.0, timeout_s=5,
                         end="loiter", observer=observer)
    assert result.ended == "loitering"  # at the new mission's last item (seq 2 at x=7), not the old one's


def test_a_mission_current_queued_after_the_swap_is_the_new_missions_also_for_a_later_item():
    # PX4 shows an upload's current item only in its next 1 Hz MISSION_CURRENT (link.steps.swap_mission,
    # tests/data/traces/px4-set-current.tlog): a vehicle that reached it sooner reports the next one
    # first. That report, queued after the swap, is followed; the old mission's, queued before, is not.
    state = flight.initial_state(ITEMS, to_local=identity, mission_mode="AUTO")
    state.in_mission = True
    state = flight.directed(state, flight.NewMission(NEW_ITEMS, current=1), now_s=10.0)
    state, _ = flight.monitor(state, FlightEvent("current", seq=2, received_s=9.9), 10.1)
    assert state.current == 1  # the old mission's, queued before the swap
    state, _ = flight.monitor(state, FlightEvent("current", seq=2, received_s=10.3), 10.4)
    assert state.current == 2 and state.syncing is None
