"""The MAVSDK backend of :class:`~habc_mission.link.protocol.VehicleClient`, through MAVSDK 4.x
(the native ``mavsdk`` package: MissionRaw, Action, Telemetry, MavlinkDirect; no gRPC server).

    MavsdkClient.connect(conn_str, *, timeout_s) -> MavsdkClient

MAVSDK's high-level Mission plugin fails on ArduPilot, so missions go through MissionRaw exactly as
planned (home at seq 0 on ArduPilot, one item with current=1 as MissionRaw requires). MAVSDK has
no MAVLink 2 signing: asking for it is an InputError. The track comes from GLOBAL_POSITION_INT through
MAVSDK's MavlinkDirect plugin, for the vehicle's own time_boot_ms (Telemetry.position has no timestamp).
"""
from __future__ import annotations

import json
import logging
import math
import queue
import threading
import time
from dataclasses import replace

try:
    import mavsdk
    from mavsdk.plugins.action import Action, ActionError
    from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
    from mavsdk.plugins.mission_raw import MissionItem as RawItem
    from mavsdk.plugins.mission_raw import MissionRaw, MissionRawError
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry
except ImportError as error:  # pragma: no cover - depends on the install
    raise ImportError(f"--backend mavsdk needs MAVSDK 4.x: pip install 'mavsdk>=4' ({error})") from error

from .. import validate
from ..errors import CommandRejected, InputError, LinkError, LinkTimeout, MissionRejected
from . import steps
from .connection import (ARDUPILOT, GCS_COMPONENT_ID, GCS_SYSTEM_ID, MODE_ROLES, PX4, Endpoint, encode_mode,
                         mavlink2, parse_connection)
from .items import FENCE, MISSION, RALLY, MissionItem
from .mission_protocol import TYPE_NAMES, mission_result_name
from .protocol import EventStream, FlightEvent, fence_breach_text, has_fix

MISSION_MODE = "MISSION"
# MissionRaw transfers, when MAVSDK's own retries run out on a lossy link: through
# tests/link/lossy_proxy.py at 20 % loss, 5 % doubled, 5 % reordered, 38 uploads of case6's items to
# the emulator's ArduPilot (proxy seeds 0-24 and 0-12, a quiet machine) needed 0-3 TIMEOUT transfers
# (median 0, ~3 s each); a fresh-clone CI run under load needed more than 5 (session 9). 10 keeps a
# dead link's failure within ~30 s; the heartbeat watch finds a dead link sooner.
TRANSFER_ATTEMPTS = 10
# MAVSDK 4.1 ends an upload at every INVALID_SEQUENCE, ArduPilot's answer to a doubled or late item,
# while ArduPilot keeps the upload open and restarts it on the same partner's next MISSION_COUNT
# (MissionItemProtocol.cpp:248-251, 64-76): through tests/link/lossy_proxy.py at 20 % loss, 5 %
# doubled, 5 % reordered, 30 uploads of case6's 8 items to the emulator's ArduPilot took 1-18
# transfers (median 2). Each restart costs one transfer (~0.3 s there), so many more are allowed
# than for a timeout.
INVALID_SEQUENCE_ATTEMPTS = 40
# Between tries after a PROTOCOL_ERROR (PX4 busy with a transfer), from the second on: the
# TRANSFER_ATTEMPTS - 2 waits (6 s) outlast PX4's 5 s protocol timeout (mavlink_mission.h:72), which
# ends another partner's stale transfer
BUSY_RETRY_S = 0.75
RETRYABLE = ("TIMEOUT", "PROTOCOL_ERROR", "BUSY", "TRANSFER_CANCELLED", "INVALID_SEQUENCE")
GUIDED_STABLE_S = 2.0  # ArduPilot: GUIDED must hold this long before arming (see _set_guided)
GUIDED_TIMEOUT_S = 60.0  # real ArduCopter refuses GUIDED ~20 s after boot, until its EKF has a position
ARM_WAIT_S = 15.0  # any refusal is retried this long
ARM_NOT_READY_WAIT_S = 60.0  # ... and "not ready yet" this long
POSITION_RATE_HZ = 10.0
ACK_TIMEOUT_S = 1.5
ACK_RETRIES = 5
MODE_CONFIRM_S = 3.0


