"""Recorded exchanges with a real autopilot (tlogs), read back as mission transfers and a track.

A tlog (as MAVProxy, QGroundControl and ``habc-mission --tlog`` write it) holds both directions.
``read_trace(path)`` splits it into what the ground station uploaded and what the vehicle
answered, what the vehicle returned on download, and the vehicle's position telemetry, so that
tests can replay the ground station's side against the emulator and compare the answers.

    trace = read_trace("tests/data/traces/ardupilot-catalogue.tlog")
    trace.uploads[0].items, trace.uploads[0].result     # items sent, MAV_MISSION_RESULT answered
    trace.downloads[0].items                             # what the vehicle sent back
    trace.positions                                      # (t_s, lat_deg, lon_deg, rel_alt_m) rows
    trace.truth                                          # the same from PX4 SIH's groundtruth, if streamed

``read_exchange(path)`` reads a scripted exchange (tools/record_exchanges.py) as steps: each
mission-protocol message the ground station sent after its first upload, with what the vehicle
answered before the next one.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from .mission_store import GLOBAL_FRAMES, MISSION, MissionItem

GCS_SYSTEM_ID = 255


@dataclass
class Transfer:
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    result: int | None = None  # the MISSION_ACK that ended it (uploads: the vehicle's)
    readback: "Transfer | None" = None  # uploads: the first download of the same type after it


@dataclass
class Trace:
    autopilot: str
    uploads: list[Transfer]
    downloads: list[Transfer]
    positions: np.ndarray  # (n, 4): vehicle seconds, lat deg, lon deg, altitude above home m
    home: tuple[float, float, float] | None  # lat, lon, alt AMSL of the last HOME_POSITION
    reached: list[int]
    # (n, 4) like ``positions`` but on the tlog's clock, from HIL_STATE_QUATERNION: PX4 SIH's
    # groundtruth when it was streamed (sitl/real.py start_px4_sih(groundtruth_hz=)), the vehicle's
    # true track, not its estimate; the altitude is above the ground the vehicle stood on at the
    # start (its first samples). Empty if none.
    truth: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))


def _item(msg, mission_type: int) -> MissionItem:
    legacy = msg.get_type() == "MISSION_ITEM" and msg.frame in GLOBAL_FRAMES  # lat / lon in degrees
    x, y = (round(msg.x * 1e7), round(msg.y * 1e7)) if legacy else (int(msg.x), int(msg.y))
    return MissionItem(seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
                       autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2,
                       param3=msg.param3, param4=msg.param4, x=x, y=y, z=msg.z,
                       mission_type=getattr(msg, "mission_type", mission_type))


def _autopilot(msg) -> str:
    return "px4" if msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4 else "ardupilot"


def read_trace(path: str | Path) -> Trace:
    """Uploads (ground station -> vehicle), downloads and the track of one tlog."""
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    uploads: list[Transfer] = []
    downloads: list[Transfer] = []
    up: Transfer | None = None
    down: Transfer | None = None
    positions, reached, truth = [], [], []
    home = None
    autopilot = ""
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        kind = msg.get_type()
        from_gcs = msg.get_srcSystem() == GCS_SYSTEM_ID
        mission_type = getattr(msg, "mission_type", MISSION)
        if kind == "HEARTBEAT" and not from_gcs and msg.get_srcComponent() == 1 and not autopilot:
            autopilot = _autopilot(msg)
        elif kind == "MISSION_COUNT" and from_gcs:
            up = Transfer(mission_type, msg.count)
            uploads.append(up)
        elif kind == "MISSION_COUNT" and not from_gcs:
            down = Transfer(mission_type, msg.count)
            downloads.append(down)
            if up is not None and up.readback is None and up.mission_type == mission_type:
                up.readback = down
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            transfer = up if from_gcs else down
            if transfer is not None and msg.seq == len(transfer.items):
                transfer.items.append(_item(msg, transfer.mission_type))
        elif kind == "MISSION_ACK" and not from_gcs and up is not None and up.result is None:
            up.result = msg.type
        elif kind == "MISSION_ACK" and from_gcs and down is not None and down.result is None:
            down.result = msg.type
        elif kind == "GLOBAL_POSITION_INT" and not from_gcs:
            positions.append((msg.time_boot_ms / 1000.0, msg.lat / 1e7, msg.lon / 1e7,
                              msg.relative_alt / 1000.0))
        elif kind == "HIL_STATE_QUATERNION" and not from_gcs:
            # PX4 1.15 sends time_usec 0 in this stream: the tlog's receive time stands in
            truth.append((msg._timestamp, msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0))
        elif kind == "HOME_POSITION" and not from_gcs:
            home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
        elif kind == "MISSION_ITEM_REACHED" and not from_gcs:
            reached.append(msg.seq)
    track = np.array(positions, dtype=float).reshape(-1, 4)
    return Trace(autopilot, uploads, downloads, track, home, reached, _above_ground(truth))


GROUND_SAMPLES = 20  # the groundtruth's first samples, on the ground before takeoff


def _above_ground(rows: list) -> np.ndarray:
    """Groundtruth rows with the altitude AMSL turned into height above the starting ground."""
    truth = np.array(rows, dtype=float).reshape(-1, 4)
    if len(truth):
        truth[:, 3] -= truth[:GROUND_SAMPLES, 3].mean()
    return truth


# What a vehicle says about a mission transfer in text (PX4: mavlink_mission.cpp; ArduPilot:
# MissionItemProtocol.cpp): other status texts (boot, EKF, GPS) have no place in an exchange.
MISSION_TEXT = re.compile(
    r"WPM:|partner id mismatch|download request|MISSION_ITEM|Mission|Flight plan|Operation timeout")
_ANSWER_TYPES = ("MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_ACK", "MISSION_REQUEST",
                 "MISSION_REQUEST_INT")
_ASKED_TYPES = ("MISSION_REQUEST_LIST", "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK",
                "MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_CLEAR_ALL")


@dataclass
class Step:
    """One ground-station message of an exchange and the vehicle's answers to it (``describe``)."""
    sent: object  # the pymavlink message as recorded
    component: int  # the ground-station component that sent it
    answers: list[str] = field(default_factory=list)
    sent_s: float = 0.0  # when it was sent (the tlog's clock)
    listened_s: float = 0.0  # how long the recording listened before the ground station's next message


