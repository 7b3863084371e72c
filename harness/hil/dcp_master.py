"""A small DCP 1.0 master (UDP_IPv4) that drives a plant slave and a controller slave through
one whole session (docs/hil-realtime.md §6): ``stage6dof hil dcp-run`` and the tests.

Registration (SRT), configuration (time resolution and steps from the slave description's
step, inputs and outputs wired plant ↔ controller over one data id each way, network
information for both), ``STC_prepare`` → PREPARED, ``STC_configure`` → CONFIGURED,
``STC_initialize`` → INITIALIZED, ``STC_send_outputs`` → CONFIGURED, ``STC_run`` →
SYNCHRONIZING → SYNCHRONIZED, ``STC_run`` at a common start second → RUNNING, the run, then
``STC_stop`` → STOPPED and ``STC_deregister``. Every request waits for its ``RSP_ack`` (a
``RSP_nack`` is an error naming the standard's code) and every state for its
``NTF_state_changed``; each wait is bounded.
"""

from __future__ import annotations

import socket
import struct
import time
from dataclasses import dataclass, field

from ..errors import HarnessError
from .dcp_pdu import FLOAT64, STATES, UDP_IPV4, Response, T, basic, cfg, parse_response, register, run, stc

__all__ = ["SlaveInfo", "DcpMaster", "DcpError"]

LOOPBACK = 0x7F000001


class DcpError(HarnessError):
    """A slave refused a request (RSP_nack) or did not answer in time."""


@dataclass
class SlaveInfo:
    """What the master knows of a slave: its control address, uuid, id, inputs and outputs (names)."""

    name: str
    control: tuple[str, int]
    uuid: bytes
    slave_id: int
    inputs: list[str]
    outputs: list[str]
    data_port: int = 0
    seq: int = -1
    states: list[str] = field(default_factory=list)


