"""The emulator process: sockets, the simulated clock, the vehicle, the tlog, and ``habc-sitl``.

In-process use (tests)::

    with Emulator(SitlConfig(autopilot="px4", listen="tcp:127.0.0.1:0", speedup=0)) as emu:
        port = emu.tcp_port
        emu.step(5.0)            # lockstep: advance 5 simulated seconds now
        emu.vehicle.truth_track  # ground truth

With ``speedup > 0`` a background thread runs ticks paced by the wall clock; with ``speedup=0``
(lockstep) the thread only serves the sockets and ``step()`` advances time. Either way every
vehicle access happens under ``emu.lock`` (``with emu.lock: ...`` for in-process inspection).
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from sitl import personality as personalities
from sitl.cli_checks import ArgumentParser, endpoint, finite_float
from sitl.clock import SimClock
from sitl.faults import FaultConfig, FaultInjector, LinkFaultConfig, add_fault_arguments, faults_from_args
from sitl.signing import VehicleSigning, key_from_file
from sitl.tlog import TlogWriter
from sitl.transport import Transport, parse_endpoint
from sitl.vehicle import Environment, Vehicle

log = logging.getLogger(__name__)

ARDUPILOT_SITL_HOME = (-35.363261, 149.165230, 584.0, 353.0)
MAX_SIM_STEP_S = 0.5  # simulated seconds one loop iteration may advance (real-time mode)
MAX_DRAIN_ROUNDS = 50  # socket reads per iteration before time advances anyway


@dataclass
class SitlConfig:
    """Everything ``habc-sitl`` takes on its command line, plus test knobs."""

    autopilot: str = "ardupilot"
    listen: str | None = "tcp:127.0.0.1:5760"
    outputs: tuple[str, ...] = ()
    home: tuple[float, float, float, float] = ARDUPILOT_SITL_HOME
    speedup: float = 1.0          # 0 = lockstep (emu.step drives time)
    seed: int | None = None
    sysid: int = 1
    compid: int = 1
    tlog: str | None = None
    tick_hz: float = 50.0
    prearm_delay_s: float | None = None   # None: the personality's (ArduPilot 8 s, PX4 38 s)
    busy_after_change_s: float = 0.0      # PX4: TEMPORARILY_REJECTED arming this long after an
                                          # upload or mode change
    storage_ready_after_s: float = 0.0    # ArduPilot: uploads get NO_SPACE this long after boot
    wind_m_s: float = 0.0
    wind_from_deg: float = 0.0
    gust_m_s: float = 0.0
    gps_noise_m: float = 0.0
    params: dict[str, float] = field(default_factory=dict)
    faults: FaultConfig = FaultConfig()       # both directions (sitl/faults.py), seeded by seed
    faults_up: FaultConfig | None = None      # client -> vehicle only (overrides faults)
    faults_down: FaultConfig | None = None    # vehicle -> client only (overrides faults)
    signing_key: bytes | None = None          # MAVLink 2 signing, 32 bytes (sitl/signing.py)

    def __post_init__(self) -> None:
        personalities.get(self.autopilot)
        if self.listen:
            parse_endpoint(self.listen)
        for spec in self.outputs:
            parse_endpoint(spec)
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"sysid {self.sysid} out of range 1..255")
        if not 1 <= self.compid <= 255:
            raise ValueError(f"compid {self.compid} out of range 1..255")
        if not self.speedup >= 0:
            raise ValueError(f"speedup {self.speedup} must be >= 0")
        lat, lon, _alt, _hdg = self.home
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise ValueError(f"home {self.home}: latitude/longitude out of range")


class Emulator:
    """A vehicle behind sockets. Context manager; ``start()``/``stop()`` also work."""

    def __init__(self, config: SitlConfig | None = None) -> None:
        self.config = config or SitlConfig()
        cfg = self.config
        self.clock = SimClock(tick_s=1.0 / cfg.tick_hz, speedup=cfg.speedup)
        self.lock = threading.RLock()
        self._tlog = TlogWriter(cfg.tlog, self.clock.now) if cfg.tlog else None
        self.transport = Transport(sysid=cfg.sysid, compid=cfg.compid,
                                   tap=self._tlog.write if self._tlog else None)
        self.faults = FaultInjector(LinkFaultConfig(cfg.faults_up or cfg.faults, cfg.faults_down or cfg.faults,
                                                    cfg.seed or 0), now=self.clock.now)
        self.signing = VehicleSigning(cfg.signing_key) if cfg.signing_key is not None else None
        self.transport.on_new_link = self._on_new_link
        self.vehicle = Vehicle(
            personalities.get(cfg.autopilot), now=self.clock.now, home=cfg.home,
            sysid=cfg.sysid, compid=cfg.compid, prearm_delay_s=cfg.prearm_delay_s,
            busy_after_change_s=cfg.busy_after_change_s, seed=cfg.seed,
            storage_ready_after_s=cfg.storage_ready_after_s,
            environment=Environment(cfg.wind_m_s, cfg.wind_from_deg, cfg.gust_m_s, cfg.gps_noise_m),
            links=lambda: self.transport.links, param_overrides=cfg.params)
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._known_links: set[int] = set()
        self._stopped = False
        self.tcp_port: int | None = None
        self._max_ticks_per_iteration = max(1, int(round(MAX_SIM_STEP_S / self.clock.tick_s)))

    # -- lifecycle ----------------------------------------------------------------------------------
    def start(self) -> "Emulator":
        cfg = self.config
        if cfg.listen:
            ep = parse_endpoint(cfg.listen)
            self.transport.listen_tcp(ep.host, ep.port)
            self.tcp_port = self.transport.tcp_port
        for spec in cfg.outputs:
            self.transport.open(spec)
        self._attach_new_links()
        self._running.set()
        self.clock.reanchor()
        self._thread = threading.Thread(target=self._run, name="habc-sitl", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop and close every socket and the tlog (safe to call twice)."""
        if self._stopped:
            return
        self._stopped = True
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.transport.close()
        if self._tlog is not None:
            self._tlog.close()

    def __enter__(self) -> "Emulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- in-process API -------------------------------------------------------------------------------
    def step(self, seconds: float) -> None:
        """Lockstep only: advance ``seconds`` of simulated time now (serving sockets in between)."""
        if not self.clock.lockstep:
            raise RuntimeError("step() needs lockstep mode (SitlConfig(speedup=0))")
        ticks = int(round(seconds / self.clock.tick_s))
        for _ in range(ticks):
            with self.lock:
                self._poll(0.0)
                self._tick()

    def run_until(self, predicate: Callable[[Vehicle], bool], timeout_s: float) -> bool:
        """Until ``predicate(vehicle)`` holds or ``timeout_s`` simulated seconds pass (stepping in
        lockstep, waiting in real time); returns whether it held."""
        end = self.clock.now() + timeout_s
        while self.clock.now() < end:
            with self.lock:
                if predicate(self.vehicle):
                    return True
            if self.clock.lockstep:
                self.step(self.clock.tick_s)
            else:
                time.sleep(0.005)
        with self.lock:
            return predicate(self.vehicle)

    def reset_vehicle(self, home: tuple[float, float, float, float]) -> None:
        """Disarm on the ground at a new home (same clock, parameters and stored plans)."""
        with self.lock:
            self.vehicle.reset(home)

    # -- the loop -------------------------------------------------------------------------------------
    def _on_new_link(self, link) -> None:
        """Every new link gets fault injection (a pass-through unless configured) and signing."""
        self.faults.attach(link)
        if self.signing is not None:
            self.signing.attach(link)

    def _attach_new_links(self) -> None:
        for link in self.transport.links:
            self._attach(link)

    def _attach(self, link) -> None:
        """Give a link seen for the first time its telemetry streams."""
        if id(link) not in self._known_links:
            self._known_links.add(id(link))
            self.vehicle.telemetry.attach(link)

    def _poll(self, timeout_s: float) -> int:
        ready = self.transport.poll(timeout_s, self._on_message)
        self._attach_new_links()
        return ready

    def _drain(self) -> None:
        """Handle everything already waiting on the sockets (bounded, so a flood cannot stall time)."""
        for _ in range(MAX_DRAIN_ROUNDS):
            if not self._poll(0.0):
                return

    def _on_message(self, msg, link) -> None:
        self._attach(link)
        self.vehicle.handle(msg, link)

    def _tick(self) -> None:
        self.clock.advance()
        try:
            self.vehicle.tick(self.clock.tick_s)
        except Exception:  # logged; the vehicle keeps its last state and the link stays up
            log.exception("vehicle tick failed at %.2f s", self.clock.now())
        self.vehicle.telemetry.send_due(self.transport.links)

    def _run(self) -> None:
        try:
            while self._running.is_set():
                if self.clock.lockstep:
                    with self.lock:
                        self._poll(0.0)
                    time.sleep(0.002)
                    continue
                with self.lock:
                    # Input first: heartbeats that queued up while this thread was starved must be
                    # seen before simulated time moves on, or a busy machine fakes a GCS loss.
                    self._drain()
                    # At most MAX_SIM_STEP_S of simulated time per iteration: after a long stall the
                    # simulation falls behind the wall clock (the clock re-anchors) instead of jumping
                    # ahead in one go without reading input, as ArduPilot SITL slows down under load.
                    for _ in range(self.clock.ticks_due(max_ticks=self._max_ticks_per_iteration)):
                        self._tick()
                wait = min(self.clock.wall_until_next_tick(), 0.02)
                if wait > 0:
                    time.sleep(wait) if not self.transport.links else self._idle_wait(wait)
        except Exception:
            log.exception("emulator loop crashed")
            raise

    def _idle_wait(self, wait: float) -> None:
        with self.lock:
            self._poll(wait)


