"""What our FMI 2.0 and FMI 3.0 instance wrappers share: errors that name the FMU, the call,
the time and the log (docs/interfaces.md §6), fmpy calls guarded into such errors, the
teardown (terminate, reset, close) through fmpy's slave object, and the protocol every
caller uses whatever the FMI version (the master, its two stepping loops, the HIL bridge):

- ``FMI_VERSION`` ("2.0", "3.0"), which :func:`harness.instances.open_instance` reads, the
  one place that picks the class from a model description;
- ``scalars(model)``: the variables by name as they are wired (FMI 3.0 arrays as scalars);
- the hot path ``arrays``, ``set_real``, ``get_real``, ``get_int``, ``do_step``, ``failure``;
- the C loop's view ``c_step`` and ``c_vector`` (:class:`CVector`);
- the FMU state ``get_state``, ``set_state``, ``free_state``.
"""

from __future__ import annotations

import shutil
from collections import deque
from pathlib import Path
from typing import Any, NamedTuple

from .errors import FmuCallError

__all__ = ["InstanceBase", "CVector"]


class CVector(NamedTuple):
    """One hot call of the C loop (``s6d_cosim_vec`` in ``c/s6d_cosim.c``): the function, the
    value references, the buffer the call reads or writes (``full``, ``n_values``), the caller's
    ``n`` values (``buf``) and where each sits in ``full`` (``pos``: None when ``buf`` is ``full``),
    the element type of ``full`` (0 double, 1 int, 2 bool). Addresses as ints (None: empty)."""

    call: int
    vr: int | None
    n_vr: int
    full: int | None
    n_values: int
    buf: int | None
    pos: Any
    n: int
    elem: int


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

    def _open(self, name: str, fmu_path: str | Path, model: Any, log_limit: int) -> None:
        """What every instance holds before its binary is loaded; the FMU extracted."""
        from fmpy import extract

        self.name = name
        self.fmu = Path(fmu_path).name
        self.model = model
        self.variables = self.scalars(model)  # by name, as wired
        self.log = deque(maxlen=log_limit)
        self.time = 0.0
        self._slave = None
        self._unzip = extract(str(fmu_path))

    @staticmethod
    def scalars(model: Any) -> dict[str, Any]:
        """The FMU's variables by name as the master wires them (each subclass: its version's)."""
        raise NotImplementedError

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

    # --- the FMU state (fmpy spells the calls differently per version) --------------------
    def get_state(self) -> Any:
        return self._guarded(f"{self.FMI}GetFMUstate", self._state_calls()[0])

    def set_state(self, state: Any) -> None:
        self._guarded(f"{self.FMI}SetFMUstate", lambda: self._state_calls()[1](state))

    def free_state(self, state: Any) -> None:
        self._guarded(f"{self.FMI}FreeFMUstate", lambda: self._state_calls()[2](state))

    def _state_calls(self) -> tuple[Any, Any, Any]:
        """fmpy's get, set and free of the FMU state (each subclass names its version's)."""
        raise NotImplementedError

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