class DcpMaster:
    """One master socket; :meth:`session` runs the whole session of two slaves."""

    def __init__(self, timeout_s: float = 10.0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.timeout_s = timeout_s
        self._by_addr: dict[tuple[str, int], SlaveInfo] = {}

    def close(self) -> None:
        self.sock.close()

    # --- one request --------------------------------------------------------------------------
    def next_seq(self, s: SlaveInfo) -> int:
        s.seq = (s.seq + 1) & 0xFFFF
        return s.seq

    def send(self, s: SlaveInfo, pdu: bytes) -> None:
        self._by_addr[s.control] = s
        self.sock.sendto(pdu, s.control)

    def receive(self, until: float) -> tuple[Response | None, SlaveInfo | None]:
        self.sock.settimeout(max(1e-3, until - time.monotonic()))
        try:
            data, addr = self.sock.recvfrom(2048)
        except TimeoutError:
            return None, None
        s = self._by_addr.get(addr[:2])
        r = parse_response(data)
        if r is not None and s is not None and r.type_id == T.NTF_STATE_CHANGED:
            s.states.append(STATES[r.state] if r.state < len(STATES) else str(r.state))
        return r, s

    def request(self, s: SlaveInfo, pdu: bytes) -> Response:
        """Send ``pdu`` (its sequence id already s.seq) and wait for the answer to it."""
        self.send(s, pdu)
        seq = struct.unpack_from("<H", pdu, 1)[0]
        end = time.monotonic() + self.timeout_s
        while time.monotonic() < end:
            r, who = self.receive(end)
            if r is not None and who is s and r.type_id != T.NTF_STATE_CHANGED and r.resp_seq == seq:
                return r
        raise DcpError(f"DCP slave {s.name} at {s.control[0]}:{s.control[1]} did not answer PDU 0x{pdu[0]:02X}")

    def must(self, s: SlaveInfo, pdu: bytes) -> None:
        r = self.request(s, pdu)
        if r.type_id != T.RSP_ACK:
            raise DcpError(f"DCP slave {s.name} refused PDU 0x{pdu[0]:02X}: {r.error_name}")

    def wait_state(self, slaves: list[SlaveInfo], state: str, timeout_s: float | None = None) -> None:
        end = time.monotonic() + (timeout_s or self.timeout_s)
        while time.monotonic() < end and not all(s.states and s.states[-1] == state for s in slaves):
            self.receive(end)
        late = [s.name for s in slaves if not (s.states and s.states[-1] == state)]
        if late:
            raise DcpError(f"DCP slaves {', '.join(late)} did not reach {state}")

    def state_change(self, slaves: list[SlaveInfo], type_id: int, state: str, then: str, timeout_s=None) -> None:
        for s in slaves:
            self.must(s, stc(type_id, self.next_seq(s), s.slave_id, state))
        self.wait_state(slaves, then, timeout_s)

    # --- the session --------------------------------------------------------------------------
    def configure(self, s: SlaveInfo, peer: SlaveInfo, in_id: int, out_id: int, res: tuple[int, int]) -> None:
        """Time resolution and steps, inputs from ``peer``'s outputs (by name), outputs to ``peer``."""
        q = self.next_seq
        self.must(s, cfg(T.CFG_TIME_RES, q(s), s.slave_id, ("I", res[0]), ("I", res[1])))
        self.must(s, cfg(T.CFG_STEPS, q(s), s.slave_id, ("I", 1), ("H", out_id)))
        for pos in range(len(s.inputs)):
            vr = pos
            self.must(s, cfg(T.CFG_INPUT, q(s), s.slave_id, ("H", in_id), ("H", pos), ("Q", vr), ("B", FLOAT64)))
        for pos in range(len(s.outputs)):
            vr = len(s.inputs) + pos
            self.must(s, cfg(T.CFG_OUTPUT, q(s), s.slave_id, ("H", out_id), ("H", pos), ("Q", vr)))
        net = (("B", UDP_IPV4),)
        self.must(s, cfg(T.CFG_SOURCE_NETWORK_INFORMATION, q(s), s.slave_id, ("H", in_id), *net,
                         ("H", s.data_port), ("I", LOOPBACK)))  # fmt: skip
        self.must(s, cfg(T.CFG_TARGET_NETWORK_INFORMATION, q(s), s.slave_id, ("H", out_id), *net,
                         ("H", peer.data_port), ("I", LOOPBACK)))  # fmt: skip

    def session(self, plant: SlaveInfo, ctrl: SlaveInfo, duration_s: float, res: tuple[int, int]) -> dict:
        """Registration to STOPPED and deregistered; returns the states each slave reported."""
        both = [plant, ctrl]
        for s in both:
            self.must(s, register(self.next_seq(s), s.slave_id, s.uuid))
        self.wait_state(both, "CONFIGURATION")
        if ctrl.inputs != plant.outputs or plant.inputs != ctrl.outputs:
            raise DcpError(f"the slaves' signals do not pair: {plant.outputs} → {ctrl.inputs}")
        self.configure(plant, ctrl, 1, 2, res)
        self.configure(ctrl, plant, 2, 1, res)
        self.state_change(both, T.STC_PREPARE, "CONFIGURATION", "PREPARED")
        self.state_change(both, T.STC_CONFIGURE, "PREPARED", "CONFIGURED", 60)
        self.state_change(both, T.STC_INITIALIZE, "CONFIGURED", "INITIALIZED")
        self.state_change(both, T.STC_SEND_OUTPUTS, "INITIALIZED", "CONFIGURED")
        for s in both:
            self.must(s, run(self.next_seq(s), s.slave_id, "CONFIGURED", 0))
        self.wait_state(both, "SYNCHRONIZED")
        start = int(time.time()) + 2  # a common second, both slaves' epoch
        for s in both:
            self.must(s, run(self.next_seq(s), s.slave_id, "SYNCHRONIZED", start))
        self.wait_state(both, "RUNNING")
        time.sleep(max(0.0, start + duration_s + 0.05 - time.time()))
        self.state_change([ctrl, plant], T.STC_STOP, "RUNNING", "STOPPED")
        for s in both:
            self.must(s, stc(T.STC_DEREGISTER, self.next_seq(s), s.slave_id, "STOPPED"))
        return {s.name: list(s.states) for s in both}

    def inf_state(self, s: SlaveInfo) -> Response:
        """INF_state (it does not take a sequence id of the state-change series): RSP_state_ack."""
        return self.request(s, basic(T.INF_STATE, (s.seq + 1) & 0xFFFF, s.slave_id))
