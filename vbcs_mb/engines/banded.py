"""Symmetric banded matrices in LAPACK's lower storage, ``ab[d, j] = A[j + d, j]``.

A :class:`Band` also records each row's and column's reach, so a block-diagonal
matrix (bridge, vehicle) keeps each block's own bandwidth and no work is done on the
zeros between blocks; Cholesky keeps that envelope. Factor once with :func:`factor`,
then :func:`solve` and :func:`matvec` run as compiled loops (a few microseconds for a
bridge of a few hundred DOF).

>>> A = np.array([[4.0, 1.0, 0.0], [1.0, 4.0, 1.0], [0.0, 1.0, 4.0]])
>>> B = band(A)
>>> out = np.empty(3); matvec(B, np.ones(3), out); out.tolist()
[5.0, 6.0, 5.0]
>>> x = np.empty(3); solve(factor(B), out, x); np.round(x, 12).tolist()
[1.0, 1.0, 1.0]
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg as sl
from . import jit
from .jit import kernel


class Band(NamedTuple):
    ab: np.ndarray  # (kd + 1, n) lower band storage
    lo: np.ndarray  # lo[i]: row i reaches lo[i] left of the diagonal
    hi: np.ndarray  # hi[j]: column j reaches hi[j] below the diagonal

    @property
    def n(self) -> int:
        return self.ab.shape[1]


def bandwidth(A) -> int:
    """The largest |i - j| of a nonzero entry (dense or sparse)."""
    r, c = A.nonzero() if hasattr(A, "toarray") else np.nonzero(A)
    return int(np.max(np.abs(r - c))) if len(r) else 0


def band(A, kd=None) -> Band:
    """Band of a dense or sparse symmetric matrix; a sparse one's diagonals are read without a dense copy
    (the same values; Case 2's 500-DOF K: ~4.9 instead of ~7.1 ms with the copy)."""
    sparse = hasattr(A, "diagonal") and hasattr(A, "toarray")
    A = A if sparse else np.asarray(A, dtype=float)
    kd = bandwidth(A) if kd is None else kd
    n = A.shape[0]
    ab = np.zeros((kd + 1, n))
    for d in range(kd + 1):
        ab[d, : n - d] = A.diagonal(-d) if sparse else np.diagonal(A, -d)
    return from_ab(ab)


def from_ab(ab) -> Band:
    """Band from lower storage, computing the row reach (envelope) and column reach."""
    kd, n = ab.shape[0] - 1, ab.shape[1]
    lo = np.zeros(n, dtype=np.int64)
    for d in range(1, kd + 1):
        rows = np.nonzero(ab[d, : n - d])[0] + d
        lo[rows] = np.maximum(lo[rows], d)
    hi = np.zeros(n, dtype=np.int64)
    for r in np.nonzero(lo)[0]:
        cols = np.arange(r - lo[r], r)
        hi[cols] = np.maximum(hi[cols], r - cols)
    return Band(ab, lo, hi)


def combine(*terms) -> Band:
    """sum of coef * band over (coef, Band) pairs (same size, any widths)."""
    kd = max(b.ab.shape[0] for _, b in terms)
    ab = np.zeros((kd, terms[0][1].n))
    for coef, b in terms:
        ab[: b.ab.shape[0]] += coef * b.ab
    return from_ab(ab)


def factor(A: Band) -> Band:
    """Banded Cholesky factor L (lower storage) of A, for :func:`solve`; L has A's envelope."""
    return Band(sl.cholesky_banded(A.ab, lower=True), A.lo, A.hi)


def matvec(A: Band, x, out) -> None:
    """out = A x."""
    jit.impl(_matvec)(A.ab, A.hi, x, out)


def solve(L: Band, b, out) -> None:
    """out = A^-1 b from the factor L of A (out may alias b)."""
    jit.impl(_solve)(L.ab, L.lo, L.hi, b, out)


@kernel(error_model="numpy")
def _matvec(ab, hi, x, out):
    n = x.size
    for j in range(n):
        out[j] = ab[0, j] * x[j]
    for j in range(n):
        for d in range(1, hi[j] + 1):
            a = ab[d, j]
            out[j + d] += a * x[j]
            out[j] += a * x[j + d]


@kernel(error_model="numpy")
def _solve(cb, lo, hi, b, out):
    n = b.size
    for i in range(n):
        s = b[i]
        for d in range(1, lo[i] + 1):
            s -= cb[d, i - d] * out[i - d]
        out[i] = s * (1.0 / cb[0, i])  # the reciprocal is off the chain of dependent rows: 20 % faster
    for i in range(n - 1, -1, -1):
        s = out[i]
        for d in range(1, hi[i] + 1):
            s -= cb[d, i] * out[i + d]
        out[i] = s * (1.0 / cb[0, i])


def diagonal_blocks(*bands: Band) -> list:
    """(start, size) of the contiguous diagonal blocks of the bands' common pattern: no entry of any band
    couples two of them (the separate spans' modes, the cars without couplers).

    >>> B = band(np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 3.0]]))
    >>> diagonal_blocks(B)
    [(0, 2), (2, 1)]
    """
    n = bands[0].n
    reach = np.maximum.accumulate(np.arange(n) + np.max([b.hi for b in bands], axis=0))  # the last row each column reaches
    ends = np.nonzero(reach <= np.arange(n))[0]
    starts = np.concatenate([[0], ends[:-1] + 1])
    return [(int(s), int(e - s + 1)) for s, e in zip(starts, ends)]


NO_ROWS = (np.zeros(0, np.uint64), np.zeros(0))  # no compressed rows (Chen-Ricles: its bands alone)
INVERSE_FILL = 3  # a block's explicit inverse is used if it has at most this many times its factor's entries
INVERSE_MAX = 64  # unknowns: larger blocks (a full FE span: a dense inverse) are not inverted at all


def sparse_step(M: Band, C: Band, K: Band, L: Band, dt: float):
    """The central-difference step's products in compressed rows, where the band's chains are slow:
    r = f - C v - K u row by row over the nonzeros, and a = A^-1 r (A = M + dt/2 C, ``L`` its factor) by
    the explicit inverse on each diagonal block (:func:`diagonal_blocks`) whose inverse is sparse (at
    most :data:`INVERSE_FILL` times its factor's entries: a modal bridge's diagonal, the cars), the
    rows independent sums instead of the substitutions' chain of dependent rows; the same results up to
    rounding (tests/test_blocks.py). The others are solved by ``L`` as before.

    The inverse's rows are taken in groups of 1, 2 or 4 adjacent rows (:func:`_groups`) over the union of
    their columns (a zero where a row has none: a car's rows of its dense inverse, four modes), their
    sums interleaved: each sum is a chain of dependent additions, and a group runs 2-4 of them at once
    and reads its columns once (Case 2's inverse rows 0.69 -> 0.42 us). A zero's product adds nothing
    (b finite), so each row's sum is that of its nonzeros as before, to the bit. (Grouping the [C K]
    rows the same way measured 2 % slower: their patterns differ from row to row.)

    Returns (SPI, SPX, L'): SPI (uint64: unsigned indices compile without numba's negative-index
    wrap-around, twice as fast here) = [1 if some row is left to L' (else 0), where the [C K] rows'
    columns start, the number of inverse groups, where they start; the [C K] rows' pointers (2n + 1),
    the inverse groups (first row, rows, start of the values, columns, start of the columns; rows
    without one: solved by L'), the columns], SPX the values (a group's rows one after the other); L'
    is L with the inverted blocks' rows cleared (their diagonal 1), for :func:`_solve`. Every sum is
    that of its row's nonzeros in the order of their columns."""
    n = M.n
    A = dense(combine((1.0, M), (0.5 * dt, C)))
    Ai, inv = np.zeros((n, n)), np.zeros(n, bool)
    Ld = np.tril(dense(L))
    for s, b in diagonal_blocks(M, C, K):
        if b > INVERSE_MAX:
            continue
        r = slice(s, s + b)
        Bi = sl.solve(A[r, r], np.eye(b), assume_a="pos")  # structural zeros stay exact zeros (Cholesky)
        if np.count_nonzero(Bi) <= INVERSE_FILL * np.count_nonzero(Ld[r, r]):
            Ai[r, r], inv[r] = Bi, True
    Cd, Kd = dense(C), dense(K)
    ptr, cols, vals = [0], [], []
    for row in [r for i in range(n) for r in (Cd[i], Kd[i])]:  # the [C K] rows: a column per value
        j = np.nonzero(row)[0]
        cols += j.tolist()
        vals += row[j].tolist()
        ptr.append(len(cols))
    sol = []
    for i, g in _groups((Ai,), np.nonzero(inv)[0]):  # the inverse's groups: their columns' union once
        j = np.nonzero(np.any(Ai[i:i + g] != 0, axis=0))[0]
        sol.append([i, g, len(vals), len(j), len(cols)])
        cols += j.tolist()
        vals += Ai[i:i + g, j].ravel().tolist()
    start = 4 + len(ptr)
    cbase = start + 5 * len(sol)
    table = [x for i, g, q, m, c in sol for x in (i, g, q, m, c + cbase)]
    SPI = np.array([int(not inv.all()), cbase, len(sol), start] + ptr + table + cols, dtype=np.uint64)
    return SPI, np.array(vals, dtype=float), _without(L, inv, True)


def _groups(mats, rows, fill=2.0):
    """(first row, rows) of groups of 4, 2 or 1 adjacent ``rows``: the largest whose union of columns in
    ``mats`` (the rows' products) holds at most ``fill`` times their nonzeros (plus 8: the modes' single
    entries group too).

    >>> A = np.diag([1.0, 2.0, 3.0, 4.0, 5.0])
    >>> _groups((A,), range(5))
    [(0, 4), (4, 1)]
    """
    out, rows = [], list(rows)
    k = 0
    while k < len(rows):
        i, best = rows[k], 1
        for g in (2, 4):
            if k + g <= len(rows) and rows[k + g - 1] == i + g - 1:
                padded = sum(g * np.count_nonzero(np.any(A[i:i + g] != 0, axis=0)) for A in mats)
                if padded <= fill * sum(np.count_nonzero(A[i:i + g]) for A in mats) + 8:
                    best = g
        out.append((i, best))
        k += best
    return out


def compressed_rows(A):
    """(I, X): the nonzeros of the rows of a dense (m, n) matrix (the sampled midspans of
    :func:`~.stepping.fill_row`): I (uint64) =
    [m, the rows' pointers (m + 1), the columns (ascending)], X their values.

    >>> I, X = compressed_rows(np.array([[0.0, 2.0], [3.0, 0.0]]))
    >>> I.tolist(), X.tolist()
    ([2, 0, 1, 2, 1, 0], [2.0, 3.0])
    """
    A = np.asarray(A, dtype=float)
    ptr, cols, vals = [0], [], []
    for row in A:
        j = np.nonzero(row)[0]
        cols += j.tolist()
        vals += row[j].tolist()
        ptr.append(len(cols))
    return np.array([A.shape[0]] + ptr + cols, dtype=np.uint64), np.array(vals, dtype=float)


def dense(B: Band) -> np.ndarray:
    """The full symmetric matrix of a band."""
    kd, n = B.ab.shape[0] - 1, B.n
    A = np.zeros((n, n))
    for d in range(kd + 1):
        i = np.arange(n - d)
        A[i + d, i] = A[i, i + d] = B.ab[d, : n - d]
    return A


def _without(B: Band, rows, one: bool) -> Band:
    """B with the rows and columns ``rows`` (a mask; whole diagonal blocks) cleared, their diagonal 1 with ``one``."""
    ab = B.ab.copy()
    ab[:, rows] = 0.0
    if one:
        ab[0, rows] = 1.0
    return Band(ab, np.where(rows, 0, B.lo), np.where(rows, 0, B.hi))


# unsigned constants: an index mixing uint64 with a plain int is signed, and numba wraps a signed index
# around (a compare and a select each)
_U0, _U1, _U2, _U3, _U4, _U5 = (np.uint64(k) for k in (0, 1, 2, 3, 4, 5))


@kernel(inline="always")
def _dot4(SPI, SPX, q, m, c, x):
    """The sums of four rows' values SPX[q + r m: q + (r + 1) m] times x at the columns SPI[c: c + m]."""
    s0, s1, s2, s3 = 0.0, 0.0, 0.0, 0.0
    q1 = q + m
    q2 = q1 + m
    q3 = q2 + m
    for j in range(m):
        xj = x[SPI[c + j]]
        s0 += SPX[q + j] * xj
        s1 += SPX[q1 + j] * xj
        s2 += SPX[q2 + j] * xj
        s3 += SPX[q3 + j] * xj
    return s0, s1, s2, s3


@kernel(inline="always")
def _dot2(SPI, SPX, q, m, c, x):
    """:func:`_dot4` of two rows."""
    s0, s1 = 0.0, 0.0
    q1 = q + m
    for j in range(m):
        xj = x[SPI[c + j]]
        s0 += SPX[q + j] * xj
        s1 += SPX[q1 + j] * xj
    return s0, s1


@kernel(inline="always")
def _dot1(SPI, SPX, q, m, c, x):
    """:func:`_dot4` of one row."""
    s0 = 0.0
    for j in range(m):
        s0 += SPX[q + j] * x[SPI[c + j]]
    return s0


@kernel(inline="always")
def _sparse_residual(SPI, SPX, v, u, r):
    """r = r - C v - K u over the compressed rows of :func:`sparse_step` (r holds f)."""
    base, h = SPI[1], _U4
    for i in range(r.size):
        sc, sk = 0.0, 0.0
        for q in range(SPI[h], SPI[h + _U1]):
            sc += SPX[q] * v[SPI[base + q]]
        for q in range(SPI[h + _U1], SPI[h + _U2]):
            sk += SPX[q] * u[SPI[base + q]]
        r[i] = r[i] - sc - sk
        h += _U2


@kernel(inline="always")
def _sparse_solve(SPI, SPX, L, LO, HI, b, out):
    """out = A^-1 b: the inverse's row groups of :func:`sparse_step`, the factor ``L`` (L') on the other rows (out is not b)."""
    if SPI.size == 0 or SPI[0]:  # no compressed rows (Chen-Ricles), or some rows left to the factor
        _solve(L, LO, HI, b, out)
    if SPI.size == 0:
        return
    for p in range(SPI[2]):
        h = SPI[3] + _U5 * p
        i, g, q, m, c = SPI[h], SPI[h + _U1], SPI[h + _U2], SPI[h + _U3], SPI[h + _U4]
        if g == 4:
            out[i], out[i + _U1], out[i + _U2], out[i + _U3] = _dot4(SPI, SPX, q, m, c, b)
        elif g == 2:
            out[i], out[i + _U1] = _dot2(SPI, SPX, q, m, c, b)
        else:
            out[i] = _dot1(SPI, SPX, q, m, c, b)
