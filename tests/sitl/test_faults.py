import pytest

from sitl.faults import FaultConfig, FaultyChannel


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def frames(n):
    return [i.to_bytes(4, "big") * 4 for i in range(n)]


def run(config, n=2000, seed=1, step_s=0.001):
    clock = FakeClock()
    channel = FaultyChannel(config, seed=seed, now=clock)
    out = []
    for frame in frames(n):
        channel.push(frame)
        clock.t += step_s
        out.extend(channel.pop_due())
    clock.t += 100.0
    out.extend(channel.pop_due())
    return channel, out


def test_default_is_a_pass_through_in_order():
    channel, out = run(FaultConfig(), n=100)
    assert out == frames(100)
    assert channel.stats["lost"] == 0


def test_loss_rate_is_close_to_the_configured_probability():
    channel, out = run(FaultConfig(loss=0.25))
    assert 0.21 < 1 - len(out) / 2000 < 0.29
    assert channel.stats["lost"] == 2000 - len(out)


def test_duplicates_appear_twice():
    _, out = run(FaultConfig(duplicate=0.1))
    extra = len(out) - len(set(out))
    assert 150 < extra < 250


def test_reorder_changes_order_but_loses_nothing():
    _, out = run(FaultConfig(reorder=0.1))
    assert sorted(out) == sorted(frames(2000))
    assert out != frames(2000)


def test_latency_holds_frames_until_due():
    clock = FakeClock()
    channel = FaultyChannel(FaultConfig(latency_ms=80), seed=3, now=clock)
    channel.push(b"abc")
    clock.t = 0.079
    assert channel.pop_due() == []
    clock.t = 0.081
    assert channel.pop_due() == [b"abc"]


def test_corruption_flips_bits_without_changing_length():
    _, out = run(FaultConfig(corrupt=1.0), n=50)
    assert all(len(a) == len(b) and a != b for a, b in zip(out, frames(50)))


def test_same_seed_same_faults():
    config = FaultConfig(loss=0.2, duplicate=0.05, reorder=0.05, latency_ms=80, jitter_ms=40, corrupt=0.01)
    assert run(config, seed=7)[1] == run(config, seed=7)[1]
    assert run(config, seed=7)[1] != run(config, seed=8)[1]


@pytest.mark.parametrize("field,value", [("loss", 1.5), ("reorder", -0.1), ("latency_ms", -1)])
def test_out_of_range_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        FaultConfig(**{field: value})


# -- on the emulator's links -----------------------------------------------------------------------

def _frames_of(*msgs, signed=False):
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    if signed:
        mav.signing.secret_key = b"k" * 32
        mav.signing.sign_outgoing = True
    return [bytes(m.pack(mav)) for m in msgs]


@pytest.mark.parametrize("signed", [False, True])
def test_frame_splitter_cuts_any_chunking_into_the_frames(signed):
    import random

    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from sitl.faults import FrameSplitter
    msgs = [mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
            mavlink2.MAVLink_statustext_message(4, b"hello"),
            mavlink2.MAVLink_mission_item_int_message(1, 1, 3, 6, 16, 0, 1, 0, 0, 0, 0, 1, 2, 3.0, 0)]
    frames = _frames_of(*msgs, signed=signed)
    v1 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    frames.append(bytes(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(v1, force_mavlink1=True)))
    stream = b"\x00junk" + b"".join(frames)
    rng = random.Random(3)
    for _ in range(20):
        splitter, out, i = FrameSplitter(), [], 0
        while i < len(stream):
            n = rng.randrange(1, 40)
            out += splitter.feed(stream[i:i + n])
            i += n
        assert out == frames


def test_faults_apply_in_simulated_time_each_way():
    """Lockstep: 300 ms up and 200 ms down of simulated latency; however long the test waits in wall
    time, the COMMAND_ACK arrives only once 0.5 s of vehicle time have been stepped."""
    import time

    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from sitl.server import Emulator, SitlConfig
    from sitl.testing import LockstepGcs
    config = SitlConfig(listen="tcp:127.0.0.1:0", speedup=0, prearm_delay_s=1.0, seed=1,
                        faults_up=FaultConfig(latency_ms=300), faults_down=FaultConfig(latency_ms=200))
    with Emulator(config) as emu:
        gcs = _lockstep_gcs(emu, LockstepGcs)
        try:
            gcs.conn.mav.command_long_send(1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0,
                                           mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
            time.sleep(0.3)  # wall time alone moves nothing
            got = gcs.step(0.44, chunk_s=0.02)
            assert not [m for m in got if m.get_type() == "COMMAND_ACK"]
            got = gcs.step(0.1, chunk_s=0.02)
            assert [m for m in got if m.get_type() == "COMMAND_ACK"]
        finally:
            gcs.close()


def _lockstep_gcs(emu, cls):
    """LockstepGcs waits for a HEARTBEAT right away; with latency, step until one is through."""
    import types
    gcs = cls.__new__(cls)
    from pymavlink import mavutil
    gcs.emu, gcs.log = emu, []
    gcs.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{emu.tcp_port}", source_system=255,
                                          source_component=190, autoreconnect=False)
    for _ in range(50):
        if any(m.get_type() == "HEARTBEAT" for m in gcs.step(0.1)):
            break
    gcs.close = types.MethodType(cls.close, gcs)
    return gcs


def test_the_link_can_be_cut_and_restored_while_running(make_emulator, gcs):
    from sitl.faults import LinkFaultConfig
    emu = make_emulator(speedup=5.0)
    conn = gcs(emu.tcp_port)
    with emu.lock:
        emu.faults.cut()
    while conn.recv_match(blocking=False) is not None:  # what was already on the way
        pass
    assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.5) is None  # 7.5 s of vehicle time
    with emu.lock:
        emu.faults.set(LinkFaultConfig())
    assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0) is not None
    stats = emu.faults.stats()[0]
    assert stats["down"]["lost"] > 0
