"""The MAVLink command protocol (COMMAND_LONG / COMMAND_INT -> COMMAND_ACK), and the commands a
mission flight needs: mode, arm, take off, start the mission, RTL, land, brake, message rates.

Per mavlink.io/en/services/command.html: a command is resent when no COMMAND_ACK arrives within the
timeout, COMMAND_LONG's ``confirmation`` counts the retransmissions, IN_PROGRESS means "keep
waiting, do not resend", and any result but ACCEPTED is a refusal, reported by its MAV_RESULT name
with the STATUSTEXTs the vehicle sent meanwhile (they say why: "PreArm: ...").
"""
from __future__ import annotations

import math
import re
import time
from typing import Callable

from ..errors import CommandRejected, LinkTimeout
from .connection import ARDUPILOT, PX4, MavlinkClient, encode_mode, mavlink2

COMMAND_TIMEOUT_S = 1.5
COMMAND_RETRIES = 5
IN_PROGRESS_TIMEOUT_S = 30.0
EXPLAIN_GRACE_S = 0.3  # wait this long after a refusal for the STATUSTEXT that explains it

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
IN_PROGRESS = mavlink2.MAV_RESULT_IN_PROGRESS
TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
FAILED = mavlink2.MAV_RESULT_FAILED


def result_name(result: int) -> str:
    entry = mavlink2.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_RESULT({result})"


def command_name(command: int) -> str:
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD({command})"


def _explain(client: MavlinkClient, mark: int) -> str:
    texts = client.statustexts_since(mark)
    if not texts:
        time.sleep(EXPLAIN_GRACE_S)
        texts = client.statustexts_since(mark)
    return f" ({'; '.join(texts[-3:])})" if texts else ""


def _run(client: MavlinkClient, command: int, encode, *, label: str, timeout_s: float,
         retries: int, in_progress_timeout_s: float, raise_on_refusal: bool = True,
         already_done: Callable[[], bool] | None = None):
    """Send ``encode(attempt)`` until a COMMAND_ACK for ``command`` arrives; return the ack.

    A refusal that answers a retransmission may mean the first copy worked and its ACK was lost
    (a second takeoff is refused once flying): ``already_done()`` then decides."""
    mark = client.statustext_mark()
    with client.listen(["COMMAND_ACK"], lambda m: m.command == command) as inbox:
        for attempt in range(retries + 1):
            client.send(encode(attempt))
            try:
                ack = inbox.get(timeout_s, what=f"COMMAND_ACK for {label}")
            except LinkTimeout:
                continue
            deadline = time.monotonic() + in_progress_timeout_s
            while ack.result == IN_PROGRESS:
                ack = inbox.get(max(0.0, deadline - time.monotonic()),
                                what=f"final COMMAND_ACK for {label} (still in progress)")
            if ack.result != ACCEPTED and attempt > 0 and already_done is not None and already_done():
                return ack
            if ack.result != ACCEPTED and raise_on_refusal:
                name = result_name(ack.result)
                raise CommandRejected(f"{label} refused: {name}{_explain(client, mark)}", name)
            return ack
    raise LinkTimeout(f"no COMMAND_ACK for {label} from {client.endpoint.text} after "
                      f"{retries + 1} tries of {timeout_s:g} s")


def command_long(client: MavlinkClient, command: int, params=(), *, label: str | None = None,
                 timeout_s: float = COMMAND_TIMEOUT_S, retries: int = COMMAND_RETRIES,
                 in_progress_timeout_s: float = IN_PROGRESS_TIMEOUT_S, raise_on_refusal: bool = True,
                 already_done: Callable[[], bool] | None = None):
    """COMMAND_LONG with up to 7 params; returns the COMMAND_ACK (CommandRejected if refused)."""
    p = list(params) + [0.0] * (7 - len(params))

    def encode(attempt: int):
        return client.conn.mav.command_long_encode(client.target_system, client.target_component,
                                                   command, min(attempt, 255), *p)

    return _run(client, command, encode, label=label or command_name(command), timeout_s=timeout_s,
                retries=retries, in_progress_timeout_s=in_progress_timeout_s,
                raise_on_refusal=raise_on_refusal, already_done=already_done)


