"""Reference preview buffer (docs/model.md §5 "Preview"; docs/interfaces.md §2).

With lead L the reference source outputs r(t_k + L Ts) at sample k. The controller keeps
the last L+1 references it received, so its window is r(t_k) … r(t_k + L) (oldest to
newest). Until it holds L+1 the missing older entries are filled with the oldest one it
holds. One class, used by the DMPC FMU and the direct loop alike.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PreviewBuffer"]


class PreviewBuffer:
    """The last L+1 six-element references, oldest first.

    Parameters
    ----------
    L : int
        Preview (lead) in samples, >= 0.
    storage : numpy.ndarray, optional
        A contiguous float64 array of ``6*(L+1)`` elements to keep the window in (the DMPC
        hands in a view of its stacked input vector, so no copy is needed per step).
    """

    def __init__(self, L: int, storage: np.ndarray | None = None) -> None:
        if isinstance(L, bool) or not isinstance(L, int) or L < 0:
            raise ValueError(f"preview length L must be an integer >= 0, got {L!r}")
        self.L = L
        n = 6 * (L + 1)
        if storage is None:
            storage = np.zeros(n)
        if storage.shape != (n,) or storage.dtype != np.float64:
            raise ValueError(f"storage must be a float64 array of shape ({n},), got {storage.shape} {storage.dtype}")
        self._data = storage
        self._head = storage[: n - 6]  # entries 0 … L-1
        self._tail = storage[6:]  # entries 1 … L
        self._newest = storage[n - 6 :]
        self._oldest = storage[:6]
        self._dropped = np.zeros(6)
        self._undo_count = 0
        self.count = 0

    def reset(self) -> None:
        """Forget every reference."""
        self._data[:] = 0.0
        self.count = 0

    def push(self, r) -> None:
        """Receive the next reference (6 values)."""
        count = self._undo_count = self.count
        if count:
            self._dropped[:] = self._oldest
            if self.L:
                self._head[:] = self._tail
            self._newest[:] = r
            if count <= self.L:
                self.count = count + 1
        else:
            self._newest[:] = r
            if self.L:
                self._data[:] = np.tile(self._newest, self.L + 1)
            self.count = 1

    def undo_push(self) -> None:
        """Take back the last :meth:`push` (the DMPC does when that input was not finite)."""
        self.count = self._undo_count
        if self.count:
            if self.L:
                self._tail[:] = self._head.copy()
            self._oldest[:] = self._dropped

    @property
    def oldest(self) -> np.ndarray:
        """The oldest entry r(t_k) (a view; valid after a push)."""
        return self._oldest

    @property
    def newest(self) -> np.ndarray:
        """The newest entry r(t_k + L) (a view)."""
        return self._newest

    @property
    def full(self) -> bool:
        """True once L+1 references were received."""
        return self.count > self.L

    def window(self) -> np.ndarray:
        """(L+1, 6) copy, oldest … newest: r(t_k) … r(t_k + L) once full."""
        if self.count == 0:
            raise ValueError("the preview buffer is empty: push a reference first")
        return self._data.reshape(self.L + 1, 6).copy()

    def snapshot(self) -> tuple[int, np.ndarray]:
        """(count, flat copy of the window)."""
        return self.count, self._data.copy()

    def restore(self, state: tuple[int, np.ndarray]) -> None:
        """Back to a :meth:`snapshot`."""
        count, data = state
        self._data[:] = data
        self.count = int(count)
