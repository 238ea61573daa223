"""Drive a real MAVProxy process (PyPI MAVProxy) from a test: commands go to its stdin one line at
a time, exactly as typed at the MAV> prompt, and the test waits for console lines on its stdout.

MAVProxy runs its commands on the same thread that reads the vehicle, so ``--cmd`` strings run
before any packet arrives; feeding stdin lets each command see the answers to the previous one.
Closing stdin (EOF) makes MAVProxy shut down cleanly.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path


class MavproxySession:
    def __init__(self, master: str, workdir: Path, *, extra_args: tuple[str, ...] = ()):
        workdir.mkdir(parents=True, exist_ok=True)
        (workdir / "home").mkdir(exist_ok=True)
        env = dict(os.environ, HOME=str(workdir / "home"), PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
        env.pop("DISPLAY", None)
        self.command = [sys.executable, "-m", "MAVProxy.mavproxy", "--master", master,
                        "--state-basedir", str(workdir / "state"), *extra_args]
        self.process = subprocess.Popen(self.command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True, env=env, cwd=workdir,
                                        bufsize=1, start_new_session=True)
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for raw in self.process.stdout:
            # The prompt ("STABILIZE> ") is printed without a newline before the next output.
            line = re.sub(r"^(?:[A-Z_.()0-9x]+> )+", "", raw.rstrip("\n"))
            with self._changed:
                self.lines.append(line)
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    def mark(self) -> int:
        with self._changed:
            return len(self.lines)

    def send(self, command: str) -> int:
        """Type one console line; returns a mark for :meth:`expect`."""
        mark = self.mark()
        self.process.stdin.write(command + "\n")
        self.process.stdin.flush()
        return mark

    def expect(self, pattern: str, *, since: int = 0, timeout_s: float = 30.0) -> re.Match:
        """The first line after ``since`` matching ``pattern``; AssertionError with the transcript."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                for line in self.lines[since:]:
                    match = regex.search(line)
                    if match:
                        return match
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self.process.poll() is not None and not self._reader.is_alive()):
                    raise AssertionError(f"no line matching {pattern!r} within {timeout_s:g} s; "
                                         f"MAVProxy said:\n" + "\n".join(self.lines[since:][-60:]))
                self._changed.wait(min(remaining, 0.2))

    def run(self, command: str, pattern: str, *, timeout_s: float = 30.0) -> re.Match:
        return self.expect(pattern, since=self.send(command), timeout_s=timeout_s)

    def transcript(self, since: int = 0) -> list[str]:
        with self._changed:
            return list(self.lines[since:])

    def close(self) -> None:
        if self.process.poll() is None:
            try:
                self.process.stdin.close()
            except OSError:
                pass
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=5)
        # MAVProxy forks helpers (multiprocessing, same command line) that outlive it: a real-tier run
        # left one connected to a stopped SITL for 33 min (session 9). They share its session.
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self._reader.join(timeout=2)

    def __enter__(self) -> "MavproxySession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
