"""``stage6dof run`` as a user meets it (docs/running.md §2-§3): honest reference columns that re-score to
the metric, the scoring window printed, the native FMUs by default, no numerical import the run does not
need, and plots whose decimation keeps a single-sample spike."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.harness.cli import main
from stage6dof.harness.decimate import EnvelopeRows, minmax
from stage6dof.harness.inventory import default_fmu_kind
from stage6dof.harness.recorder import read_timeseries
from stage6dof.plant_model.conventions import POSE_AXES

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def e5(tmp_path_factory, fmu_dir):
    if default_fmu_kind(None) != "native":
        pytest.skip("the native FMUs are not built (make fmus)")
    out = tmp_path_factory.mktemp("e5")
    rc = main(["run", "e5", "--duration", "1.5", "--quiet", "--no-plots", "--out", str(out)])
    assert rc == 0
    cols, rows = read_timeseries(out / "timeseries.csv")
    return out, json.loads((out / "metrics.json").read_text()), cols, rows


def _pct(cols, rows, ref_col: str, axis: str, window_s: float) -> float:
    """max |r − y_meas| over t ≥ window / the reference column's range over the run, %."""
    t, r, y = rows[:, 0], rows[:, cols.index(ref_col)], rows[:, cols.index(f"plant.{axis}_meas")]
    mask = t >= window_s
    return 100.0 * np.max(np.abs(r[mask] - y[mask])) / np.ptp(r)


def test_rescoring_the_csv_reproduces_the_metric(e5):
    _out, m, cols, rows = e5
    w = m["window_start_s"]
    assert w == pytest.approx(1.0)  # E5: after the first period
    for axis in ("x", "y"):
        got = _pct(cols, rows, f"trajectory.{axis}_ref", axis, w)
        assert got == pytest.approx(m["axes"][axis]["max_error_pct"], rel=1e-12), axis
    led = _pct(cols, rows, "trajectory.x_ref_led", "x", w)  # what the old column gave: not the metric
    assert abs(led / m["axes"]["x"]["max_error_pct"] - 1) > 0.05


def test_the_led_column_is_the_reference_l_samples_ahead(e5):
    _out, m, cols, rows = e5
    n = m["preview_samples"]
    assert n == 10
    ref = scenario_reference(5)
    t = rows[:, 0]
    for j, axis in enumerate(POSE_AXES):
        r, led = rows[:, cols.index(f"trajectory.{axis}_ref")], rows[:, cols.index(f"trajectory.{axis}_ref_led")]
        np.testing.assert_array_equal(r, ref.sample(t)[:, j])  # r(t_k) from the reference the metric scores
        np.testing.assert_allclose(led[:-n], r[n:], rtol=0, atol=1e-15)  # r(t_k + L·h)


def test_the_summary_names_the_kind_and_the_window(tmp_path, capsys, e5):
    _out, m, _cols, _rows = e5
    assert m["fmu_kind"] == "native"
    csv = tmp_path / "ref.csv"
    t = np.arange(0, 0.31, 0.01)
    rows = np.column_stack([t, 1e-6 * np.sin(2 * np.pi * 5 * t), *np.zeros((5, t.size))])
    np.savetxt(csv, rows, delimiter=",", header="time,x,y,alpha,theta_x,theta_y,z", comments="")
    rc = main(["run", "reference", "--reference", str(csv), "--quiet", "--no-plots", "--out", str(tmp_path / "r")])
    out = capsys.readouterr().out
    assert rc == 0 and "(native FMUs)" in out
    assert "errors scored over t ≥ 0 s" in out  # a CSV reference: from t = 0 (docs/running.md §2)
    assert not list((tmp_path / "r").glob("*.png"))


def test_run_imports_no_scipy_matplotlib_or_control(tmp_path, e5):
    code = (
        "import sys\nfrom stage6dof.harness.cli import main\n"
        f"rc = main(['run', 'e5', '--duration', '0.05', '--quiet', '--no-plots', '--out', {str(tmp_path)!r}])\n"
        "heavy = sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'matplotlib', 'control'})\n"
        "print(rc, heavy)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.stdout.strip().splitlines()[-1] == "0 []", proc.stdout + proc.stderr


def _spiky(n: int = 100_001, at: int = 54_321) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * 1e-4
    y = 1e-6 * np.sin(2 * np.pi * t)
    y[at] = 5e-6
    y[at + 7] = -4e-6
    return t, y


def test_minmax_keeps_a_single_sample_spike():
    t, y = _spiky()
    td, yd = minmax(t, y, 600)
    assert td.size <= 1200 and yd.max() == 5e-6 and yd.min() == -4e-6
    assert np.all(np.diff(td) >= 0)  # in the order the samples occurred
    edges = np.linspace(0, t.size, 601).astype(int)
    expect = [max(y[a:b]) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    np.testing.assert_array_equal(np.maximum(yd[0::2], yd[1::2]), expect)  # each column's true max


def test_envelope_rows_keep_the_spike_of_a_long_run():
    t, y = _spiky()
    sink = EnvelopeRows([0, 1], expected_rows=t.size, max_rows=2_000)
    block = np.column_stack([t, y])
    for i in range(0, t.size, 4096):
        sink.write(block[i : i + 4096])
    sink.close()
    kept = sink.array()
    assert kept.shape[0] <= 2_100 and kept[:, 1].max() == 5e-6 and kept[:, 1].min() == -4e-6
    assert kept[0, 0] == 0.0 and kept[-1, 0] == t[-1]


def test_a_spike_survives_into_the_drawn_plot():
    from matplotlib.figure import Figure

    from stage6dof.harness.plots import _line

    t, y = _spiky()
    ax = Figure(figsize=(6, 2), dpi=100).subplots()
    _line(ax, t, y)
    (line,) = ax.get_lines()
    drawn = np.asarray(line.get_ydata())
    assert drawn.size <= 2 * ax.get_window_extent().width + 2
    assert drawn.max() == 5e-6 and drawn.min() == -4e-6


def _subparser(name: str):
    from stage6dof.harness.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return sub.choices[name]


@pytest.mark.parametrize("command", ["run", "reproduce", "sweep", "export-ssp"])
def test_every_option_says_what_it_does_and_every_kind_is_named(command):
    p = _subparser(command)
    silent = [a.option_strings or a.dest for a in p._actions if not a.help and a.dest not in ("help",)]
    if command in ("run", "reproduce", "sweep"):
        assert silent == [], silent
        kind = next(a for a in p._actions if a.dest == "fmu_kind")
        assert kind.default is None  # resolved at run time: native where built
        assert all(k in kind.help for k in kind.choices), kind.help
    if command == "export-ssp":
        assert any(a.dest == "fmu_kind" for a in p._actions)


def test_run_help_lists_every_experiment():
    text = _subparser("run").format_help()
    for n in range(1, 11):
        assert f"\n  e{n} " in text, n
