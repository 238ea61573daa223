"""Where the bench's tasks run: in this process, a local process pool, or a Dask cluster.

Each is a ``concurrent.futures.Executor`` used the same way (submit chunks of tasks, collect them
as they complete), so results never depend on the executor: every task carries its own seed.
"""
from __future__ import annotations

import os
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import contextmanager
from typing import Callable, Iterator

from ..errors import InputError

EXECUTORS = ("local", "dask")


class InlineExecutor(Executor):
    """Runs each submitted call at once in the calling process (``--workers 1``, and tests that
    inject a planner the pool could not pickle). Exceptions are raised at submit, as a stop."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        future.set_result(fn(*args, **kwargs))
        return future


def default_workers() -> int:
    return os.cpu_count() or 1


@contextmanager
def open_executor(kind: str = "local", *, workers: int | None = None, scheduler: str | None = None,
                  initializer: Callable | None = None,
                  initargs: tuple = ()) -> Iterator[tuple[Executor, int]]:
    """An executor and its number of parallel slots; closed (pending work cancelled) on exit.
    ``initializer(*initargs)`` runs first in each local worker (and here with one worker): where
    the workers fork, as on Linux, ``initargs`` reach them without being pickled."""
    if kind == "local":
        workers = default_workers() if workers is None else workers
        if workers < 1:
            raise InputError(f"--workers must be at least 1, got {workers}")
        if workers == 1:
            if initializer is not None:
                initializer(*initargs)
            yield InlineExecutor(), 1
            return
        pool = ProcessPoolExecutor(max_workers=workers, initializer=initializer, initargs=initargs)
        pool.submit(os.getpid).result()  # start the workers now, before any progress-bar thread
        try:
            yield pool, workers
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    if kind == "dask":
        with _dask_executor(scheduler) as opened:
            yield opened
        return
    raise InputError(f"--executor must be one of {', '.join(EXECUTORS)}, got {kind!r}")


@contextmanager
def _dask_executor(scheduler: str | None) -> Iterator[tuple[Executor, int]]:
    """A Dask distributed Client used as a concurrent.futures executor."""
    if not scheduler:
        raise InputError("--executor dask needs --scheduler ADDRESS (for example tcp://127.0.0.1:8786)")
    try:
        from distributed import Client
    except ImportError as error:
        raise InputError("--executor dask needs Dask distributed: pip install -e '.[dask]'") from error
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as error:
        raise InputError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({error})") from error
    try:
        slots = sum(client.nthreads().values()) or 1
        executor = client.get_executor(pure=False)
        try:
            yield executor, slots
        finally:
            executor.shutdown(wait=False)
    finally:
        client.close()