# -- command line ------------------------------------------------------------------------------------
MAX_SPEEDUP = 1000.0  # simulated seconds per wall second
MAX_DELAY_S = 3600.0  # --prearm-delay
MAX_WIND_M_S = 50.0  # --wind, --gust: a storm; no multicopter holds position in more
MAX_GPS_NOISE_M = 100.0
_HOME_FIELDS = (("latitude", finite_float(-90.0, 90.0)), ("longitude", finite_float(-180.0, 180.0)),
                ("altitude", finite_float(-1000.0, 10000.0)), ("heading", finite_float(0.0, 360.0)))


def _parse_home(text: str) -> tuple[float, float, float, float]:
    parts = text.split(",")
    if len(parts) == 3:
        parts.append("0")
    if len(parts) != 4:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT[,HEADING], got {text[:40]!r}")
    values = []
    for (name, check), part in zip(_HOME_FIELDS, parts):
        try:
            values.append(check(part))
        except argparse.ArgumentTypeError as error:
            raise argparse.ArgumentTypeError(f"{name} {error}") from None
    return tuple(values)  # type: ignore[return-value]


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="habc-sitl", description="Pure-Python MAVLink 2 multicopter "
                       "emulator with ArduPilot Copter and PX4 personalities.")
    p.add_argument("--autopilot", choices=sorted(personalities.PERSONALITIES), default="ardupilot")
    p.add_argument("--listen", type=endpoint("tcp"), default="tcp:127.0.0.1:5760",
                   help="tcp:HOST:PORT server (port 0: any free port; '' for none)")
    p.add_argument("--out", type=endpoint("udpout"), action="append", default=[], metavar="udpout:HOST:PORT",
                   help="UDP output to a ground station (repeatable)")
    p.add_argument("--home", type=_parse_home, default=ARDUPILOT_SITL_HOME,
                   metavar="LAT,LON,ALT,HEADING")
    p.add_argument("--speedup", type=finite_float(0.0, MAX_SPEEDUP, above=True), default=1.0)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--sysid", type=int, default=1)
    p.add_argument("--compid", type=int, default=1, help="component id (MAVSDK needs 1)")
    p.add_argument("--tlog", default=None, metavar="FILE")
    p.add_argument("--prearm-delay", type=finite_float(0.0, MAX_DELAY_S), default=None, metavar="S",
                   help="simulated seconds until the position estimate is ready")
    p.add_argument("--wind", type=finite_float(0.0, MAX_WIND_M_S), default=0.0, metavar="M_S")
    p.add_argument("--gust", type=finite_float(0.0, MAX_WIND_M_S), default=0.0, metavar="M_S")
    p.add_argument("--gps-noise", type=finite_float(0.0, MAX_GPS_NOISE_M), default=0.0, metavar="M")
    p.add_argument("--truth-csv", default=None, metavar="FILE",
                   help="write the ground-truth track as CSV on exit")
    p.add_argument("--signing-key-file", default=None, metavar="FILE",
                   help="MAVLink 2 signing: FILE holds a passphrase, the key is its SHA-256 (MAVProxy "
                        "`signing setup`); unsigned and wrongly signed messages are then ignored")
    add_fault_arguments(p)
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def _reliability_options(args) -> dict:
    """SitlConfig fields from the fault and signing options (ValueError names a bad value)."""
    up, down = faults_from_args(args)
    key = key_from_file(args.signing_key_file) if args.signing_key_file else None
    return {"faults_up": up, "faults_down": down, "signing_key": key}


