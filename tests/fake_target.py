"""A stand-in real-time target for ``stage6dof hil play`` tests: its own process (no shared GIL).

It answers every §7 datagram with the pose made from the voltages in it (axis j = GAIN ·
(V_j − 50 V)), stops answering after ``--silent-after`` answers, and ends at the first
``stopped`` datagram (or after ``--timeout`` s), printing one JSON line: its port first, then
the statuses it received.

    python -m tests.fake_target [--silent-after N] [--timeout S]
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time

from stage6dof.harness.hil.datagram import STOPPED, decode, encode

GAIN = 1e-7


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--silent-after", type=int, default=None)
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args(argv)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.settimeout(0.5)
    print(json.dumps({"port": sock.getsockname()[1]}), flush=True)
    seq, answers, statuses, t0 = 0, 0, [], time.perf_counter()
    while time.perf_counter() - t0 < args.timeout:
        try:
            data, addr = sock.recvfrom(4096)
        except TimeoutError:
            continue
        d = decode(data)
        statuses.append(d["status"])
        if d["status"] == STOPPED:
            break
        if args.silent_after is not None and answers >= args.silent_after:
            continue
        pose = [GAIN * (v - 50.0) for v in d["values"]]
        sock.sendto(encode(pose, seq=seq, echo=int(d["seq"]), time_s=time.perf_counter() - t0), addr)
        seq, answers = seq + 1, answers + 1
    print(json.dumps({"statuses": statuses}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
