"""Delay compensators of the hybrid loop: what to command so the actuator achieves the target.

Every compensator has ``step(target, measured=None) -> command`` (only :class:`Adaptive`
uses ``measured``), ``reset(x0[, rate])`` and a dataclass ``state`` with ``clone()``;
:func:`vbcs_mb.hybrid.control.make_compensator` builds one by name, and
:class:`~vbcs_mb.hybrid.control.Controller` chains it with the PID and the filter (see that
module for the loop's arrangement and the delay to compensate). Exact, they ask what 1/T
asks at every frequency; with ``band=B`` they invert the actuator only up to B Hz
(:mod:`~vbcs_mb.hybrid.bandlimit`).

>>> c = Polynomial(order=2, delay=1e-3, dt=1e-3)
>>> c.weights.tolist()                      # x_{k+1} = 3 x_k - 3 x_{k-1} + x_{k-2}
[3.0, -3.0, 1.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P

from ..errors import VbcsError
from .blocks import History, history, positive, push, vector

__all__ = ["lagrange_weights", "NoCompensation", "Polynomial", "Inverse", "Adaptive", "AdaptiveState"]

def lagrange_weights(s, order, deriv=0) -> np.ndarray:
    """Weights c_j, j = 0..order, with sum_j c_j x_{k-j} = p^(deriv)(s) dt^deriv, where p is the
    polynomial of degree ``order`` through (t_k - j dt, x_{k-j}) and s = (t - t_k) / dt.

    Exact Lagrange coefficients, any real s (s > 0 extrapolates ahead):
    l_j(s) = prod_{m != j} (s + m) / (m - j).

    >>> lagrange_weights(0.5, 1).tolist()              # half a step ahead, linear
    [1.5, -0.5]
    >>> (6 * lagrange_weights(0.0, 3, deriv=1)).round(12).tolist()   # x' dt, 3rd order
    [11.0, -18.0, 9.0, -2.0]
    >>> lagrange_weights(0.0, 3, deriv=2).round(12).tolist()           # x'' dt^2, 2nd order
    [2.0, -5.0, 4.0, -1.0]
    """
    if int(order) != order or order < 0:
        raise VbcsError(f"polynomial order must be an integer >= 0, got {order!r}")
    c = np.empty(order + 1)
    for j in range(order + 1):
        others = [m for m in range(order + 1) if m != j]
        lj = P.polyfromroots([-m for m in others]) / np.prod([m - j for m in others])
        c[j] = P.polyval(s, P.polyder(lj, deriv))
    return c


# ------------------------------------------------------------- compensators

class _Stencil:
    """A compensator that outputs weights @ (the last len(weights) targets)."""

    weights: np.ndarray
    dt: float

    def reset(self, x0=0.0, rate=0.0) -> None:
        self.state = history(x0, self.weights.size, rate, self.dt)

    def response(self, f) -> np.ndarray:
        """sum_j c_j e^{-i 2 pi f j dt}: the gain of the stencil at f (Hz)."""
        f = np.atleast_1d(np.asarray(f, dtype=float))
        return np.exp(-2j * np.pi * f[:, None] * self.dt * np.arange(self.weights.size)[None, :]) @ self.weights

    def step(self, target, measured=None) -> np.ndarray:
        target = vector(target, self.n, "target")
        if self.state is None:
            self.reset(target)
        self.state = push(self.state, target)
        return self.weights @ self.state.past


class NoCompensation(_Stencil):
    """command = target.

    >>> NoCompensation(1e-3).step(np.array([0.5])).tolist()
    [0.5]
    """

    def __init__(self, dt=1e-3, n=None):
        self.dt, self.weights, self.n, self.state = positive("compensator dt", dt), np.ones(1), n, None


class Polynomial(_Stencil):
    """Horiuchi et al. (1999) polynomial extrapolation: command = p(t_k + delay), p of degree
    ``order`` through the last order + 1 targets (exact Lagrange weights, non-integer
    delay / dt allowed). Reproduces polynomial targets of that degree exactly; for a smooth
    target the error is O(dt^(order+1)) times the (order+1)-th derivative (times
    prod_{m=0..order} (s + m) / (order+1)!, s = delay/dt: 2.6e3 for order 3 and s = 14.3).
    The weights are large (sum |c_j| = 5.2e3 below) and so is the gain far from DC: over
    14.29 ms at dt = 1 ms it is 2.1 / 11.5 / 28 at 20 / 50 / 79 Hz for order 2 and
    1.2 / 18.7 / 75 for order 3. Keep it for smooth targets (a rough track's contact
    displacement is not one: 79 Hz is 2.83 cycles/m at 100 km/h).

    >>> Polynomial(order=3, delay=14.3e-3, dt=1e-3).weights.round(2).tolist()
    [719.07, -2016.23, 1892.53, -594.38]
    """

    def __init__(self, order=3, delay=0.0, dt=1e-3, n=None):
        self.dt, self.order, self.delay, self.n = positive("compensator dt", dt), order, float(delay), n
        if not np.isfinite(self.delay):
            raise VbcsError(f"compensated delay must be a number of seconds, got {delay!r}")
        self.weights, self.state = lagrange_weights(self.delay / self.dt, order), None


class Inverse(_Stencil):
    """Inverse compensation of Eq. (15) (after Chen & Ricles 2009): command = 1/T(s) target.

    1/T(s) = e^{tau s} (1 + a1 s + a2 s^2),  a1 = 2 xi / w,  a2 = 1 / w^2, and the hold plus
    end-of-step sample of the ActuatorBank add a lead e^{-s dt/2}, so the command is

        command_k = q(lead) + a1 q'(lead) + a2 q''(lead),   lead = tau - dt/2,

    q the polynomial of degree ``order`` through the last order + 1 targets (backward
    differences): for order 3, q' = (11 x_k - 18 x_{k-1} + 9 x_{k-2} - 2 x_{k-3}) / 6 dt and
    q'' = (2 x_k - 5 x_{k-1} + 4 x_{k-2} - x_{k-3}) / dt^2 at lead = 0. The rational part is
    inverted exactly; the errors are those of the differences, O(dt^order) in q' and
    O(dt^(order-1)) in q'' (times a1, a2), and of reading the hold as a pure dt/2 lead,
    whose gain is sinc(W dt / 2) = 1 - (W dt)^2 / 24 at frequency W (7e-6 at 2 Hz, 1 ms).
    Its gain is that of 1/T: 1.9 / 4.8 / 9.8 at 20 / 50 / 79 Hz (1/|T| = 1.9 / 4.7 / 8.5),
    the command the actuator needs, so command rates grow accordingly.

    >>> inv = Inverse(1.5, 210.0, 0.5e-3, 1e-3)      # lead = 0 at the paper's values
    >>> round(inv.a1 * 1e3, 4), round(inv.a2 * 1e6, 3), inv.lead
    (14.2857, 22.676, 0.0)
    >>> inv.weights.round(3).tolist()
    [72.542, -156.236, 112.132, -27.438]
    """

    def __init__(self, xi=1.5, w=210.0, tau=0.5e-3, dt=1e-3, order=3, n=None):
        self.dt, self.n = positive("compensator dt", dt), n
        w, xi = positive("inverse w", w), positive("inverse xi", xi)
        self.a1, self.a2, self.lead = 2.0 * xi / w, 1.0 / (w * w), float(tau) - 0.5 * self.dt
        if order < 2:
            raise VbcsError(f"inverse compensation needs order >= 2 (a second derivative), got {order!r}")
        s = self.lead / self.dt
        self.weights = (
            lagrange_weights(s, order)
            + self.a1 / self.dt * lagrange_weights(s, order, 1)
            + self.a2 / self.dt**2 * lagrange_weights(s, order, 2)
        )
        self.state = None

    def response(self, f) -> np.ndarray:
        """The ideal inverse e^{lead s} (1 + a1 s + a2 s^2), s = i 2 pi f (what the stencil approximates)."""
        s = 2j * np.pi * np.atleast_1d(np.asarray(f, dtype=float))
        return np.exp(self.lead * s) * (1.0 + self.a1 * s + self.a2 * s * s)


@dataclass
class AdaptiveState:
    target: History  # last targets
    measured: History  # last measured displacements
    u_prev: np.ndarray  # (n,) the command issued at the previous step
    R: np.ndarray  # (n, 3, 3) forgetting-weighted normal matrix of the scaled regressors
    r: np.ndarray  # (n, 3) forgetting-weighted right-hand side
    a: np.ndarray  # (n, 3) current coefficients a0 (-), a1 (s), a2 (s^2)
    k: int = 0  # steps since the reset
    origin: np.ndarray = None  # (n,) the position at the reset; the fit works on deviations from it
    filt: object = None  # band-limited: the target low-pass' FilterState (then ``target`` is filtered)

    def clone(self) -> "AdaptiveState":
        return AdaptiveState(self.target.clone(), self.measured.clone(), self.u_prev.copy(), self.R.copy(),
                             self.r.copy(), self.a.copy(), self.k, self.origin.copy(),
                             self.filt.clone() if self.filt else None)


class Adaptive:
    """Adaptive time-series compensator (Chae, Kazemibidokhti & Ricles 2013):

        command_k = x0 + a0 (x_k - x0) + a1 x'_k + a2 x''_k   (x the target; x', x'' by the order-3
                                                   backward differences of :class:`Inverse`)

    with (a0, a1, a2) re-estimated every step by least squares over the recent past: the
    issued command u_j regressed on the measured displacement m_j (its response, sampled at
    the end of step j) and its differences, u_j - x0 ~ a0 (m_j - x0) + a1 m'_j + a2 m''_j
    (x0 the position at the reset: a static offset carries no information on the gain, and
    a gain error then does not scale it), so the fit is
    the plant's inverse and a1 / a0 its lag (14.29 ms for the paper's actuator at dt = 1 ms).
    Past samples are weighted by lambda^age, lambda = 1 - dt / memory (``memory`` s, the
    effective window); a ridge of relative size ``ridge`` pulls the estimate towards
    ``a_init`` (nothing is learnt from a constant or zero signal: the fit stays at a_init),
    and each coefficient is clipped to ``bounds`` (defaults: gain 0.8-1.25, lag 0-100 ms,
    a2 within +-1e-3 s^2). For the first ``settle`` seconds after a reset (default 0.1 s)
    the coefficients stay at a_init while the data accumulate: a fit to a handful of
    samples is ill-posed and would swing between the bounds. The regressors are scaled by (1, T0, T0^2), T0 = 10 ms, to keep
    the 3x3 systems well conditioned. ``measured`` must be the unfiltered displacement
    (a filter's lag would be learnt as plant lag) and the fit assumes the command issued is
    this block's output (no PID added, the default).

    ``band`` > 0 (Hz) band-limits the command (:mod:`~vbcs_mb.hybrid.bandlimit`): x' and x''
    become Q_j F x, the target low-passed at 3 x band and differentiated by 3-tap stencils
    fitted to (i 2 pi f)^j over 0..band, and the compensation (the command less the target)
    is faded in over ``fade`` s. As a
    jump of the coefficients is a jump of the command (delta a1 x'), they then also follow
    the fit through a first-order lag of ``smooth`` s (0.1 s): when the first motion
    arrives (Case 2's span entries) a fit to a few samples swings to the bounds for ~30 ms.

    >>> ad = Adaptive(dt=1e-3); ad.reset(np.zeros(2)); ad.state.a.tolist()
    [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    >>> Adaptive(dt=1e-3, band=6.0).Dx.round(1).tolist()[1]     # the band-limited x' stencil
    [18212.7, -35575.5, 17362.8]
    """

    T0 = 0.01  # s, scale of the regressors

    def __init__(self, dt=1e-3, memory=1.0, ridge=1e-6, a_init=(1.0, 0.0, 0.0),
                 bounds=((0.8, 1.25), (0.0, 0.1), (-1e-3, 1e-3)), settle=0.1, n=None, band=0.0, fade=0.02,
                 smooth=0.1):
        self.dt, self.memory = positive("compensator dt", dt), positive("adaptive memory", memory)
        self.n = n
        self.n_settle = int(round(float(settle) / self.dt))
        self.lam, self.ridge = 1.0 - min(self.dt / self.memory, 1.0), float(ridge)
        self.a_init, self.bounds = np.asarray(a_init, dtype=float), np.asarray(bounds, dtype=float)
        if self.a_init.shape != (3,) or self.bounds.shape != (3, 2):
            raise VbcsError("adaptive a_init must be 3 numbers and bounds 3 (low, high) pairs")
        self.scale = np.array([1.0, self.T0, self.T0**2])
        self.D = np.stack([lagrange_weights(0.0, 3, k) / self.dt**k for k in range(3)])  # (3, 4)
        self.lowpass, self.Dx, self.fade_steps, self.beta = None, self.D, 0, 1.0  # Dx: on the target's history
        if band:
            from .bandlimit import TAPS, band_lowpass, fit_taps

            self.lowpass = band_lowpass(band, self.dt, n)
            self.Dx = np.stack([fit_taps(lambda f, j=j: (2j * np.pi * f) ** j, band, self.dt, self.lowpass.sos, TAPS,
                                         direct=0.0) for j in range(3)])  # row 0 unused: x itself, unfiltered
            self.fade_steps = max(1, int(round(float(fade) / self.dt)))
            self.beta = min(self.dt / float(smooth), 1.0) if smooth else 1.0
        self.state = None

    @property
    def delay_estimate(self) -> np.ndarray:
        """a1 / a0 per actuator (s): the lag being compensated."""
        return self.state.a[:, 1] / self.state.a[:, 0]

    def reset(self, x0=0.0, rate=0.0) -> None:
        x0 = np.atleast_1d(np.asarray(x0, dtype=float))
        n, m = x0.size, self.Dx.shape[1]
        target, filt = history(x0, m, rate, self.dt), None
        if self.lowpass is not None:
            target, filt = History(self.lowpass.reset(x0, rate, keep=m)), self.lowpass.state
        self.state = AdaptiveState(target, history(x0, 4, rate, self.dt), x0.copy(), np.zeros((n, 3, 3)),
                                   np.zeros((n, 3)), np.tile(self.a_init, (n, 1)), 0, x0.copy(), filt)

    def _fit(self, R, r):
        """Ridge least squares towards a_init, in scaled variables, then clipped to the bounds."""
        n = R.shape[0]
        lam = self.ridge * np.trace(R, axis1=1, axis2=2) / 3.0 + 1e-300
        prior = self.a_init / self.scale
        M = R + lam[:, None, None] * np.eye(3)
        b = r + lam[:, None] * prior
        a = np.linalg.solve(M, b[:, :, None])[:, :, 0] * self.scale
        return np.clip(a, self.bounds[:, 0], self.bounds[:, 1]).reshape(n, 3)

    def step(self, target, measured) -> np.ndarray:
        if measured is None:
            raise VbcsError("the adaptive compensator needs the measured displacement: step(target, measured)")
        target, measured = vector(target, self.n, "target"), vector(measured, self.n, "measured")
        if self.state is None:
            self.reset(measured)
        s = self.state
        m_hist = push(s.measured, measured)
        x0 = s.origin
        phi = (self.D @ (m_hist.past - x0)).T * self.scale  # (n, 3) scaled regressors
        R = self.lam * s.R + phi[:, :, None] * phi[:, None, :]
        r = self.lam * s.r + phi * (s.u_prev - x0)[:, None]
        a = s.a + self.beta * (self._fit(R, r) - s.a) if s.k >= self.n_settle else s.a
        filt = None
        if self.lowpass is not None:
            self.lowpass.state = s.filt
            x_hist, filt = push(s.target, self.lowpass(target)), self.lowpass.state
        else:
            x_hist = push(s.target, target)
        terms = (self.Dx @ (x_hist.past - x0)).T  # (n, 3): x - x0, x', x''
        if self.lowpass is not None:
            from .bandlimit import fade_in

            terms[:, 0] = target - x0  # beyond the band the command is then a0 (x - x0) + x0
            u = x0 + terms[:, 0] + fade_in(s.k + 1, self.fade_steps) * np.sum(
                (a - [1.0, 0.0, 0.0]) * terms, axis=1)
        else:
            u = x0 + np.sum(a * terms, axis=1)
        self.state = AdaptiveState(x_hist, m_hist, u.copy(), R, r, a, s.k + 1, x0, filt)
        return u
