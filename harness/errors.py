"""The harness's error types: each names what is wrong, so the CLI can print one line."""

from __future__ import annotations

__all__ = ["HarnessError", "SystemDescriptionError", "SystemError_", "FmuCallError", "explaining_line"]


class HarnessError(Exception):
    """A user-facing error of the harness (bad file, bad option, failed run)."""


class SystemDescriptionError(HarnessError, ValueError):
    """A system description that cannot run (unknown FMU or variable, bad connection, …)."""


SystemError_ = SystemDescriptionError  # the name before; new code says SystemDescriptionError


class FmuCallError(HarnessError):
    """An FMI call returned an error/discard/fatal status (or raised) during a run.

    The message is one line: the component, its FMU file, the call, the time, the status
    and the FMU's own explanation (its last error or fatal log line, else its last line).
    """

    def __init__(
        self, component: str, call: str, time: float, status: int | str, log: list[str], fmu: str | None = None
    ) -> None:
        self.component, self.call, self.time, self.status, self.log = component, call, time, status, log
        self.fmu = fmu
        line = explaining_line(log)
        which = f"FMU '{component}'" + (f" ({fmu})" if fmu else "")
        super().__init__(
            f"{which} failed in {call} at t = {time:.6g} s (status {status})" + (f": {line}" if line else "")
        )


def explaining_line(log: list[str]) -> str | None:
    """The log line that explains a failure, flattened to one line: the last error/fatal one, else the last."""
    if not log:
        return None
    errors = [m for m in log if m.startswith(("[error]", "[fatal]"))]
    return " ".join((errors or log)[-1].split())
