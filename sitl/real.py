"""Start and stop a real autopilot SITL (ArduPilot Copter, PX4 SIH) at a given home, for tests
and for the fidelity command. The binaries are built outside this repository; they are found
through environment variables:

    HABC_ARDUCOPTER           the arducopter SITL binary (ArduPilot 4.5.7: build/sitl/bin/arducopter)
    HABC_ARDUCOPTER_DEFAULTS  its default parameters (Tools/autotest/default_params/copter.parm)
    HABC_PX4_BUILD            PX4's build directory (build/px4_sitl_default, with bin/px4 and etc/)
    PX4_SIH_NOISE_SCALE       passed on to px4 like the rest of the environment: the local build
                              variant of docs/px4-sih.md ("SIH without its noise") scales SIH's
                              hard-coded sensor noise by it (0: none); upstream's px4 ignores it
    HABC_PX4_QUIET_BUILD      that variant's build directory: the real tier's scale-1 PX4
                              campaign (tests/realsitl) flies it with PX4_SIH_NOISE_SCALE=0

    with start(autopilot, home=(lat, lon, alt_m, heading_deg)) as sitl:
        sitl.connection        # e.g. "tcp:127.0.0.1:5770" (ArduPilot) or "udpin:127.0.0.1:24550" (PX4)

Each instance runs in a scratch directory of its own with wiped parameters (ArduPilot ``-w``,
PX4 ``-w RUNDIR``), on ports no other process holds, and is killed with its process group on exit.
Nothing here imports habc_mission: the emulator package stays independent of the product.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ARDUCOPTER_ENV = "HABC_ARDUCOPTER"
ARDUCOPTER_DEFAULTS_ENV = "HABC_ARDUCOPTER_DEFAULTS"
PX4_BUILD_ENV = "HABC_PX4_BUILD"
AUTOPILOTS = ("ardupilot", "px4")
ARDUPILOT_BASE_PORT = 5760  # instance I serves TCP 5760 + 10 I (and 5762, 5763 + 10 I)
PX4_SIH_AIRFRAME = "10040"  # sihsim_quadx
# EKF2 told the truth about SIH's sensors (PX4 1.15.4 source; no parameter changes the noise itself):
# - simulator_sih/sih.cpp:440-441 adds white noise of 0.5 / 1.7 / 1.4 m/s^2 to the accelerometer and
#   0.14 / 0.07 / 0.03 rad/s to the gyro at the 200 Hz loop (min(IMU_GYRO_RATEMAX, IMU_INTEG_RATE)),
#   far above EKF2's defaults (EKF2_ACC_NOISE 0.35, EKF2_GYR_NOISE 0.015): set to the largest values
#   the parameters allow (ekf2/module.yaml: 1.0 and 0.1);
# - sensor_gps_sim/SensorGpsSim.cpp:110-118 samples the groundtruth of the moment (no latency) and adds
#   0.2 m / 0.5 m white noise, while EKF2_GPS_DELAY assumes a receiver 110 ms late: 0.
# Measured on case 1 (docs/px4-sih.md): the estimate's distance from SIH's groundtruth fell from
# 0.09-0.20 m (mean over the flight, three flights) to 0.07-0.10 m.
PX4_SIH_EKF2 = {"EKF2_ACC_NOISE": 1.0, "EKF2_GYR_NOISE": 0.1, "EKF2_GPS_DELAY": 0.0}
START_TIMEOUT_S = 30.0


class RealSitlUnavailable(RuntimeError):
    """The binaries for a real SITL are not configured here (the message says which variable)."""


@dataclass
class RealSitl:
    autopilot: str
    connection: str
    process: subprocess.Popen
    workdir: Path
    log_path: Path
    home: tuple[float, float, float, float]
    _own_workdir: bool = field(default=True, repr=False)
    leftovers: tuple[Path, ...] = ()  # files the process leaves behind when killed

    def __enter__(self) -> "RealSitl":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def alive(self) -> bool:
        return self.process.poll() is None

    def log_tail(self, lines: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    def stop(self) -> None:
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGTERM)
                self.process.wait(timeout=10)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                try:
                    os.killpg(self.process.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.process.wait(timeout=10)
        if self._own_workdir:
            shutil.rmtree(self.workdir, ignore_errors=True)
        for path in self.leftovers:
            path.unlink(missing_ok=True)


def missing(autopilot: str) -> str | None:
    """Why ``autopilot`` cannot be started here (None if it can)."""
    if autopilot == "ardupilot":
        needed = (ARDUCOPTER_ENV, ARDUCOPTER_DEFAULTS_ENV)
        paths = [os.environ.get(name, "") for name in needed]
        check = [Path(p) for p in paths]
    elif autopilot == "px4":
        needed = (PX4_BUILD_ENV,)
        build = os.environ.get(PX4_BUILD_ENV, "")
        check = [Path(build) / "bin" / "px4", Path(build) / "etc"] if build else [Path("")]
        paths = [build]
    else:
        return f"unknown autopilot {autopilot!r}"
    for name, value in zip(needed, paths):
        if not value:
            return f"{name} is not set (see sitl/real.py: the real {autopilot} SITL is built outside the repository)"
    for path in check:
        if not path.exists():
            return f"{path} does not exist (from {', '.join(needed)})"
    return None


def recorder_arguments(description: str) -> argparse.ArgumentParser:
    """The arguments every tool that records a real autopilot takes (tools/record_*.py)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--autopilot", choices=AUTOPILOTS, required=True)
    parser.add_argument("--out", type=Path, required=True)
    return parser


