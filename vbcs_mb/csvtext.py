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

import os

import numpy as np

from .engines import jit
from .engines.jit import kernel

WIDTH = 24  # bytes per formatted value: "-1.234567891e-308" is 17


POW10 = 10.0 ** np.arange(23)  # exact: every power of ten up to 1e22 is a double
PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), np.uint8)  # "00" "01" ... "99"


@kernel(nogil=True)
def _format(x, bits, ncol, text, pow10, pairs, holes):
    """The CSV text of the values x (row-major, ``ncol`` a line) into ``text`` (at least WIDTH + 1 bytes a
    value), in one pass: each value ``"%.10g" % v``, or, where Python must format it (a near-tie at the 10th
    digit, or |v| outside [1e-12, 1e30] where the scaling is inexact), a hole: ``holes[h] = (its index, its
    place in the text)``. Returns (bytes used, holes). ``bits``: x's bits (``x.view(np.uint64)``), whose
    exponent field gives a value's binary exponent (frexp is a call a value: ~10 % of the kernel). The
    kernel allocates nothing and makes no view, so its cached code loads without numba's array module (~65 ms
    of imports). The ten digits are locals, not a scratch array (a store into ``text`` may alias an array, so
    every digit was read back from memory), written all ten at once with the point's place skipped (what lies
    past a value's end is written over by the next), their trailing zeros counted without a loop: ~47 -> ~37
    ns a value (Case 2's rows, 2026-12-24). One function, the value's formatting
    written into the loop (a ``while`` of one pass, left by ``break`` with the new position q, or -1): a
    function called per value, even inlined, took a reference on each array it was given, 8 atomic counts
    a value (~70 ns of its ~90). ``nogil``: two threads format the two halves of a large block at once
    (:func:`rows_bytes`)."""
    p, h = 0, 0
    for i in range(x.size):
        v, w, q = x[i], p, -1  # w: where this value's text goes
        while True:
            if v != v:
                text[w], text[w + 1], text[w + 2] = 110, 97, 110  # nan
                q = w + 3
                break
            neg = v < 0 or (v == 0 and np.copysign(1.0, v) < 0)
            a = -v if neg else v
            if neg:
                text[w] = 45
                w += 1
            if a == np.inf:
                text[w], text[w + 1], text[w + 2] = 105, 110, 102  # inf
                q = w + 3
                break
            if a == 0:
                text[w] = 48
                q = w + 1
                break
            if a < 1e-12 or a > 1e30:
                q = -1
                break
            E = np.int64((bits[i] >> np.uint64(52)) & np.uint64(2047)) - 1023  # floor(log2 a), as frexp(a)[1] - 1
            X = int(np.floor(E * 0.30102999566398120))  # floor(log10 a), or one less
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
                q = -1
                break
            D = np.int64(np.floor(s + 0.5))
            if D >= 10000000000:
                D //= 10
                X += 1
            U = np.uint64(D)
            hi = U // np.uint64(100000)  # the ten digits as two halves of five, each digit a local (no scratch array)
            lo = U - np.uint64(100000) * hi
            t = hi // np.uint64(10000)
            r = hi - np.uint64(10000) * t
            p1 = r // np.uint64(100)
            p2 = r - np.uint64(100) * p1
            d0 = np.uint8(np.uint64(48) + t)
            d1, d2, d3, d4 = pairs[2 * p1], pairs[2 * p1 + 1], pairs[2 * p2], pairs[2 * p2 + 1]
            t = lo // np.uint64(10000)
            r = lo - np.uint64(10000) * t
            p1 = r // np.uint64(100)
            p2 = r - np.uint64(100) * p1
            d5 = np.uint8(np.uint64(48) + t)
            d6, d7, d8, d9 = pairs[2 * p1], pairs[2 * p1 + 1], pairs[2 * p2], pairs[2 * p2 + 1]
            z = d9 == 48  # the trailing zeros, counted without a loop (a loop's exit is a branch to mispredict)
            tz = np.int64(z)
            z = z and d8 == 48
            tz += z
            z = z and d7 == 48
            tz += z
            z = z and d6 == 48
            tz += z
            z = z and d5 == 48
            tz += z
            z = z and d4 == 48
            tz += z
            z = z and d3 == 48
            tz += z
            z = z and d2 == 48
            tz += z
            z = z and d1 == 48
            tz += z
            last = 9 - tz
            if -4 <= X < 10:
                if X >= 0:  # all ten digits, the point's place skipped (past the value's end: written over next)
                    text[w] = d0
                    text[w + 1 + (X < 1)] = d1
                    text[w + 2 + (X < 2)] = d2
                    text[w + 3 + (X < 3)] = d3
                    text[w + 4 + (X < 4)] = d4
                    text[w + 5 + (X < 5)] = d5
                    text[w + 6 + (X < 6)] = d6
                    text[w + 7 + (X < 7)] = d7
                    text[w + 8 + (X < 8)] = d8
                    text[w + 9 + (X < 9)] = d9
                    text[w + X + 1] = 46
                    w += last + 2 if last > X else X + 1
                else:
                    text[w], text[w + 1], text[w + 2], text[w + 3], text[w + 4] = 48, 46, 48, 48, 48
                    z0 = w + 1 - X
                    text[z0], text[z0 + 1], text[z0 + 2], text[z0 + 3], text[z0 + 4] = d0, d1, d2, d3, d4
                    text[z0 + 5], text[z0 + 6], text[z0 + 7], text[z0 + 8], text[z0 + 9] = d5, d6, d7, d8, d9
                    w = z0 + last + 1
            else:
                text[w], text[w + 1], text[w + 2], text[w + 3], text[w + 4], text[w + 5] = d0, 46, d1, d2, d3, d4
                text[w + 6], text[w + 7], text[w + 8], text[w + 9], text[w + 10] = d5, d6, d7, d8, d9
                w += last + 2 if last > 0 else 1
                text[w] = 101
                text[w + 1] = 45 if X < 0 else 43
                w += 2
                ax = -X if X < 0 else X
                if ax >= 100:
                    text[w] = 48 + ax // 100
                    w += 1
                text[w], text[w + 1] = 48 + (ax // 10) % 10, 48 + ax % 10
                w += 2
            q = w
            break
        if q < 0:
            holes[h, 0], holes[h, 1] = i, p
            h += 1
        else:
            p = q
        text[p] = 10 if (i + 1) % ncol == 0 else 44
        p += 1
    return p, h


def rows(block: np.ndarray) -> str:
    """The CSV text of a 2-D block: one line per row, ``"%.10g"`` values, ``","`` between."""
    return rows_bytes(block).decode("ascii")


SPLIT = 20_000  # values in a block from which its two halves are formatted at once, one in a thread of their own


def rows_bytes(block: np.ndarray, threads: int | None = None) -> bytes:
    """:func:`rows` as ASCII bytes (what a file takes, without a round trip through str). A block of
    :data:`SPLIT` values or more on a machine of two cores or more (or ``threads=2``) is formatted as two
    halves of rows at once, the first in a thread of its own (the kernel runs without the GIL): the same
    bytes (each row's text is its own), in half the wall time where a second core is free (Case 2's blocks
    of 500 rows: 115 500 values, ~7 ms each alone)."""
    block = np.ascontiguousarray(block, dtype=float)
    if block.size == 0:
        return b""
    if jit.python_mode():  # the kernels not compiled yet (a first run): Python's own formatting, the definition
        return "".join(",".join(["%.10g" % v for v in row]) + "\n" for row in block.tolist()).encode("ascii")
    threads = threads or (2 if block.size >= SPLIT and (os.cpu_count() or 1) > 1 else 1)
    if threads < 2 or len(block) < 2:
        return _text(block)
    import threading

    half, first = len(block) // 2, []

    def format_first():
        try:
            first.append(_text(block[:half]))
        except BaseException as e:  # noqa: BLE001 - raised again in the caller's thread
            first.append(e)

    t = threading.Thread(target=format_first, name="vbcs-csv", daemon=True)
    t.start()
    try:
        second = _text(block[half:])
    finally:
        t.join()
    if isinstance(first[0], BaseException):
        raise first[0]
    return first[0] + second


def _text(block: np.ndarray) -> bytes:
    """The CSV text of a C-contiguous block of at least one value, by the kernel (Python's ``%`` for its holes)."""
    x = block.ravel()
    text = np.empty(x.size * (WIDTH + 1), np.uint8)
    holes = np.empty((x.size, 2), np.int64)
    used, h = _format(x, x.view(np.uint64), block.shape[1], text, POW10, PAIRS, holes)
    out = text[:used].tobytes()
    if not h:
        return out
    parts, at = [], 0
    for i, place in holes[:h]:
        parts += [out[at:place], ("%.10g" % x[i]).encode("ascii")]
        at = place
    return b"".join(parts + [out[at:]])
