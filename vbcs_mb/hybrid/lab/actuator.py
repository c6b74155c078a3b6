"""Servo-hydraulic actuator model of the paper, Eq. (15), discretised exactly.

    T(s) = w^2 e^{-tau s} / (s^2 + 2 xi w s + w^2)

The paper's values xi = 1.5, w = 210 rad/s, tau = 0.5 ms make it overdamped, with
poles p = -xi w +- w sqrt(xi^2 - 1) = -80.2 and -549.8 rad/s, DC gain 1 and a
low-frequency lag (group delay at s -> 0) of 2 xi / w + tau = 14.29 + 0.5 = 14.79 ms.

Discretisation (an :class:`ActuatorBank` at ``dt``). Step k holds the command u_k
over [t_k, t_k + dt) (zero-order hold) and returns the displacement at t_{k+1}.
With the state z = (x, x') and

    z' = A z + B u(t - tau),   A = [[0, 1], [-w^2, -2 xi w]],   B = [0, w^2],

split tau = (d + f) dt, d integer, 0 <= f < 1. The delayed input is then u_{k-d-1}
on [t_k, t_k + f dt) and u_{k-d} on [t_k + f dt, t_{k+1}), so integrating exactly
over the two sub-intervals (the modified z-transform construction) gives

    z_{k+1} = Phi(dt) z_k + Phi((1-f) dt) Gamma(f dt) u_{k-d-1} + Gamma((1-f) dt) u_{k-d},
    Phi(h) = e^{A h},   Gamma(h) = int_0^h e^{A s} ds B,

both from one matrix exponential of [[A, B], [0, 0]] h. The samples equal the
continuous response to the held command to round-off, for any tau (tests check
1e-9 against :func:`step_response`).

Lag of the discrete chain: the hold advances a slowly varying command by dt/2 in the
mean and the end-of-step sample shifts it by dt, so the sequence achieved[k] lags
command[k] by 2 xi / w + tau - dt/2 = 14.29 ms at dt = 1 ms (:attr:`ActuatorModel.lag`;
the exact DC lag of the samples, sum_{k>=1} (1 - s(t_k)) dt, differs from it by 0.03 us
at tau = 0.5 ms and 0.3 us at 2.3 ms). A loop that sends, in step k, the target for t_{k+1}
sees exactly this lag between achieved and target.

>>> act = ActuatorModel(xi=1.5, w=210.0, tau=0.5e-3, dt=1e-3, n=1)
>>> act.d, act.f                      # tau = (0 + 0.5) dt
(0, 0.5)
>>> [round(float(p), 1) for p in continuous_poles(1.5, 210.0)]
[-80.2, -549.8]
>>> [round(float(p), 5) for p in act.discrete_poles()]   # e^{p dt}
[0.92292, 0.57707]
>>> round(act.lag * 1e3, 3)           # ms, achieved[k] behind command[k]
14.286
>>> act.reset(np.zeros(1))
>>> [round(float(act.step(np.ones(1))[0]), 6) for _ in range(3)]   # unit step
[0.004972, 0.03679, 0.085136]
>>> [round(float(y), 6) for y in step_response(np.array([1e-3, 2e-3, 3e-3]), 1.5, 210.0, 0.5e-3)]
[0.004972, 0.03679, 0.085136]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ...errors import VbcsError

__all__ = [
    "ActuatorState",
    "ActuatorModel",
    "continuous_poles",
    "state_space",
    "zoh",
    "split_delay",
    "discretise",
    "step_response",
    "square_wave",
]


# ------------------------------------------------------------------ the math

def _check(xi, w, tau, dt):
    for name, v in (("xi", xi), ("w", w), ("dt", dt)):
        if not (np.isfinite(v) and v > 0):
            raise VbcsError(f"actuator {name} must be a positive number, got {v!r}")
    if not (np.isfinite(tau) and tau >= 0):
        raise VbcsError(f"actuator tau must be a number of seconds >= 0, got {tau!r}")


def continuous_poles(xi, w) -> np.ndarray:
    """Poles of s^2 + 2 xi w s + w^2 (rad/s): -xi w -+ w sqrt(xi^2 - 1), complex if xi < 1."""
    r = w * np.sqrt(complex(xi * xi - 1.0))
    p = np.array([-xi * w + r, -xi * w - r])
    return p.real if abs(xi) >= 1 else p


def state_space(xi, w):
    """A (2x2), B (2,) of x'' + 2 xi w x' + w^2 x = w^2 u, state (x, x')."""
    A = np.array([[0.0, 1.0], [-w * w, -2.0 * xi * w]])
    B = np.array([0.0, w * w])
    return A, B


def zoh(A, B, h):
    """Phi = e^{A h} and Gamma = int_0^h e^{A s} ds B, from one exponential of [[A, B], [0, 0]] h.

    B is (n,) for one input or (n, m) for m inputs; Gamma has B's shape.
    """
    n = A.shape[0]
    B = np.asarray(B, dtype=float)
    cols = B.reshape(n, -1)
    M = np.zeros((n + cols.shape[1], n + cols.shape[1]))
    M[:n, :n], M[:n, n:] = A * h, cols * h
    E = expm(M)
    return E[:n, :n], E[:n, n:].reshape(B.shape)


def split_delay(tau, dt):
    """tau = (d + f) dt with integer d >= 0 and 0 <= f < 1 (f snapped to 0 within 1e-9)."""
    q = tau / dt
    d = int(np.floor(q + 1e-9))
    f = q - d
    return d, (0.0 if abs(f) < 1e-9 else float(f))


def discretise(xi, w, tau, dt):
    """(Phi, G1, G2, d): z_{k+1} = Phi z_k + G1 u_{k-d-1} + G2 u_{k-d} (exact, ZOH command)."""
    A, B = state_space(xi, w)
    d, f = split_delay(tau, dt)
    Phi, _ = zoh(A, B, dt)
    Phi2, G2 = zoh(A, B, (1.0 - f) * dt)
    _, Gf = zoh(A, B, f * dt)
    return Phi, Phi2 @ Gf, G2, d


def step_response(t, xi, w, tau):
    """Continuous response of Eq. (15) to a unit step at t = 0 (zero for t < tau).

    s(t') = 1 + (p2 e^{p1 t'} - p1 e^{p2 t'}) / (p1 - p2), t' = t - tau, with the
    poles p1, p2 (complex for xi < 1; the critically damped limit for xi = 1).

    >>> round(float(step_response(0.02, 1.5, 210.0, 0.5e-3)), 6)
    0.754991
    """
    t = np.asarray(t, dtype=float)
    tp = np.maximum(t - tau, 0.0)
    if abs(xi - 1.0) < 1e-6:
        s = 1.0 - np.exp(-w * tp) * (1.0 + w * tp)
    else:
        p1, p2 = continuous_poles(xi, w).astype(complex)
        s = (1.0 + (p2 * np.exp(p1 * tp) - p1 * np.exp(p2 * tp)) / (p1 - p2)).real
    return np.where(t > tau, s, 0.0)


def square_wave(t, period, amplitude):
    """+amplitude in the first half of each period (from t = 0), -amplitude in the second.

    >>> square_wave(np.array([0.0, 0.05, 0.1, 0.15, 0.2]) + 1e-4, 0.2, 2.0).tolist()
    [2.0, 2.0, -2.0, -2.0, 2.0]
    """
    phase = np.mod(np.asarray(t, dtype=float) / period, 1.0)
    return np.where(phase < 0.5, amplitude, -amplitude)


# --------------------------------------------------------------- the block

@dataclass
class ActuatorState:
    """z (n, 2): displacement (m) and velocity (m/s) per actuator; past (d + 1, n):
    the previous commands, newest first (u_{k-1}, ..., u_{k-d-1})."""

    z: np.ndarray
    past: np.ndarray

    def clone(self) -> "ActuatorState":
        return ActuatorState(self.z.copy(), self.past.copy())


class ActuatorModel:
    """n identical actuators of Eq. (15) at step dt (an ActuatorBank); see the module doc.

    The state lives in :attr:`state` (an :class:`ActuatorState`); :meth:`advance` is the
    pure step (state in, state out), :meth:`step` the ActuatorBank one.
    """

    def __init__(self, xi=1.5, w=210.0, tau=0.5e-3, dt=1e-3, n=1):
        _check(xi, w, tau, dt)
        if int(n) != n or n < 1:
            raise VbcsError(f"actuator count n must be a positive integer, got {n!r}")
        self.xi, self.w, self.tau, self.dt, self.n = float(xi), float(w), float(tau), float(dt), int(n)
        self.d, self.f = split_delay(self.tau, self.dt)
        self.Phi, self.G1, self.G2, _ = discretise(self.xi, self.w, self.tau, self.dt)
        self.state = self.initial_state(np.zeros(self.n))

    @property
    def lag(self) -> float:
        """Low-frequency lag (s) of achieved[k] behind command[k]: 2 xi / w + tau - dt/2."""
        return 2.0 * self.xi / self.w + self.tau - 0.5 * self.dt

    def discrete_poles(self) -> np.ndarray:
        """Eigenvalues of Phi = e^{p dt} (the delay adds d + 1 poles at z = 0, or d if f = 0)."""
        return np.sort(np.linalg.eigvals(self.Phi))[::-1]

    def _vector(self, a, what):
        a = np.broadcast_to(np.asarray(a, dtype=float), (self.n,)) if np.ndim(a) == 0 else np.asarray(a, float)
        if a.shape != (self.n,):
            raise VbcsError(f"{what} must have shape ({self.n},) for {self.n} actuators, got {a.shape}")
        return a

    def initial_state(self, achieved0) -> ActuatorState:
        """At rest at achieved0, having been commanded achieved0 for ever."""
        x0 = self._vector(achieved0, "achieved0")
        z = np.zeros((self.n, 2))
        z[:, 0] = x0
        return ActuatorState(z, np.tile(x0, (self.d + 1, 1)))

    def advance(self, state: ActuatorState, command) -> tuple[ActuatorState, np.ndarray]:
        """One step under the held command: (new state, displacement at the end of the step)."""
        u = self._vector(command, "command")
        seq = np.concatenate([u[None, :], state.past])  # seq[j] = u_{k-j}
        z = state.z @ self.Phi.T + np.outer(seq[self.d + 1], self.G1) + np.outer(seq[self.d], self.G2)
        return ActuatorState(z, seq[: self.d + 1].copy()), z[:, 0].copy()

    def reset(self, achieved0) -> None:
        self.state = self.initial_state(achieved0)

    def step(self, command) -> np.ndarray:
        self.state, x = self.advance(self.state, command)
        return x
