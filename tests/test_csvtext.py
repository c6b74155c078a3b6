"""timeseries.csv's compiled "%.10g": the same bytes as Python's % formatting, on values nobody wrote."""

import os
import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vbcs_mb.csvtext import rows

EXAMPLES = int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", "200"))


def python(block):
    fmt = ",".join(["%.10g"] * block.shape[1]) + "\n"
    return (fmt * len(block)) % tuple(block.ravel())


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=1, max_size=60),
       st.integers(1, 6))
def test_any_double_formats_as_python_does(values, ncol):
    block = np.array(values + [0.0] * (-len(values) % ncol)).reshape(-1, ncol)
    assert rows(block) == python(block)


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(st.integers(0, 2**64 - 1))
def test_any_bit_pattern_formats_as_python_does(bits):
    x = np.array([[struct.unpack("<d", struct.pack("<Q", bits))[0]]])
    assert rows(x) == python(x)


def test_ties_powers_of_ten_and_the_edges_of_fixed_notation():
    # exact ties at the 10th digit round half to even; 9.9999999995 and 99999.999995 round up over a power
    # of ten; %g switches to exponents below 1e-4 and at 1e10
    x = np.array([[12345678.125, 12345678.135, 0.5, 2.5e-5, 9.9999999995, 99999.999995, 9999999999.5,
                   1e-4, 9.99999999949e-5, 1e10, 9999999999.0, -0.0, 0.0, 5e-324, 1.7976931348623157e308,
                   1e-12, 1e30, 0.1 + 0.2, 1 / 3, -np.inf, np.nan]])
    assert rows(x) == python(x)


def test_a_run_sized_block_with_many_fallbacks():
    rng = np.random.default_rng(7)
    x = np.round(rng.standard_normal((300, 40)) * 10.0 ** rng.integers(-14, 33, (300, 40)), 3)
    assert rows(x) == python(x)
    assert rows(np.zeros((0, 3))) == ""


def test_a_block_in_two_threads_is_the_block_in_one():
    from vbcs_mb.csvtext import SPLIT, rows_bytes

    rng = np.random.default_rng(11)
    for shape in ((SPLIT // 7 + 1, 7), (3, 5), (2, 1)):  # above the split, and a block of 3 / 2 rows split by hand
        x = rng.standard_normal(shape) * 10.0 ** rng.integers(-14, 33, shape)  # holes in both halves
        x[0, 0], x[-1, -1] = np.nan, -0.0
        one = rows_bytes(x, threads=1)
        assert rows_bytes(x, threads=2) == one == python(x).encode("ascii")
        if x.size >= SPLIT:
            assert rows_bytes(x) == one  # the default on this machine, whatever its cores
