"""``stage6dof hil play``: an excitation sent to a real-time target over the §7 datagram, recorded.

The target here is a small UDP peer in its own process (tests/fake_target.py) that answers
every datagram with a pose made from the voltages it received (axis j = 1e-7 m/V · (V_j −
V_bias)), so what play recorded can be checked row by row.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stage6dof.harness.errors import HarnessError
from stage6dof.harness.hil.datagram import RAMPING, RUNNING, STOPPED
from stage6dof.harness.hil.play import PlayConfig, play
from stage6dof.plant_model.excitation import SLEW_MARGIN, Excitation, design_excitation
from stage6dof.plant_model.identification import load_record
from stage6dof.plant_model.parameters import load_parameters
from tests.fake_target import GAIN

P = load_parameters()
ROOT = Path(__file__).resolve().parent.parent


class Target:
    """tests/fake_target.py in its own process; ``statuses``: what it received, once it ended."""

    def __init__(self, silent_after: int | None = None) -> None:
        args = [sys.executable, "-m", "tests.fake_target"]
        if silent_after is not None:
            args += ["--silent-after", str(silent_after)]
        self.proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, text=True)
        self.port = json.loads(self.proc.stdout.readline())["port"]
        self.statuses: list[float] = []

    def finish(self) -> None:
        out, _ = self.proc.communicate(timeout=30)
        self.statuses = json.loads(out.strip().splitlines()[-1])["statuses"]


def _answer_delays(volts: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Per row k: k − j for the latest row j < k whose voltages the recorded pose answers (0: none)."""
    sent: dict[tuple, int] = {}
    out = np.zeros(len(volts), dtype=int)
    for k in range(len(volts)):
        j = sent.get(tuple(np.round(pose[k] / GAIN + 50.0, 6)))
        out[k] = k - j if j is not None else 0
        sent[tuple(np.round(volts[k], 6))] = k
    return out


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _play(tmp_path, exc: Excitation, target: Target, **kw):
    """Play ``exc`` to ``target``; the watchdog is lenient (2000 periods) unless given: this machine stalls."""
    kw.setdefault("watchdog_periods", 2000)
    path = exc.write_csv(tmp_path / "excite.csv")
    cfg = PlayConfig(path, ("127.0.0.1", target.port), tmp_path / "data.csv", ("127.0.0.1", _free_port()), **kw)
    try:
        return play(cfg), cfg
    finally:
        target.finish()


def test_play_sends_the_excitation_and_records_the_targets_answers(tmp_path):
    exc = design_excitation(P, "chirp", legs=(1, 5), duration=0.3)
    target = Target()
    stats, cfg = _play(tmp_path, exc, target)
    assert stats["status"] == "completed" and stats["rows"] == stats["rows_planned"] == len(exc.volts) + 1
    rec = load_record(cfg.out, P)  # a data set for stage6dof model fit
    assert rec.step_s == pytest.approx(exc.sample_time, rel=1e-9)
    assert np.array_equal(rec.volts[1:], exc.volts) and np.all(rec.volts[0] == 50.0)
    pose = rec.pose + rec.offset
    delay = _answer_delays(rec.volts, pose)
    assert np.all(delay[1:] >= 1)  # every row holds the target's answer to a row sent before it
    assert np.bincount(delay[1:]).argmax() in (1, 2)  # mostly the link's one or two periods (a stall: more)
    assert target.statuses[-1] == STOPPED and RUNNING in target.statuses


def test_play_ramps_from_the_bias_and_back(tmp_path):
    volts = np.full((400, 6), 50.0)
    volts[:, 3] = 80.0  # an excitation that starts and ends away from the bias
    exc = Excitation("file", 1e-4, volts, (4,), 30.0)
    stats, cfg = _play(tmp_path, exc, Target())
    rec = load_record(cfg.out, P)
    v = rec.volts[:, 3]
    step = SLEW_MARGIN * P.value_dict()["slew_rate_out"] * 1e-4
    assert v[0] == 50.0 and v[-1] == 50.0 and v.max() == 80.0
    assert np.abs(np.diff(v)).max() <= step * (1 + 1e-12)
    assert stats["rows_planned"] == 400 + 1 + 2 * int(np.ceil(30.0 / step))


def test_a_silent_target_ends_in_the_safe_state(tmp_path):
    volts = np.full((3000, 6), 50.0)
    volts[10:, 1] = np.minimum(60.0, 50.0 + 3.0 * np.arange(1, 2991))  # up within the slew limit (3.7 V a sample)
    target = Target(silent_after=300)  # silent while leg 2 is at 60 V: play ramps it back
    stats, cfg = _play(tmp_path, Excitation("file", 1e-4, volts, (2,), 10.0), target, watchdog_periods=50)
    assert stats["status"] == "safe state"
    assert stats["rows"] < stats["rows_planned"]
    assert stats["events"][0]["reason"] == "no datagram from the target for 50 periods"
    assert RUNNING in target.statuses and RAMPING in target.statuses and target.statuses[-1] == STOPPED


def test_no_target_is_refused_after_the_connect_timeout(tmp_path):
    exc = design_excitation(P, "steps", legs=(1,), duration=0.1)
    path = exc.write_csv(tmp_path / "excite.csv")
    cfg = PlayConfig(path, ("127.0.0.1", _free_port()), tmp_path / "d.csv", ("127.0.0.1", _free_port()))
    cfg.connect_timeout_s = 0.3
    with pytest.raises(HarnessError, match=r"no valid datagrams from the target 127\.0\.0\.1:\d+ within 0\.3 s"):
        play(cfg)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,V_1,V_2,V_3,V_4,V_5,V_6\n0,50,50,50,50,50,50\n0.0001,50,50,120,50,50,50\n")
    cfg.excitation = bad
    with pytest.raises(HarnessError, match=r"row 3, V_3 = 120.0 V lies outside the amplifier's range"):
        play(cfg)
