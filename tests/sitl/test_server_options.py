"""``habc-sitl``'s options are checked while argparse parses them (sitl/cli_checks.py): a hostile
float (NaN, inf, out of range, not a number) or connection string (a host that cannot exist, a port
out of range) ends as one line on stderr with exit status 2, never a traceback; valid values work."""
from __future__ import annotations

import argparse
import math
import os
import socket

import hostile
import pytest
from hypothesis import given
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
from sitl import cli_checks  # noqa: E402
from sitl.server import Emulator, SitlConfig, build_parser, main  # noqa: E402

pytestmark = pytest.mark.timeout(120)


def _float_options() -> dict[str, tuple[float, float, bool]]:
    """option -> (low, high, above) of every option whose type is a finite_float checker."""
    found = {}
    for action in build_parser()._actions:
        bounds = getattr(action.type, "bounds", None)
        if bounds is not None:
            found[action.option_strings[-1]] = bounds
    return found


FLOAT_OPTIONS = _float_options()


def _refused(argv, capsys) -> str:
    """The one stderr line of main(argv) refusing it with exit status 2."""
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert err.count("\n") == 1 and err.endswith("\n") and "Traceback" not in err, err
    assert err.startswith("habc-sitl: error: argument "), err
    return err


def test_every_float_option_goes_through_the_one_checker():
    plain_floats = [a.option_strings for a in build_parser()._actions if a.type is float]
    assert plain_floats == []
    for option in ("--speedup", "--prearm-delay", "--wind", "--gust", "--gps-noise", "--loss",
                   "--latency-ms-up", "--jitter-ms-down", "--corrupt"):
        assert option in FLOAT_OPTIONS


@pytest.mark.parametrize("argv, text", [
    (["--wind", "nan"], "argument --wind: must be a finite number in [0, 50], got 'nan'"),
    (["--gps-noise", "inf"], "argument --gps-noise: must be a finite number in [0, 100], got 'inf'"),
    (["--prearm-delay", "nan"], "argument --prearm-delay: must be a finite number in [0, 3600]"),
    (["--speedup", "nan"], "argument --speedup: must be a finite number in (0, 1000]"),
    (["--speedup", "0"], "(0, 1000], got '0'"),
    (["--gust", "-1"], "argument --gust:"),
    (["--loss-down", "1e999"], "argument --loss-down: must be a finite number in [0, 1]"),
    (["--wind=--"], "argument --wind: expected one value, not '--'"),
    (["--wind", "1\n2"], r"got '1\n2'"),
    (["--home", "nan,149,584"], "argument --home: latitude must be a finite number in [-90, 90]"),
    (["--home=-35,inf,584,0"], "longitude must be a finite number"),
    (["--home", "1,2"], "argument --home: expected LAT,LON,ALT[,HEADING]"),
    (["--out", "udpout:256.1.1.1:14550"], "host '256.1.1.1' is neither an IP address nor a host name"),
    (["--out", "udpout:127.0.0.1:0"], "port 0 out of range 1..65535"),
    (["--out", "udpout:127.0.0.1:65536"], "port 65536 out of range"),
    (["--out", "udpout:-gcs:14550"], "neither an IP address nor a host name"),
    (["--out", "udpout:::1:14550"], "expected tcp:HOST:PORT or udpout:HOST:PORT"),
    (["--out", "udpout:[::1:14550"], "expected tcp:HOST:PORT"),
    (["--out", "udpout:[1.2.3.4]:14550"], "expected tcp:HOST:PORT"),
    (["--out", "udpout:[::g]:14550"], "neither an IP address"),
    (["--out", "tcp:127.0.0.1:5760"], "argument --out: connection string 'tcp:127.0.0.1:5760': expected udpout"),
    (["--listen", "udpout:127.0.0.1:5760"], "argument --listen:"),
    (["--listen", "tcp:127.0.0.1:+1"], "port '+1' is not a number"),
    (["--listen", "tcp:127.0.0.1:\uff11"], "is not a number"),
    (["--listen", "tcp:1.2.3:5760"], "host '1.2.3'"),
])
def test_hostile_values_are_one_line_and_exit_2(argv, text, capsys):
    assert text in _refused(argv, capsys)


