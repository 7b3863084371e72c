"""DCP 1.0 over UDP_IPv4 (docs/hil-realtime.md §6): the native runner as a slave, our master.

A whole session (registration to STOPPED, the loop closed for 3 s of E5) driven by
harness/hil/dcp_master.py; malformed and out-of-state PDUs answered with the standard's
RSP_nack codes, the slave still alive after each; the slave description (.dcpx). Loopback
only, every wait bounded.
"""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from fmpy import read_model_description

from stage6dof.harness.hil import dcp_pdu as pdu
from stage6dof.harness.hil.dcp_cli import dcp_run
from stage6dof.harness.hil.dcp_slave import slave_uuid
from stage6dof.plant_model.conventions import POSE_MEAS, VOLTAGES
from tests.test_hil_loop import REALTIME_MAX_STALL_US, REALTIME_MISS_PCT, _free_ports, _tracking_failures
from tests.test_hil_runner import offline_native  # noqa: F401 (a fixture)

ROOT = Path(__file__).resolve().parent.parent
SESSION = ["CONFIGURATION", "PREPARING", "PREPARED", "CONFIGURING", "CONFIGURED", "INITIALIZING", "INITIALIZED",
           "SENDING_I", "CONFIGURED", "SYNCHRONIZING", "SYNCHRONIZED", "RUNNING", "STOPPING", "STOPPED"]  # fmt: skip


@pytest.fixture(scope="module")
def session(native_fmu_dirs: dict) -> dict:
    return dcp_run(native_fmu_dirs["native"], 3.0)


def test_a_session_goes_from_registration_to_stopped_on_both_slaves(session: dict) -> None:
    cap = {"plant": 10**9, "controller": 30_000}  # the controller steps its 3 s of reference, then holds
    for name in ("plant", "controller"):
        s = session[name]
        assert s["status"] == "completed" and s["state"] == "ALIVE"
        assert s["states_visited"].split(",") == ["ALIVE", *SESSION, "ALIVE"]  # deregistered at the end
        assert session["master_states"][name] == SESSION  # every state notified to the master
        assert s["nacks"] == {} and s["dat_bad"] == 0 and s["sessions"] == 1
        assert s["time_resolution"] == [1, 10000] and s["steps_per_period"] == 1
        # stopped by the master after 3 s of wall time: a loaded machine runs fewer periods (catch-up)
        assert s["steps"] > 100 and s["dat_in"] > 0 and s["fmu_steps"] == min(s["steps"], cap[name])


def _realtime(s: dict) -> bool:
    return (
        s["deadline_miss_pct"] is not None
        and s["deadline_miss_pct"] <= REALTIME_MISS_PCT
        and s["loop_jitter_us"]["max"] <= REALTIME_MAX_STALL_US
    )


def test_the_dcp_loop_tracks_like_the_offline_native_run(session: dict, offline_native: dict) -> None:  # noqa: F811
    ctrl, plant = session["controller"], session["plant"]
    bad = _tracking_failures(ctrl, offline_native, 1.2)
    if bad and not (_realtime(ctrl) and _realtime(plant)):
        pytest.skip(f"machine too loaded for a real-time loop ({ctrl['deadline_miss_pct']:.1f} % misses): {bad}")
    assert not bad, bad


# --- one slave against hostile and out-of-state PDUs ------------------------------------------


class _Slave:
    """A plant slave process and a raw master socket."""

    def __init__(self, fmu: Path) -> None:
        (self.port,) = _free_ports(1)
        env = {**os.environ, "PYTHONPATH": str(ROOT.parent)}
        cmd = [sys.executable, "-m", "stage6dof.harness", "hil", "serve", "--transport", "dcp", "--fmu", str(fmu),
               "--bind", f"127.0.0.1:{self.port}", "--floor-s", "0"]  # fmt: skip
        self.p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + 90
        while time.monotonic() < end and "alive" not in (line := self.p.stderr.readline()):
            assert line or self.p.poll() is None, self.p.stderr.read()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)
        self.uuid = slave_uuid(read_model_description(str(fmu)).guid, "plant").bytes

    def ask(self, data: bytes) -> pdu.Response:
        """Send ``data``; the first response (notifications skipped)."""
        self.sock.sendto(data, ("127.0.0.1", self.port))
        end = time.monotonic() + 5
        while time.monotonic() < end:
            r = pdu.parse_response(self.sock.recv(2048))
            if r is not None and r.type_id != pdu.T.NTF_STATE_CHANGED:
                return r
        raise AssertionError(f"no answer to {data.hex()}")

    def state(self, seq: int) -> str:
        r = self.ask(pdu.basic(pdu.T.INF_STATE, seq, 1))
        assert r.type_id == pdu.T.RSP_STATE_ACK, r
        return pdu.STATES[r.state]

    def close(self) -> tuple[int, str]:
        try:
            out, _ = self.p.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            self.p.kill()
            out, _ = self.p.communicate()
        self.sock.close()
        return self.p.returncode, out


def _nack(r: pdu.Response) -> str:
    assert r.type_id == pdu.T.RSP_NACK, r
    return r.error_name


