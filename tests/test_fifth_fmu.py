"""A fifth FMU by data (docs/fmus/README.md §3): the C fixture model Counter as a real FMU.

The test writes Counter's interface (below) and uses its model file
(tests/fixtures/c_model/counter_model.c, which implements the model hooks of
fmus/c/s6d_model.h itself) — nothing else: no edit of fmus/, no list of FMUs or kinds.
It is built in every kind that applies (the compiled ones; it has no Python adapter),
validated, and run through fmpy in each: y += gain·u·h per step, count = steps + offset,
at the default experiment's step (the parameter file's sample time).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from stage6dof.fmus.build import build_compiled
from stage6dof.fmus.interfaces import Interface, Variable
from stage6dof.fmus.kinds import KINDS
from stage6dof.plant_model.parameters import DEFAULT_PARAMETER_FILE, load_parameters

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_TIME_S = load_parameters().value("sample_time")

COUNTER = Interface(
    name="Counter",
    description="A counter: y integrates gain·u, count counts the steps (a test fixture)",
    members=(
        Variable("u", "Real", "input", 0.0, "the integrated input"),
        Variable("y", "Real", "output", 0.0, "the integral of gain·u"),
        Variable("gain", "Real", "parameter", 1.0, "the gain (> 0)"),
        Variable("count", "Integer", "output", 0, "steps done plus offset"),
        Variable("flag", "Boolean", "parameter", False, "a Boolean parameter"),
        Variable("label", "String", "parameter", "counter", "a String parameter"),
        Variable("offset", "Integer", "parameter", 0, "added to count"),
    ),
    variable_step=True,
    model_file="counter_model.c",
    model_dir=ROOT / "tests" / "fixtures" / "c_model",
    c_model="hooks",
    kinds=("native", "fmi3"),
)
APPLIES = [k for k in KINDS if k in COUNTER.kinds]


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("counter")
    return {k: build_compiled(k, out / k, DEFAULT_PARAMETER_FILE, fmus=[COUNTER])[0] for k in APPLIES}


def test_the_counter_has_every_compiled_kind_and_no_python_one():
    assert APPLIES == [k for k, p in KINDS.items() if p.compiled] and APPLIES


@pytest.mark.parametrize("kind", APPLIES)
def test_each_kind_validates_and_describes_the_interface(built, kind):
    fmu = built[kind]
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert md.fmiVersion == KINDS[kind].fmi_version
    names = [v.name for v in md.modelVariables if v.causality != "independent"]
    assert names == [v.name for v in COUNTER.variables]
    for v in md.modelVariables:
        if v.causality != "independent":
            want = COUNTER.variable(v.name)
            assert (v.causality, v.variability, v.description) == (want.causality, want.variability, want.description)
    ex = md.defaultExperiment
    assert float(ex.stepSize) == SAMPLE_TIME_S and float(ex.startTime) == 0.0 and float(ex.stopTime) > 0.0
    assert md.coSimulation.canHandleVariableCommunicationStepSize is True


@pytest.mark.parametrize("kind", APPLIES)
def test_each_kind_counts_and_integrates_at_the_default_step(built, kind):
    u, gain, offset, stop = 2.0, 0.5, 7, 0.01
    res = simulate_fmu(
        str(built[kind]),
        stop_time=stop,
        start_values={"u": u, "gain": gain, "offset": offset},
        output=["y", "count"],
    )
    steps = np.arange(len(res))
    assert np.allclose(np.diff(res["time"]), SAMPLE_TIME_S, rtol=1e-9)
    assert list(res["count"]) == list(steps + offset)
    assert np.allclose(res["y"], gain * u * SAMPLE_TIME_S * steps, rtol=1e-12, atol=0.0)
