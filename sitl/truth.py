"""The vehicle's ground-truth track, kept in bounded memory.

One row per simulation tick: (t_s, lat_deg, lon_deg, alt_m AMSL, n_m, e_m, d_m, vn_m_s, ve_m_s,
vd_m_s). A Python list of tuples grew by ~27 MB per simulated hour at 50 Hz and was never cleared
(a campaign reuses one emulator for many cases), so rows go into float64 numpy chunks (80 bytes a
row) and the oldest chunk is dropped once more than ``max_rows`` are held (default one simulated
hour at 50 Hz, ~14 MB). For the whole of a long run, stream it to CSV as it is recorded
(``stream_csv``, ``habc-sitl --truth-csv FILE``).

It reads like the list it replaced: ``len(track)``, ``track[-1]``, ``track[i:j]``, iteration
(tuples of floats), plus ``array()`` -> (n, 10) ndarray, ``dropped`` (rows let go) and ``clear()``.
"""
from __future__ import annotations

from collections import deque
from typing import IO, Iterator

import numpy as np

COLUMNS = ("t_s", "lat_deg", "lon_deg", "alt_m", "n_m", "e_m", "d_m", "vn_m_s", "ve_m_s", "vd_m_s")
DEFAULT_MAX_ROWS = 180_000  # one simulated hour at the default 50 Hz tick
CHUNK_ROWS = 4096


def format_csv_row(row) -> str:
    """One CSV line: lat/lon with 7 decimals (about 1 cm), the rest with 3."""
    return ",".join(f"{x:.7f}" if i in (1, 2) else f"{x:.3f}" for i, x in enumerate(row)) + "\n"


class TruthTrack:
    """Bounded ground-truth rows (see the module docstring)."""

    def __init__(self, *, max_rows: int = DEFAULT_MAX_ROWS, chunk_rows: int = CHUNK_ROWS) -> None:
        if chunk_rows < 1 or max_rows < chunk_rows:
            raise ValueError(f"need 1 <= chunk_rows ({chunk_rows}) <= max_rows ({max_rows})")
        self.max_rows = max_rows
        self.chunk_rows = chunk_rows
        self.dropped = 0
        self._full: deque[np.ndarray] = deque()
        self._current = np.empty((chunk_rows, len(COLUMNS)))
        self._fill = 0
        self._csv: IO[str] | None = None

    # -- recording ----------------------------------------------------------------------------------
    def append(self, row) -> None:
        self._current[self._fill] = row
        self._fill += 1
        if self._csv is not None:
            self._csv.write(format_csv_row(row))
        if self._fill == self.chunk_rows:
            self._full.append(self._current)
            self._current = np.empty_like(self._current)
            self._fill = 0
            while len(self._full) * self.chunk_rows > self.max_rows:
                self._full.popleft()
                self.dropped += self.chunk_rows

    def clear(self) -> None:
        self._full.clear()
        self._fill = 0

    def stream_csv(self, path: str) -> None:
        """From now on also write every row to ``path`` (header first, rows already held next)."""
        self.close()
        self._csv = open(path, "w")
        self._csv.write(",".join(COLUMNS) + "\n")
        for row in self:
            self._csv.write(format_csv_row(row))

    def close(self) -> None:
        if self._csv is not None:
            self._csv.close()
            self._csv = None

    # -- reading (like a list of tuples) ------------------------------------------------------------
    def array(self) -> np.ndarray:
        """The rows held, oldest first, as an (n, 10) array (a copy)."""
        return np.vstack([*self._full, self._current[:self._fill]])

    def __len__(self) -> int:
        return len(self._full) * self.chunk_rows + self._fill

    def __iter__(self) -> Iterator[tuple[float, ...]]:
        for chunk in self._full:
            yield from map(tuple, chunk.tolist())
        yield from map(tuple, self._current[:self._fill].tolist())

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [tuple(r) for r in self.array()[index].tolist()]
        n = len(self)
        i = index + n if index < 0 else index
        if not 0 <= i < n:
            raise IndexError(f"truth track index {index} out of range ({n} rows)")
        chunk, j = divmod(i, self.chunk_rows)
        rows = self._full[chunk] if chunk < len(self._full) else self._current
        return tuple(rows[j].tolist())

    def __bool__(self) -> bool:
        return len(self) > 0