def ready_to_record(tool: str, args: argparse.Namespace) -> bool:
    """Whether ``args.autopilot`` can be started here (else one line on stderr, naming ``tool``);
    ``args.out`` made."""
    why = missing(args.autopilot)
    if why:
        print(f"{tool}: {why}", file=sys.stderr)
        return False
    args.out.mkdir(parents=True, exist_ok=True)
    return True


def _tcp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(ports_of, is_free, *, first: int = 1, last: int = 200, usable=lambda instance: True) -> int:
    """The lowest instance number in first..last whose ports are all free (and ``usable``)."""
    for instance in range(first, last + 1):
        if usable(instance) and all(is_free(port) for port in ports_of(instance)):
            return instance
    raise RuntimeError(f"no free SITL instance in {first}..{last}")


def _ardupilot_ports(instance: int) -> tuple[int, ...]:
    base = ARDUPILOT_BASE_PORT + 10 * instance
    return (base, base + 2, base + 3)


def _launch(autopilot: str, command: list[str], env, workdir: Path, own_workdir: bool,
            home: tuple[float, float, float, float], connection: str, bound) -> RealSitl:
    """Start ``command`` in its own process group, logging to the work directory, and wait until
    ``bound()`` says it holds its MAVLink port."""
    log_path = workdir / f"{autopilot}.log"
    with log_path.open("wb") as log:
        process = subprocess.Popen(command, cwd=workdir, env=env, stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, start_new_session=True)
    sitl = RealSitl(autopilot, connection, process, workdir, log_path, home, own_workdir)
    deadline = time.monotonic() + START_TIMEOUT_S
    while not bound():
        if process.poll() is not None or time.monotonic() > deadline:
            tail = sitl.log_tail(5)
            sitl.stop()
            raise RuntimeError(f"{autopilot} SITL did not open {connection} within {START_TIMEOUT_S:g} s "
                               f"(exit code {process.returncode}); its log: {tail}")
        time.sleep(0.1)
    return sitl


def _workdir(prefix: str, workdir: Path | None) -> tuple[Path, bool]:
    if workdir is not None:
        workdir.mkdir(parents=True, exist_ok=True)
        return workdir, False
    return Path(tempfile.mkdtemp(prefix=prefix)), True


def start_arducopter(home: tuple[float, float, float, float], *, speedup: float = 1.0,
                     params: dict[str, float] | None = None, workdir: Path | None = None) -> RealSitl:
    """ArduCopter SITL (``--model +``) at ``home`` = (lat, lon, alt AMSL m, heading deg).

    It serves MAVLink on TCP 5760 + 10 I (the first client gets SERIAL0); it waits for that client
    before its clock runs."""
    why = missing("ardupilot")
    if why:
        raise RealSitlUnavailable(why)
    workdir, own = _workdir("habc-arducopter-", workdir)
    defaults = [os.environ[ARDUCOPTER_DEFAULTS_ENV]]
    if params:
        extra = workdir / "habc.parm"
        extra.write_text("".join(f"{name} {value:g}\n" for name, value in params.items()))
        defaults.append(str(extra))
    instance = free_instance(_ardupilot_ports, _tcp_free)
    lat, lon, alt, heading = home
    command = [os.environ[ARDUCOPTER_ENV], "--model", "+", "--speedup", f"{speedup:g}",
               "--defaults", ",".join(defaults), "--home", f"{lat:.8f},{lon:.8f},{alt:.2f},{heading:.1f}",
               "-w", "-I", str(instance)]
    port = _ardupilot_ports(instance)[0]
    return _launch("ardupilot", command, os.environ, workdir, own, home, f"tcp:127.0.0.1:{port}",
                   lambda: not _tcp_free(port))


