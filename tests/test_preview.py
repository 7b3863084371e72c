"""PreviewBuffer: the fill rule and state of docs/interfaces.md §2."""

from __future__ import annotations

import numpy as np
import pytest

from stage6dof.controller.preview import PreviewBuffer


def ref(i: float) -> np.ndarray:
    return np.full(6, float(i))


def test_fill_rule_until_full_then_sliding():
    b = PreviewBuffer(3)
    with pytest.raises(ValueError):
        b.window()
    b.push(ref(1))
    assert np.array_equal(b.window()[:, 0], [1, 1, 1, 1])
    b.push(ref(2))
    assert np.array_equal(b.window()[:, 0], [1, 1, 1, 2])
    b.push(ref(3))
    assert not b.full
    b.push(ref(4))
    assert b.full and np.array_equal(b.window()[:, 0], [1, 2, 3, 4])
    b.push(ref(5))
    assert np.array_equal(b.window()[:, 0], [2, 3, 4, 5])
    assert b.window().shape == (4, 6)


def test_zero_preview_holds_the_newest():
    b = PreviewBuffer(0)
    b.push(ref(7))
    b.push(ref(8))
    assert b.full and np.array_equal(b.window(), ref(8)[None])


def test_snapshot_restore_and_undo():
    b = PreviewBuffer(2)
    for i in range(2):
        b.push(ref(i))
    s = b.snapshot()
    b.push(ref(9))
    b.undo_push()
    assert np.array_equal(b.window(), PreviewBuffer_restored(s, 2).window())
    b.push(ref(5))
    b.push(ref(6))
    b.restore(s)
    assert b.count == 2 and np.array_equal(b.window()[:, 0], [0, 0, 1])


def PreviewBuffer_restored(state, L):  # helper named after the class
    b = PreviewBuffer(L)
    b.restore(state)
    return b


def test_bad_length_rejected():
    with pytest.raises(ValueError, match="L"):
        PreviewBuffer(-1)
