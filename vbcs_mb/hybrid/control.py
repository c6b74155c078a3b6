"""The controller of paper Fig. 1: delay compensation + PID + filter, discrete at dt.

Loop arrangement (one step k, all arrays vectorised over n actuators):

    command_k = compensator(target_k) + PID(e_k),   e_k = target(t_k - g) - lowpass(measured_{k-1})

``target_k`` is what the numerical substructure wants achieved at t_{k+1};
``measured_{k-1}`` is what the lab measured at t_k (the end of the previous step), so
the error compares it with the target of that same instant, delayed by the filter's
low-frequency group delay g when the measurement is filtered (the filtered signal lags
by g; comparing it with the undelayed target would make the PID fight a lag that is
only in the filter). :class:`Controller` chains the blocks this way. The PID's
default kp = ki = kd = 0 gives pure feed-forward, as the virtual actuator model already
contains its inner servo loop. A compensator that tracks a filtered signal (rather
than the true displacement) instead adds g to the delay it compensates.

Compensators all have ``step(target, measured=None) -> command``; only
:class:`Adaptive` uses ``measured``. For :class:`~vbcs_mb.hybrid.lab.actuator.ActuatorModel`
the delay to compensate is its ``lag`` = 2 xi / w + tau - dt/2 (14.29 ms at the paper's
values and dt = 1 ms; see that module for the dt/2). Exact, these compensators ask what
1/T asks at every frequency (up to 9.3 m/s on a rough track); ``make_compensator(...,
band=B)`` and ``Adaptive(band=B)`` invert the actuator only up to B Hz
(:mod:`~vbcs_mb.hybrid.bandlimit`, docs/actuators.md), which ``vbcs hybrid`` does by default.

Every block carries its ``dt``, keeps its state in a dataclass ``state`` with
``clone()``, and starts with ``reset(x0)`` (histories filled with x0, i.e. at rest; or
``reset(x0, rate)``: on the straight past x0 - j dt rate);
without a reset the first input fills them, so a loop starting from a loaded, non-zero
position does not see a step from zero (which an extrapolator would amplify ~1e3
times). The optional ``n`` only checks that inputs have shape (n,).

>>> c = make_compensator("polynomial", order=2, delay=1e-3, dt=1e-3)
>>> c.weights.tolist()                      # x_{k+1} = 3 x_k - 3 x_{k-1} + x_{k-2}
[3.0, -3.0, 1.0]
>>> c.reset(np.zeros(1)); [float(c.step(np.array([v]))[0]) for v in (1.0, 4.0, 9.0)]
[3.0, 9.0, 16.0]
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np

from ..errors import VbcsError
from .blocks import History, LowPass, clone, history, positive, push, vector
from .compensators import Adaptive, Inverse, NoCompensation, Polynomial
from .names import BAND_LIMITED

__all__ = ["PID", "Controller", "COMPENSATORS", "make_compensator", "LoopController"]


# ---------------------------------------------------------------------- PID

@dataclass
class PIDState:
    integral: np.ndarray  # sum of e dt (m s)
    e_prev: np.ndarray  # last error (m)

    def clone(self) -> "PIDState":
        return clone(self)


class PID:
    """u_k = kp e_k + ki sum_{i<=k} e_i dt + kd (e_k - e_{k-1}) / dt (rectangle-rule integral,
    backward-difference derivative). Default all zero: pure feed-forward.

    >>> pid = PID(kp=2.0, ki=10.0, dt=0.1); pid.reset(np.zeros(1))
    >>> [float(pid(np.array([1.0]))[0]) for _ in range(3)]   # 2 + 10 * 0.1 k
    [3.0, 4.0, 5.0]
    """

    def __init__(self, kp=0.0, ki=0.0, kd=0.0, dt=1e-3, n=None):
        self.kp, self.ki, self.kd, self.dt = float(kp), float(ki), float(kd), positive("PID dt", dt)
        self.n, self.state = n, None

    def reset(self, x0=0.0, rate=0.0) -> None:
        z = np.zeros_like(np.atleast_1d(np.asarray(x0, dtype=float)))
        self.state = PIDState(z.copy(), z.copy())

    def __call__(self, error) -> np.ndarray:
        e = vector(error, self.n, "PID error")
        if self.state is None:
            self.reset(np.zeros_like(e))
        s = self.state
        integral = s.integral + e * self.dt
        u = self.kp * e + self.ki * integral + self.kd * (e - s.e_prev) / self.dt
        self.state = PIDState(integral, e.copy())
        return u

    step = __call__


# ------------------------------------------------------------------- filter

# --------------------------------------------------------------- the chain

@dataclass
class ControllerState:
    targets: History  # the last targets, enough to interpolate target(t_k - g)

    def clone(self) -> "ControllerState":
        return ControllerState(self.targets.clone())


class Controller:
    """Fig. 1 as one block: ``step(target_k, measured_{k-1}) -> command_k`` (module doc).

    e_k = target(t_k - g) - lowpass(measured_{k-1}): the target of the instant the
    measurement was taken, t_k, delayed by g = lowpass.group_delay() (0 without a filter),
    linearly interpolated between stored targets. All blocks must share one dt.
    """

    def __init__(self, compensator, pid=None, lowpass=None):
        self.compensator, self.pid, self.lowpass = compensator, pid or PID(dt=compensator.dt), lowpass
        dts = {type(b).__name__: b.dt for b in (compensator, self.pid, lowpass) if b is not None}
        if len(set(dts.values())) > 1:
            raise VbcsError(f"controller blocks must share one dt, got {dts}")
        self.dt = compensator.dt
        self.g = lowpass.group_delay() if lowpass is not None else 0.0
        q = 1.0 + self.g / self.dt  # the target of t_k - g is q steps behind target_k
        self._i, self._w = int(np.floor(q)), q - np.floor(q)
        self.state = None

    def reset(self, x0=0.0, rate=0.0) -> None:
        """Every block on the straight past x0 - j dt rate (at rest when rate = 0), as if the
        loop had tracked it for ever: a loop that starts moving does not see a step."""
        for b in (self.compensator, self.pid, self.lowpass):
            if b is not None:
                b.reset(x0, rate)
        self.state = ControllerState(history(x0, self._i + 2, rate, self.dt))

    def step(self, target, measured) -> np.ndarray:
        if self.state is None:
            self.reset(measured)
        targets = push(self.state.targets, target)
        self.state = ControllerState(targets)
        past = targets.past
        reference = (1.0 - self._w) * past[self._i] + self._w * past[self._i + 1]
        m = self.lowpass(measured) if self.lowpass is not None else np.asarray(measured, dtype=float)
        ff = self.compensator.step(target, measured)
        return ff + self.pid(reference - m)


# ------------------------------------------------------------------ factory

COMPENSATORS = {"none": NoCompensation, "polynomial": Polynomial, "inverse": Inverse, "adaptive": Adaptive}
SHARED = ("n", "dt", "delay", "order", "xi", "w", "tau", "band")  # may be passed to every compensator


def make_compensator(name, **params):
    """A compensator by name: "none" | "polynomial" | "inverse" | "adaptive", params to its class.

    The shared names (n, dt, delay, order, xi, w, tau, band) are dropped when that compensator
    does not take them, so one call can serve every name; any other unknown name raises.
    ``band`` > 0 (Hz) band-limits polynomial and inverse compensation
    (:class:`~vbcs_mb.hybrid.bandlimit.BandLimited` around the exact one's ``response``) and
    adaptive compensation (its ``band``); "none" has nothing to limit.

    >>> type(make_compensator("inverse", dt=1e-3, band=6.0)).__name__
    'BandLimited'

    >>> make_compensator("none", dt=1e-3, delay=14.3e-3, xi=1.5).dt
    0.001
    >>> make_compensator("none", dleay=1.0)
    Traceback (most recent call last):
    ...
    vbcs_mb.errors.VbcsError: compensator 'none' takes no parameter 'dleay'; it takes: dt, n

    >>> make_compensator("smith")
    Traceback (most recent call last):
    ...
    vbcs_mb.errors.VbcsError: unknown compensator 'smith'; allowed: 'none', 'polynomial', 'inverse', 'adaptive'
    """
    if name not in COMPENSATORS:
        allowed = ", ".join(repr(k) for k in COMPENSATORS)
        raise VbcsError(f"unknown compensator {name!r}; allowed: {allowed}")
    cls = COMPENSATORS[name]
    takes = inspect.signature(cls).parameters
    for k in params:
        if k not in takes and k not in SHARED:
            raise VbcsError(f"compensator {name!r} takes no parameter {k!r}; it takes: {', '.join(takes)}")
    band = params.pop("band", 0.0) if "band" not in takes else 0.0
    comp = cls(**{k: v for k, v in params.items() if k in takes})
    if band and name in BAND_LIMITED:
        from .bandlimit import BandLimited

        return BandLimited(comp.response, comp.dt, band, comp.n)
    return comp


# ------------------------------------------------------------ the loop's controller

class LoopController:
    """Fig. 1's controller as the hybrid loop uses it: :class:`Controller` (delay compensation +
    PID on the tracking error) and the filter on the measured displacements and forces that go
    back to the numerical substructure.

    ``cfg``: the test's :class:`~vbcs_mb.hybrid.config.HybridConfig`; ``design``: a
    :class:`~vbcs_mb.hybrid.design.Design` (band, notches, taps) for the compensator instead of
    ``cfg``'s; ``lag``: the actuator model's low-frequency lag
    (s) at this loop's timing (``ActuatorModel.lag`` = 2 xi / w + tau - dt / 2). The
    compensated delay ("auto") is that lag plus the filter's group delay: the command then
    leads by what the actuator and the filter together lag.
    """

    def __init__(self, n: int, cfg, dt: float, lag: float, design=None):
        fc = cfg.filter_hz
        self.filters = (LowPass(fc, dt, n=n), LowPass(fc, dt, n=n)) if fc > 0 else None
        delay = cfg.compensation_delay
        if delay == "auto":
            delay = lag + (self.filters[0].group_delay() if self.filters else 0.0)
        self.delay = delay
        band = cfg.compensation_band_hz
        params = dict(n=n, dt=dt, delay=delay, xi=cfg.actuator_xi, w=cfg.actuator_w, tau=cfg.actuator_tau,
                      band=band)
        if cfg.compensation == "polynomial":
            params["order"] = cfg.compensation_order
        if cfg.compensation == "adaptive" and band:  # start from the model's inverse
            params["a_init"] = (1.0, lag, 1.0 / cfg.actuator_w ** 2)
        if design is not None:  # designed on the identified plant (:mod:`~vbcs_mb.hybrid.design`)
            from .bandlimit import BandLimited
            from .compensators import NoCompensation

            comp = (BandLimited(None, dt, design.band, n, notches=design.notches, weights=design.weights)
                    if design.band > 0 else NoCompensation(dt, n))
        else:
            comp = make_compensator(cfg.compensation, **params)
        pid = PID(cfg.pid_kp, cfg.pid_ki, cfg.pid_kd, dt, n=n)
        self.ctl = Controller(comp, pid, LowPass(fc, dt, n=n) if fc > 0 else None)
        self.preview = None  # the track's preview (:class:`~.preview.Preview`): added to step k's command

    def prime(self, x0, rate0) -> None:
        """Put the controller on the straight past x0 - j dt rate0, tracked for ever (a smooth start)."""
        self.ctl.reset(x0, rate0)

    def command(self, target, meas, k=None):
        """Step ``k``'s command (k >= 1: the test's steps from its start; the preview's index)."""
        u = self.ctl.step(target, meas)
        return u if self.preview is None or k is None else u + self.preview.at(k)

    def measured(self, disp, force):
        if self.filters is None:
            return disp, force
        return self.filters[0](disp), self.filters[1](force)
