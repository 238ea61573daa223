"""An in-process fuzz target for the emulator: bytes and messages in, invariants checked after each.

    target = FuzzTarget("ardupilot", seed=1)
    target.feed_bytes(data, link=0)          # the frame parser entry point (Link.parse) and on
    target.feed_message(msg, link=1)         # a message packed by a ground station, then parsed
    target.tick(n)                           # n simulated ticks (timeouts, re-requests, telemetry)
    target.check()                           # raises InvariantBroken

Invariants (checked by ``check``, counted in ``stats``):
- no exception escapes, and none is swallowed by the emulator's safety nets (an ERROR logged by a
  ``sitl`` logger counts as a crash: without the net the vehicle would have died);
- a stored list (mission, fence, rally) always passes ``mission_store.validate_list`` again;
- a stored list changes only to a complete one: its length is a count some client announced (or
  0 after a clear) and every item is one that a client sent for that seq (or was already stored).

``generate(rng)`` makes one input (raw bytes, truncated/corrupted frames, unknown ids, any message
of the dialect with random fields including NaN/inf, mission-protocol sequences with huge counts and
out-of-range seqs, commands and parameters), used by tools/fuzz_emulator.py; the tests drive the
same target from hypothesis strategies.
"""
from __future__ import annotations

import logging
import math
import random
import struct
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import personality as personalities
from sitl import storage
from sitl.clock import SimClock
from sitl.mission_protocol import item_from_message
from sitl.mission_store import MISSION, MISSION_TYPES, validate_list
from sitl.transport import Link
from sitl.vehicle import Vehicle

M = mavlink2
GCS_IDS = ((255, 190), (254, 190))  # two ground stations (the second uploader)


class InvariantBroken(AssertionError):
    """The emulator crashed or applied an invalid or partial list."""


class _CrashCounter(logging.Handler):
    def __init__(self) -> None:
        super().__init__(level=logging.ERROR)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@dataclass
class FuzzStats:
    inputs: int = 0
    messages_delivered: int = 0
    crashes: int = 0
    invalid_applied: int = 0
    lists_applied: int = 0
    bytes_out: int = 0
    first_crash: str = ""
    kinds: dict[str, int] = field(default_factory=dict)


