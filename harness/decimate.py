"""Display-sized decimation that keeps the peaks: min and max per pixel column (docs/running.md §3).

- :func:`minmax` — a series of N samples drawn into W pixel columns becomes 2·W points,
  each column's smallest and largest sample in the order they occurred, so a single-sample
  spike is still drawn at full height (a stride would drop it).
- :class:`EnvelopeRows` — a recorder sink (:mod:`harness.recorder`) that keeps a long
  run's rows in flat memory: every row up to ``max_rows``, else, per bucket of rows, the
  row-wise minimum and maximum of each column (timed at the bucket's first and last row),
  so the same peaks reach the plots.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["minmax", "EnvelopeRows", "MAX_ROWS"]

MAX_ROWS = 200_000  # rows kept as they are for the plots; above it, envelopes of buckets


def minmax(t: np.ndarray, y: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` decimated to at most 2·``columns`` points, the min and max of each column of samples."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = t.size
    columns = max(1, int(columns))
    if n <= 2 * columns:
        return t, y
    edges = np.linspace(0, n, columns + 1).astype(np.intp)
    starts = edges[:-1]
    i_min = starts + _arg_reduce(y, edges, np.minimum)
    i_max = starts + _arg_reduce(y, edges, np.maximum)
    first = np.minimum(i_min, i_max)
    second = np.maximum(i_min, i_max)
    idx = np.column_stack([first, second]).reshape(-1)
    return t[idx], y[idx]


def _arg_reduce(y: np.ndarray, edges: np.ndarray, op: np.ufunc) -> np.ndarray:
    """Per bucket [edges[i], edges[i+1]): the offset of its first extreme sample (NaN never wins)."""
    filled = np.where(np.isnan(y), np.inf if op is np.minimum else -np.inf, y)
    starts = edges[:-1]
    extreme = op.reduceat(filled, starts)
    bucket = np.repeat(np.arange(starts.size), np.diff(edges))
    index = np.where(filled == extreme[bucket], np.arange(y.size), y.size)
    return np.minimum.reduceat(index, starts) - starts


class EnvelopeRows:
    """A sink keeping ``columns`` of every row while there are at most ``max_rows``, else envelopes.

    ``expected_rows`` (the run's row count) sets the bucket: rows are kept as they are when
    it fits in ``max_rows``; otherwise each bucket of ``b`` rows becomes two rows, the
    column-wise minimum (at the bucket's first time) and maximum (at its last time).
    """

    def __init__(self, columns: Sequence[int], expected_rows: int, max_rows: int = MAX_ROWS) -> None:
        self.columns = np.asarray(columns, dtype=np.intp)
        self.bucket = 1 if expected_rows <= max_rows else -(-2 * expected_rows // max_rows)
        self._blocks: list[np.ndarray] = []
        self._carry = np.empty((0, self.columns.size))

    def write(self, block: np.ndarray) -> None:
        rows = block[:, self.columns]
        if self.bucket == 1:
            self._blocks.append(np.array(rows))
            return
        rows = np.concatenate([self._carry, rows])
        whole = (rows.shape[0] // self.bucket) * self.bucket
        self._carry = np.array(rows[whole:])
        if whole:
            self._blocks.append(self._envelope(rows[:whole], self.bucket))

    def _envelope(self, rows: np.ndarray, bucket: int) -> np.ndarray:
        b = rows.reshape(-1, bucket, rows.shape[1])
        lo, hi = b.min(axis=1), b.max(axis=1)
        lo[:, 0], hi[:, 0] = b[:, 0, 0], b[:, -1, 0]
        return np.column_stack([lo, hi]).reshape(-1, rows.shape[1])

    def close(self) -> None:
        if self.bucket > 1 and self._carry.shape[0]:
            self._blocks.append(self._envelope(self._carry, self._carry.shape[0]))
            self._carry = np.empty((0, self.columns.size))

    def array(self) -> np.ndarray:
        if not self._blocks:
            return np.empty((0, self.columns.size))
        return np.concatenate(self._blocks)
