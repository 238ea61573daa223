"""pytest options for the example flight tests: ``--connect CONN`` flies them on a real autopilot
(ArduPilot or PX4 SITL) instead of the bundled emulator, ``--speedup N`` sets the emulator's pace."""
import pytest


def pytest_addoption(parser):
    parser.addoption("--connect", default=None, metavar="CONN",
                     help="pymavlink connection string of an autopilot (default: the bundled emulator)")
    parser.addoption("--speedup", type=float, default=40.0, metavar="N",
                     help="bundled emulator: simulated seconds per wall second (default 40)")


@pytest.fixture(scope="session")
def flight_options(request) -> dict:
    """Keyword options for habc_mission.fly_case / Campaign from the command line."""
    connect = request.config.getoption("--connect")
    options = {"speedup": request.config.getoption("--speedup")}
    if connect:
        # A real vehicle cannot be moved between cases: fly each case from where it stands.
        options.update(connect=connect, anchor_at_vehicle=True)
    return options
