"""habc_mission.validate, the front door (issue 12): each check returns a value in its stated range
or raises one InputError line naming the place; the Python API's settings go through it too."""
from __future__ import annotations

import argparse
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from habc_mission import api, validate
from habc_mission.campaign import CampaignSettings
from habc_mission.errors import InputError
from habc_mission.link.items import MissionItem
from hostile import SURFACE, option_text, values

WAYPOINT = mavlink2.MAV_CMD_NAV_WAYPOINT
FRAME = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def _one_line(error: InputError, where: str) -> None:
    message = str(error)
    assert "\n" not in message and message.startswith(where), message


@SURFACE
@given(value=values, low=st.sampled_from([-90.0, 0.0, 1e-3]), high=st.sampled_from([1.0, 90.0, 20_000.0]),
       low_open=st.booleans())
def test_number_is_finite_and_in_range_or_one_line(value, low, high, low_open):
    try:
        x = validate.number(value, "file: field", low, high, low_open=low_open, what="thing")
    except InputError as error:
        _one_line(error, "file: field: thing must be a finite number")
        return
    assert isinstance(x, float) and math.isfinite(x) and low <= x <= high and not (low_open and x == low)


@SURFACE
@given(text=option_text)
def test_finite_float_option_type(text):
    parse = validate.finite_float(0.0, 3600.0, low_open=True)
    try:
        x = parse(text)
    except argparse.ArgumentTypeError as error:
        assert "\n" not in str(error) and str(error).startswith("must be a finite number > 0 and <= 3600")
        return
    assert math.isfinite(x) and 0 < x <= 3600


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "NaN", "1e400", "0", "-5", "3601"])
def test_finite_float_refuses_what_a_bare_comparison_lets_through(text):
    with pytest.raises(argparse.ArgumentTypeError):
        validate.finite_float(0.0, 3600.0, low_open=True)(text)


@pytest.mark.parametrize("host, ok", [("256.1.1.1", False), ("1.2.3", False), ("a b", False), ("-x", False),
                                      ("127.0.0.1", True), ("0.0.0.0", True), ("localhost", True),
                                      ("ardupilot-sitl", True), ("::1", True)])
def test_hosts_that_cannot_exist_are_refused(host, ok):
    if ok:
        assert validate.host(host, "conn") == host
    else:
        with pytest.raises(InputError, match="neither an IP address nor a host name"):
            validate.host(host, "conn")


def test_nan_is_legitimate_only_where_mavlink_gives_it_a_meaning():
    assert validate.nan_allowed(WAYPOINT, 4)  # yaw: NaN keeps the heading
    assert not validate.nan_allowed(WAYPOINT, 1)  # hold time
    assert validate.nan_allowed(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, 1)  # "Empty"
    assert math.isnan(validate.param(None, "p", WAYPOINT, 4))
    with pytest.raises(InputError, match="param1 of command 16 must be a finite number"):
        validate.param(None, "p", WAYPOINT, 1)


items = st.builds(MissionItem, seq=st.just(0),
                  frame=st.one_of(st.just(FRAME), st.integers(-5, 30)),
                  command=st.one_of(st.sampled_from([WAYPOINT, mavlink2.MAV_CMD_NAV_TAKEOFF, mavlink2.MAV_CMD_DO_CHANGE_SPEED,
                                                     mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH]), st.integers(-10, 70_000)),
                  current=st.integers(-1, 2), autocontinue=st.integers(-1, 2),
                  param1=values, param2=values, param3=values, param4=values,
                  x=st.one_of(st.integers(-2 ** 32, 2 ** 32), st.just(-353632159)),
                  y=st.one_of(st.integers(-2 ** 32, 2 ** 32), st.just(1491652300)),
                  z=values, mission_type=st.integers(-1, 300))


@SURFACE
@given(item=items)
def test_an_item_either_fits_mavlink_or_is_refused(item):
    try:
        validate.mission_items([item])
    except InputError as error:
        _one_line(error, "mission item 0: ")
        return
    # accepted: it packs as MISSION_ITEM_INT (no struct.error), and NaN only where MAVLink allows it
    mav = mavlink2.MAVLink(None)
    mav.mission_item_int_encode(1, 1, 0, item.frame, item.command, item.current, item.autocontinue,
                                item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
                                item.mission_type).pack(mav)
    for n in (1, 2, 3, 4):
        assert not math.isnan(getattr(item, f"param{n}")) or validate.nan_allowed(item.command, n)
    if item.command in validate.POSITION_COMMANDS:
        assert math.isfinite(item.z)


def test_more_items_than_mavlink_counts_are_refused_before_any_is_looked_at():
    with pytest.raises(InputError, match="65536 items, a MAVLink mission holds at most 65535"):
        validate.mission_items([None] * 65_536)


@pytest.mark.parametrize("path, problem", [("{tmp}/no/such/dir/report.json", "does not exist"),
                                           ("{tmp}", "is a directory")])
def test_output_file_is_checked_before_the_work(tmp_path, path, problem):
    with pytest.raises(InputError, match=problem):
        validate.writable_file(path.format(tmp=tmp_path), "--report")
    assert validate.writable_file(tmp_path / "report.json", "--report") == tmp_path / "report.json"
    assert list(tmp_path.iterdir()) == []  # the probe leaves nothing behind


def test_output_directory_on_a_full_device_is_refused():
    import os
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    # /dev/full is not a directory: a file under it cannot be written
    with pytest.raises(InputError):
        validate.writable_file("/dev/full/report.json", "--report")


# ------------------------------------------------------------------ the Python API

SETTINGS = ["algorithm", "bees", "cycles", "waypoints", "margin_m", "shortcut"]


@SURFACE
@given(name=st.sampled_from(SETTINGS), value=values)
def test_planner_settings_from_the_api_are_valid_or_refused(name, value):
    try:
        settings = api.planner_settings(**{name: value})
    except InputError as error:
        assert "\n" not in str(error)
        return
    got = getattr(settings, name)
    assert got is None or not isinstance(got, float) or math.isfinite(got)
    if name == "waypoints" and got is not None:
        assert 1 <= got <= validate.MAX_WAYPOINTS


CAMPAIGN = ["speedup", "connect_timeout_s", "flight_timeout_s", "verify_margin_m", "connect", "seed", "algorithm"]


@SURFACE
@given(name=st.sampled_from(CAMPAIGN), value=st.one_of(values, st.sampled_from(["udpout:256.1.1.1:14550",
                                                                                   "tcp:127.0.0.1:5760"])))
def test_campaign_settings_are_valid_or_refused(name, value):
    try:
        settings = CampaignSettings(**{name: value})
    except InputError as error:
        assert "\n" not in str(error)
        return
    except TypeError:  # a string where a number belongs: the dataclass's own comparison
        pytest.fail(f"{name}={value!r} raised TypeError, not InputError")
    got = getattr(settings, name)
    if name == "connect":
        assert got is None or got == "tcp:127.0.0.1:5760"
    elif name == "algorithm":
        assert got in ("habc", "abc", "lahc", "exact")
    elif got is not None:
        assert math.isfinite(got) and got >= 0


@pytest.mark.parametrize("lat, lon, alt", [(math.nan, 0.0, 0.0), (91.0, 0.0, 0.0), (0.0, math.inf, 0.0),
                                           (0.0, 0.0, 1e9), (None, 0.0, 0.0)])
def test_anchor_at_refuses_positions_that_cannot_exist(lat, lon, alt):
    with pytest.raises(InputError):
        api.anchor_at(api.load("paper"), (0.0, 5.0), lat, lon, alt)