def test_malformed_and_out_of_state_pdus_get_the_standards_nack_and_the_slave_lives(native_fmu_dirs) -> None:
    s = _Slave(native_fmu_dirs["native"] / "StagePlant.fmu")
    try:
        reg = pdu.register(0, 1, s.uuid)
        assert _nack(s.ask(reg[:-1])) == "INVALID_LENGTH"
        assert _nack(s.ask(pdu.register(0, 1, bytes(16)))) == "INVALID_UUID"
        assert _nack(s.ask(pdu.register(0, 1, s.uuid, op_mode="NRT"))) == "INVALID_OP_MODE"
        assert _nack(s.ask(pdu.register(0, 1, s.uuid, major=2))) == "INVALID_MAJOR_VERSION"
        assert _nack(s.ask(pdu.stc(pdu.T.STC_PREPARE, 0, 1, "ALIVE"))) == "PROTOCOL_ERROR_PDU_NOT_ALLOWED_IN_THIS_STATE"
        assert _nack(s.ask(bytes([0x55, 0, 0, 1, 0]))) == "NOT_SUPPORTED_PDU"
        s.sock.sendto(b"", ("127.0.0.1", s.port))  # nothing to answer: ignored
        assert s.state(0) == "ALIVE"
        assert s.ask(reg).type_id == pdu.T.RSP_ACK and s.state(1) == "CONFIGURATION"
        assert _nack(s.ask(pdu.stc(pdu.T.STC_PREPARE, 5, 1, "CONFIGURATION"))) == "INVALID_SEQUENCE_ID"
        assert _nack(s.ask(pdu.stc(pdu.T.STC_PREPARE, 1, 1, "PREPARED"))) == "INVALID_STATE_ID"
        assert _nack(s.ask(pdu.stc(pdu.T.STC_RUN, 1, 1, "CONFIGURATION"))) == "INVALID_LENGTH"
        run = pdu.run(1, 1, "CONFIGURATION", 0)
        assert _nack(s.ask(run)) == "PROTOCOL_ERROR_PDU_NOT_ALLOWED_IN_THIS_STATE"
        assert _nack(s.ask(pdu.cfg(pdu.T.CFG_STEPS, 1, 1, ("I", 3), ("H", 1)))) == "INVALID_STEPS"
        assert _nack(s.ask(pdu.cfg(pdu.T.CFG_TIME_RES, 1, 1, ("I", 1), ("I", 1000)))) == "INVALID_TIME_RESOLUTION"
        bad_vr = pdu.cfg(pdu.T.CFG_INPUT, 1, 1, ("H", 1), ("H", 0), ("Q", 99), ("B", pdu.FLOAT64))
        assert _nack(s.ask(bad_vr)) == "INVALID_VALUE_REFERENCE"
        bad_type = pdu.cfg(pdu.T.CFG_INPUT, 1, 1, ("H", 1), ("H", 0), ("Q", 0), ("B", 8))
        assert _nack(s.ask(bad_type)) == "INVALID_SOURCE_DATA_TYPE"
        good = pdu.cfg(pdu.T.CFG_INPUT, 1, 1, ("H", 1), ("H", 0), ("Q", 0), ("B", pdu.FLOAT64))
        assert s.ask(good).type_id == pdu.T.RSP_ACK
        gap = pdu.cfg(pdu.T.CFG_INPUT, 2, 1, ("H", 1), ("H", 2), ("Q", 1), ("B", pdu.FLOAT64))
        assert s.ask(gap).type_id == pdu.T.RSP_ACK
        assert _nack(s.ask(pdu.stc(pdu.T.STC_PREPARE, 3, 1, "CONFIGURATION"))) == "INCOMPLETE_CONFIG_GAP_INPUT_POS"
        assert s.ask(pdu.basic(pdu.T.CFG_CLEAR, 3, 1)).type_id == pdu.T.RSP_ACK
        assert s.ask(good[:1] + struct.pack("<H", 4) + good[3:]).type_id == pdu.T.RSP_ACK
        assert _nack(s.ask(pdu.stc(pdu.T.STC_PREPARE, 5, 1, "CONFIGURATION"))) == "INCOMPLETE_CONFIG_NW_INFO_INPUT"
        assert s.state(5) == "CONFIGURATION"  # alive and where it was
        assert s.ask(pdu.stc(pdu.T.STC_DEREGISTER, 5, 1, "CONFIGURATION")).type_id == pdu.T.RSP_ACK
    finally:
        rc, out = s.close()
    assert rc == 0, out


@pytest.mark.parametrize("kind", ["native", "fmi3"])
def test_the_dcpx_describes_the_fmus_inputs_outputs_and_time_resolution(native_fmu_dirs, tmp_path, kind) -> None:
    from stage6dof.harness.cli import main as cli_main

    fmu = native_fmu_dirs[kind] / "DMPC.fmu"
    out = tmp_path / "DMPC.dcpx"
    assert cli_main(["hil", "dcpx", str(fmu), "--out", str(out), "--control", "127.0.0.1:50123"]) == 0
    root = ET.parse(out).getroot()
    assert root.tag == "dcpSlaveDescription" and root.get("dcpMajorVersion") == "1"
    assert root.get("uuid") == str(slave_uuid(read_model_description(str(fmu)).guid, "controller"))
    res = root.find("TimeRes/Resolution")
    assert (res.get("numerator"), res.get("denominator")) == ("1", "10000")
    control = root.find("TransportProtocols/UDP_IPv4/Control")
    assert (control.get("host"), control.get("port")) == ("127.0.0.1", "50123")
    variables = root.findall("Variables/Variable")
    ins = [v.get("name") for v in variables if v.find("Input") is not None]
    outs = [v.get("name") for v in variables if v.find("Output") is not None]
    assert ins == list(POSE_MEAS) and outs == list(VOLTAGES)
    assert [int(v.get("valueReference")) for v in variables] == list(range(12))
    assert [float(v.find("Output/Float64").get("start")) for v in variables[6:]] == [50.0] * 6
