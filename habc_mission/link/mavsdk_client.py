"""The second client: the same small interface as the pymavlink backend, through MAVSDK 4.x
(the native ``mavsdk`` package: MissionRaw, Action, Telemetry; no gRPC server to start).

    MavsdkClient.connect(conn_str, *, timeout_s, time_scale=1.0) -> MavsdkClient
        .autopilot, .home(), .upload_verified(items, mission_type), .download(mission_type),
        .flight() -> FlightLink for link.flight.fly_mission, .close()

MAVSDK's high-level Mission plugin fails on ArduPilot, so missions go through MissionRaw exactly as
planned (home at seq 0 on ArduPilot, one item with current=1 as MissionRaw requires). MAVSDK has
no MAVLink 2 signing: asking for it is an InputError. The track comes from GLOBAL_POSITION_INT through
MAVSDK's MavlinkDirect plugin, for the vehicle's own time_boot_ms (Telemetry.position has no timestamp;
without MavlinkDirect its receive time scaled by ``time_scale``, the emulator's speedup, is used).
"""
from __future__ import annotations

import json
import logging
import math
import queue
import threading
import time
from dataclasses import replace

from .. import validate
from ..errors import CommandRejected, InputError, LinkError, LinkTimeout, MissionRejected
from .connection import (ARDUPILOT, GCS_COMPONENT_ID, GCS_SYSTEM_ID, PX4, Endpoint, encode_mode, mavlink2,
                         parse_connection)
from .flight import FlightEvent, has_fix
from .items import FENCE, MISSION, RALLY, MissionItem
from .mission_protocol import TYPE_NAMES, compare_items

MISSION_MODE = "MISSION"
TRANSFER_ATTEMPTS = 5  # MissionRaw transfers, when MAVSDK's own retries run out on a lossy link
RETRYABLE = ("TIMEOUT", "PROTOCOL_ERROR", "BUSY", "TRANSFER_CANCELLED")
GUIDED_STABLE_S = 2.0  # ArduPilot: GUIDED must hold this long before arming (see _set_guided)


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


def _import_mavsdk():
    try:
        import mavsdk  # noqa: F401
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mission_raw import MissionRaw
        from mavsdk.plugins.telemetry import Telemetry
    except ImportError as error:  # pragma: no cover - depends on the install
        raise InputError(f"--backend mavsdk needs MAVSDK 4.x: pip install 'mavsdk>=4' ({error})") from None
    return mavsdk, Action, MissionRaw, Telemetry


