"""What the vehicle does when its mission is replaced while it flies it in AUTO (issue 14).

Measured on the real autopilots (docs/swap-measurements.md, tools/measure_swap.py: a mission whose
current waypoint is moved, uploaded half-way along the leg to it, then MISSION_SET_CURRENT with the
same seq), and read in ArduPilot's source:

ArduPilot Copter 4.5.7
    ArduCopter/mode_auto.cpp ModeAuto::run: ``mis_change_detector.check_for_mission_change()``;
    if it says so while the mission runs and the submode is WP, ``restart_current_nav_cmd()`` and
    STATUSTEXT CRITICAL "Auto mission changed, restarted command". The detector
    (libraries/AP_Mission/AP_Mission_ChangeDetector.cpp) compares the next
    ``mis_change_detect_cmd_max`` = 3 nav commands from the current nav index, item by item
    (``memcmp`` of the whole command, its index included), and reports a change only when the
    current index did not change. So: a change within the next three nav commands restarts the
    current one at once in WP submode (measured: flew on ~7-11 m at ~6 m/s and turned towards
    the new waypoint after 2-3 s, MISSION_CURRENT unchanged: the restarted leg starts at the
    stopping point, :func:`stopping_distance_m`); in any other submode (takeoff, loiter, land, RTL...) or for a
    change further ahead the vehicle goes on flying what it was flying. MISSION_SET_CURRENT after
    that changed nothing visible (it was already heading to the new waypoint).
PX4 1.15.4 (SIH)
    The position setpoint switches to the new current item within 1 s of the upload;
    MISSION_CURRENT and the mode (AUTO.MISSION) stay; no STATUSTEXT. In the source
    (src/modules/navigator/mission_base.cpp, updateMavlinkMission): a mission whose data changed
    (its ``mission_id``, the CRC32 of the items that mavlink_mission.cpp computes, among others)
    calls onMissionUpdate, which while the mission is active resets the triplets and sets the
    mission items again from the current seq: any change anywhere counts, an identical upload
    changes nothing. The vehicle first
    decelerates (4.0 -> 0.4 m/s in 3 s) before it heads for the new item (measured: it then went
    back along a line through the new waypoint, about 6 s and 12 m more than a straight turn): the
    line from where the vehicle was at the upload (the new triplet's previous is invalid,
    FlightTaskAuto.cpp:446-452 takes the position; measured at 1 m/s, docs/swap-measurements.md),
    which sitl/modes.py AutoMode._px4_stop_for_swap flies. MISSION_SET_CURRENT after that changed nothing.

MISSION_SET_CURRENT to the seq being flown (:func:`set_current_restarts`): ArduPilot restarts that
command in any submode (libraries/AP_Mission/AP_Mission.cpp set_current_cmd: while the mission
runs it clears nav_cmd_loaded and calls advance_current_nav_cmd(index), the same path
restart_current_nav_cmd takes), which is why the upload-then-set-current swap leaves a stale item
on ArduPilot even outside WP submode. PX4 does nothing for it (mavlink_mission.cpp
handle_mission_set_current publishes the mission with that current_seq; mission_base.cpp
checkMissionDataChanged sees no change of dataman id, mission_id or current_seq). The bundled
emulator (sitl/modes.py AutoMode) restarts only when the seq differs: not ArduPilot's rule.

:func:`mission_replaced` turns that into a decision a personality's AUTO mode acts on: restart
the current item from the new list (and tell the ground station), or keep flying the item it
had. Pure: items in, decision out; no vehicle, no clock.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Sequence

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.physics import inv_sqrt_controller

M = mavlink2

# AP_Mission::is_nav_cmd: ids up to MAV_CMD_NAV_LAST (95), and three exceptions.
_NAV_LAST = 95
_NAV_EXTRA = frozenset({M.MAV_CMD_NAV_SET_YAW_SPEED, M.MAV_CMD_NAV_SCRIPT_TIME, M.MAV_CMD_NAV_ATTITUDE_TIME})


def is_nav_command(command: int) -> bool:
    """ArduPilot's rule for a navigation command (AP_Mission::is_nav_cmd)."""
    return command <= _NAV_LAST or command in _NAV_EXTRA


