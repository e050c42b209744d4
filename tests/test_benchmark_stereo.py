"""benchmarks/stereo.py: the per-pixel window choice (ICI rule) of ``--adaptive``."""

from __future__ import annotations

import numpy as np
from conftest import load_benchmark


def _module():
    return load_benchmark("stereo")


def test_ici_keeps_growing_the_window_while_it_agrees_and_stops_at_a_bias():
    ici = _module().ici_select
    sig = [np.full(3, s, np.float32) for s in (0.2, 0.1, 0.05)]
    # pixel 0: all windows agree -> the largest; pixel 1: the largest window is biased by
    # 0.5 px, far outside both smaller intervals -> the middle one; pixel 2: the middle window
    # already disagrees with the smallest -> the smallest
    d = [
        np.array([1.0, 1.0, 1.0], np.float32),
        np.array([1.05, 1.0, 1.6], np.float32),
        np.array([1.02, 1.5, 1.6], np.float32),
    ]
    out, s, k = ici(d, sig, gamma=1.0)
    assert k.tolist() == [2, 1, 0]
    np.testing.assert_allclose(out, [d[2][0], d[1][1], d[0][2]])
    np.testing.assert_allclose(s, [0.05, 0.1, 0.2])


def test_ici_needs_every_smaller_window_not_only_the_previous_one():
    ici = _module().ici_select
    sig = [np.full(1, s, np.float32) for s in (0.3, 0.2, 0.1)]
    # each interval overlaps its neighbour, but the third misses the first: the intersection
    # of all three is empty
    d = [np.array([0.0]), np.array([0.45]), np.array([0.7])]
    _, _, k = ici([x.astype(np.float32) for x in d], sig, gamma=1.0)
    assert k.tolist() == [1]


def test_ici_is_invalid_where_the_smallest_window_is():
    ici = _module().ici_select
    d = [np.array([np.nan, 1.0], np.float32), np.array([1.0, 1.0], np.float32)]
    sig = [np.full(2, 0.1, np.float32), np.full(2, 0.05, np.float32)]
    out, s, k = ici(d, sig, gamma=2.0)
    assert k.tolist() == [-1, 1]
    assert np.isnan(out[0]) and np.isnan(s[0]) and out[1] == 1.0
