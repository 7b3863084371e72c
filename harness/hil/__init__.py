"""Hardware in the loop: one FMU paced in real time against a remote peer over UDP.

The bridge (:mod:`harness.hil.bridge`) runs the DMPC (or PID) or the StagePlant FMU at
its communication step, exchanging the datagram of docs/interfaces.md §7
(:mod:`harness.hil.datagram`) with a peer: another bridge, or a real-time target whose
UDP blocks send and receive one vector of little-endian doubles. Modules:

- :mod:`~harness.hil.datagram` — the §7 wire format, validation, malformed-datagram reasons;
- :mod:`~harness.hil.signals` — signal lists (TOML ``receive``/``send``), side detection;
- :mod:`~harness.hil.pacing` — the absolute spin schedule and the phase alignment to a peer;
- :mod:`~harness.hil.sequence` — the sequence window, re-synchronisation, lost/duplicate counts;
- :mod:`~harness.hil.link` — the UDP socket, the peer-address filter, the receive bookkeeping (late, …);
- :mod:`~harness.hil.session` — one run: connect, periods, the safe-state path on an error;
- :mod:`~harness.hil.limits` — the safe state's bias and Δu bounds, from the FMU;
- :mod:`~harness.hil.records` — per-period records (timing, values held, the trace);
- :mod:`~harness.hil.inject` — seeded fault injection on the sending side;
- :mod:`~harness.hil.watchdog` — the safe state (hold, ramp to bias, stop);
- :mod:`~harness.hil.stats` — percentiles, tracking error, the trace CSV, statistics JSON;
- :mod:`~harness.hil.cli` — ``stage6dof hil serve``.
"""