def connection_to_mavsdk_url(conn_str: str) -> str:
    """Our pymavlink connection string as a MAVSDK URL (udpin://, udpout://, tcpout://, serial://)."""
    return endpoint_to_mavsdk_url(parse_connection(conn_str))


def endpoint_to_mavsdk_url(endpoint: Endpoint) -> str:
    kind = endpoint.kind
    if kind == "serial":
        return f"serial://{endpoint.device}:{endpoint.baud}"
    scheme = {"udp": "udpin", "udpin": "udpin", "udpout": "udpout", "tcp": "tcpout",
              "tcpin": "tcpin"}.get(kind)
    if scheme is None:
        raise InputError(f"connection {endpoint.text!r}: MAVSDK has no equivalent of {kind}:")
    return f"{scheme}://{endpoint.host}:{endpoint.port}"


def _to_raw(item: MissionItem):
    return RawItem(seq=item.seq, frame=item.frame, command=item.command, current=item.current,
                   autocontinue=item.autocontinue, param1=item.param1, param2=item.param2,
                   param3=item.param3, param4=item.param4, x=int(item.x), y=int(item.y), z=item.z,
                   mission_type=item.mission_type)


def _from_raw(raw, mission_type: int) -> MissionItem:
    return MissionItem(seq=raw.seq, frame=raw.frame, command=raw.command, current=raw.current,
                       autocontinue=raw.autocontinue, param1=raw.param1, param2=raw.param2,
                       param3=raw.param3, param4=raw.param4, x=raw.x, y=raw.y, z=raw.z,
                       mission_type=mission_type)


_LOG = logging.getLogger("habc_mission.mavsdk")


def _route_mavsdk_log(mavsdk) -> None:
    """MAVSDK prints its log to stdout; send it to Python logging instead (debug and info at DEBUG)."""
    levels = {0: logging.DEBUG, 1: logging.DEBUG, 2: logging.WARNING, 3: logging.ERROR}

    def handler(level, message, file, line) -> bool:
        _LOG.log(levels.get(int(level), logging.INFO), "%s", message)
        return True

    mavsdk.log_subscribe(handler)


def _flight_mode_name(mode) -> str:
    name = getattr(mode, "name", str(mode))
    return {"RETURN_TO_LAUNCH": "RTL"}.get(name, name)


