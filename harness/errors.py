"""The harness's error types: each names what is wrong, so the CLI can print one line."""

from __future__ import annotations

__all__ = ["HarnessError", "SystemError_", "FmuCallError"]


class HarnessError(Exception):
    """A user-facing error of the harness (bad file, bad option, failed run)."""


class SystemError_(HarnessError, ValueError):  # noqa: N818 - "SystemError" is a builtin
    """A system description that cannot run (unknown FMU or variable, bad connection, …)."""


class FmuCallError(HarnessError):
    """An FMI call returned an error/discard/fatal status (or raised) during a run."""

    def __init__(self, component: str, call: str, time: float, status: int | str, log: list[str]) -> None:
        self.component, self.call, self.time, self.status, self.log = component, call, time, status, log
        last = f": {log[-1]}" if log else ""
        super().__init__(f"FMU '{component}' failed in {call} at t = {time:.6g} s (status {status}){last}")
