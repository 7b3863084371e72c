"""A minute at 10 kHz keeps memory flat: peak RSS within 50 MB of a 1 s run (issue 4; slow)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = """
import resource, sys
from stage6dof.harness.cli import main
code = main(sys.argv[1:])
print("MAXRSS_KB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
sys.exit(code)
"""


def peak_rss_mb(fmu_dir: Path, out: Path, duration: float) -> float:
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
def test_sixty_seconds_at_10khz_keeps_memory_flat(fmu_dir, tmp_path):
    short = peak_rss_mb(fmu_dir, tmp_path / "short", 1.0)
    long = peak_rss_mb(fmu_dir, tmp_path / "long", 60.0)
    rows = sum(1 for _ in (tmp_path / "long" / "timeseries.csv").open()) - 1
    assert rows == 600_001
    print(f"peak RSS: 1 s run {short:.1f} MB, 60 s run {long:.1f} MB")
    assert long - short < 50.0
