"""MAVProxy module: plan HABC missions, upload and fly them through MAVProxy's own link.

    module load habc_mission.mavproxy_habc
    habc scenario paper | FILE.toml           choose the map (default: paper)
    habc plan case1 [--algorithm habc|abc|lahc|exact] [--seed N] [--bees N] [--cycles N]
                    [--waypoints N] [--margin M] [--no-shortcut]
    habc upload [--fence] [--end land|rtl|loiter] [--scale K] [--anchor-at-vehicle]
                                              --scale K flies the map K times larger (as
                                              plan --upload --scale: PX4 on GPS needs 5 on the paper map)
    habc fly [--timeout S]                    AUTO, monitor, verify the flown track (default
                                              timeout: from the flown path, as habc-mission fly)
    habc status                               scenario, plan, mission, vehicle, live clearance
    habc show                                 obstacles, margins, path, track on the map (module load map)
    habc save DIR                             mission.plan and mission.waypoints of the last upload
    habc zone add NAME circle X Y R | add NAME ellipse X Y A B [ANGLE] | add NAME polygon X,Y X,Y X,Y ...
    habc zone clear NAME                      while flying: a no-fly zone appears (or is lifted) and the
                                              mission is replanned and swapped in flight (local metres)
    habc reroute ZONES... [--margin M] [--fence] [--move-inside] [--seed N]
                                              the vehicle's mission around no-fly zones: download,
                                              reroute the crossing legs, upload, read back

The module is thin: it parses commands and hands the work to the package (planning, mission, the
link's mission protocol and flight, verify). The link runs over MAVProxy's master connection: a
:class:`MavproxyLink` is a MavlinkClient without a socket or threads of its own, fed with every
packet MAVProxy's main loop hands to :meth:`HabcModule.mavlink_packet`, sending with MAVProxy's
``master.mav``. Long jobs (plan, upload, fly) run on one worker thread because MAVProxy handles
commands on the same thread that receives packets. After an upload MAVProxy's own wp (and fence)
module fetches the new lists, so its `wp list`, map and editor show them. Errors are printed as one
line (``habc: error: ...``); nothing raised here can unload the module.
"""
from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

try:
    from MAVProxy.modules.lib import mp_module
except ImportError as error:  # pragma: no cover - only without the extra
    raise ImportError("habc_mission.mavproxy_habc needs MAVProxy: "
                      "pip install 'habc-mission[mavproxy]'") from error

from . import api, pipeline, validate
from .errors import HabcError, InputError
from .formats import write_mission_files
from .link.client import PymavlinkClient
from .link.connection import Endpoint, MavlinkClient
from .mission.items import ENDINGS
from .verify import event_line

SHOW_LAYER = "HABC"
TRACK_REDRAW_S = 1.0
MAVPROXY_LISTS = ("wp", "fence", "rally")  # MAVProxy's mission-protocol modules (mission_item_protocol)
LISTS_IDLE_TIMEOUT_S = 10.0  # at most this long for their fetch before ours; ~0.1 s on a local link
LISTS_POLL_S = 0.05


class MavproxyLink(MavlinkClient):
    """A MavlinkClient over MAVProxy's master link: MAVProxy receives (``feed``) and heartbeats."""

    def __init__(self, master):
        address = getattr(master, "address", "master")
        super().__init__(Endpoint(text=f"MAVProxy link {address}", kind="mavproxy"), master)

    def start(self) -> None:
        """Nothing to start: MAVProxy's main loop receives and sends heartbeats."""

    def close(self) -> None:
        """Nothing to close: the connection belongs to MAVProxy."""

    def feed(self, msg) -> None:
        self._dispatch(msg)


class _Parser(validate.OneValueParser):
    """argparse for console commands: a bad option is an InputError line, never SystemExit."""

    def error(self, message):
        raise InputError(f"{self.prog}: {message}")

    def exit(self, status=0, message=None):
        if message:
            print(message.rstrip())
        raise _Done()


class _Done(Exception):
    """--help was printed; nothing else to do."""


def _plan_parser() -> _Parser:
    parser = _Parser(prog="habc plan", add_help=True)
    parser.add_argument("case", help="case id of the current scenario, e.g. case1")
    parser.add_argument("--algorithm", default="habc", choices=["habc", "abc", "lahc", "exact"])
    parser.add_argument("--seed", type=int, default=api.DEFAULT_SEED)
    parser.add_argument("--bees", type=int, default=None)
    parser.add_argument("--cycles", type=int, default=None)
    parser.add_argument("--waypoints", type=int, default=None)
    parser.add_argument("--margin", type=validate.finite_float(0.0, validate.MAX_MAP_EXTENT_M), default=None,
                        dest="margin_m")
    parser.add_argument("--no-shortcut", action="store_false", dest="shortcut")
    return parser