def command_int(client: MavlinkClient, command: int, *, frame: int, params=(), x: int = 0, y: int = 0,
                z: float = 0.0, label: str | None = None, timeout_s: float = COMMAND_TIMEOUT_S,
                retries: int = COMMAND_RETRIES, in_progress_timeout_s: float = IN_PROGRESS_TIMEOUT_S):
    """COMMAND_INT (positions in degE7); returns the COMMAND_ACK (CommandRejected if refused)."""
    p = list(params) + [0.0] * (4 - len(params))

    def encode(attempt: int):
        return client.conn.mav.command_int_encode(client.target_system, client.target_component,
                                                  frame, command, 0, 1, *p, x, y, z)

    return _run(client, command, encode, label=label or command_name(command), timeout_s=timeout_s,
                retries=retries, in_progress_timeout_s=in_progress_timeout_s)


def wait_mode(client: MavlinkClient, mode: str, timeout_s: float) -> bool:
    """True once a HEARTBEAT shows ``mode`` (False after ``timeout_s``; the ack already said yes)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if client.mode == mode:
            return True
        time.sleep(0.02)
    return client.mode == mode


def set_mode(client: MavlinkClient, mode: str, *, confirm_s: float = 0.0) -> None:
    """DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and the autopilot's encoding of ``mode``
    (ArduPilot custom_mode number; PX4 main and sub mode)."""
    base, main, sub = encode_mode(client.autopilot, mode)
    command_long(client, mavlink2.MAV_CMD_DO_SET_MODE, (base, main, sub), label=f"mode {mode}")
    if confirm_s > 0:
        wait_mode(client, mode, confirm_s)


def set_role_mode(client: MavlinkClient, role: str, **kwargs) -> str:
    """set_mode by role (guided, auto, loiter, brake, rtl, land); returns the mode name used."""
    mode = client.mode_name(role)
    set_mode(client, mode, **kwargs)
    return mode


# Refusals that only mean "not ready yet" (estimator settling, no home yet); others are final.
NOT_READY_TEXT = re.compile(r"waiting|need position|not ready|unstable|initiali[sz]|estimat|ekf|home|gps"
                            r"|gyros inconsistent|accels inconsistent",
                            re.IGNORECASE)
ARM_WAIT_S = 15.0  # any FAILED / TEMPORARILY_REJECTED is retried this long
ARM_NOT_READY_WAIT_S = 60.0  # ... and "not ready yet" this long (PX4 settles ~38 s after boot)


def arm(client: MavlinkClient, *, wait_s: float = ARM_WAIT_S, not_ready_wait_s: float = ARM_NOT_READY_WAIT_S,
        retry_period_s: float = 0.5) -> None:
    """Arm, retrying TEMPORARILY_REJECTED (PX4 just after an upload or mode change) and FAILED for
    ``wait_s``, and for up to ``not_ready_wait_s`` while the vehicle says it is not ready yet
    ("AHRS: waiting for home", "Need Position Estimate", "vertical velocity unstable")."""
    start = time.monotonic()
    mark = client.statustext_mark()
    while True:
        ack = command_long(client, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1,), label="arm",
                           raise_on_refusal=False)
        if ack.result == ACCEPTED:
            return
        waited = time.monotonic() - start
        texts = client.statustexts_since(mark)
        # Any reason given since the first try counts: ArduPilot sends its PreArm reasons, then
        # unrelated texts ("Field Elevation Set: 584m", seen on 4.5.7 SITL) after them.
        not_ready = ack.result == TEMPORARILY_REJECTED or any(NOT_READY_TEXT.search(text) for text in texts)
        retry = ack.result in (TEMPORARILY_REJECTED, FAILED) and (
            waited < wait_s or (not_ready and waited < max(wait_s, not_ready_wait_s)))
        if not retry:
            name = result_name(ack.result)
            raise CommandRejected(f"arm refused: {name}{_explain(client, mark)}", name)
        time.sleep(retry_period_s)


def disarm(client: MavlinkClient, *, force: bool = False) -> None:
    command_long(client, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (0, 21196 if force else 0),
                 label="disarm")


def takeoff(client: MavlinkClient, altitude_m: float, *, home_amsl_m: float | None = None) -> None:
    """NAV_TAKEOFF. ArduPilot takes ``altitude_m`` above home; PX4 wants AMSL (``home_amsl_m`` + alt)."""
    if client.autopilot == PX4:
        if home_amsl_m is None:
            raise ValueError("PX4 takeoff needs home_amsl_m")
        params = (-1, 0, 0, math.nan, math.nan, math.nan, home_amsl_m + altitude_m)
    else:
        params = (0, 0, 0, 0, 0, 0, altitude_m)
    command_long(client, mavlink2.MAV_CMD_NAV_TAKEOFF, params, label="takeoff",
                 already_done=lambda: _climbing(client))


def _climbing(client: MavlinkClient, *, within_s: float = 1.0) -> bool:
    """Armed and off the ground (the first takeoff worked), seen within ``within_s``."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        msg = client.latest.get("GLOBAL_POSITION_INT")
        if client.armed and msg is not None and msg.relative_alt >= 100:  # 0.1 m, in mm
            return True
        time.sleep(0.02)
    return False