@hostile.SURFACE
@given(option=st.sampled_from(sorted(FLOAT_OPTIONS)), text=hostile.option_text)
def test_any_float_option_value_is_in_range_or_refused_in_one_line(option, text, capsys):
    low, high, above = FLOAT_OPTIONS[option]
    argv = [f"{option}={text}"]
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exit_:
        err = capsys.readouterr().err
        assert exit_.code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
        assert f"argument {option}" in err, err
        return
    value = getattr(args, option.lstrip("-").replace("-", "_"))
    assert math.isfinite(value) and (value > low if above else value >= low) and value <= high


@hostile.SURFACE
@given(kind=st.sampled_from(["tcp", "udpout"]), host=st.one_of(hostile.text, st.sampled_from(
    ["256.1.1.1", "1.2.3.4.5", "999.0.0.1", "a..b", "-a", "a-", "x" * 64, "::1", "[::1", "1.2.3", "0x7f.1",
     "a_b", "1.1.1.1.", "\uff11.1.1.1"])), port=st.one_of(hostile.option_text, st.integers(-5, 70000).map(str)))
def test_any_connection_string_is_valid_or_refused_in_one_line(kind, host, port, capsys):
    option = "--listen" if kind == "tcp" else "--out"
    try:
        args = build_parser().parse_args([f"{option}={kind}:{host}:{port}"])
    except SystemExit as exit_:
        err = capsys.readouterr().err
        assert exit_.code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
        return
    # Accepted: the port is a plain number in range and the host an address or a plausible name.
    assert port.isascii() and port.isdigit() and (0 if kind == "tcp" else 1) <= int(port) <= 65535
    assert host.isascii() and not host.startswith("-") and ".." not in host
    assert args.listen if kind == "tcp" else args.out


@pytest.mark.parametrize("argv", [
    ["--speedup", "1000", "--wind", "50", "--gust", "0", "--gps-noise", "2.5", "--prearm-delay", "0"],
    ["--speedup", "0.1", "--loss", "1", "--latency-ms-up", "60000", "--jitter-ms", "0"],
    ["--home", "-35.36,149.16,584,353", "--home=90,-180,-1000,360"],
    ["--listen", "tcp:0.0.0.0:0", "--out", "udpout:[::1]:14550", "--out", "udpout:gcs.example.com:1"],
    ["--listen", "tcp:[::]:5760", "--out", "udpout:localhost:65535", "--out", "udpout:127.0.0.1:14550"],
    ["--listen", ""],
])
def test_valid_values_still_parse(argv):
    from sitl.server import _attach_home_value
    args = build_parser().parse_args(_attach_home_value(argv))
    SitlConfig(listen=args.listen or None, outputs=tuple(args.out), home=args.home, speedup=args.speedup,
               prearm_delay_s=args.prearm_delay, wind_m_s=args.wind, gust_m_s=args.gust,
               gps_noise_m=args.gps_noise)


def test_the_checker_states_its_range():
    check = cli_checks.finite_float(0.0, 1.0)
    assert check("0.5") == 0.5 and check("1") == 1.0 and check("0") == 0.0
    for text in ("nan", "inf", "-0.1", "1.0000001", "", "one"):
        with pytest.raises(argparse.ArgumentTypeError, match=r"must be a finite number in \[0, 1\]"):
            check(text)
    with pytest.raises(argparse.ArgumentTypeError, match="got 'xxxxx"):
        check("x" * 5000)
    assert len(str(pytest.raises(argparse.ArgumentTypeError, check, "x" * 5000).value)) < 120


def test_ipv6_endpoints_serve_and_send():
    if not socket.has_ipv6:
        pytest.skip("no IPv6")
    try:
        gcs = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        gcs.bind(("::1", 0))
    except OSError:
        pytest.skip("no IPv6 loopback")
    gcs.settimeout(5)
    port = gcs.getsockname()[1]
    with Emulator(SitlConfig(listen="tcp:[::1]:0", outputs=(f"udpout:[::1]:{port}",), speedup=10,
                             prearm_delay_s=0.5)) as emu:
        assert gcs.recv(512)[:1] == b"\xfd"  # a MAVLink 2 frame (the heartbeat) over UDP
        with socket.create_connection(("::1", emu.tcp_port), timeout=5) as tcp:
            assert tcp.recv(512)[:1] == b"\xfd"
    gcs.close()
