"""What our C layer expects of a Python slave (the Python side of ``fmus/c/s6d_pymodel.c``).

The FMI 2.0 glue (``fmus/c/s6d_fmi2.c``) owns the state machine, the argument checks, the
GUID check, the current time and the FMU-state container; behind its model hooks
(``fmus/c/s6d_model.h``), ``s6d_pymodel.c`` calls a slave object of this shape.
:class:`~.base.AdapterSlave` implements it; a test checks that every adapter does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

from .state_records import Record

__all__ = ["SlaveContract"]


@runtime_checkable
class SlaveContract(Protocol):
    """The calls and attributes the C layer uses.

    ``_values`` is the value table (indexed by value reference); ``_real_vars[vr]`` says
    that ``vr`` is a Real variable and ``_real_inputs[vr]`` that it is a Real input: the C
    layer reads and writes those entries directly (finite values only) and calls
    ``get_real``/``set_real`` for anything else, which check and name the variable.
    ``_table_kinds[vr]`` is 2 for an Integer and 3 for a Boolean variable (0 otherwise): Integer
    and Boolean gets of those entries read ``_values`` directly too.
    """

    _values: list[Any]
    _real_vars: list[bool]
    _real_inputs: list[bool]
    _table_kinds: list[int]

    def setup_experiment(self, start_time: float, stop_time: float | None, tolerance: float | None) -> None: ...
    def enter_initialization_mode(self) -> None: ...
    def exit_initialization_mode(self) -> None: ...
    def terminate(self) -> None: ...
    def reset(self) -> None: ...
    def do_step(self, current_time: float, step_size: float) -> bool: ...

    def get_real(self, vrs: Sequence[int]) -> Sequence[float]: ...
    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None: ...
    def get_integer(self, vrs: Sequence[int]) -> Sequence[int]: ...
    def set_integer(self, vrs: Sequence[int], values: Sequence[int]) -> None: ...
    def get_boolean(self, vrs: Sequence[int]) -> Sequence[bool]: ...
    def set_boolean(self, vrs: Sequence[int], values: Sequence[bool]) -> None: ...
    def get_string(self, vrs: Sequence[int]) -> Sequence[str]: ...
    def set_string(self, vrs: Sequence[int], values: Sequence[str]) -> None: ...

    def state_records(self) -> list[Record]:
        """The FMU state's records ``(name, type, shape, bytes)`` (:mod:`.state_records`)."""
        ...

    def load_state_records(self, records: Sequence[Sequence[Any]]) -> None:
        """Restore from checked records; raise (naming the record) before changing anything."""
        ...