# ArduCopter ModeAuto's submode while each command runs (mode_auto.cpp: do_nav_wp, do_loiter_time
# and do_loiter_unlimited call wp_start (WP); do_land flies to its location in WP first, then
# land_start (LAND); do_circle moves to the edge first (CIRCLE_MOVE_TO_EDGE); takeoff_start,
# rtl_start, do_loiter_to_alt set their own).
_SUBMODES = {M.MAV_CMD_NAV_WAYPOINT: "wp", M.MAV_CMD_NAV_SPLINE_WAYPOINT: "wp", M.MAV_CMD_NAV_LOITER_TIME: "wp",
             M.MAV_CMD_NAV_LOITER_UNLIM: "wp", M.MAV_CMD_NAV_TAKEOFF: "takeoff",
             M.MAV_CMD_NAV_RETURN_TO_LAUNCH: "rtl", M.MAV_CMD_NAV_LOITER_TURNS: "circle",
             M.MAV_CMD_NAV_LOITER_TO_ALT: "loiter_to_alt", M.MAV_CMD_NAV_PAYLOAD_PLACE: "nav_payload_place"}


def ardupilot_submode(command: int, *, descending: bool = False) -> str:
    """ArduCopter AUTO's submode while ``command`` runs; a NAV_LAND is "wp" while it flies to its
    location and "land" once it descends (``descending``)."""
    if command == M.MAV_CMD_NAV_LAND:
        return "land" if descending else "wp"
    return _SUBMODES.get(command, "wp")


@dataclass(frozen=True)
class SwapRule:
    """One autopilot's response to a mission replaced during AUTO (module docstring)."""

    name: str
    compared_nav_commands: int | None  # ArduPilot: the next 3 nav commands; None: any change counts
    restart_submodes: frozenset[str] | None  # submodes in which a change restarts the item; None: all
    statustext: tuple[int, str] | None  # (severity, text) sent when it restarts
    # PX4: the new item flown at once from where the vehicle is, its trajectory carried on, so the old
    # velocity is brought round while it slows (AutoMode._px4_stop_for_swap; no stop of its own first)
    decelerate_first: bool
    set_current_same_seq_restarts: bool  # MISSION_SET_CURRENT to the seq being flown restarts it
    # the restarted leg starts at the stopping point of the current motion (ArduPilot, see
    # stopping_distance_m), not where the vehicle is: it flies on before it turns
    restart_from_stopping_point: bool = False
    # a new list that ends before the item being flown: ArduPilot flies on the command it has loaded
    # (its restart fails, see mission_replaced); otherwise the mission ends at once
    past_end_keeps_flying: bool = False
    past_end_text: tuple[int, str] | None = None  # sent then, in a restart submode
    # PX4: the upload's item flagged current becomes the current seq (mavlink_mission.cpp, sitl/
    # mission_protocol.py current_from_upload) and onMissionUpdate sets the items from it: the
    # restart is at that seq, not at the stale item's (which a shorter new list may not have)
    restart_at_uploaded_current: bool = False


ARDUPILOT = SwapRule(name="ardupilot", compared_nav_commands=3, restart_submodes=frozenset({"wp"}),
                     statustext=(M.MAV_SEVERITY_CRITICAL, "Auto mission changed, restarted command"),
                     decelerate_first=False, set_current_same_seq_restarts=True,
                     restart_from_stopping_point=True, past_end_keeps_flying=True,
                     past_end_text=(M.MAV_SEVERITY_CRITICAL, "Auto mission changed but failed to restart command"))
PX4 = SwapRule(name="px4", compared_nav_commands=None, restart_submodes=None, statustext=None,
               decelerate_first=True, set_current_same_seq_restarts=False, restart_at_uploaded_current=True)
RULES = {rule.name: rule for rule in (ARDUPILOT, PX4)}


@dataclass(frozen=True)
class SwapDecision:
    """What the AUTO mode does after a mission upload completed while it flew ``seq``."""

    restart: bool  # start item ``seq`` of the new list now (the vehicle leaves the stale leg)
    seq: int  # the current item afterwards: unchanged on both autopilots (MISSION_CURRENT stays)
    statustext: tuple[int, str] | None = None
    decelerate_first: bool = False
    from_stopping_point: bool = False  # the new leg's origin is the stopping point (SwapRule)
    ends: bool = False  # nothing at ``seq`` in the new list and the mission ends now


