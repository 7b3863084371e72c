"""What the paper reports (docs/model.md §6 table), for the report's side-by-side columns.

These are the paper's published results, not model constants: the simulation never
reads them. Errors in % of the reference's peak-to-peak range; settling in s; strokes SI.
"""

from __future__ import annotations

__all__ = ["PAPER"]

PAPER: dict[str, dict] = {
    "e1": {"settling_time_s": {"x": 0.034, "y": 0.041, "z": 0.062}, "controller": "DMPC"},
    "e2": {"strokes": {"x": 8.2e-6, "y": 10.5e-6, "z": 13.2e-6, "alpha": 225e-6, "theta_x": 107e-6, "theta_y": 100e-6}},
    "e3": {"note": "each step distinguishable"},
    "e4": {"dmpc": {"y": 1.20}, "pid": {"y": 2.16}},
    "e5": {"dmpc": {"x": 1.86, "y": 1.62}, "pid": {"x": 3.96, "y": 2.44}},
    "e6": {"dmpc": {"x": 1.2, "y": 1.2, "z": 1.2, "alpha": 2.06, "theta_x": 3.2, "theta_y": 3.9}},
    "e7": {"dmpc": {"y": 1.56, "z": 1.26}},
    "e8": {"dmpc": {"x": 1.92, "y": 1.72}},
    "e9": {"dmpc": {"x": 1.87, "z": 1.65}},
    "e10": {"dmpc": {"x": 2.26, "y": 1.95, "z": 1.55}},
    # Table I (FEA, without PEAs), by the motion of each mode; modes 5, 8, 9 (the ring) are not rigid-body
    "modes_hz": {"theta_x": 323.31, "theta_y": 323.33, "alpha": 526.4, "z": 677.75, "x": 1120.1, "y": 1120.3},
}