class FuzzTarget:
    """A vehicle without sockets, two ground-station links, and the invariant checks."""

    def __init__(self, autopilot: str = "ardupilot", *, seed: int = 0, capture: bool = False) -> None:
        self.clock = SimClock(tick_s=0.02, speedup=0)
        self.links: list[Link] = []
        self.vehicle = Vehicle(personalities.get(autopilot), now=self.clock.now,
                               home=(-35.363261, 149.165230, 584.0, 353.0), prearm_delay_s=0.0,
                               seed=seed, links=lambda: self.links)
        self.stats = FuzzStats()
        self.capture = capture
        self.received: list[list] = [[] for _ in GCS_IDS]  # what the vehicle sent each link (capture)
        self._rx = [M.MAVLink(None) for _ in GCS_IDS]
        for i, (sysid, compid) in enumerate(GCS_IDS):
            link = Link(f"fuzz{i}", 1, 1, lambda data, i=i: self._sink(i, data))
            self.links.append(link)
            self.vehicle.telemetry.attach(link)
        self.gcs = [M.MAVLink(None, srcSystem=s, srcComponent=c) for s, c in GCS_IDS]
        self.sent_items: dict[tuple[int, int], list] = {}  # (mission_type, seq) -> items received
        self.announced: dict[int, set[int]] = {t: {0} for t in MISSION_TYPES}
        self._versions = {t: self.vehicle.store.type_version(t) for t in MISSION_TYPES}
        self._lists = {t: self.vehicle.store.items(t) for t in MISSION_TYPES}
        self._crashes = _CrashCounter()
        logging.getLogger("sitl").addHandler(self._crashes)
        self.tick(5)

    def close(self) -> None:
        logging.getLogger("sitl").removeHandler(self._crashes)

    def _sink(self, index: int, data: bytes) -> None:
        self.stats.bytes_out += len(data)
        if self.capture:  # every frame the vehicle sends must parse (and carry a good CRC)
            msgs = self._rx[index].parse_buffer(data) or []
            if any(m.get_type() == "BAD_DATA" for m in msgs):
                raise InvariantBroken(f"the vehicle sent a malformed frame: {data.hex()}")
            self.received[index].extend(msgs)

    def replies(self, link: int, kind: str) -> list:
        """Messages of ``kind`` the vehicle sent to ``link`` (with ``capture=True``); clears them."""
        got = [m for m in self.received[link] if m.get_type() == kind]
        self.received[link] = [m for m in self.received[link] if m.get_type() != kind]
        return got

    # -- input -------------------------------------------------------------------------------------
    def feed_bytes(self, data: bytes, link: int = 0) -> None:
        target = self.links[link]
        for msg in target.parse(data):
            self._note(msg)
            self.stats.messages_delivered += 1
            self.vehicle.handle(msg, target)

    def feed_message(self, msg, link: int = 0) -> None:
        self.feed_bytes(bytes(msg.pack(self.gcs[link])), link)

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            self.clock.advance()
            self.vehicle.tick(self.clock.tick_s)
            self.vehicle.telemetry.send_due(self.links)

    def _note(self, msg) -> None:
        """Remember what the vehicle was told, to recognise a list it may legitimately apply."""
        kind = msg.get_type()
        mission_type = getattr(msg, "mission_type", MISSION)
        if kind == "MISSION_COUNT" and mission_type in self.announced:
            self.announced[mission_type].add(int(msg.count))
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            try:
                item = item_from_message(msg)[0]
                # what the autopilot keeps of it (sitl/storage.py): the form a stored list holds
                item = storage.store(self.vehicle.personality.mission.storage_model, item)[2]
            except Exception:  # noqa: BLE001 - the vehicle will refuse it; nothing to remember
                return
            self.sent_items.setdefault((mission_type, int(msg.seq)), []).append(item)

    # -- invariants ----------------------------------------------------------------------------------
    def check(self) -> None:
        if self._crashes.records:
            record = self._crashes.records[0]
            self.stats.crashes += len(self._crashes.records)
            self._crashes.records.clear()
            text = record.getMessage()
            if record.exc_info:
                text += f": {record.exc_info[0].__name__}: {record.exc_info[1]}"
            self.stats.first_crash = self.stats.first_crash or text
            raise InvariantBroken(f"emulator error: {text}")
        store = self.vehicle.store
        for mission_type in MISSION_TYPES:
            version = store.type_version(mission_type)
            if version == self._versions[mission_type]:
                continue
            items = store.items(mission_type)
            problem = self._list_problem(mission_type, items)
            self._versions[mission_type], self._lists[mission_type] = version, items
            self.stats.lists_applied += 1
            if problem:
                self.stats.invalid_applied += 1
                raise InvariantBroken(f"mission type {mission_type}: {problem}")

    def _list_problem(self, mission_type: int, items) -> str:
        try:
            validate_list(mission_type, items, self.vehicle.store.capacity(mission_type))
        except Exception as error:  # noqa: BLE001 - any refusal is the finding
            return f"stored list fails validation: {error}"
        home_at_zero = self.vehicle.personality.mission.home_at_seq0 and mission_type == MISSION
        old = self._lists[mission_type]
        # A whole upload stores exactly the announced count (ArduPilot's home slot included); a clear
        # stores nothing; a partial write (ArduPilot) keeps the length.
        if len(items) not in self.announced[mission_type] | {0, len(old)}:
            return f"{len(items)} items stored but no client announced that count"
        for item in items:
            if home_at_zero and item.seq == 0:
                continue
            if item.seq < len(old) and _same(item, old[item.seq]):
                continue
            if not any(_same(item, sent) for sent in self.sent_items.get((mission_type, item.seq), ())):
                return f"item {item.seq} stored but never sent by a client: {item}"
        return ""


