"""The sifting pass's spline evaluation in blocks of four samples against the one-sample-at-a-time one.

``_evaluate_blocks`` rounds every segment up to whole blocks and lets the following segments overwrite
what a block wrote past its segment's end. Knots here are laid out as the mirrored envelopes lay them:
integer positions, some before the first sample and past the last one (segments with no sample of
their own), gaps of one sample (segments of one sample) up to long ones.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion import _emd_kernels


@st.composite
def knots(draw):
    """(n, positions, values): ascending integer knot positions spanning 0 .. n - 1, at least four."""
    n = draw(st.integers(5, 300))
    start = -draw(st.integers(0, 12))
    gaps = draw(st.lists(st.integers(1, 24), min_size=3, max_size=80))
    tk = start + np.concatenate([[0], np.cumsum(gaps)]).astype(np.float64)
    while tk[-1] < n - 1:  # span the grid
        tk = np.append(tk, tk[-1] + draw(st.integers(1, 24)))
    seed = draw(st.integers(0, 2**31))
    return n, tk, np.random.default_rng(seed).standard_normal(tk.shape[0]) * 10.0 ** draw(st.integers(-3, 3))


def _solved(tk, yk):
    """Spacings and second derivatives of the not-a-knot spline through the knots (``spline_into``'s)."""
    m = tk.shape[0]
    work = np.empty((5, m))
    _emd_kernels.spline_into(tk, yk, m, np.empty(8), work)
    return work[0], work[4]


def _coefficients(yk, h, mm):
    """The segments' coefficients as ``sift_pass`` hands them to ``_evaluate_blocks``."""
    m = yk.shape[0]
    c0 = np.empty(m)
    c1 = np.empty(m)
    _emd_kernels._coefficients_into(yk, h, mm, m, c0, c1)
    return c0, c1


@settings(max_examples=150, deadline=None)
@given(knots())
def test_blocks_of_four_give_the_per_sample_values_to_the_bit(case):
    n, tk, yk = case
    m = tk.shape[0]
    h, mm = _solved(tk, yk)
    expected = np.empty(n)
    _emd_kernels._evaluate(tk, yk, m, h, mm, expected)
    out = np.full(n + 3, np.nan)  # every sample must be written: NaN would show one that is not
    _emd_kernels._evaluate_blocks(tk, yk, m, h, mm, out, n, *_coefficients(yk, h, mm))
    np.testing.assert_array_equal(out[:n], expected)


def test_a_segment_of_one_sample_between_long_ones_keeps_its_own_value():
    """Knots at 4 and 5 make segment [5, 6) one sample long: the block of the long segment before it
    writes samples 5-7 first, and the short one's own block must be what stays at 5."""
    tk = np.array([-3.0, 0.0, 4.0, 5.0, 13.0, 19.0])
    yk = np.array([1.0, -2.0, 3.0, -4.0, 0.5, 2.0])
    n = 20
    m = tk.shape[0]
    h, mm = _solved(tk, yk)
    expected = np.empty(n)
    _emd_kernels._evaluate(tk, yk, m, h, mm, expected)
    out = np.full(n + 3, np.nan)
    _emd_kernels._evaluate_blocks(tk, yk, m, h, mm, out, n, *_coefficients(yk, h, mm))
    np.testing.assert_array_equal(out[:n], expected)
