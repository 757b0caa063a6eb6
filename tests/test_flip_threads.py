"""FLIP on small images runs on one OpenMP thread, with the same result as on several."""

from __future__ import annotations

from typing import Any

import flip_evaluator
import numpy as np
import pytest

from renderconf.judge import compare


def _pair(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A fixed reference/test pair of n×n sRGB display values: a smooth ramp and the same
    ramp with a bright square and a little seeded noise."""
    y, x = np.mgrid[0:n, 0:n] / (n - 1)
    ref = np.stack([x, y, 0.5 * (x + y)], axis=-1)
    test = ref + np.random.default_rng(7).normal(0.0, 0.03, ref.shape)
    test[n // 4:n // 2, n // 4:n // 2] = 1.0
    return ref.astype(np.float32), np.clip(test, 0.0, 1.0).astype(np.float32)


@pytest.fixture
def threads_seen(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The OpenMP thread count in force each time flip-evaluator is called."""
    runtime = compare._openmp_runtime()
    assert runtime is not None, "flip-evaluator's OpenMP runtime was not found"
    seen: list[int] = []
    evaluate = flip_evaluator.evaluate

    def spy(*args: Any, **kwargs: Any) -> Any:
        seen.append(runtime.omp_get_max_threads())
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(flip_evaluator, "evaluate", spy)
    return seen


def test_small_images_are_compared_on_one_thread_and_the_setting_is_restored(
        threads_seen: list[int]) -> None:
    runtime = compare._openmp_runtime()
    assert runtime is not None
    with compare._openmp_threads(3):
        compare.flip(*_pair(64))
        assert runtime.omp_get_max_threads() == 3
        side = int(np.sqrt(compare.FLIP_ONE_THREAD_PIXELS)) + 1
        compare.flip(*_pair(side))
    assert threads_seen == [1, 3]


def test_flip_is_bit_identical_on_one_thread_and_on_several(
        threads_seen: list[int], monkeypatch: pytest.MonkeyPatch) -> None:
    a, b = _pair(96)
    one_metrics, one_map = compare.flip(a, b)
    monkeypatch.setattr(compare, "FLIP_ONE_THREAD_PIXELS", 0)
    with compare._openmp_threads(4):
        many_metrics, many_map = compare.flip(a, b)
    assert threads_seen == [1, 4]
    assert one_metrics == many_metrics
    assert one_map.tobytes() == many_map.tobytes()
    assert 0.0 < one_metrics["mean"] < 1.0