def _same(a, b) -> bool:
    for name in ("command", "frame", "x", "y", "param1", "param2", "param3", "param4", "z"):
        va, vb = getattr(a, name), getattr(b, name)
        if va == vb or (isinstance(va, float) and isinstance(vb, float) and math.isnan(va) and math.isnan(vb)):
            continue
        if isinstance(va, float) or isinstance(vb, float):
            if abs(float(va) - float(vb)) <= 1e-6 * max(1.0, abs(float(va))):
                continue
        return False
    return True


# -- generation ------------------------------------------------------------------------------------

SPECIAL_FLOATS = (0.0, -0.0, 1.0, -1.0, float("nan"), float("inf"), float("-inf"), 3.4e38, -3.4e38, 1e-45, 65535.0,
                  2.0 ** 31, -(2.0 ** 31), 1e7, 90.0, 180.0)
_INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
               "int32_t": (-2 ** 31, 2 ** 31 - 1), "uint32_t": (0, 2 ** 32 - 1), "int64_t": (-2 ** 63, 2 ** 63 - 1),
               "uint64_t": (0, 2 ** 64 - 1)}
PROTOCOL_MESSAGES = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                     "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                     "MISSION_SET_CURRENT", "MISSION_WRITE_PARTIAL_LIST", "MISSION_REQUEST_PARTIAL_LIST",
                     "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "PARAM_SET", "PARAM_REQUEST_READ",
                     "PARAM_REQUEST_LIST", "HEARTBEAT", "SET_POSITION_TARGET_GLOBAL_INT",
                     "SET_POSITION_TARGET_LOCAL_NED", "REQUEST_DATA_STREAM", "TIMESYNC")
_CLASSES = {cls.msgname: cls for cls in mavlink2.mavlink_map.values()}
_ALL_NAMES = tuple(sorted(_CLASSES))
COMMANDS = tuple(sorted({M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_DO_SET_MODE,
                         M.MAV_CMD_MISSION_START, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND,
                         M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_SET_MESSAGE_INTERVAL,
                         M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_DO_FENCE_ENABLE,
                         M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_DO_PAUSE_CONTINUE,
                         M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN}))
NAV_COMMANDS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_LOITER_UNLIM,
                M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_NAV_LOITER_TIME,
                M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_RALLY_POINT,
                M.MAV_CMD_DO_JUMP, 0, 65535)


def random_value(rng: random.Random, ftype: str, *, special: float = 0.3):
    if ftype in ("float", "double"):
        if rng.random() < special:
            return rng.choice(SPECIAL_FLOATS)
        return rng.uniform(-1e3, 1e3)
    if ftype == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 17))).replace(b"\x00", b"A")
    low, high = _INT_RANGES[ftype]
    if rng.random() < special:
        return rng.choice((low, high, 0, 1, min(high, 65535), min(high, 255)))
    return rng.randint(low, min(high, low + 2000) if rng.random() < 0.7 else high)


def random_message(rng: random.Random, name: str | None = None, **fixed):
    """Any dialect message (or ``name``) with random fields; ``fixed`` overrides fields."""
    cls = _CLASSES[name or rng.choice(_ALL_NAMES)]
    values = []
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes):
        length = lengths[fname]
        if fname in fixed:
            values.append(fixed[fname])
        elif length and ftype != "char":
            values.append([random_value(rng, ftype) for _ in range(length)])
        elif ftype == "char":
            value = random_value(rng, ftype)
            values.append(value[:length] if length else value[:1])
        else:
            values.append(random_value(rng, ftype))
    return cls(*values)