def item_content(item) -> tuple:
    """An item as ArduPilot compares it: every field (the seq too) but the ``current`` flag, which
    is upload metadata, not part of the stored command."""
    return tuple(getattr(item, f.name) for f in fields(item) if f.name != "current")


def upcoming_nav(items: Sequence, seq: int, count: int) -> tuple:
    """The contents of the next ``count`` nav items from ``seq`` on (fewer at the end of the list).
    DO_JUMP is not followed (AP_Mission::get_next_cmd does follow it; our missions have none)."""
    found = []
    for item in items[seq:]:
        if len(found) == count:
            break
        if is_nav_command(item.command):
            found.append(item_content(item))
    return tuple(found)


def mission_replaced(rule: SwapRule, old_items: Sequence, new_items: Sequence, seq: int, submode: str) -> SwapDecision:
    """The decision for a mission replaced by ``new_items`` while AUTO flew item ``seq`` of
    ``old_items`` in ``submode`` ("wp", "takeoff", "land", "loiter", "rtl", ...). The items are
    records with the fields of a MISSION_ITEM_INT (seq, frame, command, params, x, y, z, ...)."""
    in_submode = rule.restart_submodes is None or submode in rule.restart_submodes
    if seq >= len(new_items):
        # Nothing at the current index. ArduPilot 4.5.7: the change detector reports the change,
        # restart_current_nav_cmd refuses an index >= num_commands (AP_Mission.cpp:645, "failed to
        # restart", mode_auto.cpp:108) and the command loaded in memory (_nav_cmd) flies on to its
        # end, when advance_current_nav_cmd finds nothing after it and the mission completes
        # (AP_Mission.cpp:338-340); a MISSION_SET_CURRENT meanwhile starts the item it names.
        if not rule.past_end_keeps_flying:
            return SwapDecision(restart=False, seq=seq, ends=True)
        return SwapDecision(restart=False, seq=seq, statustext=rule.past_end_text if in_submode else None)
    if rule.compared_nav_commands is None:
        changed = [item_content(i) for i in old_items] != [item_content(i) for i in new_items]
    else:
        n = rule.compared_nav_commands
        changed = upcoming_nav(old_items, seq, n) != upcoming_nav(new_items, seq, n)
    if not (changed and in_submode):
        return SwapDecision(restart=False, seq=seq)
    return SwapDecision(restart=True, seq=seq, statustext=rule.statustext, decelerate_first=rule.decelerate_first,
                        from_stopping_point=rule.restart_from_stopping_point)


# ArduCopter's PSC_POSXY_P default (AC_PosControl.h POSCONTROL_POS_XY_P 1.0)
ARDUPILOT_POS_XY_P = 1.0


def stopping_distance_m(speed_m_s: float, accel_m_s2: float, pos_p: float = ARDUPILOT_POS_XY_P) -> float:
    """How far ArduPilot's stopping point lies ahead at ``speed_m_s``.

    The restart of a changed mission item (ModeAuto::run -> restart_current_nav_cmd -> do_nav_wp)
    calls AC_WPNav::set_wp_destination, which re-initialises an interrupted leg
    (AC_WPNav.cpp:294 ``if (!is_active() || !_flags.reached_destination) wp_and_spline_init``):
    origin, destination and the position target go to the stopping point
    (AC_WPNav.cpp:193-195, AC_PosControl::init_xy_controller_stopping_point, AC_PosControl.cpp:470-476),
    so the new leg starts there, from rest. The distance is AP_Math/control.cpp
    inv_sqrt_controller(v, PSC_POSXY_P, WPNAV_ACCEL): v / p below the linear speed accel / p,
    else accel / (2 p^2) + v^2 / (2 accel). At 6.1 m/s with the defaults (p 1, 2.5 m/s^2): 8.7 m;
    real 4.5.7 flew on ~7-11 m at ~6 m/s before it turned (docs/swap-measurements.md)."""
    if speed_m_s <= 0.0 or accel_m_s2 <= 0.0:
        return 0.0
    return inv_sqrt_controller(speed_m_s, pos_p, accel_m_s2)


def set_current_restarts(rule: SwapRule, flying_seq: int, requested_seq: int) -> bool:
    """Whether MISSION_SET_CURRENT ``requested_seq`` while AUTO flies ``flying_seq`` starts that
    item afresh (both autopilots do for another seq; only ArduPilot for the same one)."""
    return requested_seq != flying_seq or rule.set_current_same_seq_restarts