def _attach_home_value(argv: list[str]) -> list[str]:
    """``--home -35.36,149.16,584,353`` as users type it: argparse alone reads the southern
    latitude as an option, so glue the value on (``--home=-35.36,...``)."""
    argv = list(argv)
    for i, word in enumerate(argv[:-1]):
        if word == "--home" and argv[i + 1].startswith("-"):
            argv[i:i + 2] = [f"--home={argv[i + 1]}"]
            break
    return argv


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(_attach_home_value(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(message)s")
    try:
        config = SitlConfig(autopilot=args.autopilot, listen=args.listen or None,
                            outputs=tuple(args.out), home=args.home, speedup=args.speedup,
                            seed=args.seed, sysid=args.sysid, compid=args.compid, tlog=args.tlog,
                            prearm_delay_s=args.prearm_delay, wind_m_s=args.wind,
                            gust_m_s=args.gust, gps_noise_m=args.gps_noise,
                            **_reliability_options(args))
        emu = Emulator(config)
        if args.truth_csv:
            emu.vehicle.truth_track.stream_csv(args.truth_csv)
        emu.start()
    except (ValueError, OSError) as error:
        print(f"habc-sitl: {error}", file=sys.stderr)
        return 2
    host = parse_endpoint(args.listen).host if args.listen else ""
    where = f"tcp:{f'[{host}]' if ':' in host else host}:{emu.tcp_port}" if emu.tcp_port else ""
    print(f"habc-sitl: {args.autopilot} sysid {args.sysid} {where} {' '.join(args.out)} "
          f"speedup {args.speedup:g} (Ctrl-C to stop)", flush=True)
    stop = threading.Event()
    # SIGINT handled here, not left to Python's KeyboardInterrupt: a process started in the
    # background of a non-interactive shell inherits SIGINT ignored (POSIX, asynchronous lists),
    # and Python then installs no handler of its own, so Ctrl-C / kill -INT did nothing (CI's
    # test_command_line_runs_until_interrupted, the server still waiting 30 s after the signal)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    try:
        while not stop.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
        emu.vehicle.truth_track.close()  # --truth-csv: streamed as recorded, complete however long the run
        for line in _reliability_summary(emu):
            print(f"habc-sitl: {line}", flush=True)
    return 0


def _reliability_summary(emu: Emulator) -> list[str]:
    """On exit: what the signing check dropped and what the fault injection did."""
    lines = []
    if emu.signing is not None:
        s = emu.signing.stats
        lines.append(f"signing: {s.good} good, {s.bad_signature} bad signature or replay, "
                     f"{s.unsigned_accepted} accepted unsigned (RADIO_STATUS), {s.rejected} rejected")
    if emu.faults.config.active:
        for i, link in enumerate(emu.faults.stats()):
            lines.append(f"faults on link {i}: up {link['up']}, down {link['down']}")
    return lines


if __name__ == "__main__":
    sys.exit(main())