def _item(rng: random.Random, mission_type: int, seq: int, count: int, legacy: bool):
    lat, lon = -35.363261 + rng.uniform(-0.01, 0.01), 149.165230 + rng.uniform(-0.01, 0.01)
    frame = rng.choice((0, 3, 5, 6, 2, 1, 10, 11, 255))
    command = rng.choice(NAV_COMMANDS)
    params = [rng.choice((0.0, 1.0, 2.0, float("nan"), 5.0, -1.0)) if rng.random() < 0.5 else rng.uniform(-100, 100)
              for _ in range(4)]
    z = rng.choice((10.0, 0.0, float("nan"), -5.0, 1e9)) if rng.random() < 0.2 else rng.uniform(1, 50)
    if legacy:
        return M.MAVLink_mission_item_message(1, rng.choice((1, 1, 1, 0, 7)), seq, frame, command, 0, 1, *params,
                                              lat, lon, z, mission_type)
    x, y = int(lat * 1e7), int(lon * 1e7)
    if rng.random() < 0.1:
        x, y = rng.choice(((0, 0), (2 ** 31 - 1, -(2 ** 31)), (900000001, 0)))
    return M.MAVLink_mission_item_int_message(1, rng.choice((1, 1, 1, 0, 7)), seq, frame, command,
                                              int(seq == 0), 1, *params, x, y, z, mission_type)


def mission_session(rng: random.Random) -> list[tuple[int, object]]:
    """An upload (sometimes two interleaved uploaders), with skipped, repeated and out-of-range seqs."""
    mission_type = rng.choice(MISSION_TYPES + (MISSION, MISSION, 7, 255))
    count = rng.choice((0, 1, 2, 3, 5, 10, 65535, 724, 725, 2001, rng.randrange(0, 40)))
    legacy = rng.random() < 0.2
    out: list[tuple[int, object]] = [(0, M.MAVLink_mission_count_message(1, 1, count, mission_type))]
    if rng.random() < 0.3:  # a second uploader at the same time
        out.append((1, M.MAVLink_mission_count_message(1, 1, rng.randrange(1, 10), mission_type)))
    n = min(count, 40) if count < 1000 else rng.randrange(0, 5)
    for seq in range(n):
        if rng.random() < 0.08:
            seq = rng.choice((seq + 1, seq - 1, count, 65535, 0))
        link = 1 if rng.random() < 0.05 else 0
        out.append((link, _item(rng, mission_type, max(0, min(seq, 65535)), count, legacy)))
        if rng.random() < 0.05:
            out.append((link, out[-1][1]))  # duplicate
    if rng.random() < 0.2:
        out.append((0, M.MAVLink_mission_request_list_message(1, 1, mission_type)))
        out.append((0, M.MAVLink_mission_request_int_message(1, 1, rng.choice((0, 1, count, 65535)), mission_type)))
    if rng.random() < 0.1:
        out.append((0, M.MAVLink_mission_ack_message(1, 1, rng.randrange(0, 20), mission_type)))
    if rng.random() < 0.05:
        out.append((rng.randrange(2), M.MAVLink_mission_clear_all_message(1, 1, mission_type)))
    return out


def command_message(rng: random.Random):
    params = [rng.choice(SPECIAL_FLOATS) if rng.random() < 0.3 else rng.uniform(-10, 10) for _ in range(7)]
    command = rng.choice(COMMANDS) if rng.random() < 0.9 else rng.randrange(0, 65536)
    if command == M.MAV_CMD_DO_SET_MODE and rng.random() < 0.6:
        params[0], params[1] = 1.0, float(rng.choice((0, 3, 4, 5, 6, 9, 17, 21, 99, 4 << 16)))
    if rng.random() < 0.5:
        return M.MAVLink_command_long_message(1, 1, command, rng.randrange(0, 3), *params)
    x, y = (int(v) if math.isfinite(v) and abs(v) < 2 ** 31 else 0 for v in params[4:6])
    return M.MAVLink_command_int_message(1, 1, rng.choice((0, 3, 5, 6)), command, 0, 0, *params[:4], x, y, params[6])


