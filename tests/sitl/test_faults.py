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
