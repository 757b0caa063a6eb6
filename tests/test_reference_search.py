"""The coverage classes' edge lookup searches its queries in sorted order
(:func:`renderconf.expectation.coverage.search_sorted`): the answers must be NumPy's
``searchsorted`` of the queries as given — the first index whose key is at least the
query — in the queries' own order."""

from __future__ import annotations

import numpy as np

from renderconf.expectation.coverage import CACHED_KEYS, search_sorted


def test_search_sorted_is_searchsorted_in_the_queries_order() -> None:
    """Above and below the size where the queries are sorted first."""
    rng = np.random.default_rng(7)
    for n in (400, 4 * CACHED_KEYS):
        keys = np.sort(rng.integers(0, n // 8, n).astype(np.uint64))  # repeated keys
        queries = rng.integers(0, n // 7, 3000).astype(np.uint64)  # some past the end
        np.testing.assert_array_equal(search_sorted(keys, queries),
                                      np.searchsorted(keys, queries))


def test_search_sorted_closed_form() -> None:
    """Keys 10, 20, 20, 30: 5 → 0, 10 → 0, 20 → 1 (the first of the equal keys), 25 → 3,
    31 → 4 (past the end)."""
    keys = np.array([10, 20, 20, 30], dtype=np.uint64)
    queries = np.array([31, 20, 5, 25, 10], dtype=np.uint64)
    assert search_sorted(keys, queries).tolist() == [4, 1, 0, 3, 0]
    assert search_sorted(keys, queries[:0]).tolist() == []
    many = np.repeat(keys, CACHED_KEYS)  # the sorted-queries search
    assert search_sorted(many, queries).tolist() == [4 * CACHED_KEYS, CACHED_KEYS, 0,
                                                     3 * CACHED_KEYS, 0]
