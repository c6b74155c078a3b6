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
    r, c = np.nonzero(A)
    return int(np.max(np.abs(r - c))) if len(r) else 0


def band(A, kd=None) -> Band:
    """Band of a dense or sparse symmetric matrix."""
    A = A.toarray() if hasattr(A, "toarray") else np.asarray(A, dtype=float)
    kd = bandwidth(A) if kd is None else kd
    n = A.shape[0]
    ab = np.zeros((kd + 1, n))
    for d in range(kd + 1):
        ab[d, : n - d] = np.diagonal(A, -d)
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


@kernel
def _matvec(ab, hi, x, out):
    n = x.size
    for j in range(n):
        out[j] = ab[0, j] * x[j]
    for j in range(n):
        for d in range(1, hi[j] + 1):
            a = ab[d, j]
            out[j + d] += a * x[j]
            out[j] += a * x[j + d]


@kernel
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
