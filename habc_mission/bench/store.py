"""The bench's records on disk: ``results.csv`` (one row per run) and ``traces.jsonl`` (per run,
the convergence curve and the path, for the figures). Both are appended and flushed as runs
finish, so an interrupted bench loses at most the runs in flight; ``--resume`` reads them back.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from ..errors import InputError
from .tasks import COLUMNS

Key = tuple[str, str, str, int]  # case, algorithm, variant label, run

_INTS = ("run", "seed", "cycles_to_converge", "bees", "cycles", "waypoints", "restarts",
         "max_restarts")
_FLOATS = ("length_m", "runtime_s", "unshortened_length_m", "margin_m", "lp", "time_limit_s")
_BOOLS = ("feasible", "shortcut", "paper")


def row_key(row: dict) -> Key:
    return (row["case"], row["algorithm"], row["variant"], int(row["run"]))


class ResultStore:
    """Append-only results of one bench directory."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self.results_path = self.directory / "results.csv"
        self.traces_path = self.directory / "traces.jsonl"

    def prepare(self, *, resume: bool) -> tuple[list[dict], list[dict]]:
        """Rows and traces already recorded (empty unless ``resume``); refuses to overwrite."""
        self.directory.mkdir(parents=True, exist_ok=True)
        if not resume:
            if self.results_path.exists() and self.results_path.stat().st_size > 0:
                raise InputError(f"{self.results_path} already holds results: pass --resume to "
                                 "continue that bench, or --out another directory")
            self.results_path.write_text("")
            self.traces_path.write_text("")
            return [], []
        for path in (self.results_path, self.traces_path):
            _drop_partial_line(path)
        return self.read_rows(), self.read_traces()

    def read_rows(self) -> list[dict]:
        if not self.results_path.exists() or self.results_path.stat().st_size == 0:
            return []
        with self.results_path.open(newline="") as handle:
            reader = csv.DictReader(handle)
            if tuple(reader.fieldnames or ()) != COLUMNS:
                raise InputError(f"{self.results_path}: not a bench results file of this version "
                                 f"(columns {reader.fieldnames})")
            return [parse_row(row) for row in reader]

    def read_traces(self) -> list[dict]:
        if not self.traces_path.exists():
            return []
        with self.traces_path.open() as handle:
            return [json.loads(line) for line in handle if line.strip()]

    def append(self, rows: list[dict], traces: list[dict]) -> None:
        """Append and flush; traces first, so a row on disk always has its trace."""
        with self.traces_path.open("a") as handle:
            for trace in traces:
                handle.write(json.dumps(trace, separators=(",", ":")) + "\n")
        new_file = not self.results_path.exists() or self.results_path.stat().st_size == 0
        with self.results_path.open("a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=COLUMNS, lineterminator="\n")
            if new_file:
                writer.writeheader()
            for row in rows:
                writer.writerow({name: format_value(row[name]) for name in COLUMNS})


def format_value(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


def parse_row(raw: dict) -> dict:
    """A CSV row back to the types ``run_task`` wrote."""
    row: dict = dict(raw)
    for name in _INTS:
        row[name] = int(raw[name]) if raw[name] != "" else None
    for name in _FLOATS:
        row[name] = float(raw[name]) if raw[name] != "" else None
    for name in _BOOLS:
        row[name] = raw[name] == "true"
    return row


def _drop_partial_line(path: Path) -> None:
    """Cut a last line left unfinished by a crash, so appending continues on a clean line."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        path.write_bytes(data[: data.rfind(b"\n") + 1])
