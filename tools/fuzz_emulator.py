"""Fuzz the emulator in-process: generated inputs into its frame parser and protocol state machines.

    python tools/fuzz_emulator.py --count 100000 [--seed 1] [--autopilot both]

Inputs (sitl.fuzz.generate): random bytes, truncated / bit-flipped / bad-CRC / wrong-length frames,
unknown message ids, any dialect message with random fields (NaN, inf, extremes), mission uploads
with huge counts (65535), out-of-range and repeated seqs and a second simultaneous uploader,
downloads of items that do not exist, commands with NaN params, parameter reads and writes.
After each input the invariants of sitl.fuzz.FuzzTarget are checked (no crash, no swallowed
exception, no invalid or partial list stored). Prints the counts; exit 1 if any invariant broke.
"""
from __future__ import annotations

import argparse
import sys
import time

from sitl import fuzz


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=100_000, help="inputs in total (split over the personalities)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--autopilot", choices=("ardupilot", "px4", "both"), default="both")
    args = p.parse_args(argv)
    autopilots = ("ardupilot", "px4") if args.autopilot == "both" else (args.autopilot,)
    totals = {"inputs": 0, "messages": 0, "crashes": 0, "invalid": 0, "applied": 0}
    failed = False
    for k, autopilot in enumerate(autopilots):
        share = args.count // len(autopilots) + (1 if k < args.count % len(autopilots) else 0)
        start = time.monotonic()
        stats = fuzz.run(share, seed=args.seed + k, autopilot=autopilot)
        elapsed = time.monotonic() - start
        print(f"{autopilot}: inputs {stats.inputs}, messages delivered {stats.messages_delivered}, "
              f"crashes {stats.crashes}, missions applied invalid {stats.invalid_applied} "
              f"(lists applied {stats.lists_applied}), {elapsed:.1f} s; by kind {stats.kinds}")
        if stats.first_crash:
            print(f"  first crash: {stats.first_crash}")
        totals["inputs"] += stats.inputs
        totals["messages"] += stats.messages_delivered
        totals["crashes"] += stats.crashes
        totals["invalid"] += stats.invalid_applied
        totals["applied"] += stats.lists_applied
        failed |= bool(stats.crashes or stats.invalid_applied)
    print(f"total: inputs {totals['inputs']}, messages delivered {totals['messages']}, crashes {totals['crashes']}, "
          f"missions applied invalid {totals['invalid']} (valid lists applied {totals['applied']})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
