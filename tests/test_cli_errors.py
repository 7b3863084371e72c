"""Every input file and CLI path refuses bad input with one line; no run is unbounded.

Table-driven over malformed system files, SSP files, CSV references, sweep files and
options: ``stage6dof`` exits 2 and prints exactly one line on stderr that names the file
(where there is one) and the item, never a traceback. Misspelled keys are refused with a
"did you mean" naming the right key. A step count above the limit (README "Limits and
input checks", harness.limits) is refused before any FMU is loaded, naming the limit and
``--max-steps``, which raises it. ``--debug`` shows the traceback. The table runs
``main()`` in-process (the same code as the ``stage6dof`` command); the traceback and
the unbounded cases also run the real command in a subprocess.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

import stage6dof.controller.reference_csv as reference_csv
from stage6dof.harness import master as master_mod
from stage6dof.harness.cli import main
from stage6dof.harness.limits import DEFAULT_MAX_STEPS
from stage6dof.harness.sweep.spec import SweepError, load_sweep

ROOT = Path(__file__).resolve().parent.parent
HEADER = "time,x,y,alpha,theta_x,theta_y,z"

SYSTEM = """\
[system]
step = 1e-4
stop = 0.01
order = ["controller", "plant", "trajectory"]
connect_by_name = true

[components.controller]
fmu = "{fmus}/DMPC.fmu"

[components.plant]
fmu = "{plant}"
parameters = {{ seed = 3 }}

[components.trajectory]
fmu = "{fmus}/Trajectory.fmu"
parameters = {{ scenario = 5 }}
"""

SWEEP = """\
[sweep]
scenario = "e5"
duration_s = 0.4
window_start_s = 0.2

[[controllers]]
type = "dmpc"
preview = 0
"""


@dataclass
class Env:
    """Where a case writes its files, and the FMUs."""

    tmp: Path
    fmus: Path

    def system(self, text: str | None = None, name: str = "system.toml", plant: Path | None = None) -> Path:
        body = text if text is not None else SYSTEM.format(fmus=self.fmus, plant=plant or self.fmus / "StagePlant.fmu")
        path = self.tmp / name
        path.write_text(body, encoding="utf-8")
        return path

    def edited_system(self, old: str, new: str) -> Path:
        text = self.system().read_text()
        assert old in text
        return self.system(text.replace(old, new, 1))

    def csv(self, body: str | bytes, name: str = "ref.csv") -> Path:
        path = self.tmp / name
        path.write_bytes(body if isinstance(body, bytes) else body.encode())
        return path

    def sweep(self, text: str, name: str = "sweep.toml") -> Path:
        path = self.tmp / name
        path.write_text(text, encoding="utf-8")
        return path

    def run_ref(self, csv: Path) -> list[str]:
        return ["run", "reference", "--reference", str(csv), "--quiet", "--fmu-dir", str(self.fmus), "--out", "o"]

    def simulate(self, system: Path) -> list[str]:
        return ["simulate", str(system), "--quiet", "--out", str(self.tmp / "o")]

    def dry_sweep(self, sweep: Path) -> list[str]:
        return ["sweep", str(sweep), "--dry-run", "--fmu-dir", str(self.fmus)]


def _fmu_variant(src: Path, dst: Path, binary: bytes | None) -> Path:
    """A copy of ``src`` whose linux64 binary is replaced by ``binary`` (None: left out)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if name.startswith("binaries/linux64/"):
                if binary is None:
                    continue
                data = binary
            zout.writestr(name, data)
    return dst


def _no_binary(e: Env) -> list[str]:
    plant = _fmu_variant(e.fmus / "StagePlant.fmu", e.tmp / "NoBinary.fmu", None)
    return e.simulate(e.system(plant=plant))


def _not_elf(e: Env) -> list[str]:
    plant = _fmu_variant(e.fmus / "StagePlant.fmu", e.tmp / "NotElf.fmu", b"MZ\x90\x00 a Windows DLL, not ELF")
    return e.simulate(e.system(plant=plant))


