"""The zero-phase Butterworth low-pass of the EN 1990 A2 deck acceleration, without scipy.signal.

``scipy.signal`` takes 0.6-0.9 s to import (it imports scipy.stats, interpolate, optimize and
spatial); every run needs this one filter for its summary, so it is here: the design of
``scipy.signal.butter(order, fc, fs=fs, output="sos")`` (analog prototype, pre-warped bilinear
transform, conjugate pole pairs as second-order sections, the pair nearest the unit circle
last, the gain in the first) and ``scipy.signal.sosfiltfilt(sos, x)`` (odd extension of
3 (2 n_sections + 1) samples at each end, initial states of the steady step response,
forward then backward in direct form II transposed). tests/test_filters.py checks both
against scipy.signal to 1e-12.

>>> sos = butter_sos(4, 30.0, 1000.0)
>>> sos.shape, sos[:, 3].tolist()
((2, 6), [1.0, 1.0])
>>> y = sosfiltfilt(sos, np.ones(100))           # a constant passes unchanged
>>> bool(np.allclose(y, 1.0, rtol=0, atol=1e-12))
True
"""

from __future__ import annotations

import functools

import numpy as np

from .engines import jit
from .engines.jit import kernel


def butter_sos(order: int, fc: float, fs: float) -> np.ndarray:
    """Second-order sections (n, 6) = [b0, b1, b2, 1, a1, a2] of a digital Butterworth low-pass
    of even ``order`` with cut-off ``fc`` (Hz) at sampling rate ``fs`` (Hz)."""
    if order < 2 or order % 2:
        raise ValueError(f"butter_sos: order must be even and >= 2, got {order}")
    if not 0 < fc < fs / 2:
        raise ValueError(f"butter_sos: need 0 < fc < fs / 2, got fc = {fc}, fs = {fs}")
    warped = 4.0 * np.tan(np.pi * (2.0 * fc / fs) / 2.0)  # scipy's pre-warping at its internal fs = 2
    p = -np.exp(1j * np.pi * np.arange(-order + 1, order, 2) / (2 * order)) * warped
    pz = (4.0 + p) / (4.0 - p)  # bilinear transform; every zero lands at z = -1
    k = float(np.real(warped**order / np.prod(4.0 - p)))
    upper = pz[pz.imag > 0]
    upper = upper[np.argsort(-np.abs(1.0 - np.abs(upper)))]  # farthest from the unit circle first
    sos = np.zeros((len(upper), 6))
    sos[:, 0], sos[:, 1], sos[:, 2], sos[:, 3] = 1.0, 2.0, 1.0, 1.0
    sos[:, 4], sos[:, 5] = -2.0 * upper.real, np.abs(upper) ** 2
    sos[0, :3] *= k
    return sos


def steady_state(sos) -> np.ndarray:
    """Initial states (n, 2) for which a unit step passes without a transient (scipy's sosfilt_zi)."""
    zi, scale = np.zeros((len(sos), 2)), 1.0
    for s, (b0, b1, b2, _, a1, a2) in enumerate(sos):
        B1, B2 = b1 - a1 * b0, b2 - a2 * b0
        z0 = (B1 + B2) / (1.0 + a1 + a2)
        zi[s] = scale * z0, scale * (B2 - a2 * z0)
        scale *= (b0 + b1 + b2) / (1.0 + a1 + a2)
    return zi


@functools.lru_cache(maxsize=16)
def _steady_state(sos: bytes, n: int) -> np.ndarray:
    """:func:`steady_state` of a design by its bytes (shared: not to be changed)."""
    return steady_state(np.frombuffer(sos).reshape(n, 6))


@kernel
def sosfilt(sos, x, zi, y):
    """y = the cascade of sections applied to x from states zi (updated), direct form II transposed."""
    for n in range(x.size):
        xc = x[n]
        for s in range(sos.shape[0]):
            xn = sos[s, 0] * xc + zi[s, 0]
            zi[s, 0] = sos[s, 1] * xc - sos[s, 4] * xn + zi[s, 1]
            zi[s, 1] = sos[s, 2] * xc - sos[s, 5] * xn
            xc = xn
        y[n] = xc


def sosfiltfilt(sos, x) -> np.ndarray:
    """Zero-phase filtering of x (1-D, longer than 3 (2 n_sections + 1) samples)."""
    x = np.ascontiguousarray(x, dtype=float)
    edge = 3 * (2 * len(sos) + 1)
    if x.size <= edge:
        raise ValueError(f"sosfiltfilt: the signal needs more than {edge} samples, got {x.size}")
    ext = np.concatenate([2 * x[0] - x[edge:0:-1], x, 2 * x[-1] - x[-2:-edge - 2:-1]])
    sos = np.ascontiguousarray(sos, dtype=float)
    zi = _steady_state(sos.tobytes(), len(sos))  # once per design: a verification filters ~700 channels a run
    y = np.empty_like(ext)
    jit.impl(sosfilt)(sos, ext, zi * ext[0], y)
    back = np.ascontiguousarray(y[::-1])
    jit.impl(sosfilt)(sos, back, zi * back[0], y)
    return y[::-1][edge:-edge].copy()


class CausalLowpass:
    """The same Butterworth run forward only, over columns ``cols`` of blocks of rows, its state carried from
    block to block (a live view cannot wait for the rest of the record); ``None`` without columns.

    >>> f = CausalLowpass([0], 1e-3)
    >>> y = np.concatenate([f(np.ones((50, 1))), f(np.ones((450, 1)))])[:, 0]
    >>> bool(abs(y[-1] - 1.0) < 1e-6), bool(y[0] < 0.01)   # a step settles to 1; it starts from rest
    (True, True)
    """

    def __init__(self, cols, dt, fc=30.0, order=4):
        self.cols = list(cols)
        self.sos = butter_sos(order, fc, 1.0 / dt) if self.cols and fc < 0.5 / dt else None
        self.zi = np.zeros((len(self.cols), order // 2, 2))

    def __call__(self, rows):
        if not self.cols:
            return None
        X = np.asarray(rows, dtype=float)[:, self.cols]
        if self.sos is None:
            return X
        Y = np.empty_like(X)
        for j in range(X.shape[1]):
            y = np.empty(len(X))
            sosfilt(self.sos, np.ascontiguousarray(X[:, j]), self.zi[j], y)
            Y[:, j] = y
        return Y
