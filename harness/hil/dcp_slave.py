"""``stage6dof hil serve --transport dcp``: the native runner as a DCP 1.0 slave (docs/hil-realtime.md §6).

:class:`DcpSlave` prepares the runner like :class:`~harness.hil.runner.NativeBridge` (the
same side, signal lists, step, parameters, reference) and starts it with ``transport 1``:
it listens for a DCP master on ``--bind`` (the ``Control`` address of the slave
description), instantiates the FMU at ``STC_configure``, and ends when the master
deregisters it. The FMU's receive signals are the DCP inputs (value references 0 … n−1),
its send signals the outputs (n …); the time resolution is the FMU's step, one step per
period (:func:`slave_uuid`, :func:`write_dcpx`: the slave description).
"""

from __future__ import annotations

import uuid
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import HarnessError
from .runner import NativeBridge, _floor, _records
from .signals import CONTROLLER

__all__ = ["DcpSlave", "slave_uuid", "write_dcpx", "time_resolution"]


def slave_uuid(guid: str, side: str) -> uuid.UUID:
    """The slave's uuid: fixed by the FMU's GUID and its side, so the .dcpx and the slave agree."""
    return uuid.uuid5(uuid.NAMESPACE_URL, f"stage6dof:dcp:{side}:{guid}")


def time_resolution(step_s: float) -> tuple[int, int]:
    """(numerator, denominator) of the resolution: one FMU step, e.g. 1/10000 s."""
    den = round(1.0 / step_s)
    if den < 1 or abs(1.0 / den - step_s) > 1e-12 * step_s:
        raise HarnessError(f"step {step_s!r} s is not 1/N s: no DCP time resolution 1/N for it")
    return 1, den


class DcpSlave(NativeBridge):
    """One DCP slave process; :meth:`run` returns its results when the master has deregistered it."""

    def _entries(self, st, work: Path) -> dict[str, Any]:
        out = super()._entries(st, work)
        out |= {
            "transport": 1,
            "dcp_uuid": slave_uuid(self._md.guid or "", st.side).hex,
            "exit_on_deregister": 1,
            "peer_host": st.bind[0],
            "peer_port": st.bind[1],
        }
        return out

    def _bridge_section(self, st) -> dict[str, Any]:
        out = super()._bridge_section(st)
        out["bridge"]["transport"] = "DCP 1.0 UDP_IPv4"
        return out

    def _compose(self, st, r: dict[str, Any], rows: np.ndarray, floor: np.ndarray) -> None:
        """The slave's results (states visited, PDU and data counts, timing, tracking)."""
        self._dcp_stats(st, r, rows)
        self.stats["vm_floor"] = _floor(floor, r, st.h)

    def _dcp_stats(self, st, r: dict[str, Any], rows: np.ndarray) -> None:
        from .pacing import percentiles

        timed = rows[rows[:, 4] >= 0] if rows.size else rows
        self.stats.update({k: r[k] for k in r if k not in ("rows", "row_width", "first_start_ns", "last_end_ns")})
        j = int(r["steps"])
        self.stats["deadline_miss_pct"] = 100.0 * r["deadline_misses"] / j if j else None
        self.stats["step_time_us"] = percentiles(timed[:, 5])
        self.stats["loop_jitter_us"] = percentiles(timed[:, 4])
        rec = _records(st, rows, self.cfg.record is not None)
        if st.side == CONTROLLER and st.reference is not None and j:
            self.stats["tracking"] = rec.tracking(st.reference, j, st.h)
        if self.cfg.record is not None:
            rec.write_trace(self.cfg.record, st.h)


def write_dcpx(fmu: Path, out: Path, control: tuple[str, int], signals: Path | None = None) -> Path:
    """The DCP slave description of ``fmu`` served at ``control`` (host, port)."""
    from .bridge import BridgeConfig, _read_model
    from .runner_plan import FmuView
    from .signals import detect_side

    if not Path(fmu).is_file():
        raise HarnessError(f"{fmu}: no such file (build the FMUs with `stage6dof build`)")
    side = detect_side(FmuView.of(_read_model(Path(fmu))).model, fmu)
    cfg = BridgeConfig(fmu=Path(fmu), signals=signals, scenario="e5" if side == CONTROLLER else None)
    probe = DcpSlave(cfg)
    st = probe._prepare()
    num, den = time_resolution(st.h)
    root = ET.Element(
        "dcpSlaveDescription",
        {"dcpMajorVersion": "1", "dcpMinorVersion": "0", "dcpSlaveName": probe._md.modelName,
         "uuid": str(slave_uuid(probe._md.guid or "", st.side)), "variableNamingConvention": "flat"},
    )  # fmt: skip
    ET.SubElement(ET.SubElement(root, "OpMode"), "SoftRealTime")
    ET.SubElement(ET.SubElement(root, "TimeRes"), "Resolution",
                  {"numerator": str(num), "denominator": str(den), "fixed": "true", "recommended": "true"})  # fmt: skip
    udp = ET.SubElement(ET.SubElement(root, "TransportProtocols"), "UDP_IPv4")
    ET.SubElement(udp, "Control", {"host": control[0], "port": str(control[1])})
    dat = ET.SubElement(udp, "DAT_input_output", {"host": control[0]})
    ET.SubElement(dat, "AvailablePortRange", {"from": "1024", "to": "65535"})
    flags = ("canAcceptConfigPdus", "canHandleReset", "canHandleVariableSteps", "canMonitorHeartbeat",
             "canProvideLogOnRequest", "canProvideLogOnNotification")  # fmt: skip
    ET.SubElement(root, "CapabilityFlags", {f: "true" if i < 2 else "false" for i, f in enumerate(flags)})
    variables = ET.SubElement(root, "Variables")
    names = list(st.signals.receive) + list(st.signals.send)
    for vr, name in enumerate(names):
        var = probe.view.var(name)
        v = ET.SubElement(variables, "Variable", {"name": name, "valueReference": str(vr)})
        if var.description:
            v.set("description", var.description)
        kind = ET.SubElement(v, "Input" if vr < len(st.signals.receive) else "Output")
        start = var.start if var.start not in (None, "") else "0.0"
        ET.SubElement(kind, "Float64", {"start": repr(float(start))})
    ET.indent(root)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(out, encoding="UTF-8", xml_declaration=True)
    return out
