"""DCP 1.0 PDUs over UDP_IPv4 (docs/hil-realtime.md §6): type ids, states, error codes, layouts.

Little-endian, no length indicator on UDP. A request carries ``type_id u8 | pdu_seq_id u16 |
receiver u8`` (state-change requests also ``state_id u8``); a slave answers ``RSP_ack``,
``RSP_nack`` (with the expected sequence id and an error code), ``RSP_state_ack`` or
``RSP_error_ack``, and reports every state it enters with ``NTF_state_changed``. Data:
``DAT_input_output`` = ``0xF0 | pdu_seq_id u16 | data_id u16 | float64 per position``.
The slave side is ``harness/hil/c/s6d_dcp.c``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

__all__ = ["T", "STATES", "ERRORS", "Response", "parse_response", "stc", "register", "run", "basic", "cfg"]


class T:
    """PDU type ids."""

    STC_REGISTER, STC_DEREGISTER, STC_PREPARE, STC_CONFIGURE, STC_INITIALIZE = 0x01, 0x02, 0x03, 0x04, 0x05
    STC_RUN, STC_DO_STEP, STC_SEND_OUTPUTS, STC_STOP, STC_RESET = 0x06, 0x07, 0x08, 0x09, 0x0A
    CFG_TIME_RES, CFG_STEPS, CFG_INPUT, CFG_OUTPUT, CFG_CLEAR = 0x20, 0x21, 0x22, 0x23, 0x24
    CFG_TARGET_NETWORK_INFORMATION, CFG_SOURCE_NETWORK_INFORMATION = 0x25, 0x26
    INF_STATE, INF_ERROR = 0x80, 0x81
    RSP_ACK, RSP_NACK, RSP_STATE_ACK, RSP_ERROR_ACK = 0xB0, 0xB1, 0xB2, 0xB3
    NTF_STATE_CHANGED = 0xE0
    DAT_INPUT_OUTPUT = 0xF0


STATES = (
    "ALIVE", "CONFIGURATION", "PREPARING", "PREPARED", "CONFIGURING", "CONFIGURED", "INITIALIZING", "INITIALIZED",
    "SENDING_I", "SYNCHRONIZING", "SYNCHRONIZED", "RUNNING", "COMPUTING", "COMPUTED", "SENDING_D", "STOPPING",
    "STOPPED", "ERROR_HANDLING", "ERROR_RESOLVED",
)  # fmt: skip
S = {name: i for i, name in enumerate(STATES)}

ERRORS = {
    0x1001: "PROTOCOL_ERROR_GENERIC",
    0x1003: "PROTOCOL_ERROR_PDU_NOT_ALLOWED_IN_THIS_STATE",
    0x2001: "INVALID_LENGTH",
    0x2005: "INVALID_MAJOR_VERSION",
    0x2006: "INVALID_MINOR_VERSION",
    0x2007: "INVALID_NETWORK_INFORMATION",
    0x2008: "INVALID_OP_MODE",
    0x200B: "INVALID_SOURCE_DATA_TYPE",
    0x200C: "INVALID_START_TIME",
    0x200D: "INVALID_STATE_ID",
    0x200E: "INVALID_STEPS",
    0x200F: "INVALID_TIME_RESOLUTION",
    0x2010: "INVALID_TRANSPORT_PROTOCOL",
    0x2011: "INVALID_UUID",
    0x2012: "INVALID_VALUE_REFERENCE",
    0x2013: "INVALID_SEQUENCE_ID",
    0x3001: "INCOMPLETE_CONFIG_GAP_INPUT_POS",
    0x3002: "INCOMPLETE_CONFIG_GAP_OUTPUT_POS",
    0x3004: "INCOMPLETE_CONFIG_NW_INFO_INPUT",
    0x3005: "INCOMPLETE_CONFIG_NW_INFO_OUTPUT",
    0x3008: "INCOMPLETE_CONFIG_STEPS",
    0x4005: "NOT_SUPPORTED_PDU",
}
CODE = {name: code for code, name in ERRORS.items()}
OP_MODES = {"HRT": 0, "SRT": 1, "NRT": 2}
FLOAT64 = 9
UDP_IPV4 = 0


@dataclass(frozen=True)
class Response:
    """A slave's answer: its type id, the slave id, the request's sequence id and the payload fields."""

    type_id: int
    sender: int
    resp_seq: int | None = None
    exp_seq: int | None = None
    error: int | None = None
    state: int | None = None

    @property
    def error_name(self) -> str | None:
        return None if self.error is None else ERRORS.get(self.error, f"0x{self.error:04X}")


def parse_response(data: bytes) -> Response | None:
    """A response or notification PDU, or None for anything else (of the wrong length)."""
    if len(data) < 3:
        return None
    t = data[0]
    if t == T.RSP_ACK and len(data) == 4:
        return Response(t, data[1], struct.unpack_from("<H", data, 2)[0])
    if t == T.RSP_NACK and len(data) == 8:
        seq, exp, err = struct.unpack_from("<HHH", data, 2)
        return Response(t, data[1], seq, exp, err)
    if t == T.RSP_STATE_ACK and len(data) == 5:
        return Response(t, data[1], struct.unpack_from("<H", data, 2)[0], state=data[4])
    if t == T.RSP_ERROR_ACK and len(data) == 6:
        seq, err = struct.unpack_from("<HH", data, 2)
        return Response(t, data[1], seq, error=err)
    if t == T.NTF_STATE_CHANGED and len(data) == 3:
        return Response(t, data[1], state=data[2])
    return None


def basic(type_id: int, seq: int, receiver: int) -> bytes:
    return struct.pack("<BHB", type_id, seq & 0xFFFF, receiver)


def stc(type_id: int, seq: int, receiver: int, state: str | int) -> bytes:
    state_id = S[state] if isinstance(state, str) else state
    return basic(type_id, seq, receiver) + bytes([state_id])


def register(seq: int, receiver: int, uuid: bytes, op_mode: str = "SRT", major: int = 1, minor: int = 0) -> bytes:
    return stc(T.STC_REGISTER, seq, receiver, "ALIVE") + uuid + bytes([OP_MODES[op_mode], major, minor])


def run(seq: int, receiver: int, state: str, start_time_s: int) -> bytes:
    return stc(T.STC_RUN, seq, receiver, state) + struct.pack("<q", start_time_s)


def cfg(type_id: int, seq: int, receiver: int, *fields: tuple[str, int]) -> bytes:
    """A configuration PDU: the basic header, then each (struct code, value) field."""
    return basic(type_id, seq, receiver) + b"".join(struct.pack("<" + code, v) for code, v in fields)


def dat(seq: int, data_id: int, values: list[float]) -> bytes:
    return struct.pack(f"<BHH{len(values)}d", T.DAT_INPUT_OUTPUT, seq & 0xFFFF, data_id, *values)