class MavsdkClient:
    """VehicleClient over MAVSDK; build it with :meth:`connect`."""

    def __init__(self, endpoint: Endpoint, sdk, system):
        self.endpoint = endpoint
        self._sdk = sdk
        self.system = system
        self.action = Action(system)
        self.mission_raw = MissionRaw(system)
        self.telemetry = Telemetry(system)
        self._direct = None
        kind = system.autopilot_type().name
        self.autopilot = PX4 if kind == "PX4" else ARDUPILOT

    @classmethod
    def connect(cls, conn_str: str, *, timeout_s: float = 10.0, signing_key: bytes | None = None) -> "MavsdkClient":
        if signing_key is not None:
            raise InputError("--backend mavsdk cannot sign: MAVSDK has no MAVLink 2 signing "
                             "(use --backend pymavlink with --signing-key-file)")
        endpoint = parse_connection(conn_str)
        url = endpoint_to_mavsdk_url(endpoint)
        _route_mavsdk_log(mavsdk)
        config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        sdk = mavsdk.Mavsdk(config)
        result = sdk.add_any_connection(url)
        if result != mavsdk.ConnectionResult.SUCCESS:
            sdk.destroy()
            raise LinkError(f"cannot open {endpoint.text} ({url}) with MAVSDK: {result.name}")
        system = sdk.first_autopilot(timeout_s)
        if system is None:
            sdk.destroy()
            raise LinkTimeout(f"no heartbeat from {endpoint.text} within {timeout_s:g} s (MAVSDK)")
        return cls(endpoint, sdk, system)

    def close(self) -> None:
        try:
            self._sdk.destroy()
        except Exception:  # noqa: BLE001 - teardown must not mask the real outcome
            pass

    def __enter__(self) -> "MavsdkClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def home_is_item_zero(self) -> bool:
        return self.autopilot == ARDUPILOT

    @property
    def mission_mode(self) -> str:
        return MISSION_MODE

    @property
    def armed(self) -> bool:
        try:
            return bool(self.telemetry.armed())
        except Exception:  # noqa: BLE001 - nothing received yet
            return False

    # ----- vehicle state
    def home(self, *, timeout_s: float = 30.0) -> tuple[float, float, float]:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                h = self.telemetry.home()
                if not math.isnan(h.latitude_deg):
                    return h.latitude_deg, h.longitude_deg, h.absolute_altitude_m
            except Exception:  # noqa: BLE001 - not received yet
                pass
            if time.monotonic() > deadline:
                raise LinkTimeout(f"no home position from {self.endpoint.text} within {timeout_s:g} s")
            time.sleep(0.05)

    def latest_position(self) -> FlightEvent | None:
        try:
            p = self.telemetry.position()
        except Exception:  # noqa: BLE001 - nothing received yet
            return None
        if math.isnan(p.latitude_deg) or (p.latitude_deg == 0.0 and p.longitude_deg == 0.0):
            return None
        return FlightEvent("position", lat_deg=p.latitude_deg, lon_deg=p.longitude_deg,
                           rel_alt_m=p.relative_altitude_m, alt_m=p.absolute_altitude_m)

    def seconds_since_heartbeat(self) -> float:
        # MAVSDK hides heartbeats; it reports the link lost through is_connected.
        try:
            return 0.0 if self.system.is_connected() else 1e9
        except Exception:  # noqa: BLE001
            return 1e9

    # ----- missions
    def upload(self, items: list[MissionItem], *, mission_type: int = MISSION) -> None:
        items = validate.mission_items(items, TYPE_NAMES[mission_type])
        items = [replace(item, seq=i, mission_type=mission_type) for i, item in enumerate(items)]
        if mission_type == MISSION and items and not any(i.current for i in items):
            items[0] = replace(items[0], current=1)  # MissionRaw wants exactly one current item
        raw = [_to_raw(item) for item in items]
        method = {MISSION: self.mission_raw.upload_mission, FENCE: self.mission_raw.upload_geofence,
                  RALLY: self.mission_raw.upload_rally_points}[mission_type]
        failures: dict[str, int] = {}
        while True:
            try:
                method(raw)
                return
            except MissionRawError as error:
                name = error.result.name
                if name not in RETRYABLE:
                    raise MissionRejected(f"vehicle rejected the upload (MAVSDK {name})", name) from None
                failures[name] = failures.get(name, 0) + 1
                allowed = INVALID_SEQUENCE_ATTEMPTS if name == "INVALID_SEQUENCE" else TRANSFER_ATTEMPTS
                if failures[name] >= allowed:
                    raise LinkTimeout(f"upload to {self.endpoint.text} failed {sum(failures.values())} times "
                                      f"(MAVSDK {name})") from None
                if name == "PROTOCOL_ERROR":
                    self._end_our_open_transfer(mission_type, wait=failures[name] > 1)
                # MAVSDK gave up on a lossy link: start the transfer again

    def _end_our_open_transfer(self, mission_type: int, *, wait: bool) -> None:
        """After MAVSDK's PROTOCOL_ERROR, PX4's MISSION_ACK(ERROR) to MISSION_COUNT while a transfer
        is open ("WPM: IGN MISSION_COUNT: Busy", mavlink_mission.cpp:1012-1018): a download of ours
        whose final MISSION_ACK was lost stays open until PX4's 5 s protocol timeout, and MAVSDK's
        retries at once met it each time (10 in 0.01 s on the emulator's PX4). MISSION_ACK
        (OPERATION_CANCELLED) from us, its partner, ends it (:634-650); another partner's transfer
        is not ended by it (partner check, :635), so the tries after the first wait BUSY_RETRY_S each."""
        try:
            self._send("MISSION_ACK", {"type": mavlink2.MAV_MISSION_OPERATION_CANCELLED, "mission_type": mission_type})
        except Exception:  # noqa: BLE001 - best effort: the retry's own answer tells
            pass
        if wait:
            time.sleep(BUSY_RETRY_S)

    def download(self, *, mission_type: int = MISSION, expect_count: int | None = None) -> list[MissionItem]:
        method = {MISSION: self.mission_raw.download_mission, FENCE: self.mission_raw.download_geofence,
                  RALLY: self.mission_raw.download_rallypoints}[mission_type]
        for attempt in range(4):
            try:
                raw = method()
            except MissionRawError as error:
                name = error.result.name
                if (name == "NO_MISSION_AVAILABLE" and expect_count or name in RETRYABLE) and attempt < 3:
                    time.sleep(0.5)
                    continue
                if name == "NO_MISSION_AVAILABLE":
                    return []
                raise MissionRejected(f"download failed (MAVSDK {name})", name) from None
            items = [_from_raw(r, mission_type) for r in raw]
            if items or not expect_count:
                return items
            time.sleep(0.5)
        return items

    def upload_verified(self, items: list[MissionItem], *, mission_type: int = MISSION) -> str:
        return steps.upload_verified(self, items, mission_type=mission_type)

    def clear(self, *, mission_type: int = MISSION) -> None:
        """MISSION_CLEAR_ALL of ``mission_type`` (MissionRaw clears only the mission), until MISSION_ACK."""
        what = TYPE_NAMES[mission_type]
        ack = self._exchange("MISSION_CLEAR_ALL", {"mission_type": mission_type}, "MISSION_ACK",
                             lambda f: f.get("mission_type", MISSION) == mission_type, what=f"{what} clear ack")
        if ack["type"] != mavlink2.MAV_MISSION_ACCEPTED:
            name = mission_result_name(ack["type"])
            raise MissionRejected(f"vehicle refused to clear its {what}: {name}", name)

    def set_current(self, seq: int) -> None:
        try:
            self.mission_raw.set_current_mission_item(seq)
        except MissionRawError as error:
            raise CommandRejected(f"set current item {seq} refused: {error.result.name} (MAVSDK)",
                                  error.result.name) from None

    def enable_fence(self) -> bool:
        """ArduPilot: FENCE_ENABLE=1 through the Param plugin (PX4 enforces an uploaded fence itself)."""
        if self.autopilot != ARDUPILOT:
            return False
        try:
            Param(self.system).set_param_int("FENCE_ENABLE", 1)
        except Exception:  # noqa: BLE001 - reported as not enabled
            return False
        return True

    # ----- commands
    def request_telemetry(self) -> None:
        """The streams a flight needs: real ArduPilot sends almost nothing until asked, and MAVSDK
        asks only for what Telemetry.set_rate_* names."""
        for message_id, hz in ((mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, POSITION_RATE_HZ),
                               (mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT, 2.0),
                               (mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0),
                               (mavlink2.MAVLINK_MSG_ID_FENCE_STATUS, 2.0),
                               (mavlink2.MAVLINK_MSG_ID_HOME_POSITION, 0.5)):
            self.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (message_id, 1e6 / hz))

    def set_mode(self, role: str) -> None:
        if role not in MODE_ROLES[self.autopilot]:
            raise ValueError(f"mode role {role!r}")
        if role == "guided" and self.autopilot == ARDUPILOT:
            self._set_guided(timeout_s=GUIDED_TIMEOUT_S)
            return
        actions = {"brake": self.brake, "loiter": self.brake, "rtl": self.return_to_launch, "land": self.land}
        if role in actions:
            actions[role]()
            return
        base, main, sub = encode_mode(self.autopilot, MODE_ROLES[self.autopilot][role])
        self.command_long(mavlink2.MAV_CMD_DO_SET_MODE, (base, main, sub))

    def arm(self, *, wait_s: float = ARM_WAIT_S, not_ready_wait_s: float = ARM_NOT_READY_WAIT_S) -> None:
        """Arm, retrying TEMPORARILY_REJECTED / BUSY (and FAILED on ArduPilot, whose PreArm reasons
        MAVSDK does not show) for ``not_ready_wait_s``, any other refusal for ``wait_s``."""
        start = time.monotonic()
        while True:
            try:
                self.action.arm()
                return
            except ActionError as error:
                name = error.result.name
                not_ready = name in ("TEMPORARILY_REJECTED", "BUSY") or (self.autopilot == ARDUPILOT
                                                                         and name == "FAILED")
                if time.monotonic() - start > (max(wait_s, not_ready_wait_s) if not_ready else wait_s):
                    raise CommandRejected(f"arm refused: {name} (MAVSDK)", name) from None
                time.sleep(0.5)

    def takeoff(self, altitude_m: float) -> None:
        self._act("set takeoff altitude", self.action.set_takeoff_altitude, float(altitude_m))
        self._act("takeoff", self.action.takeoff)

    def start_mission(self) -> None:
        """MissionRaw.start_mission: AUTO (ArduPilot) and MISSION_START."""
        try:
            self.mission_raw.start_mission()
        except MissionRawError as error:
            raise CommandRejected(f"mission start refused: {error.result.name} (MAVSDK)",
                                  error.result.name) from None

    def brake(self) -> None:
        self._act("hold", self.action.hold)

    def return_to_launch(self) -> None:
        self._act("RTL", self.action.return_to_launch)

    def land(self) -> None:
        self._act("land", self.action.land)

    def _act(self, label: str, call, *args) -> None:
        try:
            call(*args)
        except ActionError as error:
            name = error.result.name
            raise CommandRejected(f"{label} refused: {name} (MAVSDK)", name) from None

    def _set_guided(self, *, timeout_s: float) -> None:
        """DO_SET_MODE GUIDED (MAVSDK's Action has no mode setter), resent each second until
        Telemetry reports it for GUIDED_STABLE_S (MAVSDK calls ArduCopter's GUIDED OFFBOARD).
        MAVSDK arms in whatever mode the vehicle is in; real ArduCopter boots in STABILIZE, where
        NAV_TAKEOFF is refused (FAILED), and refuses GUIDED until its EKF has a position ("Mode
        change to GUIDED failed: requires position", 4.5.7 SITL ~20 s after boot)."""
        base, custom, _ = encode_mode(ARDUPILOT, "GUIDED")
        deadline = time.monotonic() + timeout_s
        guided_since = None
        while time.monotonic() < deadline:
            if self.telemetry.flight_mode().name != "OFFBOARD":
                guided_since = None
                self.command_long(mavlink2.MAV_CMD_DO_SET_MODE, (base, custom))
                time.sleep(1.0)
                continue
            guided_since = guided_since or time.monotonic()
            # Just after boot ArduPilot sets the RC mode switch's mode once it reads RC: GUIDED taken
            # before that is lost (seen: GUIDED, then STABILIZE 0.2 s later). It has to stay.
            if time.monotonic() - guided_since >= GUIDED_STABLE_S:
                return
            time.sleep(0.05)
        raise CommandRejected(f"vehicle did not switch to GUIDED within {timeout_s:g} s (MAVSDK)", "GUIDED")

    # ----- raw MAVLink through MavlinkDirect
    def direct(self):
        """The client's one MavlinkDirect plugin (raw messages both ways), made on first use."""
        if self._direct is None:
            self._direct = MavlinkDirect(self.system)
        return self._direct

    def _send(self, name: str, fields: dict) -> None:
        system_id = self.system.get_system_id()
        fields = {"target_system": system_id, "target_component": 1, **fields}
        self.direct().send_message(MavlinkMessage(message_name=name, system_id=GCS_SYSTEM_ID,
                                                  component_id=GCS_COMPONENT_ID, target_system_id=system_id,
                                                  target_component_id=1, fields_json=json.dumps(fields)))

    def command_long(self, command: int, params=()) -> None:
        """Send one COMMAND_LONG through MavlinkDirect (no ack awaited: callers watch the effect)."""
        values = [float(v) for v in params] + [0.0] * (7 - len(params))
        self._send("COMMAND_LONG", {"command": command, "confirmation": 0,
                                    **{f"param{n}": value for n, value in enumerate(values, start=1)}})

    def _exchange(self, name: str, fields: dict, answer: str, accept, *, what: str) -> dict:
        """Send ``name`` until an ``answer`` whose fields ``accept`` arrives (ACK_RETRIES resends)."""
        answers: queue.Queue = queue.Queue()

        def on_answer(message, _ud) -> None:
            try:
                got = json.loads(message.fields_json)
            except ValueError:
                return
            if accept(got):
                answers.put(got)

        direct = self.direct()
        handle = direct.subscribe_message(answer, on_answer)
        try:
            for _ in range(ACK_RETRIES + 1):
                self._send(name, fields)
                try:
                    return answers.get(timeout=ACK_TIMEOUT_S)
                except queue.Empty:
                    continue
        finally:
            direct.unsubscribe_message(handle)
        raise LinkTimeout(f"no {what} from {self.endpoint.text} within {ACK_RETRIES + 1} tries of "
                          f"{ACK_TIMEOUT_S:g} s (MAVSDK)")

    # ----- telemetry
    def open_events(self) -> EventStream:
        tel, mission, direct = self.telemetry, self.mission_raw, self.direct()
        state = {"armed": False, "mode": ""}
        lock = threading.Lock()
        handles: list[tuple] = []

        def close() -> None:
            for unsubscribe, handle in handles:
                try:
                    unsubscribe(handle)
                except Exception:  # noqa: BLE001
                    pass

        stream = EventStream(close)

        def put_state(**change) -> None:
            with lock:
                state.update(change)
                stream.put(FlightEvent("state", armed=state["armed"], mode=state["mode"]))

        def on_position(message, _ud) -> None:
            try:
                f = json.loads(message.fields_json)
                if has_fix(f["lat"], f["lon"]):
                    stream.put(FlightEvent("position", t_s=f["time_boot_ms"] / 1000.0, lat_deg=f["lat"] / 1e7,
                                           lon_deg=f["lon"] / 1e7, rel_alt_m=f["relative_alt"] / 1000.0,
                                           alt_m=f["alt"] / 1000.0))
            except (ValueError, KeyError, TypeError):
                pass

        def on_fence(message, _ud) -> None:
            try:
                f = json.loads(message.fields_json)
            except ValueError:
                return
            breached, was = bool(f.get("breach_status")), state.get("fence", False)
            state["fence"] = breached
            if breached and not was:
                stream.put(FlightEvent("text", text=fence_breach_text(f.get("breach_type", 0),
                                                                      f.get("breach_count", 0))))

        # GLOBAL_POSITION_INT through MavlinkDirect keeps the vehicle's own time_boot_ms
        # (Telemetry.position has no timestamp).
        handles.extend([
            (direct.unsubscribe_message, direct.subscribe_message("GLOBAL_POSITION_INT", on_position)),
            (direct.unsubscribe_message, direct.subscribe_message("FENCE_STATUS", on_fence)),
            (tel.unsubscribe_armed, tel.subscribe_armed(lambda armed, _ud: put_state(armed=bool(armed)))),
            (tel.unsubscribe_flight_mode,
             tel.subscribe_flight_mode(lambda mode, _ud: put_state(mode=_flight_mode_name(mode)))),
            (tel.unsubscribe_status_text,
             tel.subscribe_status_text(lambda text, _ud: stream.put(FlightEvent("text", text=text.text)))),
            (tel.unsubscribe_landed_state, tel.subscribe_landed_state(
                lambda landed, _ud: stream.put(FlightEvent("landed", on_ground=landed.name == "ON_GROUND")))),
            (mission.unsubscribe_mission_progress, mission.subscribe_mission_progress(
                lambda progress, _ud: stream.put(FlightEvent("current", seq=progress.current)))),
        ])
        return stream
