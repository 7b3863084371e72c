"""What our FMI 2.0 and FMI 3.0 instance wrappers share: errors that name the FMU, the call,
the time and the log (INTERFACES.md §6), fmpy calls guarded into such errors, and the
teardown (terminate, reset, close) through fmpy's slave object."""

from __future__ import annotations

import shutil
from collections import deque
from typing import Any

from .errors import FmuCallError

__all__ = ["InstanceBase"]


class InstanceBase:
    """Subclasses set ``name``, ``fmu``, ``log``, ``time``, ``_slave``, ``_unzip`` and the class
    attributes ``FMI`` (the calls' prefix, "fmi2"/"fmi3") and ``STATUS_NAMES``."""

    FMI: str
    STATUS_NAMES: tuple[str, ...]
    name: str
    fmu: str
    log: deque[str]
    time: float
    _slave: Any
    _unzip: str | None

    def _status_name(self, st: Any) -> Any:
        """A status code's name (as the standard spells it), anything else as it is."""
        return self.STATUS_NAMES[st] if isinstance(st, int) and 0 <= st < len(self.STATUS_NAMES) else st

    def _fail(self, call: str, status: int | str) -> FmuCallError:
        return FmuCallError(self.name, call, self.time, status, list(self.log), self.fmu)

    def _guarded(self, call: str, fn: Any) -> Any:
        try:
            return fn()
        except FmuCallError:
            raise
        except Exception as exc:  # fmpy raises FMICallException or plain Exception
            raise self._fail(call, self._status_name(getattr(exc, "status", "failed"))) from exc

    def terminate(self) -> None:
        self._guarded(f"{self.FMI}Terminate", self._slave.terminate)

    def reset(self) -> None:
        """Reset: back to the state after instantiation (the instance can run again)."""
        self._guarded(f"{self.FMI}Reset", self._slave.reset)
        self.log.clear()
        self.time = 0.0

    def _forget_log(self) -> None:
        """What a subclass unregisters at close (nothing here)."""

    def close(self) -> None:
        """Free the instance (if any) and remove the extracted folder; safe to call twice."""
        slave, self._slave = self._slave, None
        if slave is not None and getattr(slave, "component", None) is not None:
            try:
                slave.freeInstance()
            except Exception:  # teardown must not mask the run's own error
                pass
        self._forget_log()
        if self._unzip is not None:
            shutil.rmtree(self._unzip, ignore_errors=True)
            self._unzip = None
