"""The docker/ files cannot be built here, so check that they agree with the project: every file
they copy exists, every habc-mission command line parses with the real CLI parser, every build
context and Dockerfile exists, the images run as a non-root user, and both SITLs start at the paper
scenario's origin."""
from __future__ import annotations

import json
import re
import shlex
import tomllib
from pathlib import Path

import pytest
import yaml

from habc_mission.cli import build_parser
from habc_mission.scenario import bundled_scenarios, load_scenario

REPO = Path(__file__).resolve().parents[1]
DOCKER = REPO / "docker"
COMPOSE = DOCKER / "compose.yaml"
DOC = REPO / "README.md"


def parse_dockerfile(path: Path) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs, continuation lines joined, comments dropped."""
    instructions, pending = [], ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue
        if pending and line.startswith("#"):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        line = pending + line
        pending = ""
        keyword, _, rest = line.partition(" ")
        instructions.append((keyword.upper(), rest.strip()))
    assert not pending, f"{path}: dangling line continuation"
    return instructions


def exec_form(arguments: str) -> list[str]:
    """The argument list of CMD/ENTRYPOINT; both forms accepted."""
    if arguments.startswith("["):
        return json.loads(arguments)
    return shlex.split(arguments)


def copy_sources(arguments: str) -> list[str]:
    words = [w for w in (exec_form(arguments) if arguments.startswith("[") else arguments.split())
             if not w.startswith("--")]
    return words[:-1]


def final_stage(instructions):
    starts = [i for i, (keyword, _) in enumerate(instructions) if keyword == "FROM"]
    return instructions[starts[-1]:]


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


@pytest.fixture(scope="module")
def parser():
    return build_parser()


@pytest.fixture(scope="module")
def paper_origin():
    return load_scenario(bundled_scenarios()["paper"]).origin


def built_services(compose):
    for name, service in compose["services"].items():
        if "build" in service:
            context = (COMPOSE.parent / service["build"]["context"]).resolve()
            dockerfile = context / service["build"].get("dockerfile", "Dockerfile")
            yield name, service, context, dockerfile


def habc_services(compose):
    """Services whose image is the habc-mission one (ENTRYPOINT habc-mission)."""
    habc_image = {s["image"] for _, s, _, d in built_services(compose) if d == DOCKER / "Dockerfile"}
    for name, service in compose["services"].items():
        if service.get("image") in habc_image:
            yield name, service


def test_every_build_context_and_dockerfile_exists(compose):
    services = list(built_services(compose))
    assert len(services) >= 3  # habc-mission, ArduPilot SITL, PX4 SIH
    for name, _, context, dockerfile in services:
        assert context.is_dir(), f"service {name}: build context {context} missing"
        assert dockerfile.is_file(), f"service {name}: {dockerfile} missing"


def test_every_copy_source_exists_in_its_build_context(compose):
    checked = 0
    for name, _, context, dockerfile in built_services(compose):
        for keyword, arguments in parse_dockerfile(dockerfile):
            if keyword in ("COPY", "ADD") and "--from=" not in arguments:
                for source in copy_sources(arguments):
                    assert (context / source).exists(), f"{dockerfile.name}: COPY {source} not in {context}"
                    checked += 1
    assert checked >= 4


def test_dockerignore_keeps_what_the_habc_image_copies():
    ignore = (DOCKER / "Dockerfile.dockerignore").read_text().split()
    kept = {line[1:].rstrip("/") for line in ignore if line.startswith("!")}
    assert "*" in ignore
    for keyword, arguments in parse_dockerfile(DOCKER / "Dockerfile"):
        if keyword == "COPY" and "--from=" not in arguments:
            for source in copy_sources(arguments):
                assert source.rstrip("/") in kept, f"COPY {source} is excluded by Dockerfile.dockerignore"


def test_habc_image_is_slim_python_311_installed_from_the_repository_as_non_root():
    instructions = parse_dockerfile(DOCKER / "Dockerfile")
    assert instructions[0] == ("FROM", "python:3.11-slim")
    users = [args for keyword, args in instructions if keyword == "USER"]
    assert users and users[-1] not in ("root", "0")
    installs = [args for keyword, args in instructions if keyword == "RUN" and "pip install" in args]
    assert installs
    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for args in installs:
        for extra_list in re.findall(r"\.\[([\w,-]+)\]", args):
            for extra in extra_list.split(","):
                assert extra in extras, f"pip install names extra {extra!r}, not in pyproject.toml"


def test_habc_image_entrypoint_is_the_console_script_and_its_cmd_parses(parser):
    instructions = parse_dockerfile(DOCKER / "Dockerfile")
    entry = exec_form(dict(instructions)["ENTRYPOINT"])
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert entry == ["habc-mission"] and "habc-mission" in scripts
    args = parser.parse_args(exec_form(dict(instructions)["CMD"]))
    assert callable(args.func)


def test_sitl_images_run_as_non_root():
    for name in ("ardupilot-sitl.Dockerfile", "px4-sih.Dockerfile"):
        users = [args for keyword, args in final_stage(parse_dockerfile(DOCKER / name)) if keyword == "USER"]
        assert users and users[-1] not in ("root", "0"), name


def test_every_campaign_command_parses_with_the_real_cli(compose, parser):
    commands = {name: service["command"] for name, service in habc_services(compose)}
    assert {"campaign-ardupilot", "campaign-px4"} <= set(commands)
    connections = set()
    for name, command in commands.items():
        args = parser.parse_args(command)
        assert args.command == "campaign", name
        assert args.scenario in bundled_scenarios(), name
        connections.add(args.connect)
    assert "tcp:ardupilot-sitl:5760" in connections
    assert "udpin:0.0.0.0:14550" in connections


def test_campaigns_reach_their_sitl_over_the_compose_network(compose):
    services = compose["services"]
    ardupilot = services["campaign-ardupilot"]
    assert "ardupilot-sitl" in ardupilot["depends_on"]
    host = parse_connect(ardupilot["command"]).split(":")[1]
    assert host in services  # a compose service name resolves on the compose network
    px4 = services["campaign-px4"]
    assert px4["network_mode"] == "service:px4-sih" and "px4-sih" in px4["depends_on"]


def parse_connect(command: list[str]) -> str:
    return command[command.index("--connect") + 1]


def home_argument(command: list[str]) -> list[float]:
    """ArduPilot's --home=LAT,LON,ALT,HDG (the = form: a negative latitude is not an option)."""
    (value,) = [word.split("=", 1)[1] for word in command if word.startswith("--home=")]
    return [float(v) for v in value.split(",")]


