"""The pieces the hybrid loop's discrete blocks share: checks of their parameters and inputs,
state copies, the input :class:`History`, and the :class:`LowPass` filter.

A block carries its ``dt`` and keeps its state in a dataclass of arrays with ``clone()``
(:func:`clone`), so it can be stepped from a saved state. The compensators
(:mod:`vbcs_mb.hybrid.compensators`), the band limit (:mod:`vbcs_mb.hybrid.bandlimit`) and the
controller (:mod:`vbcs_mb.hybrid.control`) all build on these.

>>> push(history([1.0], 3, rate=1.0, dt=0.5), [2.0]).past.ravel().tolist()   # newest first
[2.0, 1.0, 0.5]
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from scipy import signal

from ..errors import VbcsError

__all__ = ["positive", "vector", "clone", "History", "history", "push", "FilterState", "LowPass"]


def positive(name, v):
    if not (np.isfinite(v) and v > 0):
        raise VbcsError(f"{name} must be a positive number, got {v!r}")
    return float(v)


def vector(x, n, what):
    """x as a 1-D float array; of shape (n,) when the block was told its n."""
    x = np.atleast_1d(np.asarray(x, dtype=float))
    if n is not None and x.shape != (n,):
        raise VbcsError(f"{what} must have shape ({n},) for {n} actuators, got {x.shape}")
    return x


def clone(state):
    """Copy of a dataclass of arrays (deep enough: every field is an array)."""
    return replace(state, **{f.name: np.array(getattr(state, f.name)) for f in fields(state)})


@dataclass
class History:
    """past (m, n): the last m inputs, newest first."""

    past: np.ndarray

    def clone(self) -> "History":
        return clone(self)


def history(x0, m, rate=0.0, dt=0.0) -> History:
    """m inputs of the straight past x0 - j dt rate, j = 0..m-1 (all x0 when rate = 0)."""
    x0 = np.atleast_1d(np.asarray(x0, dtype=float))
    return History(x0[None, :] - np.arange(m)[:, None] * dt * np.asarray(rate, dtype=float))


def push(h: History, x) -> History:
    return History(np.concatenate([np.atleast_1d(np.asarray(x, dtype=float))[None, :], h.past[:-1]]))


@dataclass
class FilterState:
    z: np.ndarray  # (sections, 2, n): direct form II transposed delays

    def clone(self) -> "FilterState":
        return clone(self)


class LowPass:
    """Butterworth low-pass of ``order`` at ``fc`` (Hz), discretised by the bilinear transform
    with the cutoff prewarped (scipy.signal.butter), run as second-order sections.

    :meth:`group_delay` is its low-frequency delay: for H(z) = B(z)/A(z) at DC,
    dt (sum k b_k / sum b_k - sum k a_k / sum a_k), summed over the sections; the
    continuous order-2 filter has sqrt(2) / (2 pi fc) (11.25 ms at 20 Hz). Use it to delay
    the target the PID compares with (see :class:`Controller`), or add it to a
    compensator's delay when the filtered signal itself must track.

    >>> lp = LowPass(fc=20.0, dt=1e-3)
    >>> round(lp.group_delay() * 1e3, 3)
    11.239
    >>> lp.reset(np.ones(1)); lp(np.ones(1)).round(12).tolist()   # starts at rest at x0
    [1.0]
    """

    def __init__(self, fc, dt=1e-3, order=2, n=None):
        self.dt, self.fc = positive("filter dt", dt), positive("filter fc", fc)
        if not self.fc < 0.5 / self.dt:
            raise VbcsError(f"filter fc = {fc} Hz must be below the Nyquist frequency {0.5 / self.dt:g} Hz")
        if int(order) != order or order < 1:
            raise VbcsError(f"filter order must be a positive integer, got {order!r}")
        self.order, self.n = int(order), n
        self.sos = signal.butter(self.order, self.fc, btype="low", fs=1.0 / self.dt, output="sos")
        self.state = None

    def group_delay(self) -> float:
        """Group delay at DC (s)."""
        k = np.arange(3)
        b, a = self.sos[:, :3], self.sos[:, 3:]
        return float(self.dt * np.sum(b @ k / b.sum(1) - a @ k / a.sum(1)))

    def reset(self, x0=0.0, rate=0.0, keep=0):
        """At rest at x0, or (rate != 0) having filtered the straight past x0 - j dt rate, j >= 0,
        for ever (simulated from rest over 15 / fc s, when the slowest pole has decayed below
        e^-40); returns the last ``keep`` outputs, newest first, shape (keep, n) (None if keep = 0)."""
        x0 = np.atleast_1d(np.asarray(x0, dtype=float))
        rate = np.broadcast_to(np.asarray(rate, dtype=float), x0.shape)
        zi = signal.sosfilt_zi(self.sos)  # (sections, 2), steady state for a unit input
        if not np.any(rate):
            self.state = FilterState(zi[:, :, None] * x0[None, None, :])
            return np.tile(x0, (int(keep), 1)) if keep else None
        j = np.arange(int(np.ceil(15.0 / (self.fc * self.dt))) + int(keep), -1, -1)
        xs = x0[None, :] - j[:, None] * self.dt * rate[None, :]  # oldest first, ends at x0
        y, z = signal.sosfilt(self.sos, xs, axis=0, zi=zi[:, :, None] * xs[0][None, None, :])
        self.state = FilterState(z)
        return y[::-1][: int(keep)].copy() if keep else None

    def __call__(self, x) -> np.ndarray:
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if self.state is None:
            self.reset(x)
        if self.state.z.shape[2] != x.size:
            raise VbcsError(f"filter input has {x.size} channels, its state {self.state.z.shape[2]}: "
                            "reset it, or use one filter per signal")
        z = self.state.z.copy()
        y = x
        for i, (b0, b1, b2, _, a1, a2) in enumerate(self.sos):
            xi = y
            y = b0 * xi + z[i, 0]
            z[i, 0] = b1 * xi - a1 * y + z[i, 1]
            z[i, 1] = b2 * xi - a2 * y
        self.state = FilterState(z)
        return y

    step = __call__

    def step_pair(self, disp, force) -> tuple[np.ndarray, np.ndarray]:
        """Filter a displacement and a force vector together (one state of 2 n channels)."""
        y = self(np.concatenate([vector(disp, self.n, "disp"), vector(force, self.n, "force")]))
        return y[: y.size // 2], y[y.size // 2 :]