def describe(msg) -> str | None:
    """A vehicle's mission-protocol answer in words a replay can compare (None: not one)."""
    kind = msg.get_type()
    if kind == "STATUSTEXT":
        text = msg.text.strip()
        return f"STATUSTEXT {text}" if MISSION_TEXT.search(text) else None
    if kind not in _ANSWER_TYPES:
        return None
    to = f"type {getattr(msg, 'mission_type', MISSION)} to {msg.target_component}"
    if kind == "MISSION_COUNT":
        return f"{kind} {msg.count} {to}"
    if kind == "MISSION_ACK":
        name = mavutil.mavlink.enums["MAV_MISSION_RESULT"][msg.type].name
        return f"{kind} {name} {to}"
    if kind in ("MISSION_ITEM", "MISSION_ITEM_INT"):
        # where the item is, which tells the list it came from (an upload may land mid-download);
        # not for seq 0, which on ArduPilot is the vehicle's own home
        item = _item(msg, getattr(msg, "mission_type", MISSION))
        at = f" at {item.x},{item.y}" if msg.seq > 0 else ""
        return f"{kind} {msg.seq} current {msg.current}{at} {to}"
    return f"{kind} {msg.seq} {to}"


def read_exchange(path: str | Path) -> list[Step]:
    """The ground station's mission messages after the vehicle accepted its first upload, each
    with the vehicle's answers (``describe``) until the next one, in order of arrival. An upload's
    request repeated by the vehicle's retry timer (PX4 every 250 ms, ArduPilot every second) while
    the recording listened after a later message is not an answer to that one: it is left out
    (``RequestRepeats``)."""
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    steps: list[Step] = []
    repeats = RequestRepeats()
    uploaded = False
    while (msg := log.recv_match()) is not None:
        from_gcs = msg.get_srcSystem() == GCS_SYSTEM_ID
        if not uploaded:
            uploaded = (not from_gcs and msg.get_type() == "MISSION_ACK"
                        and msg.type == mavutil.mavlink.MAV_MISSION_ACCEPTED)
            continue
        if from_gcs and msg.get_type() in _ASKED_TYPES:
            if steps:
                steps[-1].listened_s = msg._timestamp - steps[-1].sent_s
            steps.append(Step(msg, msg.get_srcComponent(), sent_s=msg._timestamp))
            repeats.next_step()
        elif not from_gcs and steps and (said := describe(msg)) is not None and not repeats.is_repeat(said):
            steps[-1].answers.append(said)
    return steps


class RequestRepeats:
    """Tells a vehicle's upload request asked again in a later step (its retry timer) from an answer."""

    def __init__(self) -> None:
        self._last: str | None = None
        self._fresh = True  # the last request was made in this step

    def next_step(self) -> None:
        self._fresh = False

    def is_repeat(self, said: str) -> bool:
        if not said.startswith("MISSION_REQUEST"):
            return False
        if said == self._last and not self._fresh:
            return True
        self._last, self._fresh = said, True
        return False
