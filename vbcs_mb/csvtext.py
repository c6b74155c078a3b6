"""Rows of numbers as CSV text, ``"%.10g"`` for every value, byte for byte Python's, compiled.

Python's ``%`` formatting costs ~0.2 us a number: Case 2's 1.3 million (231 channels x 5790
rows) took 0.27 s, as long as everything else of a run after start-up. Here a compiled
kernel writes the digits: it scales ``|x|`` to ten digits in floating point, which is exact to
about 1e-6 of a unit in the last digit; where that is too close to a rounding tie to decide
(about one value in 10^5), or the scaling is inexact (|x| outside [1e-12, 1e30]), the value is
formatted by Python instead. So the text is always Python's: tests/test_csvtext.py compares
them on values nobody wrote.

>>> rows(np.array([[0.001, -2.5e-07, 12345678.125], [float("nan"), 1e21, -0.0]]))
'0.001,-2.5e-07,12345678.12\\nnan,1e+21,-0\\n'
"""

from __future__ import annotations

import math

import numpy as np

from .engines import jit
from .engines.jit import kernel

WIDTH = 24  # bytes per formatted value: "-1.234567891e-308" is 17


POW10 = 10.0 ** np.arange(23)  # exact: every power of ten up to 1e22 is a double


@kernel
def _digits(x, out, length, fallback, pow10, d):
    """Format each x[i] into out[i, :length[i]]; fallback[i] = True where Python must do it.
    ``pow10``: :data:`POW10`; ``d``: scratch for 10 digits (the kernel allocates nothing, so its
    cached code loads without numba's array module)."""
    for i in range(x.size):
        v = x[i]
        buf = out[i]
        fallback[i] = False
        n = 0
        if v != v:
            buf[0], buf[1], buf[2] = 110, 97, 110  # nan
            length[i] = 3
            continue
        neg = v < 0 or (v == 0 and np.copysign(1.0, v) < 0)
        a = -v if neg else v
        if neg:
            buf[0] = 45
            n = 1
        if a == np.inf:
            buf[n], buf[n + 1], buf[n + 2] = 105, 110, 102  # inf
            length[i] = n + 3
            continue
        if a == 0:
            buf[n] = 48
            length[i] = n + 1
            continue
        if a < 1e-12 or a > 1e30:
            fallback[i] = True
            length[i] = 0
            continue
        X = int(np.floor((math.frexp(a)[1] - 1) * 0.30102999566398120))  # floor(log10 a), or one less
        s = 0.0
        for _ in range(3):  # settle X so that s = a 10^(9 - X) lies in [1e9, 1e10)
            e = 9 - X
            s = a * pow10[e] if e >= 0 else a / pow10[-e]
            if s >= 1e10:
                X += 1
            elif s < 1e9:
                X -= 1
            else:
                break
        f = s - np.floor(s)
        if abs(f - 0.5) < 4e-6:  # too close to a tie to decide in floating point
            fallback[i] = True
            length[i] = 0
            continue
        D = np.int64(np.floor(s + 0.5))
        if D >= 10000000000:
            D //= 10
            X += 1
        for j in range(9, -1, -1):
            d[j] = 48 + D % 10
            D //= 10
        last = 9
        while last > 0 and d[last] == 48:
            last -= 1
        if -4 <= X < 10:
            if X >= 0:
                for j in range(X + 1):
                    buf[n] = d[j]
                    n += 1
                if last > X:
                    buf[n] = 46
                    n += 1
                    for j in range(X + 1, last + 1):
                        buf[n] = d[j]
                        n += 1
            else:
                buf[n], buf[n + 1] = 48, 46
                n += 2
                for _ in range(-X - 1):
                    buf[n] = 48
                    n += 1
                for j in range(last + 1):
                    buf[n] = d[j]
                    n += 1
        else:
            buf[n] = d[0]
            n += 1
            if last > 0:
                buf[n] = 46
                n += 1
                for j in range(1, last + 1):
                    buf[n] = d[j]
                    n += 1
            buf[n] = 101
            buf[n + 1] = 45 if X < 0 else 43
            n += 2
            ax = -X if X < 0 else X
            if ax >= 100:
                buf[n] = 48 + ax // 100
                n += 1
            buf[n], buf[n + 1] = 48 + (ax // 10) % 10, 48 + ax % 10
            n += 2
        length[i] = n


@kernel
def _join(out, length, ncol, text):
    """Values into lines: commas between, a newline after every ncol; returns the bytes used."""
    p = 0
    for i in range(length.size):
        for j in range(length[i]):
            text[p] = out[i, j]
            p += 1
        text[p] = 10 if (i + 1) % ncol == 0 else 44
        p += 1
    return p


def rows(block: np.ndarray) -> str:
    """The CSV text of a 2-D block: one line per row, ``"%.10g"`` values, ``","`` between."""
    block = np.ascontiguousarray(block, dtype=float)
    if block.size == 0:
        return ""
    if jit.python_mode():  # the kernels not compiled yet (a first run): Python's own formatting, the definition
        return "".join(",".join(["%.10g" % v for v in row]) + "\n" for row in block.tolist())
    x = block.ravel()
    out = np.empty((x.size, WIDTH), np.uint8)
    length = np.empty(x.size, np.int64)
    fallback = np.empty(x.size, np.bool_)
    _digits(x, out, length, fallback, POW10, np.empty(10, np.uint8))
    for i in np.flatnonzero(fallback):
        b = ("%.10g" % x[i]).encode("ascii")
        out[i, :len(b)] = np.frombuffer(b, np.uint8)
        length[i] = len(b)
    text = np.empty(int(length.sum()) + x.size, np.uint8)
    used = _join(out, length, block.shape[1], text)
    return text[:used].tobytes().decode("ascii")