def _reroute_parser() -> _Parser:
    parser = _Parser(prog="habc reroute", add_help=True)
    parser.add_argument("zones", nargs="+", help="zone files: .geojson, .kml/.kmz, a .plan's geofence, .osm.pbf")
    parser.add_argument("--margin", type=validate.finite_float(0.0, validate.MAX_MAP_EXTENT_M), default=None,
                        dest="margin_m")
    parser.add_argument("--fence", action="store_true", help="the zones as the vehicle's fence too")
    parser.add_argument("--move-inside", action="store_true", help="move a waypoint inside a zone out of it")
    parser.add_argument("--seed", type=int, default=api.DEFAULT_SEED)
    return parser


def _upload_parser() -> _Parser:
    parser = _Parser(prog="habc upload", add_help=True)
    parser.add_argument("--fence", action="store_true", help="obstacles as FENCE exclusion zones too")
    parser.add_argument("--end", default="land", choices=ENDINGS)
    parser.add_argument("--scale", type=validate.SCALE, default=1.0, metavar="K",
                        help="fly the map K times larger (the paper's map is a 12 m room)")
    parser.add_argument("--anchor-at-home", "--anchor-at-vehicle", dest="anchor_at_vehicle", action="store_true",
                        help="move the map so the case's start is where the vehicle is")
    return parser


def _fly_parser() -> _Parser:
    parser = _Parser(prog="habc fly", add_help=True)
    parser.add_argument("--timeout", type=validate.finite_float(0.0, validate.MAX_TIMEOUT_S, low_open=True),
                        default=None, dest="timeout_s",
                        help="seconds before the flight fails (default, as habc-mission fly: from the "
                             "flown path's length and speed)")
    return parser


