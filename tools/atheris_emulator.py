"""Coverage-guided fuzzing of the emulator with atheris (libFuzzer): bytes into the frame parser and on
into the vehicle and its protocol state machines (sitl.fuzz.FuzzTarget), invariants after each input.

    pip install atheris   # or: pip install -e .[fuzz]
    python tools/atheris_emulator.py -runs=200000 [-seed=1] [corpus_dir]

The first byte picks the link (two ground stations: a second uploader), the rest is the wire data;
every 8th input advances simulated time. A broken invariant raises InvariantBroken and libFuzzer stops
with the input (libFuzzer prints "Done N runs" when none did). Without a corpus directory argument a
seed corpus of generated frames (sitl.fuzz.generate) is written to a temporary directory.
"""
from __future__ import annotations

import sys

try:
    import atheris
except ImportError:  # optional: only this tool needs it
    sys.exit("atheris is not installed: pip install -e .[fuzz]  (or pip install atheris)")

with atheris.instrument_imports(include=["sitl", "pymavlink"]):
    from sitl import fuzz

TARGETS = {}


def _target() -> fuzz.FuzzTarget:
    if "t" not in TARGETS:
        TARGETS["t"] = fuzz.FuzzTarget("ardupilot", seed=1)
    return TARGETS["t"]


def test_one_input(data: bytes) -> None:
    target = _target()
    if not data:
        return
    target.feed_bytes(data[1:], data[0] & 1)
    target.stats.inputs += 1
    if target.stats.inputs % 8 == 0:
        target.tick(1 + (data[0] >> 4))
    target.check()


def _seed_corpus(n: int = 300) -> str:
    """A directory of generated inputs (valid, corrupted and protocol frames) to start from."""
    import random
    import tempfile
    from pathlib import Path
    directory = Path(tempfile.mkdtemp(prefix="habc-atheris-"))
    rng, target = random.Random(1), fuzz.FuzzTarget("ardupilot", seed=0)
    for i in range(n):
        _, frames = fuzz.generate(rng, target)
        link = frames[0][0]
        (directory / f"seed{i}").write_bytes(bytes([link]) + b"".join(data for _, data in frames))
    target.close()
    return str(directory)


def main() -> None:
    argv = list(sys.argv)
    if not any(not a.startswith("-") for a in argv[1:]):
        argv.append(_seed_corpus())  # libFuzzer also writes new interesting inputs there
    atheris.Setup(argv, test_one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
