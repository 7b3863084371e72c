"""Hostile input, round two: numbers and files from outside, refused at the edge (docs/limits.md §2, §5).

Each case runs ``main()`` in-process (the ``stage6dof`` command's code) and requires exit 2
and exactly one line on stderr naming the bad value, never a traceback: generated lengths
checked before anything is allocated (``model excite --duration``, ``--sample-time``,
``--seed``), ``--legs`` with an empty item, an excitation file whose jumps exceed the
amplifier's slew limit or whose sample time no target can pace, ``hil play`` numbers out of
range or a ``--bind`` that is its own ``--peer``, and a ``--record-every`` the C loop's
integer cannot hold (the same refusal from both loops: the check precedes the loop choice).
A signal list longer than the limit is refused naming its length (no quadratic check).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from stage6dof.harness.cli import main
from stage6dof.harness.errors import HarnessError
from stage6dof.harness.hil.signals import MAX_SIGNALS, _names
from stage6dof.plant_model.parameters import load_parameters


def _excitation(tmp: Path, h: float = 1e-4, jump: float = 0.0, n: int = 200) -> Path:
    """An excitation at the bias (``jump`` V added to V_1 from row 100 on)."""
    bias = load_parameters().value_dict()["V_bias"]
    volts = np.full((n, 6), bias)
    volts[n // 2 :, 0] += jump
    path = tmp / "exc.csv"
    rows = "".join(f"{k * h!r}," + ",".join(repr(float(v)) for v in row) + "\n" for k, row in enumerate(volts))
    path.write_text("time,V_1,V_2,V_3,V_4,V_5,V_6\n" + rows, encoding="utf-8")
    return path


def _excite(*extra: str, kind: str = "steps") -> Callable[[Path], list[str]]:
    return lambda tmp: ["model", "excite", "--kind", kind, "--out", str(tmp / "o.csv"), *extra]


def _play(*extra: str, **exc: float) -> Callable[[Path], list[str]]:
    return lambda tmp: ["hil", "play", str(_excitation(tmp, **exc)), "--out", str(tmp / "rec.csv"), *extra]


PEER = ("--peer", "127.0.0.1:47001")
CASES: list[tuple[str, Callable[[Path], list[str]], tuple[str, ...]]] = [
    ("excite --duration nan", _excite("--duration", "nan"), ("--duration nan",)),
    ("excite --duration 1e9", _excite("--duration", "1e9"), ("--duration 1000000000.0", "limit")),
    ("excite --duration 1e5", _excite("--duration", "1e5"), ("--duration 100000.0", "limit")),
    (
        "excite multisine 3600 s",
        _excite("--duration", "3600", kind="multisine"),
        ("--duration 3600.0", "limit"),
    ),
    ("excite --sample-time 1e-12", _excite("--sample-time", "1e-12"), ("--sample-time 1e-12",)),
    ("excite --seed -1", _excite("--seed", "-1"), ("--seed -1",)),
    ("excite --legs 1,,2", _excite("--legs", "1,,2"), ("--legs '1,,2'",)),
    ("excite --duration (default) short", _excite("--duration", "1e-3"), ("--duration 0.001",)),
    ("play --connect-timeout nan", _play(*PEER, "--connect-timeout", "nan"), ("--connect-timeout nan",)),
    ("play --connect-timeout inf", _play(*PEER, "--connect-timeout", "inf"), ("--connect-timeout inf",)),
    ("play --connect-timeout -1", _play(*PEER, "--connect-timeout", "-1"), ("--connect-timeout -1",)),
    ("play --start-after -1", _play(*PEER, "--start-after", "-1"), ("--start-after -1",)),
    ("play --bind = --peer", _play(*PEER, "--bind", "127.0.0.1:47001"), ("--bind 127.0.0.1:47001", "same socket")),
    ("play 1e-9 s sample time", _play(*PEER, h=1e-9), ("sample time of 1e-09 s",)),
    ("play a 50 V jump in one sample", _play(*PEER, jump=50.0), ("row 102", "V_1", "slew limit")),
    (
        "run --record-every 2**64",
        lambda t: ["run", "e5", "--quiet", "--out", str(t / "o"), "--record-every", str(2**64)],
        ("--record-every 18446744073709551616", "2^53"),
    ),
    (
        "run --record-every 2**64 + 1",
        lambda t: ["run", "e5", "--quiet", "--out", str(t / "o"), "--record-every", str(2**64 + 1)],
        ("--record-every 18446744073709551617",),
    ),
]


@pytest.mark.parametrize(("name", "build", "expected"), CASES, ids=[c[0] for c in CASES])
def test_hostile_argument_is_one_line_exit_2(name, build, expected, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        code = main(build(tmp_path))
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    assert code == 2, (code, out.out, out.err)
    lines = out.err.splitlines()
    assert len(lines) == 1 and "Traceback" not in out.out + out.err, out.err
    for text in expected:
        assert text in lines[0], (text, lines[0])
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / "rec.csv").exists()


def test_a_signal_list_past_the_limit_is_refused_naming_its_length():
    names = [f"s{i}" for i in range(100 * MAX_SIGNALS)]
    with pytest.raises(HarnessError, match=f"names {len(names)} signals, more than the limit of {MAX_SIGNALS}"):
        _names(names, "sig.toml", "send")
    with pytest.raises(HarnessError, match=r"names \['s1'\] more than once"):
        _names(["s0", "s1", "s2", "s1"], "sig.toml", "send")
    assert _names(names[:MAX_SIGNALS], "sig.toml", "send") == tuple(names[:MAX_SIGNALS])