def test_both_sitls_start_at_the_paper_scenario_origin(compose, paper_origin):
    lat, lon, alt, _ = home_argument(compose["services"]["ardupilot-sitl"]["command"])
    assert (lat, lon, alt) == pytest.approx((paper_origin.lat_deg, paper_origin.lon_deg, paper_origin.alt_m))
    env = compose["services"]["px4-sih"]["environment"]
    px4_home = (float(env["PX4_HOME_LAT"]), float(env["PX4_HOME_LON"]), float(env["PX4_HOME_ALT"]))
    assert px4_home == pytest.approx((paper_origin.lat_deg, paper_origin.lon_deg, paper_origin.alt_m))
    cmd = exec_form(dict(final_stage(parse_dockerfile(DOCKER / "ardupilot-sitl.Dockerfile")))["CMD"])
    assert home_argument(cmd)[:3] == pytest.approx(
        [paper_origin.lat_deg, paper_origin.lon_deg, paper_origin.alt_m])


def test_px4_image_runs_sih():
    env = " ".join(args for keyword, args in parse_dockerfile(DOCKER / "px4-sih.Dockerfile") if keyword == "ENV")
    assert "PX4_SIM_MODEL=sihsim_quadx" in env and "PX4_SYS_AUTOSTART=10040" in env


def shell_lines(markdown: str) -> list[str]:
    """The command lines of the ```bash blocks, comments dropped, continuation lines joined."""
    lines, inside, pending = [], False, ""
    for raw in markdown.splitlines():
        if raw.startswith("```"):
            inside = raw.strip() == "```bash"
            continue
        line = raw.split("#")[0].strip() if inside else ""
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        line, pending = (pending + line).strip(), ""
        if line:
            lines.append(line)
    return lines


def test_documented_docker_and_cli_commands_exist(compose, parser):
    """The commands the README tells users to run name real files, services and options."""
    lines = shell_lines(DOC.read_text())
    docker_lines = [line for line in lines if line.startswith("docker ")]
    assert len(docker_lines) >= 5
    for line in docker_lines:
        words = shlex.split(line)
        if "-f" in words:
            assert (REPO / words[words.index("-f") + 1]).is_file(), line
        if words[1:3] == ["compose", "-f"] and words[4] == "up":
            named = [w for w in words[5:] if not w.startswith("-")]
            assert named and all(name in compose["services"] for name in named), line
        if words[1:3] == ["compose", "-f"] and words[4] == "cp":
            assert words[5].split(":")[0] in compose["services"], line
        if words[1] == "build":
            assert (REPO / words[words.index("-f") + 1]).resolve() == DOCKER / "Dockerfile"
        if words[1] == "run":
            parser.parse_args(words[words.index("habc-mission") + 1:])
    cli_lines = [line for line in lines if line.startswith("habc-mission ")]
    assert len(cli_lines) >= 4
    for line in cli_lines:
        parser.parse_args(shlex.split(line)[1:])