def param_message(rng: random.Random, vehicle: Vehicle):
    names = list(vehicle.params.names())
    name = rng.choice(names) if rng.random() < 0.8 else random_value(rng, "char")[:16]
    if isinstance(name, str):
        name = name.encode()
    if rng.random() < 0.7:
        return M.MAVLink_param_set_message(1, 1, name, random_value(rng, "float", special=0.4), rng.randrange(0, 12))
    return M.MAVLink_param_request_read_message(1, 1, name, rng.choice((-1, 0, 5, 10_000, -2, 32767)))


def corrupt(rng: random.Random, frame: bytes) -> bytes:
    data = bytearray(frame)
    how = rng.randrange(6)
    if how == 0 and data:
        return bytes(data[:rng.randrange(len(data))])             # truncated
    if how == 1 and len(data) > 3:
        data[-1] ^= 0xFF                                           # bad CRC
    elif how == 2 and len(data) > 10 and data[0] == 0xFD:
        data[7:10] = struct.pack("<I", rng.randrange(2 ** 24))[:3]  # another (likely unknown) msgid
    elif how == 3 and len(data) > 1:
        data[1] = rng.randrange(256)                               # wrong length
    elif how == 4 and data:
        for _ in range(rng.randrange(1, 4)):
            data[rng.randrange(len(data))] = rng.randrange(256)
    else:
        data += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20)))  # trailing garbage
    return bytes(data)


def generate(rng: random.Random, target: FuzzTarget) -> tuple[str, list[tuple[int, bytes]]]:
    """One input: (kind, [(link, bytes), ...])."""
    kind = rng.choices(("bytes", "corrupt", "any", "protocol", "mission", "command", "param"),
                       weights=(10, 15, 15, 15, 20, 15, 10))[0]
    gcs = target.gcs
    if kind == "bytes":
        prefix = bytes([rng.choice((0xFD, 0xFE))]) if rng.random() < 0.5 else b""
        return kind, [(0, prefix + bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300))))]
    if kind == "mission":
        return kind, [(link, bytes(msg.pack(gcs[link]))) for link, msg in mission_session(rng)]
    if kind == "command":
        msg = command_message(rng)
    elif kind == "param":
        msg = param_message(rng, target.vehicle)
    elif kind == "protocol":
        msg = random_message(rng, rng.choice(PROTOCOL_MESSAGES), target_system=rng.choice((1, 1, 1, 0, 2)),
                             target_component=rng.choice((1, 1, 0, 5)))
    else:
        msg = random_message(rng)
    link = rng.randrange(2)
    try:
        frame = bytes(msg.pack(gcs[link]))
    except (struct.error, TypeError, ValueError, OverflowError):  # a field pymavlink cannot encode
        return "unencodable", [(link, bytes(rng.randrange(256) for _ in range(40)))]
    if kind == "corrupt":
        frame = corrupt(rng, frame)
    return kind, [(link, frame)]


def run(count: int, *, seed: int = 0, autopilot: str = "ardupilot", tick_every: int = 5,
        stop_on_failure: bool = False) -> FuzzStats:
    """Feed ``count`` generated inputs; count crashes and invalid lists instead of stopping."""
    rng = random.Random(seed)
    target = FuzzTarget(autopilot, seed=seed)
    try:
        for i in range(count):
            target.stats.inputs += 1
            kind, frames = generate(rng, target)
            target.stats.kinds[kind] = target.stats.kinds.get(kind, 0) + 1
            try:
                for link, data in frames:
                    target.feed_bytes(data, link)
                if i % tick_every == 0:
                    target.tick(rng.choice((1, 1, 1, 5, 60)))
                target.check()
            except InvariantBroken:
                if stop_on_failure:
                    raise
            except Exception as error:  # noqa: BLE001 - an escaped exception is a crash
                target.stats.crashes += 1
                target.stats.first_crash = target.stats.first_crash or f"{type(error).__name__}: {error}"
                if stop_on_failure:
                    raise
    finally:
        target.close()
    return target.stats
