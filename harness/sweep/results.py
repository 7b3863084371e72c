"""The results table of a sweep: ``DIR/runs.csv`` appended as runs finish, ``DIR/runs.parquet``.

One row per run: ``run_id``, its inputs (``ctrl.NAME`` for controller FMU parameters,
``plant.NAME`` for plant entries, as JSON values), its metrics (per axis
``max_error_pct_x``, ``max_error_true_pct_x``, ``max_error_x``, ``max_error_true_x``,
``rms_error_x``, ``rms_error_true_x`` …, and ``worst_max_error_pct`` over the moving
axes), ``seed``, the wall time, ``status`` and ``error``. Each finished run is one line,
written and flushed at once, so a sweep killed at any moment keeps every finished row (a
torn last line is dropped on the next start). ``runs.parquet`` is rebuilt from the CSV at
the start and at the end, in the sweep's run order, holding the runs of the current sweep.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from ...plant_model.conventions import POSE_AXES
from .runner import METRICS
from .spec import RunInputs, SweepSpec

__all__ = ["ResultStore", "columns_for", "input_row", "TIMING_COLUMNS", "read_parquet"]

INPUT_COLUMNS = ["run_id", "index", "scenario", "controller", "controller_type", "preview", "tuning", "draw", "seed"]
TAIL_COLUMNS = ["status", "error", "note", "steps", "sim_time_s", "wall_s", "sim_wall_s", "setup_s", "worker"]
TIMING_COLUMNS = ("wall_s", "sim_wall_s", "setup_s", "worker")
_INTS = {"index", "preview", "draw", "seed", "steps"}
_FLOATS = {"sim_time_s", "wall_s", "sim_wall_s", "setup_s", "worst_max_error_pct"}
_FLOATS |= {f"{m}_{a}" for m in METRICS for a in POSE_AXES} | {f"settling_time_s_{a}" for a in POSE_AXES}


def metric_columns(spec: SweepSpec) -> list[str]:
    cols = [f"{m}_{a}" for a in POSE_AXES for m in METRICS]
    if "e1" in spec.scenarios:
        cols += [f"settling_time_s_{a}" for a in POSE_AXES]
    return cols + ["worst_max_error_pct"]


def columns_for(spec: SweepSpec) -> list[str]:
    """The table's columns for this sweep, in order."""
    return (
        INPUT_COLUMNS
        + [f"ctrl.{k}" for k in spec.controller_columns]
        + [f"plant.{k}" for k in spec.plant_columns]
        + metric_columns(spec)
        + TAIL_COLUMNS
    )


def input_row(run: RunInputs) -> dict[str, Any]:
    """The input columns of one run."""
    row: dict[str, Any] = {
        "run_id": run.run_id,
        "index": run.index,
        "scenario": run.scenario,
        "controller": run.controller,
        "controller_type": run.controller_type,
        "preview": run.preview,
        "tuning": run.tuning,
        "draw": run.draw,
        "seed": run.seed,
    }
    row.update({f"ctrl.{k}": v for k, v in run.controller_params})
    row.update({f"plant.{k}": v for k, v in run.plant})
    return row


def _is_json(col: str) -> bool:
    return col.startswith(("ctrl.", "plant."))


def _encode(col: str, v: Any) -> str:
    if v is None:
        return ""
    if _is_json(col):
        return json.dumps(list(v) if isinstance(v, tuple) else v)
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _decode(col: str, text: str) -> Any:
    if text == "":
        return None
    if _is_json(col):
        v = json.loads(text)
        return tuple(v) if isinstance(v, list) else v
    if col in _INTS:
        return int(text)
    if col in _FLOATS:
        return float(text)
    return text


class ResultStore:
    """``runs.csv`` (append-only, one flushed line per finished run) and ``runs.parquet``."""

    def __init__(self, out_dir: str | Path, columns: Sequence[str]) -> None:
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.dir / "runs.csv"
        self.parquet_path = self.dir / "runs.parquet"
        self.columns = list(columns)
        self.rows: dict[str, dict[str, Any]] = {}
        self._file: io.TextIOWrapper | None = None

    # --- reading and opening -------------------------------------------------------
    def open(self) -> dict[str, dict[str, Any]]:
        """Read the finished rows (repairing a torn last line), then open for appending."""
        if self.csv_path.exists() and self.csv_path.stat().st_size:
            data = self.csv_path.read_bytes()
            if not data.endswith(b"\n"):  # killed in the middle of a line: drop it
                data = data[: data.rfind(b"\n") + 1]
                self.csv_path.write_bytes(data)
            reader = csv.reader(io.StringIO(data.decode("utf-8")))
            header = next(reader, None) or []
            for values in reader:
                if len(values) != len(header):
                    continue
                row = {c: _decode(c, v) for c, v in zip(header, values, strict=True)}
                if row.get("run_id"):
                    self.rows[row["run_id"]] = row
            if header != self.columns:
                extra = [c for c in header if c not in self.columns]
                self.columns += extra
                self._rewrite()
        else:
            self._rewrite()
        self._file = self.csv_path.open("a", encoding="utf-8", newline="")
        return self.rows

    def _rewrite(self) -> None:
        """Write the whole CSV under the current header (atomic replace)."""
        tmp = self.csv_path.with_suffix(".csv.tmp")
        with tmp.open("w", encoding="utf-8", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.columns)
            for row in self.rows.values():
                w.writerow([_encode(c, row.get(c)) for c in self.columns])
        os.replace(tmp, self.csv_path)

    # --- appending -----------------------------------------------------------------
    def append(self, row: dict[str, Any]) -> None:
        """One finished run: one line, flushed and synced before returning."""
        if self._file is None:
            raise RuntimeError("ResultStore.open() first")
        buf = io.StringIO()
        csv.writer(buf).writerow([_encode(c, row.get(c)) for c in self.columns])
        self._file.write(buf.getvalue())
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows[row["run_id"]] = {c: _decode(c, _encode(c, row.get(c))) for c in self.columns}

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    # --- the table -----------------------------------------------------------------
    def table_rows(self, runs: Iterable[RunInputs]) -> list[dict[str, Any]]:
        """The finished rows of ``runs``, in the sweep's order (as read back from the CSV)."""
        return [self.rows[r.run_id] for r in runs if r.run_id in self.rows]

    def write_parquet(self, runs: Iterable[RunInputs]) -> Path:
        """Rebuild ``runs.parquet`` from the rows of the current sweep."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = self.table_rows(runs)
        arrays = {}
        for c in self.columns:
            values = [r.get(c) for r in rows]
            if c in _INTS:
                arrays[c] = pa.array(values, type=pa.int64())
            elif c in _FLOATS:
                arrays[c] = pa.array(values, type=pa.float64())
            elif _is_json(c):
                arrays[c] = pa.array([list(v) if isinstance(v, tuple) else v for v in values])
            else:
                arrays[c] = pa.array(values, type=pa.string())
        tmp = self.parquet_path.with_suffix(".parquet.tmp")
        pq.write_table(pa.table(arrays), tmp)
        os.replace(tmp, self.parquet_path)
        return self.parquet_path


def read_parquet(path: str | Path) -> list[dict[str, Any]]:
    """``runs.parquet`` as a list of row dicts."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()