class HabcModule(mp_module.MPModule):
    """The ``habc`` console command."""

    SUBCOMMANDS = ["scenario", "plan", "upload", "fly", "status", "show", "save", "reroute", "zone"]

    def __init__(self, mpstate):
        super().__init__(mpstate, "habc", "HABC collision-free waypoint missions", public=True)
        self.scenario = None
        self.plan = None
        self.mission = None  # the Mission last uploaded and verified
        self.prepared: pipeline.Prepared | None = None  # the case it belongs to, as placed
        self.link: MavproxyLink | None = None
        self.track: list[tuple[float, float, float]] = []  # (t_s, x_m, y_m) while flying
        self.recording = False
        self.last_report = None
        self.swap = None  # the flight's in-flight replanning (inflight.InFlight) while habc fly runs
        # Jobs run one after another on one worker thread, in the order they were typed: a script
        # "habc plan case1; habc upload" queues the upload behind the plan instead of refusing it.
        self._jobs: queue.Queue = queue.Queue()
        self._worker: threading.Thread | None = None
        self._job_name = ""  # the running job, "" when idle
        self._waiting: list[str] = []  # queued jobs, oldest first
        self._lock = threading.Lock()
        self._refresh: tuple[str, ...] = ()  # MAVProxy modules to re-read the vehicle's lists
        self._track_drawn = 0.0
        self.add_command("habc", self.cmd_habc, "HABC planning, upload and flight",
                         ["<scenario|plan|upload|fly|status|show|save|reroute|zone>"])

    # ------------------------------------------------------------------ MAVProxy hooks
    def mavlink_packet(self, msg):
        master = self.master
        if master is not None and (self.link is None or self.link.conn is not master):
            self.link = MavproxyLink(master)
        if self.link is not None:
            self.link.feed(msg)
        if self.recording and msg.get_type() == "GLOBAL_POSITION_INT" and self._flown_map()[0] is not None:
            self._record(msg)

    def idle_task(self):
        """After an upload, let MAVProxy's own wp (and fence) modules fetch the new lists, so its
        `wp list`, map and mission editor show them (on MAVProxy's thread, as their own commands).
        While flying, redraw the flown track on the map once a second (if the map is loaded)."""
        now = time.monotonic()
        if self.recording and now - self._track_drawn > TRACK_REDRAW_S and self.module("map") is not None:
            self._track_drawn = now
            self._guard("show", self._draw_track, None)
        refresh, self._refresh = self._refresh, ()
        for name in refresh:
            module = self.module(name)
            fetch = getattr(module, "fetch", None)
            if fetch is not None:
                try:
                    fetch()
                except Exception as error:  # their module, our console line
                    self.say_line(f"could not refresh MAVProxy's {name} list: {error}")

    def unload(self):
        self.remove_command("habc")
        super().unload()

    # ------------------------------------------------------------------ console plumbing
    def say_line(self, text: str) -> None:
        self.console.writeln(f"habc: {text}")

    def cmd_habc(self, args):
        if not args or args[0] not in self.SUBCOMMANDS:
            self.say_line("usage: habc <" + "|".join(self.SUBCOMMANDS) + "> ...")
            return
        handler = getattr(self, f"cmd_{args[0]}")
        self._guard(args[0], handler, args[1:])

    def _guard(self, what: str, handler, args) -> None:
        """Run a handler; every failure becomes one console line."""
        try:
            handler(args)
        except _Done:
            pass
        except HabcError as error:
            self.say_line(f"error: {error}")
        except Exception as error:  # a bug must not take MAVProxy's command loop with it
            self.say_line(f"internal error in '{what}': {type(error).__name__}: {error}")

    def _start_job(self, name: str, work) -> None:
        """Queue ``work`` for the worker thread; it runs once the jobs typed before it are done
        (checks that need their results, such as "is there a plan", belong inside ``work``). It may
        print progress as it goes and returns its final lines, which are printed only once its
        results are stored and the module is idle again."""
        with self._lock:
            ahead = self._waiting[-1] if self._waiting else self._job_name  # the job it will follow
            self._waiting.append(name)
            if self._worker is None:
                self._worker = threading.Thread(target=self._work_loop, name="habc-jobs", daemon=True)
                self._worker.start()
        if ahead:
            self.say_line(f"{name}: queued behind '{ahead}'")
        self._jobs.put((name, work))

    def _work_loop(self) -> None:
        while True:
            name, work = self._jobs.get()
            with self._lock:
                self._waiting.remove(name)
                self._job_name = name
            try:
                self._run_job(name, work)
            finally:
                self._jobs.task_done()

    def _run_job(self, name: str, work) -> None:
        lines: list[str] = []
        try:
            lines = list(work() or ())
        except _Done:
            pass
        except HabcError as error:
            lines = [f"error: {error}"]
        except Exception as error:  # a bug must not take MAVProxy's command loop with it
            lines = [f"internal error in '{name}': {type(error).__name__}: {error}"]
        finally:
            with self._lock:
                self._job_name = ""
        for line in lines:
            self.say_line(line)

    def wait_idle(self, timeout_s: float) -> bool:
        """For tests driving the module in-process: True once every queued job has finished."""
        deadline = time.monotonic() + timeout_s
        while self._jobs.unfinished_tasks:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def _lists_busy(self) -> bool:
        """True while a refresh is still to be sent or one of MAVProxy's list modules is fetching
        (its ``wp_op`` is set from the request until the last item arrives)."""
        return bool(self._refresh) or any(getattr(self.module(name), "wp_op", None) is not None
                                          for name in MAVPROXY_LISTS)

    def _await_mavproxy_lists(self, timeout_s: float = LISTS_IDLE_TIMEOUT_S) -> None:
        """Before a mission transfer of ours: let MAVProxy's own fetch (the refresh after an upload,
        or a `wp list`) finish first. Both speak as MAVProxy's system and component, and real PX4
        serves one transfer at a time: a MISSION_REQUEST_LIST in the middle of another restarts it at
        item 0 (mavlink_mission.cpp:733-753), the other's next MISSION_REQUEST_INT is then out of order
        and PX4 aborts with MAV_MISSION_ERROR and "WPM: REJ. CMD: Req. WP was unexpected" (:820-846). Seen on PX4 1.15.4
        SIH: `habc fly`'s link probe (a download) right after `habc upload`'s refresh; MAVProxy's wp
        module then re-requested forever and our download never ended. After ``timeout_s`` (a fetch
        that never ends, e.g. of an empty list) ours goes ahead."""
        deadline = time.monotonic() + timeout_s
        while self._lists_busy() and time.monotonic() < deadline:
            time.sleep(LISTS_POLL_S)

    def _need_link(self) -> MavproxyLink:
        link = self.link
        if link is None or link.last_heartbeat is None:
            raise InputError("no vehicle heartbeat on MAVProxy's link yet")
        return link

    def _need_scenario(self):
        if self.scenario is None:
            self.scenario = api.load("paper")
        return self.scenario

    def _need_plan(self):
        if self.plan is None:
            raise InputError("no plan yet: habc plan CASE")
        return self.plan

    # ------------------------------------------------------------------ commands
    def cmd_scenario(self, args):
        if len(args) != 1:
            raise InputError("usage: habc scenario NAME|FILE.toml")
        self.scenario = api.load(args[0])
        self.plan = self.mission = None
        cases = ", ".join(c.id for c in self.scenario.cases)
        self.say_line(f"scenario {self.scenario.name}: {len(self.scenario.obstacles)} obstacles, "
                      f"cases {cases}")

    def cmd_plan(self, args):
        options = _plan_parser().parse_args(args)
        scenario = self._need_scenario()
        scenario.case(options.case)  # unknown case: an error line now, not on the worker
        settings = api.planner_settings(algorithm=options.algorithm, bees=options.bees,
                                        cycles=options.cycles, waypoints=options.waypoints,
                                        margin_m=options.margin_m, shortcut=options.shortcut)

        def work():
            plan = api.plan_case(scenario, options.case, seed=options.seed, settings=settings)
            self.plan, self.mission = plan, None
            return [f"planned {plan.case} with {plan.algorithm} (seed {plan.seed}): "
                    f"length {plan.length_m:.2f} m, min clearance {plan.min_clearance_m:.2f} m "
                    f"(margin {plan.margin_m:g} m), {len(plan.waypoints)} points, {plan.runtime_s:.2f} s"]

        self._start_job("plan", work)

    def cmd_upload(self, args):
        options = _upload_parser().parse_args(args)

        def work():
            plan = self._need_plan()
            client = PymavlinkClient(self._need_link())
            self._await_mavproxy_lists()
            prepared = pipeline.prepare(self._need_scenario(), plan, autopilot=client.autopilot, end=options.end,
                                        scale=options.scale, fence=options.fence)
            lines: list[str] = []  # the margin note, "uploaded 9 items, verified": said once stored
            prepared = pipeline.place(prepared, pipeline.locate(client), anchor=options.anchor_at_vehicle,
                                      remedy="start the SITL with its home there, or use habc upload "
                                             "--anchor-at-vehicle", say=lines.append)
            self.mission = self.prepared = None
            pipeline.upload(client, prepared.mission, say=lines.append)
            self.mission, self.prepared, self.scenario = prepared.mission, prepared, prepared.scenario
            self._refresh = ("wp", "fence") if options.fence else ("wp",)
            return lines

        self._start_job("upload", work)

    def cmd_fly(self, args):
        options = _fly_parser().parse_args(args)

        def work():
            self._need_plan()
            client = PymavlinkClient(self._need_link())
            prepared = self.prepared
            if self.mission is None or prepared is None:
                raise InputError("no verified mission on the vehicle yet: habc upload")
            self._await_mavproxy_lists()  # in_flight's link probe downloads the mission
            self.track = []
            # The scenario's own [[events]], and whatever `habc zone` adds while it flies.
            swap = pipeline.in_flight(client, prepared, pipeline.events_of(prepared.scenario), say=self.say_line)
            self.recording, self.swap = True, swap
            try:
                timeout_s = options.timeout_s or pipeline.flight_timeout_s(prepared)
                flight = pipeline.fly(client, prepared, timeout_s=timeout_s,
                                      on_progress=pipeline.ItemLines(prepared, self.say_line), swap=swap)
            finally:
                self.recording, self.swap = False, None
            report = pipeline.verify(prepared, flight, swap=swap)
            self.last_report = report
            return [pipeline.report_line(report)] + [f"zone {e['zone']!r}: {event_line(e)}" for e in report.events]

        self._start_job("fly", work)

    def cmd_status(self, args):
        scenario = self.scenario
        self.say_line(f"scenario: {scenario.name if scenario else '(none; habc scenario NAME)'}")
        plan = self.plan
        if plan is None:
            self.say_line("plan: none")
        else:
            self.say_line(f"plan: {plan.case} {plan.algorithm} length {plan.length_m:.2f} m, "
                          f"min clearance {plan.min_clearance_m:.2f} m")
        self.say_line(f"mission: {'uploaded and verified' if self.mission else 'not uploaded'}")
        link = self.link
        if link is None or link.last_heartbeat is None:
            self.say_line("vehicle: no heartbeat")
        else:
            self.say_line(f"vehicle: {link.autopilot} mode {link.mode} "
                          f"{'armed' if link.armed else 'disarmed'}")
            position = link.latest.get("GLOBAL_POSITION_INT")
            world = self._flown_map()[0]
            if position is not None and world is not None:
                x_m, y_m = api.geodetic_to_local_xy(world, position.lat / 1e7, position.lon / 1e7)
                clearance = api.clearance_at(world, x_m, y_m)
                self.say_line(f"position: x {x_m:.2f} m, y {y_m:.2f} m, alt {position.relative_alt / 1000:.2f} m, "
                              f"clearance {clearance:.2f} m")
        self.say_line(f"job: {self._job_name + ' running' if self._job_name else 'idle'}")
        if self.last_report is not None:
            self.say_line(f"last flight: {pipeline.report_line(self.last_report)}")

    def _flown_map(self):
        """(scenario, plan) as flown: scaled by the last upload's --scale while its plan is current,
        else as planned (the track, status and the map are in the flown map's metres)."""
        prepared = self.prepared
        if prepared is not None and prepared.plan is self.plan:
            return prepared.world, prepared.flown_plan
        return self.scenario, self.plan

    def cmd_show(self, args):
        self._need_scenario()
        drawn = self._draw(api.map_shapes(*self._flown_map(), self._track_arrays()))
        self.say_line(f"drew {drawn} shapes on the map (layer {SHOW_LAYER})")

    def _draw_track(self, _args) -> None:
        shapes = [shape for shape in api.map_shapes(self._flown_map()[0], None, self._track_arrays())
                  if shape[0] == "track"]
        self._draw(shapes)

    def _draw(self, shapes) -> int:
        map_module = self.module("map")
        if map_module is None:
            raise InputError("the map module is not loaded: module load map")
        from MAVProxy.modules.mavproxy_map.mp_slipmap_util import SlipPolygon

        for key, points, colour, width in shapes:
            map_module.map.add_object(SlipPolygon(f"habc {key}", points, layer=SHOW_LAYER,
                                                  linewidth=width, colour=colour))
        return len(shapes)

    def cmd_reroute(self, args):
        options = _reroute_parser().parse_args(args)

        def work():
            from .airspace.vehicle import reroute_on_vehicle
            from .link.client import PymavlinkClient

            lines: list[str] = []
            extra = {} if options.margin_m is None else {"margin_m": options.margin_m}
            self._await_mavproxy_lists()
            reroute_on_vehicle(PymavlinkClient(self._need_link()), options.zones, seed=options.seed,
                               fence=options.fence, move_inside=options.move_inside, say=lines.append, **extra)
            self.plan = self.mission = None  # the vehicle's mission is no longer the last plan's
            self._refresh = ("wp", "fence") if options.fence else ("wp",)
            return [part for line in lines for part in str(line).splitlines()]

        self._start_job("reroute", work)

    def cmd_zone(self, args):
        """Handled at once on MAVProxy's thread (the flight job is busy flying): the zone goes to the
        flight's replanning, which picks it up at the next position."""
        swap = self.swap
        if swap is None:
            raise InputError("habc zone: only while a flight runs (habc fly); a zone known before the "
                             "flight belongs in the scenario's [[events]] or its [[obstacles]]")
        self.say_line(swap.zone_command(args))

    def cmd_save(self, args):
        if len(args) != 1:
            raise InputError("usage: habc save DIR")
        if self.mission is None:
            raise InputError("no mission yet: habc plan CASE; habc upload")
        validate.writable_dir(args[0], "habc save")
        for path in write_mission_files(Path(args[0]), self.mission):
            self.say_line(f"wrote {path}")

    # ------------------------------------------------------------------ track
    def _record(self, msg) -> None:
        x_m, y_m = api.geodetic_to_local_xy(self._flown_map()[0], msg.lat / 1e7, msg.lon / 1e7)
        self.track.append((msg.time_boot_ms / 1000.0, x_m, y_m))

    def _track_arrays(self):
        return list(self.track)


def init(mpstate):
    """MAVProxy's entry point: ``module load habc_mission.mavproxy_habc``."""
    return HabcModule(mpstate)