def _to_raw(item: MissionItem, raw_cls):
    return raw_cls(seq=item.seq, frame=item.frame, command=item.command, current=item.current,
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
    """MAVSDK-backed client; build it with :meth:`connect`."""

    def __init__(self, endpoint: Endpoint, sdk, system, *, time_scale: float = 1.0):
        mavsdk, Action, MissionRaw, Telemetry = _import_mavsdk()
        self.endpoint = endpoint
        self._sdk = sdk
        self.system = system
        self.time_scale = time_scale
        self.action = Action(system)
        self.mission_raw = MissionRaw(system)
        self.telemetry = Telemetry(system)
        kind = system.autopilot_type().name
        self.autopilot = PX4 if kind == "PX4" else ARDUPILOT

    @classmethod
    def connect(cls, conn_str: str, *, timeout_s: float = 10.0, signing_key: bytes | None = None,
                time_scale: float = 1.0) -> "MavsdkClient":
        if signing_key is not None:
            raise InputError("--backend mavsdk cannot sign: MAVSDK has no MAVLink 2 signing "
                             "(use --backend pymavlink with --signing-key-file)")
        endpoint = parse_connection(conn_str)
        url = endpoint_to_mavsdk_url(endpoint)
        mavsdk, *_ = _import_mavsdk()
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
        return cls(endpoint, sdk, system, time_scale=time_scale)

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

    # ----- missions
    def upload(self, items: list[MissionItem], *, mission_type: int = MISSION) -> None:
        from mavsdk.plugins.mission_raw import MissionItem as RawItem, MissionRawError
        items = validate.mission_items(items, TYPE_NAMES[mission_type])
        items = [replace(item, seq=i, mission_type=mission_type) for i, item in enumerate(items)]
        if mission_type == MISSION and items and not any(i.current for i in items):
            items[0] = replace(items[0], current=1)  # MissionRaw wants exactly one current item
        raw = [_to_raw(item, RawItem) for item in items]
        method = {MISSION: self.mission_raw.upload_mission, FENCE: self.mission_raw.upload_geofence,
                  RALLY: self.mission_raw.upload_rally_points}[mission_type]
        for attempt in range(TRANSFER_ATTEMPTS):
            try:
                method(raw)
                return
            except MissionRawError as error:
                name = error.result.name
                if name in RETRYABLE and attempt < TRANSFER_ATTEMPTS - 1:
                    continue  # MAVSDK gave up on a lossy link: start the transfer again
                if name in RETRYABLE:
                    raise LinkTimeout(f"upload to {self.endpoint.text} failed {TRANSFER_ATTEMPTS} times "
                                      f"(MAVSDK {name})") from None
                raise MissionRejected(f"vehicle rejected the upload (MAVSDK {name})", name) from None

    def download(self, *, mission_type: int = MISSION, expect_count: int | None = None) -> list[MissionItem]:
        from mavsdk.plugins.mission_raw import MissionRawError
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
                raise MissionRejected(f"download failed (MAVSDK {name})", name) from None
            items = [_from_raw(r, mission_type) for r in raw]
            if items or not expect_count:
                return items
            time.sleep(0.5)
        return items

    def upload_verified(self, items: list[MissionItem], *, mission_type: int = MISSION) -> str:
        self.upload(items, mission_type=mission_type)
        back = self.download(mission_type=mission_type, expect_count=len(items))
        sent = [replace(item, seq=i, mission_type=mission_type) for i, item in enumerate(items)]
        problems = compare_items(sent, back, home_at_zero=self.home_is_item_zero, autopilot=self.autopilot)
        if problems:
            raise MissionRejected(f"read back from the vehicle differs: {'; '.join(problems[:3])}",
                                  "VERIFY_MISMATCH")
        what = {MISSION: "", FENCE: "fence ", RALLY: "rally "}[mission_type]
        return f"uploaded {len(items)} {what}items, verified"

    def enable_fence(self) -> bool:
        """ArduPilot: FENCE_ENABLE=1 through the Param plugin (PX4 enforces an uploaded fence itself)."""
        if self.autopilot != ARDUPILOT:
            return False
        from mavsdk.plugins.param import Param
        try:
            Param(self.system).set_param_int("FENCE_ENABLE", 1)
        except Exception:  # noqa: BLE001 - reported as not enabled
            return False
        return True

    def flight(self) -> "MavsdkFlight":
        return MavsdkFlight(self)

    def direct(self):
        """The client's one MavlinkDirect plugin (raw messages both ways), made on first use."""
        if getattr(self, "_direct", None) is None:
            from mavsdk.plugins.mavlink_direct import MavlinkDirect
            self._direct = MavlinkDirect(self.system)
        return self._direct

    def command_long(self, command: int, params=()) -> None:
        """Send one COMMAND_LONG through MavlinkDirect (no ack awaited: callers watch the effect)."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage
        direct = self.direct()
        system_id = self.system.get_system_id()
        values = [float(v) for v in params] + [0.0] * (7 - len(params))
        fields = {"target_system": system_id, "target_component": 1, "command": command, "confirmation": 0,
                  **{f"param{n}": value for n, value in enumerate(values, start=1)}}
        direct.send_message(MavlinkMessage(message_name="COMMAND_LONG", system_id=GCS_SYSTEM_ID,
                                           component_id=GCS_COMPONENT_ID, target_system_id=system_id,
                                           target_component_id=1, fields_json=json.dumps(fields)))


class MavsdkFlight:
    """FlightLink (see link/flight.py) over MAVSDK Telemetry, MissionRaw and Action."""

    def __init__(self, client: MavsdkClient):
        self.client = client
        self.autopilot = client.autopilot
        self._handles: list[tuple] = []
        self._last_state = time.monotonic()
        self._armed = False
        self._mode = ""
        self._t0 = time.monotonic()

    def request_telemetry(self, rate_hz: float = 10.0) -> None:
        """The streams a flight needs: real ArduPilot sends almost nothing until asked, and MAVSDK
        asks only for what Telemetry.set_rate_* names (GLOBAL_POSITION_INT here)."""
        try:
            self.client.telemetry.set_rate_position(rate_hz)
        except Exception:  # noqa: BLE001 - some autopilots refuse; the default rate still works
            pass
        for message_id, hz in ((mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT, 2.0),
                               (mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0),
                               (mavlink2.MAVLINK_MSG_ID_HOME_POSITION, 0.5)):
            self.client.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (message_id, 1e6 / hz))

    def open_events(self) -> queue.Queue:
        events: queue.Queue = queue.Queue()
        tel, mission = self.client.telemetry, self.client.mission_raw
        scale = self.client.time_scale
        lock = threading.Lock()

        def state() -> None:
            with lock:
                self._last_state = time.monotonic()
                events.put(FlightEvent("state", armed=self._armed, mode=self._mode))

        def on_position(p, _ud) -> None:
            events.put(FlightEvent("position", t_s=(time.monotonic() - self._t0) * scale,
                                   lat_deg=p.latitude_deg, lon_deg=p.longitude_deg,
                                   rel_alt_m=p.relative_altitude_m))

        def on_armed(armed, _ud) -> None:
            self._armed = bool(armed)
            state()

        def on_mode(mode, _ud) -> None:
            self._mode = _flight_mode_name(mode)
            state()

        def on_progress(progress, _ud) -> None:
            events.put(FlightEvent("current", seq=progress.current))

        def on_text(text, _ud) -> None:
            events.put(FlightEvent("text", text=text.text))

        def on_global_position_int(message, _ud) -> None:
            try:
                f = json.loads(message.fields_json)
                if not has_fix(f["lat"], f["lon"]):
                    return
                events.put(FlightEvent("position", t_s=f["time_boot_ms"] / 1000.0, lat_deg=f["lat"] / 1e7,
                                       lon_deg=f["lon"] / 1e7, rel_alt_m=f["relative_alt"] / 1000.0))
            except (ValueError, KeyError, TypeError):
                pass

        # Positions: GLOBAL_POSITION_INT through MavlinkDirect keeps the vehicle's own time_boot_ms
        # (Telemetry.position has no timestamp); Telemetry.position with scaled receive time otherwise.
        position = self._direct_positions(on_global_position_int) or \
            (tel.unsubscribe_position, tel.subscribe_position(on_position))
        self._handles = [
            position,
            (tel.unsubscribe_armed, tel.subscribe_armed(on_armed)),
            (tel.unsubscribe_flight_mode, tel.subscribe_flight_mode(on_mode)),
            (tel.unsubscribe_status_text, tel.subscribe_status_text(on_text)),
            (mission.unsubscribe_mission_progress, mission.subscribe_mission_progress(on_progress)),
        ]
        return events

    def _direct_positions(self, callback):
        try:
            direct = self.client.direct()
            return direct.unsubscribe_message, direct.subscribe_message("GLOBAL_POSITION_INT", callback)
        except Exception:  # noqa: BLE001 - an older MAVSDK without the plugin: use Telemetry
            return None

    def close_events(self) -> None:
        for unsubscribe, handle in self._handles:
            try:
                unsubscribe(handle)
            except Exception:  # noqa: BLE001
                pass
        self._handles = []

    def _act(self, label: str, call, *args) -> None:
        from mavsdk.plugins.action import ActionError
        try:
            call(*args)
        except ActionError as error:
            name = error.result.name
            raise CommandRejected(f"{label} refused: {name} (MAVSDK)", name) from None

    def start(self, *, altitude_m: float, arm_wait_s: float = 15.0, not_ready_wait_s: float = 60.0) -> None:
        """Arm (retried while the vehicle is not ready), then on ArduPilot take off in GUIDED and
        climb before MissionRaw.start_mission (AUTO + MISSION_START); on PX4 start directly."""
        from mavsdk.plugins.action import ActionError
        from mavsdk.plugins.mission_raw import MissionRawError
        c = self.client
        if c.autopilot == ARDUPILOT:
            # MAVSDK arms in whatever mode the vehicle is in; real ArduCopter boots in STABILIZE, where
            # NAV_TAKEOFF is refused (FAILED), and refuses GUIDED until its EKF has a position ("Mode
            # change to GUIDED failed: requires position", 4.5.7 SITL ~20 s after boot).
            self._set_guided(timeout_s=not_ready_wait_s)
        deadline = time.monotonic() + arm_wait_s
        while True:
            try:
                c.action.arm()
                break
            except ActionError as error:
                # Real ArduPilot answers FAILED (PreArm: ...) until its EKF and GPS are ready.
                busy = error.result.name in ("TEMPORARILY_REJECTED", "BUSY") or \
                    (c.autopilot == ARDUPILOT and error.result.name == "FAILED")
                if time.monotonic() > (deadline + max(0.0, not_ready_wait_s - arm_wait_s) if busy else deadline):
                    raise CommandRejected(f"arm refused: {error.result.name} (MAVSDK)",
                                          error.result.name) from None
                time.sleep(0.5)
        if c.autopilot == ARDUPILOT:
            self._act("set takeoff altitude", c.action.set_takeoff_altitude, float(altitude_m))
            self._act("takeoff", c.action.takeoff)
            climb_deadline = time.monotonic() + 60.0
            while time.monotonic() < climb_deadline:
                try:
                    if c.telemetry.position().relative_altitude_m >= 0.8 * altitude_m:
                        break
                except Exception:  # noqa: BLE001
                    pass
                time.sleep(0.02)
            else:
                raise LinkTimeout(f"vehicle did not climb to {0.8 * altitude_m:.1f} m within 60 s")
        try:
            c.mission_raw.start_mission()
        except MissionRawError as error:
            raise CommandRejected(f"mission start refused: {error.result.name} (MAVSDK)",
                                  error.result.name) from None

    def _set_guided(self, *, timeout_s: float = 10.0) -> None:
        """DO_SET_MODE GUIDED (MAVSDK's Action has no mode setter), resent each second until
        Telemetry reports it for GUIDED_STABLE_S (MAVSDK calls ArduCopter's GUIDED OFFBOARD)."""
        c = self.client
        base, custom, _ = encode_mode(ARDUPILOT, "GUIDED")
        deadline = time.monotonic() + timeout_s
        guided_since = None
        while time.monotonic() < deadline:
            if c.telemetry.flight_mode().name != "OFFBOARD":
                guided_since = None
                c.command_long(mavlink2.MAV_CMD_DO_SET_MODE, (base, custom))
                time.sleep(1.0)
                continue
            guided_since = guided_since or time.monotonic()
            # Just after boot ArduPilot sets the RC mode switch's mode once it reads RC: GUIDED taken
            # before that is lost (seen: GUIDED, then STABILIZE 0.2 s later). It has to stay.
            if time.monotonic() - guided_since >= GUIDED_STABLE_S:
                return
            time.sleep(0.05)
        raise CommandRejected(f"vehicle did not switch to GUIDED within {timeout_s:g} s (MAVSDK)", "GUIDED")

    def mission_mode(self) -> str:
        return MISSION_MODE

    def brake(self) -> None:
        self._act("hold", self.client.action.hold)

    def return_to_launch(self) -> None:
        self._act("RTL", self.client.action.return_to_launch)

    def land(self) -> None:
        self._act("land", self.client.action.land)

    def seconds_since_heartbeat(self) -> float:
        # MAVSDK hides heartbeats; it reports the link lost through is_connected.
        try:
            return 0.0 if self.client.system.is_connected() else 1e9
        except Exception:  # noqa: BLE001
            return 1e9
