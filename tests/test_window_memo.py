"""The window memo: outputs equal to evaluating every window, each new window evaluated once while it is
kept, the oldest dropped first, compiled and NumPy twin alike."""

from __future__ import annotations

import numpy as np
import pytest

from llmdr.learned.window_memo import WindowMemo
from llmdr.native import MODULE

IMPLS = ["compiled", "python"] if MODULE is not None else ["python"]


def network(windows: np.ndarray) -> np.ndarray:
    """A per-row function of the window's values (float32, as a backend returns)."""
    flat = windows.reshape(len(windows), -1).astype(np.float64)
    w = np.arange(1, flat.shape[1] + 1, dtype=np.float64)
    return np.stack([flat @ np.cos(k * w) for k in range(5)], axis=1).astype(np.float32)


class Counting:
    def __init__(self) -> None:
        self.rows = 0

    def __call__(self, windows: np.ndarray) -> np.ndarray:
        self.rows += len(windows)
        return network(windows)


def pool(size: int, seed: int = 0) -> np.ndarray:
    """``size`` distinct windows of DHC shape whose values are mostly 0 and 1, as observations are."""
    rng = np.random.default_rng(seed)
    out = (rng.random((size, 6, 9, 9)) < 0.2).astype(np.float32)
    out[:, 0, 0, 0] = np.arange(size)  # distinct
    return out


@pytest.fixture(params=IMPLS)
def impl(request, monkeypatch):
    if request.param == "python":
        monkeypatch.setenv("LLMDR_NOISE", "python")
    return request.param


def test_outputs_equal_evaluating_every_window_and_each_window_is_evaluated_once(impl):
    windows = pool(40)
    memo, count = WindowMemo(5), Counting()
    rng = np.random.default_rng(1)
    for _ in range(30):
        batch = windows[rng.integers(0, 40, size=17)]
        out = memo.outputs(batch, count)
        assert out.dtype == np.float64 and np.array_equal(out, network(batch).astype(np.float64))
    assert count.rows <= 40 + 17  # each distinct window once (a batch may hold one twice before it is stored)
    zero = windows.copy()
    zero[:, 1, 4, 4] = -0.0  # equal as numbers to +0.0, not as bytes: evaluated again
    before = count.rows
    memo.outputs(zero, count)
    assert count.rows == before + 40


def test_a_full_store_drops_its_oldest_windows_first(impl):
    windows = pool(12)
    row = windows[0].nbytes
    memo, count = WindowMemo(5, max_bytes=5 * row), Counting()
    memo.outputs(windows[:5], count)  # slots 0..4 hold windows 0..4
    memo.outputs(windows[5:7], count)  # windows 0 and 1 dropped
    assert len(memo) == 5 and count.rows == 7
    memo.outputs(windows[2:7], count)
    assert count.rows == 7  # 2..6 still kept
    out = memo.outputs(windows[:2], count)  # dropped: evaluated again
    assert count.rows == 9 and np.array_equal(out, network(windows[:2]).astype(np.float64))


def test_the_compiled_index_finds_what_the_twin_finds(monkeypatch):
    if MODULE is None:
        pytest.skip("the compiled module is not built")
    windows = pool(300, seed=2)
    rng = np.random.default_rng(3)
    batches = [windows[rng.integers(0, 300, size=int(rng.integers(1, 60)))] for _ in range(200)]
    counts = {}
    for name in ("compiled", "python"):
        with monkeypatch.context() as m:
            if name == "python":
                m.setenv("LLMDR_NOISE", "python")
            memo, count = WindowMemo(5, max_bytes=97 * windows[0].nbytes), Counting()  # a ring that wraps often
            for batch in batches:
                assert np.array_equal(memo.outputs(batch, count), network(batch).astype(np.float64))
            counts[name] = count.rows
    assert counts["compiled"] == counts["python"]


def test_nothing_is_kept_without_room_and_bad_outputs_are_refused(impl):
    windows = pool(4)
    memo, count = WindowMemo(5, max_bytes=0), Counting()
    memo.outputs(windows, count)
    memo.outputs(windows, count)
    assert count.rows == 8 and len(memo) == 0
    with pytest.raises(ValueError, match="shape"):
        WindowMemo(5).outputs(windows, lambda w: np.zeros((len(w), 4), np.float32))
