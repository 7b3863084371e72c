"""A minute at 10 kHz keeps memory flat, whatever the format (slow).

Every output recorded every step (600 001 rows of 40 columns, ~190 MB as float64),
written block by block to CSV, the Arrow stream or Parquet, and scored from the blocks.
What a run holds grows only up to the plots' envelope (harness.decimate.MAX_ROWS rows of
the 13 plotted columns, ~21 MB, whose bucket rounding moves it by a few MB between
lengths) and the writers' buffers: the peak RSS of a 60 s run is within 60 MB of a 1 s
run's and within 15 MB of a 30 s run's (both past that cap). Measured 2026-12-25, 1 / 30 /
60 s: CSV 147 / 181 / 189 MB, Arrow 132 / 167 / 175, Parquet 143 / 181 / 194 (its writer
keeps each row group's metadata until the footer); without the plots 108 / 110 / 110.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from stage6dof.harness.timeseries import iter_blocks, timeseries_path

ROOT = Path(__file__).resolve().parent.parent
# The run's peak RSS, read by a small parent: Linux keeps a process's peak across exec, so
# a run forked straight from this (large) test process would inherit the test's own peak.
SCRIPT = """
import resource, subprocess, sys
code = subprocess.run([sys.executable, "-m", "stage6dof.harness", *sys.argv[1:]]).returncode
print("MAXRSS_KB", resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
sys.exit(code)
"""


def peak_rss_mb(fmu_dir: Path, out: Path, duration: float, fmt: str = "csv") -> float:
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            SCRIPT,
            "run",
            "e5",
            "--duration",
            str(duration),
            "--quiet",
            "--out",
            str(out),
            "--fmu-dir",
            str(fmu_dir),
            "--format",
            fmt,
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("MAXRSS_KB"))
    return int(line.split()[1]) / 1024


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["csv", "arrow", "parquet"])
def test_sixty_seconds_at_10khz_keeps_memory_flat(fmu_dir, tmp_path, fmt):
    short = peak_rss_mb(fmu_dir, tmp_path / "short", 1.0, fmt)
    half = peak_rss_mb(fmu_dir, tmp_path / "half", 30.0, fmt)
    long = peak_rss_mb(fmu_dir, tmp_path / "long", 60.0, fmt)
    rows = sum(block.shape[0] for _, block in iter_blocks(timeseries_path(tmp_path / "long", fmt)))
    assert rows == 600_001
    print(f"peak RSS ({fmt}): 1 s run {short:.1f} MB, 30 s run {half:.1f} MB, 60 s run {long:.1f} MB")
    assert long - half < 15.0  # flat: twice the length, about the same memory
    assert long - short < 60.0
