"""The paper's experiment and beyond: ``habc-mission bench``.

Shihab, Abdullah and Hassnawi (section 4.2) ran 11 start/goal cases x 30 runs x 500 cycles with 20
bees, ABC against HABC. ``run_bench`` runs that grid (and the LAHC, exact and OMPL columns, both
margins, with and without the shortcut pass, parameter sweeps) as independent seeded tasks on a
local process pool or a Dask cluster, appends each run to ``results.csv`` as it finishes, and writes
``summary.json``, ``report.md`` and the figures.

    tasks.py      Task, Variant, derive_seed, run_task (one seeded run -> result rows)
    executors.py  inline / process pool / Dask executors
    store.py      results.csv and traces.jsonl, appended and resumable
    runner.py     BenchConfig, build_tasks, run_bench
    stats.py      per-case statistics, claim checks, the paper comparison
    report.py     report.md
    figures.py    Fig. 3-6 (matplotlib, PNG)
    peers.py      OMPL RRT*, Informed RRT*, BIT*
"""
from .runner import PEER_ALGORITHMS, SWEEPABLE, BenchConfig, BenchOutcome, build_tasks, run_bench
from .tasks import COLUMNS, Task, Variant, derive_seed

__all__ = ["BenchConfig", "BenchOutcome", "COLUMNS", "PEER_ALGORITHMS", "SWEEPABLE", "Task",
           "Variant", "build_tasks", "derive_seed", "run_bench"]
