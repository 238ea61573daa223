"""The server around the vehicle: UDP outputs, several TCP clients, tlog, robustness to garbage,
in-process reset, and the ``habc-sitl`` command line."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sitl.server import Emulator, SitlConfig, main  # noqa: E402
from sitl.testing import LockstepGcs, M, of_type  # noqa: E402
from sitl.transport import parse_endpoint  # noqa: E402

pytestmark = pytest.mark.timeout(60)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_udpout_sends_to_the_ground_station_and_answers_it():
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    with Emulator(SitlConfig(listen=None, outputs=(f"udpout:127.0.0.1:{port}",), speedup=10,
                             prearm_delay_s=0.5)):
        hb = gcs.wait_heartbeat(timeout=5)
        assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        gcs.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED
    gcs.close()


def test_several_tcp_clients_each_get_answers():
    with Emulator(SitlConfig(listen="tcp:127.0.0.1:0", speedup=0, prearm_delay_s=0.5)) as emu:
        a, b = LockstepGcs(emu), LockstepGcs(emu)
        assert a.command(31999).result == M.MAV_RESULT_UNSUPPORTED
        assert b.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 200_000).result == 0
        a.drain()
        got_a = a.step(2.0)
        time.sleep(0.1)
        got_b = b.drain()
        assert of_type(got_a, "VFR_HUD") == []  # intervals are per link
        assert len(of_type(got_b, "VFR_HUD")) == pytest.approx(10, abs=1)
        a.close()
        b.close()


def test_garbage_and_truncated_frames_never_stop_the_vehicle():
    with Emulator(SitlConfig(listen="tcp:127.0.0.1:0", speedup=0, prearm_delay_s=0.5)) as emu:
        gcs = LockstepGcs(emu)
        raw = socket.create_connection(("127.0.0.1", emu.tcp_port))
        import random
        rng = random.Random(7)
        good = M.MAVLink_command_long_message(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        frame = bytes(good.pack(M.MAVLink(None, 255, 190)))
        for _ in range(200):
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80)))
            raw.sendall(junk + b"\xfd" + frame[1:rng.randrange(2, len(frame))])
        raw.sendall(frame)
        emu.step(0.5)
        raw.close()
        assert gcs.command(31999).result == M.MAV_RESULT_UNSUPPORTED
        assert emu._thread.is_alive()
        gcs.close()


def test_tlog_records_both_directions(tmp_path):
    path = tmp_path / "flight.tlog"
    with Emulator(SitlConfig(listen="tcp:127.0.0.1:0", speedup=0, prearm_delay_s=0.5,
                             tlog=str(path))) as emu:
        gcs = LockstepGcs(emu)
        gcs.command(31999)
        gcs.step(3.0)
        gcs.close()
    log = mavutil.mavlink_connection(str(path))
    types, stamps = [], []
    while (msg := log.recv_match()) is not None:
        types.append(msg.get_type())
        stamps.append(msg._timestamp)
    assert types.count("HEARTBEAT") >= 3 and "COMMAND_LONG" in types and "COMMAND_ACK" in types
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] == pytest.approx(3.0, abs=0.2)
    # The tool users read tlogs with, as a separate program.
    mavlogdump = Path(sys.executable).with_name("mavlogdump.py")
    dump = subprocess.run([sys.executable, str(mavlogdump), "--types", "COMMAND_ACK", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0 and "COMMAND_ACK" in dump.stdout and "31999" in dump.stdout


def test_reset_vehicle_moves_home_and_disarms():
    with Emulator(SitlConfig(listen=None, speedup=0, prearm_delay_s=0.5)) as emu:
        emu.step(1.0)
        v = emu.vehicle
        with emu.lock:
            v.set_mode("GUIDED")
            assert v.arm() == M.MAV_RESULT_ACCEPTED and v.takeoff(5.0) == 0
        emu.run_until(lambda v: v.alt_rel_m > 4.5, 30)
        emu.reset_vehicle((47.397742, 8.545594, 488.0, 90.0))
        assert not v.armed and v.landed and v.alt_rel_m == 0.0
        assert v.home == pytest.approx((47.397742, 8.545594, 488.0))
        lat, lon, alt = v.geodetic()
        assert (lat, lon, alt) == pytest.approx((47.397742, 8.545594, 488.0))


def test_bad_connection_strings_name_the_problem():
    with pytest.raises(ValueError, match="udpout:HOST:PORT"):
        parse_endpoint("serial:/dev/ttyUSB0")
    with pytest.raises(ValueError, match="port"):
        parse_endpoint("tcp:127.0.0.1:http")
    with pytest.raises(SystemExit) as exit_:  # refused while parsing (tests/sitl/test_server_options.py)
        main(["--autopilot", "ardupilot", "--listen", "tcp:127.0.0.1:x"])
    assert exit_.value.code == 2


SERVER_EXIT_TIMEOUT_S = 30.0


def test_command_line_runs_until_interrupted():
    port = free_udp_port()
    # -X faulthandler: should the server not stop, SIGABRT makes it print every thread's stack.
    # SIGINT starts ignored, as in a job a non-interactive shell puts in the background (how CI
    # once ran): the server must stop on it all the same
    proc = subprocess.Popen([sys.executable, "-X", "faulthandler", "-m", "sitl.server", "--autopilot", "px4",
                             "--listen", "tcp:127.0.0.1:0", "--out", f"udpout:127.0.0.1:{port}",
                             "--speedup", "5", "--home", "47.397742,8.545594,488,0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
        hb = gcs.wait_heartbeat(timeout=10)
        assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_PX4
        gcs.close()
    finally:
        time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        try:
            # a hang detector, not a timing
            out, err = proc.communicate(timeout=SERVER_EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)
            out, err = proc.communicate(timeout=10)
            pytest.fail(f"sitl.server did not stop {SERVER_EXIT_TIMEOUT_S} s after SIGINT; its threads:\n{err}")
    assert proc.returncode == 0
    assert "Traceback" not in err and "habc-sitl: px4" in out


def test_run_until_waits_in_real_time_mode():
    with Emulator(SitlConfig(listen=None, speedup=20, prearm_delay_s=0.5)) as emu:
        assert emu.run_until(lambda v: v.prearm_ok(), 5.0)
        assert not emu.run_until(lambda v: v.armed, 0.5)
        assert emu.clock.now() >= 1.0


def test_shared_fixtures_start_both_personalities(emulator_ardupilot, emulator_px4, gcs):
    """tests/conftest.py: real-time emulators on free ports and a connected ground station."""
    for emu, autopilot in ((emulator_ardupilot, M.MAV_AUTOPILOT_ARDUPILOTMEGA),
                           (emulator_px4, M.MAV_AUTOPILOT_PX4)):
        conn = gcs(emu.tcp_port)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert hb is not None and hb.autopilot == autopilot


def test_a_stalled_emulator_reads_queued_heartbeats_before_time_moves_and_does_not_jump():
    """A starved emulator thread (here: the test holds emu.lock for 0.5 s wall = 10 s of vehicle
    time at speedup 20) must not fake a GCS loss: on resuming it first handles the heartbeats that
    queued up meanwhile, and advances at most MAX_SIM_STEP_S per loop iteration, falling behind the
    wall clock instead of jumping. (It used to run up to 4 s of ticks before reading any input,
    which expired FS_GCS_TIMEOUT = 2 s.)"""
    import threading

    from sitl import server
    speedup = 20.0
    emu = Emulator(SitlConfig(speedup=speedup, prearm_delay_s=0.0, listen="tcp:127.0.0.1:0",
                              params={"FS_GCS_ENABLE": 1, "FS_GCS_TIMEOUT": 2})).start()
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    heartbeat = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(mav)
    sock = socket.create_connection(("127.0.0.1", emu.tcp_port))
    sock.setblocking(False)
    stop = threading.Event()

    def ground_station():  # a heartbeat every 10 ms wall = 0.2 s vehicle time; reads and drops the rest
        while not stop.is_set():
            try:
                sock.sendall(heartbeat)
                while sock.recv(65536):
                    pass
            except (BlockingIOError, InterruptedError):
                pass
            except OSError:
                return
            time.sleep(0.01)

    thread = threading.Thread(target=ground_station, daemon=True)
    thread.start()
    try:
        assert emu.run_until(lambda v: v.failsafes.last_gcs_heartbeat_s is not None and v.home is not None, 20.0)
        with emu.lock:
            assert emu.vehicle.set_mode("GUIDED") == M.MAV_RESULT_ACCEPTED
        # (arming waits for the position estimate, a few vehicle seconds after boot)
        assert emu.run_until(lambda v: v.armed or (v.arm() == M.MAV_RESULT_ACCEPTED), 30.0)
        with emu.lock:
            assert emu.vehicle.takeoff(5.0) == M.MAV_RESULT_ACCEPTED
        assert emu.run_until(lambda v: v.alt_rel_m > 2.0, 30.0)
        for _ in range(2):
            with emu.lock:  # the artificial stall: the loop cannot run, heartbeats queue up
                before = emu.clock.now()
                time.sleep(0.5)
            time.sleep(0.3)  # 6 s of vehicle time at speedup 20, with heartbeats flowing
            with emu.lock:
                after = emu.clock.now()
                assert emu.vehicle.failsafes.gcs is None, emu.vehicle.statustexts[-3:]
                assert not any("Failsafe" in text for _, _, text in emu.vehicle.statustexts)
            # The stall's 10 s were not made up: the clock fell behind the wall clock (no jump).
            assert after - before < 0.8 * speedup - 5.0
        assert emu.vehicle.armed and not emu.vehicle.landed
        assert server.MAX_SIM_STEP_S < 2.0  # below the smallest FS_GCS_TIMEOUT ArduPilot accepts
    finally:
        stop.set()
        thread.join(timeout=2)
        sock.close()
        emu.stop()


def test_home_with_a_southern_latitude_is_read_without_an_equals_sign():
    from sitl.server import _attach_home_value, build_parser

    argv = _attach_home_value(["--home", "-35.36,149.16,584,353", "--speedup", "5"])
    assert build_parser().parse_args(argv).home == build_parser().parse_args(
        ["--home=-35.36,149.16,584,353", "--speedup", "5"]).home
