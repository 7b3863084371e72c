"""Run an FMU from a saved FMU state and record its outputs (in-process, or ``python -m`` in a fresh one).

``python -m tests.fmu_state_runner FOLDER MODEL GUID STATE INPUTS K0 OUT`` loads the
unpacked FMU in FOLDER, brings an instance to step mode, sets the serialised state in
the file STATE, steps the input rows of INPUTS (``.npy``, one row per step: the values
of the FMU's Real inputs) from step K0 on and saves the outputs to OUT (``.npy``).
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from tests.fmi2_driver import OK, Binary, Instance


def signals(folder: Path) -> tuple[list[int], list[int], list[int], float]:
    """Real input, Real output and Integer/Boolean output value references; the step."""
    md = read_model_description(str(folder / "modelDescription.xml"))
    ins = [v.valueReference for v in md.modelVariables if v.type == "Real" and v.causality == "input"]
    outs = [v.valueReference for v in md.modelVariables if v.type == "Real" and v.causality == "output"]
    ints = [v.valueReference for v in md.modelVariables if v.type in ("Integer", "Boolean") and v.causality == "output"]
    ts = next((float(v.start) for v in md.modelVariables if v.name == "sample_time"), 1e-4)
    return ins, outs, ints, ts


def step_rows(inst: Instance, folder: Path, inputs: np.ndarray, k0: int) -> np.ndarray:
    """Steps ``inputs[k0:]`` from the instance's current state; one output row per step."""
    ins, outs, ints, h = signals(folder)
    md = read_model_description(str(folder / "modelDescription.xml"))
    kinds = {v.valueReference: v.type for v in md.modelVariables}
    rows = []
    for k in range(k0, len(inputs)):
        if ins:
            arr = (ctypes.c_double * len(ins))(*inputs[k])
            assert inst.f("SetReal", (ctypes.c_uint * len(ins))(*ins), len(ins), arr) == OK, inst.messages()
        assert inst.f("DoStep", k * h, h, 1) == OK, inst.messages()
        out = (ctypes.c_double * len(outs))()
        assert inst.f("GetReal", (ctypes.c_uint * len(outs))(*outs), len(outs), out) == OK, inst.messages()
        row = list(out)
        for vr in ints:
            v = (ctypes.c_int * 1)()
            call = "GetInteger" if kinds[vr] == "Integer" else "GetBoolean"
            assert inst.f(call, (ctypes.c_uint * 1)(vr), 1, v) == OK
            row.append(float(v[0]))
        rows.append(row)
    inst.time = len(inputs) * h
    return np.array(rows)


def run_from_state(folder: Path, model: str, guid: str, state: bytes, inputs: np.ndarray, k0: int) -> np.ndarray:
    inst = Instance(Binary(folder / "binaries" / "linux64" / f"{model}.so"), guid, folder)
    try:
        inst.to_step_mode()
        assert inst.set_state_bytes(state) == OK, inst.messages()
        return step_rows(inst, folder, inputs, k0)
    finally:
        inst.free()


def main(argv: list[str]) -> int:
    folder, model, guid, state, inputs, k0, out = argv
    rows = run_from_state(Path(folder), model, guid, Path(state).read_bytes(), np.load(inputs), int(k0))
    np.save(out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