def _latin1_system(e: Env) -> list[str]:
    path = e.system()
    path.write_bytes(path.read_bytes().replace(b"[system]", "# réglage\n[system]".encode("latin-1")))
    return e.simulate(path)


def _unreadable_system(e: Env, monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Permission denied (faked: the tests may run as root, which reads any file)."""
    path = e.system()
    real = os.open

    def fake_open(file: Any, *args: Any, **kwargs: Any) -> int:  # the bounded readers open with os.open
        if os.fspath(file) == str(path):
            raise PermissionError(13, "Permission denied", str(file))
        return real(file, *args, **kwargs)

    monkeypatch.setattr(os, "open", fake_open)
    return e.simulate(path)


def _quoted_field_over_limit(e: Env) -> list[str]:
    field = "\n".join(["1"] * 70000)  # short lines, one quoted field of 140 kB
    return e.run_ref(e.csv(f'{HEADER}\n0,"{field}",0,0,0,0,0\n'))


def _too_many_rows(e: Env, monkeypatch: pytest.MonkeyPatch) -> list[str]:
    monkeypatch.setattr(reference_csv, "CSV_MAX_ROWS", 5)
    rows = "".join(f"{k * 0.01},0,0,0,0,0,0\n" for k in range(7))
    return e.run_ref(e.csv(f"{HEADER}\n{rows}"))


def _bad_ssp(e: Env) -> list[str]:
    path = e.tmp / "loop.ssp"
    path.write_bytes(b"this is not a zip archive")
    return e.simulate(path)


def _bad_ssd_stop(e: Env) -> list[str]:
    path = e.tmp / "loop.ssd"
    path.write_text(
        '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
        'version="1.0" name="x"><ssd:System name="s"><ssd:Elements/></ssd:System>'
        '<ssd:DefaultExperiment stopTime="soon" stepSize="1e-4"/></ssd:SystemStructureDescription>'
    )
    return e.simulate(path)


def _sweep_csv_1e300(e: Env) -> list[str]:
    e.csv(f"{HEADER}\n0,0,0,0,0,0,0\n5e5,0,0,0,0,0,0\n")  # inside |t| <= 1e6 s, beyond the step limit
    return e.dry_sweep(e.sweep(SWEEP.replace('scenario = "e5"', 'scenario = "reference"\nreference_csv = "ref.csv"')))


def _simulate_out_is_a_file(e: Env) -> list[str]:
    path = e.system()
    return ["simulate", str(path), "--out", str(path)]


Case = tuple[str, Callable[..., list[str]], tuple[str, ...]]

# (id, writes the files and returns the argv, what the one line must contain: file, item, problem)
CASES: list[Case] = [
    # --- system files: typos ------------------------------------------------------------
    (
        "section [sytem]",
        lambda e: e.simulate(e.edited_system("[system]", "[sytem]")),
        ("system.toml", "unknown key 'sytem'", "did you mean 'system'?"),
    ),
    (
        "key paramters",
        lambda e: e.simulate(e.edited_system("parameters = { seed = 3 }", "paramters = { seed = 99 }")),
        ("system.toml", "[components.plant]", "'paramters'", "did you mean 'parameters'?"),
    ),
    (
        "section conection",
        lambda e: e.simulate(e.system(e.system().read_text() + '[[conection]]\nfrom = "a.b"\nto = "c.d"\n')),
        ("system.toml", "'conection'", "did you mean 'connections'?"),
    ),
    (
        "connection key form",
        lambda e: e.simulate(
            e.system(e.system().read_text() + '[[connections]]\nform = "plant.x_meas"\nto = "controller.x_meas"\n')
        ),
        ("system.toml", "[[connections]] #1", "'form'", "did you mean 'from'?"),
    ),
    (
        "system key stpo",
        lambda e: e.simulate(e.edited_system("stop = 0.01", "stpo = 0.01")),
        ("system.toml", "[system]", "'stpo'", "did you mean 'stop'?"),
    ),
    (
        "parameter sead",
        lambda e: e.simulate(e.edited_system("seed = 3", "sead = 3")),
        ("system.toml", "component 'plant'", "'sead'", "did you mean 'seed'?"),
    ),
    (
        "connection variable typo",
        lambda e: e.simulate(
            e.system(e.system().read_text() + '[[connections]]\nfrom = "plant.x_mesa"\nto = "controller.x_meas"\n')
        ),
        ("system.toml", "'plant' has no variable 'x_mesa'", "did you mean 'x_meas'?"),
    ),
    # --- system files: types and values --------------------------------------------------
    (
        'step = "abc"',
        lambda e: e.simulate(e.edited_system("step = 1e-4", 'step = "abc"')),
        ("system.toml", "step = 'abc'"),
    ),
    (
        "step = true",
        lambda e: e.simulate(e.edited_system("step = 1e-4", "step = true")),
        ("system.toml", "step = True"),
    ),
    ("system = 5", lambda e: e.simulate(e.system("system = 5\n")), ("system.toml", "[system] must be a table")),
    (
        "components = 5",
        lambda e: e.simulate(e.system("components = 5\n")),
        ("system.toml", "[components] must be a table"),
    ),
    (
        "fmu = 5",
        lambda e: e.simulate(e.edited_system(f'fmu = "{e.fmus}/DMPC.fmu"', "fmu = 5")),
        ("system.toml", "[components.controller] fmu = 5"),
    ),
    (
        "order not a list",
        lambda e: e.simulate(e.edited_system('order = ["controller", "plant", "trajectory"]', 'order = "plant"')),
        ("system.toml", "[system] order = 'plant'"),
    ),
    (
        "connect_by_name string",
        lambda e: e.simulate(e.edited_system("connect_by_name = true", 'connect_by_name = "yes"')),
        ("system.toml", "connect_by_name = 'yes'"),
    ),
    (
        "max_steps = 0",
        lambda e: e.simulate(e.edited_system("stop = 0.01", "stop = 0.01\nmax_steps = 0")),
        ("system.toml", "[system] max_steps = 0"),
    ),
    (
        "parameter above maximum",
        lambda e: e.simulate(e.edited_system("parameters = { scenario = 5 }", "parameters = { scenario = 11 }")),
        ("system.toml", "component 'trajectory'", "'scenario' = 11", "maximum 10"),
    ),
    (
        "parameter beyond int32",
        lambda e: e.simulate(e.edited_system("seed = 3", "seed = 99999999999")),
        ("system.toml", "component 'plant'", "'seed' = 99999999999", "32-bit"),
    ),
    (
        "connections = 5",
        lambda e: e.simulate(e.system(e.system().read_text().replace("[system]", "connections = 5\n[system]"))),
        ("system.toml", "connections = 5"),
    ),
    # --- system files: the file itself ---------------------------------------------------
    ("latin-1 system file", _latin1_system, ("system.toml", "line 1", "not UTF-8")),
    ("TOML syntax error", lambda e: e.simulate(e.system("[system\nstep = 1\n")), ("system.toml", "not valid TOML")),
    ("empty system file", lambda e: e.simulate(e.system("\n\n")), ("system.toml", "empty file")),
    (
        "no components",
        lambda e: e.simulate(e.system("[system]\nstop = 0.1\n")),
        ("system.toml", "no [components.NAME] section"),
    ),
    ("missing system file", lambda e: e.simulate(e.tmp / "nope.toml"), ("nope.toml", "does not exist")),
    ("system file is a folder", lambda e: e.simulate(e.tmp), ("<tmp>", "is a folder")),
    ("system file unreadable", _unreadable_system, ("system.toml", "permission denied")),
    # --- system files: FMUs -------------------------------------------------------------
    (
        "FMU without a platform binary",
        _no_binary,
        ("system.toml", "component 'plant'", "NoBinary.fmu", "no binaries/linux64/StagePlant.so"),
    ),
    (
        "FMU with a non-ELF binary",
        _not_elf,
        ("system.toml", "component 'plant'", "NotElf.fmu", "not an ELF shared library"),
    ),
    (
        "FMU is a folder",
        lambda e: e.simulate(e.edited_system(f'fmu = "{e.fmus}/DMPC.fmu"', f'fmu = "{e.tmp}"')),
        ("system.toml", "component 'controller'", "is a folder"),
    ),
    (
        "FMU missing",
        lambda e: e.simulate(e.edited_system("DMPC.fmu", "Missing.fmu")),
        ("system.toml", "component 'controller'", "Missing.fmu", "does not exist"),
    ),
    ("simulate --out a file", _simulate_out_is_a_file, ("--out", "system.toml", "is a file")),
    # --- SSP --------------------------------------------------------------------------
    ("SSP not a zip", _bad_ssp, ("loop.ssp", "not a readable SSP archive")),
    ("SSD bad stopTime", _bad_ssd_stop, ("loop.ssd", "DefaultExperiment stopTime", "'soon'")),
    # --- CSV references ----------------------------------------------------------------
    (
        "CSV not UTF-8",
        lambda e: e.run_ref(e.csv(f"{HEADER}\n0,0,0,0,0,0,0\n0.1,0,0,0,0,0,0 # é\n".encode("latin-1"))),
        ("ref.csv", "line 3", "not UTF-8", "0xe9"),
    ),
    (
        "CSV line over the field limit",
        lambda e: e.run_ref(e.csv(f"{HEADER}\n0,{'1' * 140000},0,0,0,0,0\n")),
        ("ref.csv", "line 2", "line longer than 1024 bytes"),
    ),
    (
        "CSV quoted field over the limit",
        _quoted_field_over_limit,
        ("ref.csv", "a quoted field runs past the end of its line"),
    ),
    ("CSV too many rows", _too_many_rows, ("ref.csv", "line 7", "more than 5 data rows")),
    (
        "CSV ending at 5e5 s",
        lambda e: e.run_ref(e.csv(f"{HEADER}\n0,0,0,0,0,0,0\n5e5,0,0,0,0,0,0\n")),
        ("ref.csv", "data row 2 (line 3), column 'time'", "500000.0", "--max-steps"),
    ),
    (
        "CSV ending at 1e300 s",
        lambda e: e.run_ref(e.csv(f"{HEADER}\n0,0,0,0,0,0,0\n1e300,0,0,0,0,0,0\n")),
        ("ref.csv", "data row 2 (line 3), column 'time'", "1e+300", "|time| <= 1e+06 s"),
    ),
    (
        "CSV blank lines: the file line is named",
        lambda e: e.run_ref(e.csv(f"{HEADER}\n\n0,0,0,0,0,0,0\n\n\n0.1,0,abc,0,0,0,0\n")),
        ("ref.csv", "data row 2 (line 6), column 'y'", "not a number"),
    ),
    ("CSV empty", lambda e: e.run_ref(e.csv("")), ("ref.csv", "empty file")),
    ("CSV is a folder", lambda e: e.run_ref(e.tmp), ("<tmp>", "is a folder")),
    ("CSV missing", lambda e: e.run_ref(e.tmp / "none.csv"), ("none.csv", "No such file")),
    # --- options ------------------------------------------------------------------------
    ("run --out a file", lambda e: ["run", "e5", "--out", str(e.system())], ("--out", "system.toml", "is a file")),
    (
        "run --duration 1e300",
        lambda e: ["run", "e5", "--duration", "1e300", "--fmu-dir", str(e.fmus), "--out", "o"],
        ("--duration 1e+300", f"limit of {DEFAULT_MAX_STEPS} steps", "--max-steps"),
    ),
    (
        "run --duration inf",
        lambda e: ["run", "e5", "--duration", "inf", "--fmu-dir", str(e.fmus), "--out", "o"],
        ("--duration inf", "--max-steps"),
    ),
    ("run --step abc", lambda e: ["run", "e5", "--step", "abc"], ("--step", "'abc'")),
    ("run --max-steps 0", lambda e: ["run", "e5", "--max-steps", "0"], ("--max-steps", "0 must be >= 1")),
    ("run --window-start nan", lambda e: ["run", "e5", "--window-start", "nan", "--out", "o"], ("--window-start nan",)),
    ("run --seed -5", lambda e: ["run", "e5", "--seed", "-5", "--out", "o"], ("--seed -5",)),
    ("run e11", lambda e: ["run", "e11", "--out", "o"], ("'e11'",)),
    ("no subcommand", lambda e: [], ("command",)),
    ("export-ssp --out a folder", lambda e: ["export-ssp", "--out", str(e.tmp)], ("--out", "is a folder")),
    ("reproduce --out a file", lambda e: ["reproduce", "--out", str(e.system())], ("--out", "is a file")),
    ("reproduce --duration nan", lambda e: ["reproduce", "--duration", "nan", "--out", "o"], ("--duration nan",)),
    # --- sweep files --------------------------------------------------------------------
    (
        "sweep key scenarois",
        lambda e: e.dry_sweep(e.sweep(SWEEP.replace("scenario =", "scenarois ="))),
        ("sweep.toml", "[sweep]", "'scenarois'", "did you mean 'scenarios'?"),
    ),
    (
        "sweep section [sweeep]",
        lambda e: e.dry_sweep(e.sweep(SWEEP.replace("[sweep]", "[sweeep]"))),
        ("sweep.toml", "'sweeep'", "did you mean 'sweep'?"),
    ),
    (
        "sweep controller key tunning",
        lambda e: e.dry_sweep(e.sweep(SWEEP + '[[controllers]]\ntype = "pid"\ntunning = "paper"\n')),
        ("sweep.toml", "[[controllers]] #2", "'tunning'", "did you mean 'tuning'?"),
    ),
    (
        "sweep monte_carlo key samles",
        lambda e: e.dry_sweep(e.sweep(SWEEP + '[monte_carlo]\nsamles = 3\nplant.k_t = "±10 %"\n')),
        ("sweep.toml", "[monte_carlo]", "'samles'", "did you mean 'samples'?"),
    ),
    (
        "sweep distribution key hihg",
        lambda e: e.dry_sweep(
            e.sweep(SWEEP + '[monte_carlo]\nsamples = 2\nplant.zeta = { dist = "uniform", low = 0.01, hihg = 0.05 }\n')
        ),
        ("sweep.toml", "plant.zeta", "'hihg'", "did you mean 'high'?"),
    ),
    (
        "sweep distribution unifrom",
        lambda e: e.dry_sweep(
            e.sweep(SWEEP + '[monte_carlo]\nsamples = 2\nplant.zeta = { dist = "unifrom", low = 0.01, high = 0.05 }\n')
        ),
        ("sweep.toml", "plant.zeta", "'unifrom'", "did you mean 'uniform'?"),
    ),
    (
        "sweep controller setting typo",
        lambda e: e.dry_sweep(e.sweep(SWEEP + "settings = { r_ww = 2.0 }\n")),
        ("sweep.toml", "[[controllers]] #1", "'r_ww'", "did you mean 'r_w'?"),
    ),
    (
        "sweep grid plant not a table",
        lambda e: e.dry_sweep(e.sweep(SWEEP + "[grid]\nplant = 5\n")),
        ("sweep.toml", "[grid] plant = 5", "must be a table"),
    ),
    (
        "sweep duration_s = 1e300",
        lambda e: e.dry_sweep(e.sweep(SWEEP.replace("duration_s = 0.4", "duration_s = 1e300"))),
        ("sweep.toml", "[sweep] duration_s = 1e+300", "--max-steps"),
    ),
    (
        "sweep CSV ending at 1e300 s",
        _sweep_csv_1e300,
        ("sweep.toml", "reference_csv", "ref.csv", "500000.0", "--max-steps"),
    ),
    (
        "sweep reference_csv without the reference scenario",
        lambda e: e.dry_sweep(e.sweep(SWEEP.replace('scenario = "e5"', 'scenario = "e5"\nreference_csv = "r.csv"'))),
        ("sweep.toml", "reference_csv", "no scenario is 'reference'"),
    ),
    (
        "sweep max_steps string",
        lambda e: e.dry_sweep(e.sweep(SWEEP.replace("duration_s = 0.4", 'duration_s = 0.4\nmax_steps = "many"'))),
        ("sweep.toml", "[sweep] max_steps = 'many'"),
    ),
    (
        "sweep latin-1 file",
        lambda e: e.dry_sweep(e.csv(("# Réglage\n" + SWEEP).encode("latin-1"), "sweep.toml")),
        ("sweep.toml", "line 1", "not UTF-8"),
    ),
    ("sweep file missing", lambda e: e.dry_sweep(e.tmp / "none.toml"), ("none.toml", "does not exist")),
    ("sweep --workers 0", lambda e: e.dry_sweep(e.sweep(SWEEP)) + ["--workers", "0"], ("--workers 0",)),
]


def run_main(argv: list[str], capsys: pytest.CaptureFixture) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture
def env(tmp_path, fmu_dir, monkeypatch) -> Env:
    monkeypatch.chdir(tmp_path)  # default output folders land here
    return Env(tmp_path, fmu_dir)


@pytest.mark.parametrize(("name", "build", "expected"), CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2(name, build, expected, env, capsys, monkeypatch):
    def no_fmu(*args, **kwargs):
        raise AssertionError("an FMU was loaded for a refused input")

    monkeypatch.setattr(master_mod, "open_instance", no_fmu)
    takes_monkeypatch = build.__code__.co_argcount == 2
    argv = build(env, monkeypatch) if takes_monkeypatch else build(env)
    code, out, err = run_main(argv, capsys)
    assert code == 2, (code, out, err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in out + err
    for text in expected:
        text = str(env.tmp) if text == "<tmp>" else text
        assert text in lines[0], (text, lines[0])


def test_stop_1e300_is_refused_before_any_work(env):
    """The real command, with a stop time of 1e300 s and a CSV ending at 1e300 s: refused, not started.

    No FMU is loaded (the table above asserts that in-process); here the subprocess ends
    on its own with the message (the timeout only keeps a regression from hanging the suite).
    """
    system = env.edited_system("stop = 0.01", "stop = 1e300")
    csv = env.csv(f"{HEADER}\n0,0,0,0,0,0,0\n5e5,0,0,0,0,0,0\n")
    for argv in (env.simulate(system), env.run_ref(csv)):
        proc = subprocess.run(
            [sys.executable, "-m", "stage6dof.harness", *argv],
            capture_output=True,
            text=True,
            cwd=env.tmp,
            timeout=120,
        )
        assert proc.returncode == 2, proc.stderr
        assert len(proc.stderr.splitlines()) == 1 and "Traceback" not in proc.stderr + proc.stdout
        assert f"{DEFAULT_MAX_STEPS}" in proc.stderr or "10000 s" in proc.stderr  # the limit, named
        assert "--max-steps" in proc.stderr  # and how to raise it
        assert not (env.tmp / "o" / "timeseries.csv").exists()


def test_max_steps_raises_the_limit(env, capsys):
    """100 steps: refused under a limit of 50 (file or option), run under --max-steps 100."""
    system = env.edited_system("stop = 0.01", "stop = 0.01\nmax_steps = 50")
    code, _out, err = run_main(env.simulate(system), capsys)
    assert code == 2 and "is 100 steps, above the limit of 50 steps" in err and "--max-steps" in err
    code, _out, err = run_main(env.simulate(system) + ["--max-steps", "100"], capsys)
    assert code == 0, err
    assert json.loads((env.tmp / "o" / "metrics.json").read_text())["steps"] == 100

    run = ["run", "e5", "--duration", "0.01", "--quiet", "--fmu-dir", str(env.fmus), "--out", str(env.tmp / "r")]
    code, _out, err = run_main(run + ["--max-steps", "99"], capsys)
    assert code == 2 and "--duration 0.01 s" in err and "limit of 99 steps" in err
    code, _out, err = run_main(run + ["--max-steps", "100"], capsys)
    assert code == 0, err
    assert json.loads((env.tmp / "r" / "metrics.json").read_text())["steps"] == 100


def test_csv_duration_bounded_by_max_steps(env, capsys):
    """A CSV ending at 0.03 s (300 steps): refused under --max-steps 299, naming its row; runs under 300."""
    csv = env.csv(f"{HEADER}\n0,0,0,0,0,0,0\n0.01,1e-7,0,0,0,0,0\n0.03,1e-7,0,0,0,0,0\n")
    argv = env.run_ref(csv) + ["--preview", "0"]
    code, _out, err = run_main(argv + ["--max-steps", "299"], capsys)
    assert code == 2 and "data row 3 (line 4), column 'time'" in err and "0.0299 s" in err
    code, _out, err = run_main(argv + ["--max-steps", "300"], capsys)
    assert code == 0, err
    assert json.loads((env.tmp / "o" / "metrics.json").read_text())["steps"] == 300


def test_sweep_max_steps_setting_and_option(env):
    """[sweep] max_steps refuses a 0.4 s run (4000 steps) under 3999; --max-steps overrides it."""
    path = env.sweep(SWEEP.replace("duration_s = 0.4", "duration_s = 0.4\nmax_steps = 3999"))
    with pytest.raises(SweepError, match=r"\[sweep\] duration_s = 0.4 s .* above the limit of 3999 steps"):
        load_sweep(path, fmu_dir=env.fmus)
    spec = load_sweep(path, fmu_dir=env.fmus, max_steps=4000)
    assert [r.max_steps for r in spec.runs] == [4000]


def test_debug_shows_the_traceback(env):
    """``stage6dof --debug`` (before the subcommand): the traceback, then the same one line; exit 2."""
    system = env.edited_system("step = 1e-4", 'step = "abc"')
    base = [sys.executable, "-m", "stage6dof.harness"]
    plain = subprocess.run([*base, *env.simulate(system)], capture_output=True, text=True, cwd=env.tmp, timeout=120)
    debug = subprocess.run(
        [*base, "--debug", *env.simulate(system)], capture_output=True, text=True, cwd=env.tmp, timeout=120
    )
    assert plain.returncode == debug.returncode == 2
    assert "Traceback" not in plain.stderr and len(plain.stderr.splitlines()) == 1
    assert debug.stderr.startswith("Traceback (most recent call last):")
    assert "system_file.py" in debug.stderr and "SystemDescriptionError" in debug.stderr
    assert debug.stderr.splitlines()[-1] == plain.stderr.strip()


# --- an FMU that fails: the master names it --------------------------------------------


@pytest.fixture(scope="module")
def passthrough_fmu(tmp_path_factory) -> Path:
    """tests/fixtures/passthrough_slave.py (do_step raises at ``fail_at_step``) with our binary."""
    from stage6dof.fmus import binary

    folder = tmp_path_factory.mktemp("passthrough")
    slave = ROOT / "tests" / "fixtures" / "passthrough_slave.py"
    proc = subprocess.run(
        [sys.executable, "-m", "pythonfmu", "build", "-f", str(slave), "-d", str(folder)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    fmu = folder / "PassThroughSlave.fmu"
    binary.replace_binary(fmu, "PassThroughSlave")
    return fmu


def test_failing_fmu_is_named_with_call_time_and_log(env, passthrough_fmu):
    """Two pass-through FMUs, the second's do_step raises at step 30 (h = 1 ms): the one line names
    that component and its FMU file, fmi2DoStep, t = 0.03 s and the FMU's own log line; exit 1."""
    system = env.system(
        f'[system]\nstep = 1e-3\nstop = 0.1\n[components.first]\nfmu = "{passthrough_fmu}"\n'
        f'[components.second]\nfmu = "{passthrough_fmu}"\nparameters = {{ fail_at_step = 30 }}\n'
    )
    proc = subprocess.run(
        [sys.executable, "-m", "stage6dof.harness", *env.simulate(system)],
        capture_output=True,
        text=True,
        cwd=env.tmp,
        timeout=120,
    )
    assert proc.returncode == 1
    (line,) = proc.stderr.splitlines()
    assert "Traceback" not in proc.stderr + proc.stdout
    assert "FMU 'second' (PassThroughSlave.fmu) failed in fmi2DoStep at t = 0.03 s (status error)" in line
    assert "ValueError: fail_at_step reached at step 30" in line  # the FMU's log line
    metrics = json.loads((env.tmp / "o" / "metrics.json").read_text())
    assert metrics["failed_component"] == "second" and metrics["failed_call"] == "fmi2DoStep"
    assert metrics["steps"] == 30 and any("fail_at_step reached" in m for m in metrics["fmu_log"])


def test_plant_error_names_the_plant_its_call_and_time(fmu_dir, tmp_path):
    """A NaN into the plant at t = 0.02 s: the error names plant (StagePlant.fmu), the call, 0.02 s, its log line."""
    from stage6dof.harness.errors import explaining_line
    from stage6dof.harness.master import Master
    from stage6dof.harness.scenarios import RunSpec, build_system
    from stage6dof.plant_model.parameters import load_parameters

    p = load_parameters()
    system = build_system(RunSpec("e2", "none", duration_s=0.05), p, fmu_dir)
    inputs = {f"plant.V_{i}": (lambda t: p.actuator.V_bias) for i in range(2, 7)}
    inputs["plant.V_1"] = lambda t: float("nan") if t >= 0.02 - 1e-12 else p.actuator.V_bias
    result = Master(system, out_path=None, inputs=inputs).run()
    assert result.status == "error" and "\n" not in result.error
    assert result.error.startswith("FMU 'plant' (StagePlant.fmu) failed in fmi2SetReal at t = 0.02 s")
    line = explaining_line(result.log)
    assert line.startswith("[error]") and "V_1" in line and "nan" in line.lower()
    assert result.error.endswith(line)


def test_explaining_line_is_the_last_error_not_a_later_message():
    from stage6dof.harness.errors import FmuCallError

    log = ["[ok] ready", "[error] x = nan is not\n  a finite number", "[ok] terminating"]
    err = FmuCallError("plant", "fmi2DoStep", 0.5, "error", log, "StagePlant.fmu")
    assert str(err) == (
        "FMU 'plant' (StagePlant.fmu) failed in fmi2DoStep at t = 0.5 s (status error): "
        "[error] x = nan is not a finite number"
    )


def test_binary_that_does_not_load_is_named(env, capsys):
    """An ELF library of this machine that is no FMU (a Python extension): exit 1, one line naming
    the component, its FMU file, the loading and the loader's reason."""
    import _ctypes

    plant = _fmu_variant(env.fmus / "StagePlant.fmu", env.tmp / "Foreign.fmu", Path(_ctypes.__file__).read_bytes())
    code, out, err = run_main(env.simulate(env.system(plant=plant)), capsys)
    assert code == 1
    (line,) = err.splitlines()
    assert "Traceback" not in out + err
    assert "FMU 'plant' (Foreign.fmu) failed in loading the binary" in line and "undefined symbol: fmi2" in line