def start(autopilot: str, home: tuple[float, float, float, float], **kwargs) -> RealSitl:
    if autopilot == "ardupilot":
        return start_arducopter(home, **kwargs)
    if autopilot == "px4":
        return start_px4_sih(home, **kwargs)
    raise RealSitlUnavailable(f"unknown autopilot {autopilot!r}")


def _px4_ports(instance: int) -> tuple[int, ...]:
    """UDP ports PX4 instance I binds (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink): the GCS
    link listens on 18570 + I and answers whoever speaks to it there."""
    return (18570 + instance, 14580 + instance, 14280 + instance, 13030 + instance, 19450 + instance)


def start_px4_sih(home: tuple[float, float, float, float], *, speedup: float = 1.0,
                  params: dict[str, float] | None = None, workdir: Path | None = None,
                  ekf2_tuned: bool = True, groundtruth_hz: float = 0.0) -> RealSitl:
    """PX4 SIH quadrotor (airframe 10040, no external simulator) at ``home``.

    The home goes in through SIH_LOC_LAT0 / LON0 (degE7) and SIH_LOC_H0 (m AMSL), set in a
    px4-rc.params that rcS sources from PATH before it starts the simulator; with ``ekf2_tuned``
    the EKF2 parameters of PX4_SIH_EKF2 too (``params`` go last and win). ``groundtruth_hz`` > 0
    adds SIH's groundtruth to the GCS link as HIL_STATE_QUATERNION (mavlink/streams
    HIL_STATE_QUATERNION.hpp reads vehicle_global_position_groundtruth), through a px4-rc.mavlink
    that rcS sources from PATH after its own. The client connects with udpout to the instance's
    GCS port (MAV_SYS_ID is I + 1)."""
    why = missing("px4")
    if why:
        raise RealSitlUnavailable(why)
    build = Path(os.environ[PX4_BUILD_ENV])
    workdir, own = _workdir("habc-px4-", workdir)
    lat, lon, alt, _heading = home
    rc_dir = workdir / "rc"
    rc_dir.mkdir(exist_ok=True)
    values = {"SIH_LOC_LAT0": round(lat * 1e7), "SIH_LOC_LON0": round(lon * 1e7), "SIH_LOC_H0": alt,
              **(PX4_SIH_EKF2 if ekf2_tuned else {}), **(params or {})}
    (rc_dir / "px4-rc.params").write_text("".join(f"param set {k} {v}\n" for k, v in values.items()))
    if groundtruth_hz > 0:
        (rc_dir / "px4-rc.mavlink").write_text(
            ". ${R}etc/init.d-posix/px4-rc.mavlink\n"
            f"mavlink stream -r {groundtruth_hz:g} -s HIL_STATE_QUATERNION -u $udp_gcs_port_local\n")
    # PX4 refuses an instance whose server socket exists ("PX4 server already running for instance
    # 0"), and leaves that socket behind when killed.
    instance = free_instance(_px4_ports, _udp_free, first=0, usable=lambda i: not _px4_socket(i).exists())
    env = {**os.environ, "PX4_SYS_AUTOSTART": PX4_SIH_AIRFRAME, "PX4_SIMULATOR": "sihsim", "HEADLESS": "1",
           "PX4_SIM_SPEED_FACTOR": f"{speedup:g}", "PATH": f"{rc_dir}:{os.environ.get('PATH', '')}"}
    rundir = workdir / "run"
    command = [str(build / "bin" / "px4"), "-d", "-i", str(instance), "-w", str(rundir), str(build / "etc")]
    port = _px4_ports(instance)[0]
    sitl = _launch("px4", command, env, workdir, own, home, f"udpout:127.0.0.1:{port}",
                   lambda: not _udp_free(port))
    sitl.leftovers = (_px4_socket(instance),)
    return sitl


def _px4_socket(instance: int) -> Path:
    return Path(tempfile.gettempdir()) / f"px4-sock-{instance}"
