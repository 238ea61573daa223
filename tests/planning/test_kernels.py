"""The compiled kernels use numba's on-disk cache where numba can write one, and still work where it
cannot (a package installed read-only for a user without a writable cache directory)."""
from __future__ import annotations

import subprocess
import sys

from habc_mission.planning import problem

KERNELS = ("_sampled_one", "_crossing_one", "_move_one", "_greedy_kernel", "_lahc_kernel", "_pairwise_sum",
           "_bee_phase", "_abc_cycle_kernel", "_abc_cycles_kernel", "_lahc_drawing_kernel", "_habc_kernel")

NO_WRITABLE_CACHE = """
from numba.core import caching
caching.CacheImpl._locator_classes = []  # what numba sees when no cache directory is writable
import numpy as np
from habc_mission.planning import exact, problem, roadmap  # exact and roadmap compile at import
from habc_mission.scenario import bundled_scenarios, load_scenario
names = {names!r}
assert all(type(getattr(problem, n)._cache).__name__ == "NullCache" for n in names)
s = load_scenario(bundled_scenarios()["paper"])
p = problem.PathProblem.from_scenario(s, s.case("case1"), waypoints=2)
print(p.cost(np.array([[0.0, 4.0, 4.0, 0.0]]))[0] > 0)
"""


def test_kernels_are_cached_on_disk():
    for name in KERNELS:
        assert type(getattr(problem, name)._cache).__name__ == "FunctionCache", name


def test_kernels_work_without_a_writable_cache():
    done = subprocess.run([sys.executable, "-c", NO_WRITABLE_CACHE.format(names=KERNELS)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"
