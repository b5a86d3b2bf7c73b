"""afo_gym.bundle: one StructRef carries a call's fixed arrays, shared with Python, not copied."""

from __future__ import annotations

import numpy as np
from numba import njit

from afo_gym.bundle import Bundle, bundle


@njit
def _scale_sim_by_front(b, factor):
    x, = b.sim
    w, = b.front
    for i in range(x.shape[0]):
        x[i] *= factor * w[i]
    return b.substeps + b.tags[0]


def test_the_bundle_shares_its_arrays_and_keeps_its_scalars():
    x, w = np.arange(4.0), np.array([1.0, 2.0, 3.0, 4.0])
    b = bundle((10,), (x,), (w,), 3)
    assert isinstance(b, Bundle)
    assert _scale_sim_by_front(b, 2.0) == 13
    np.testing.assert_array_equal(x, [0.0, 4.0, 12.0, 24.0])  # written through the bundle
    w[0] = 5.0  # and a change made in Python is what compiled code reads next
    x[0] = 1.0
    _scale_sim_by_front(b, 1.0)
    assert x[0] == 5.0