def start_mission(client: MavlinkClient, first: int = 0, last: int = 0) -> None:
    command_long(client, mavlink2.MAV_CMD_MISSION_START, (first, last), label="mission start")


def return_to_launch(client: MavlinkClient) -> None:
    command_long(client, mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, (), label="RTL")


def land(client: MavlinkClient) -> None:
    command_long(client, mavlink2.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, 0, 0, 0), label="land")


def brake(client: MavlinkClient) -> str:
    """Stop where it is: BRAKE on ArduPilot, HOLD (AUTO.LOITER) on PX4. Returns the mode used."""
    return set_role_mode(client, "brake")


def loiter(client: MavlinkClient) -> str:
    return set_role_mode(client, "loiter")


def set_message_interval(client: MavlinkClient, message_id: int, rate_hz: float) -> bool:
    """SET_MESSAGE_INTERVAL; falls back to REQUEST_DATA_STREAM for autopilots that refuse it.
    Returns True if the vehicle accepted the interval itself."""
    interval_us = -1 if rate_hz <= 0 else int(1e6 / rate_hz)
    ack = command_long(client, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (message_id, interval_us),
                       label=f"message interval {message_id}", raise_on_refusal=False)
    if ack.result == ACCEPTED:
        return True
    client.send(client.conn.mav.request_data_stream_encode(
        client.target_system, client.target_component, mavlink2.MAV_DATA_STREAM_ALL,
        max(1, int(rate_hz)), 1))
    return False


def request_message(client: MavlinkClient, message_id: int, *, timeout_s: float = 3.0):
    """MAV_CMD_REQUEST_MESSAGE and wait for that message (LinkTimeout if it never comes)."""
    kind = mavlink2.mavlink_map[message_id].msgname
    with client.listen([kind]) as inbox:
        command_long(client, mavlink2.MAV_CMD_REQUEST_MESSAGE, (message_id,),
                     label=f"request {kind}")
        return inbox.get(timeout_s, what=kind)


def home_position(client: MavlinkClient, *, timeout_s: float = 30.0,
                  retry_period_s: float = 0.5) -> tuple[float, float, float]:
    """Home (lat_deg, lon_deg, alt_m AMSL) from HOME_POSITION. A vehicle just booted has no home
    until its position estimate is ready (the request is refused): ask again until ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        msg = client.latest.get("HOME_POSITION")
        if msg is not None:
            return msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0
        try:
            msg = request_message(client, mavlink2.MAVLINK_MSG_ID_HOME_POSITION,
                                  timeout_s=min(3.0, max(0.1, deadline - time.monotonic())))
            return msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0
        except (CommandRejected, LinkTimeout) as error:
            if time.monotonic() + retry_period_s >= deadline:
                raise LinkTimeout(f"no home position from {client.endpoint.text} within {timeout_s:g} s "
                                  f"(last answer: {error})") from None
        time.sleep(retry_period_s)


def autopilot_label(client: MavlinkClient) -> str:
    return "ArduPilot" if client.autopilot == ARDUPILOT else "PX4"
