"""Step-by-step integrators for ``M a + C v + K u = f(t, u, v)`` with constant banded M, C, K.

``f`` carries everything time-varying (the moving wheel contacts); the constant
matrices are factored once. Each integrator keeps its state in a :class:`State`
(u, v, a and its own extras) and advances it in place with ``step(state, t1)``.

- ``central_difference`` (default): the paper's method, as explicit Newmark (beta = 0,
  gamma = 1/2) with the damping matrix taken at the new velocity (a factor of
  M + dt/2 C); second order in u and v. Stable for ``w_max dt < 2`` at any damping
  (:mod:`vbcs_mb.engines.stability`), hence the bridge's modal truncation.
- ``cr``: Chen and Ricles (2008), explicit in u and v, unconditionally stable for
  linear systems: ``alpha = 4 (4M + 2 dt C + dt^2 K)^-1 M``,
  ``v1 = v + dt alpha a``, ``u1 = u + dt v + dt^2 alpha a``, then a1 from equilibrium.
  Second order in u from rest; its velocity uses a_n only, so under moving loads it
  is first order in v (tests/test_integrators.py measures both).
- ``newmark``: average acceleration (beta = 1/4, gamma = 1/2), implicit, second order;
  the moving contacts are solved by fixed-point iteration on f to a relative 1e-10.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import VbcsError
from . import banded as bd


@dataclass
class State:
    u: np.ndarray
    v: np.ndarray
    a: np.ndarray
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class BandedSystem:
    """Constant M, C, K in lower band storage, and the force function f(t, u, v, out).

    ``events`` (optional): the contact law's hooks (:mod:`.contact`), ``commit(t) -> bool`` after each
    step (True: the step's forces had a touchdown within it) and ``correction(out)``, f(point) - f(step)
    of the last evaluation; the integrators then start the next step from the point forces
    (:func:`touchdown`)."""

    M: bd.Band
    C: bd.Band
    K: bd.Band
    force: object
    events: object = None

    @property
    def n(self) -> int:
        return self.M.n

    def residual(self, t, u, v, out):
        """out = f(t, u, v) - C v - K u."""
        tmp = np.empty(self.n)
        self.force(t, u, v, out)
        bd.matvec(self.C, v, tmp)
        out -= tmp
        bd.matvec(self.K, u, tmp)
        out -= tmp


def touchdown(sys: BandedSystem, t1: float, a, factor, scratch) -> bool:
    """Accept the step to t1 (``sys.events.commit``); after a touchdown within it, a += A^-1 (f(point) -
    f(step)) with ``factor`` the factor of the A the scheme solved a with. Returns whether it did."""
    ev = sys.events
    if ev is None or not ev.commit(t1):
        return False
    r, tmp = scratch
    ev.correction(r)
    bd.solve(factor, r, tmp)
    a += tmp
    return True


class ChenRicles:
    name = "cr"

    def __init__(self, sys: BandedSystem, dt: float):
        self.sys, self.dt = sys, dt
        self.Mf = bd.factor(sys.M)
        self.Df = bd.factor(bd.combine((4.0, sys.M), (2 * dt, sys.C), (dt * dt, sys.K)))
        self._r = np.empty(sys.n)

    def start(self, t0, u0, v0) -> State:
        s = State(u0.copy(), v0.copy(), np.empty_like(u0))
        self._accel(t0, s)
        return s

    def _accel(self, t, s):
        self.sys.residual(t, s.u, s.v, self._r)
        bd.solve(self.Mf, self._r, s.a)
        self._alpha_a(s)

    def _alpha_a(self, s):
        z = np.empty_like(s.a)
        bd.matvec(self.sys.M, s.a, z)
        bd.solve(self.Df, 4.0 * z, z)
        s.extra["alpha_a"] = z

    def predict(self, s: State):
        """(u, v) at the end of the next step: explicit, so exact before its forces are known."""
        z, dt = s.extra["alpha_a"], self.dt
        return s.u + dt * s.v + dt * dt * z, s.v + dt * z

    def step(self, s: State, t1: float) -> None:
        z, dt = s.extra["alpha_a"], self.dt
        s.u += dt * s.v + dt * dt * z
        s.v += dt * z
        self._accel(t1, s)
        if touchdown(self.sys, t1, s.a, self.Mf, (self._r, np.empty_like(s.a))):
            self._alpha_a(s)


class CentralDifference:
    """Explicit Newmark (beta = 0, gamma = 1/2): the displacement update needs no new forces;
    the damping force is taken at v_{n+1} = v_n + dt/2 (a_n + a_{n+1}), so each step solves
    (M + dt/2 C) a_{n+1} = f(t_{n+1}, u_{n+1}, v_n + dt a_n) - C (v_n + dt/2 a_n) - K u_{n+1}
    (a factor computed once). Its stability limit is w_max dt < 2 at any damping
    (:mod:`vbcs_mb.engines.stability`); the engine checks it before the first step. Only the
    velocity dependence inside f (the wheel contacts' dampers, small) is explicit."""

    name = "central_difference"

    def __init__(self, sys: BandedSystem, dt: float):
        self.sys, self.dt = sys, dt
        self.Mf = bd.factor(sys.M)
        self.Ef = bd.factor(bd.combine((1.0, sys.M), (0.5 * dt, sys.C)))
        self._r, self._tmp = np.empty(sys.n), np.empty(sys.n)

    def start(self, t0, u0, v0) -> State:
        s = State(u0.copy(), v0.copy(), np.empty_like(u0))
        self.sys.residual(t0, s.u, s.v, self._r)
        bd.solve(self.Mf, self._r, s.a)
        return s

    def predict(self, s: State):
        """(u, predicted v) of the next step: explicit, so exact before its forces are known."""
        dt = self.dt
        return s.u + dt * s.v + 0.5 * dt * dt * s.a, s.v + dt * s.a

    def step(self, s: State, t1: float) -> None:
        dt, sys, r, tmp = self.dt, self.sys, self._r, self._tmp
        s.u += dt * s.v + 0.5 * dt * dt * s.a
        vp = s.v + dt * s.a
        s.v += 0.5 * dt * s.a  # the known half of v_{n+1}
        sys.force(t1, s.u, vp, r)
        bd.matvec(sys.C, s.v, tmp)
        r -= tmp
        bd.matvec(sys.K, s.u, tmp)
        r -= tmp
        bd.solve(self.Ef, r, s.a)
        s.v += 0.5 * dt * s.a
        touchdown(sys, t1, s.a, self.Ef, (r, tmp))


class Newmark:
    name = "newmark"

    def __init__(self, sys: BandedSystem, dt: float, tol: float = 1e-10, max_iter: int = 100,
                 state_dependent: bool = True):
        """``state_dependent=False``: f does not depend on (u, v) (a prescribed base motion), so one
        solve per step is exact and the fixed-point iteration is skipped."""
        self.sys, self.dt, self.tol, self.max_iter = sys, dt, tol, max_iter
        self.state_dependent = state_dependent
        self.Mf = bd.factor(sys.M)
        self.Kf = bd.factor(bd.combine((4 / dt**2, sys.M), (2 / dt, sys.C), (1.0, sys.K)))
        self._f = np.empty(sys.n)

    def start(self, t0, u0, v0) -> State:
        s = State(u0.copy(), v0.copy(), np.empty_like(u0))
        self.sys.residual(t0, s.u, s.v, self._f)
        bd.solve(self.Mf, self._f, s.a)
        return s

    def predict(self, s: State):
        """A second-order predictor of the next step (implicit: the step itself iterates)."""
        dt = self.dt
        return s.u + dt * s.v + 0.5 * dt * dt * s.a, s.v + dt * s.a

    def step(self, s: State, t1: float) -> None:
        dt, sys = self.dt, self.sys
        tmp, rhs0 = np.empty_like(s.u), np.empty_like(s.u)
        bd.matvec(sys.M, 4 / dt**2 * s.u + 4 / dt * s.v + s.a, rhs0)
        bd.matvec(sys.C, 2 / dt * s.u + s.v, tmp)
        rhs0 += tmp
        u1 = s.u + dt * s.v + 0.5 * dt * dt * s.a
        if not self.state_dependent:
            sys.force(t1, u1, s.v, self._f)
            bd.solve(self.Kf, rhs0 + self._f, u1)
            self._finish(s, u1)
            return
        for _ in range(self.max_iter):
            v1 = 2 / dt * (u1 - s.u) - s.v
            sys.force(t1, u1, v1, self._f)
            new = np.empty_like(u1)
            bd.solve(self.Kf, rhs0 + self._f, new)
            change = np.max(np.abs(new - u1))
            u1 = new
            if change <= self.tol * (np.max(np.abs(u1)) + 1e-30):
                break
        else:
            raise VbcsError(
                f"newmark: the wheel-bridge coupling did not converge at t = {t1:.4f} s "
                f"in {self.max_iter} iterations; reduce run.dt"
            )
        v1 = 2 / dt * (u1 - s.u) - s.v
        sys.force(t1, u1, v1, self._f)
        self._finish(s, u1)
        touchdown(sys, t1, s.a, self.Mf, (self._f, np.empty_like(s.a)))

    def _finish(self, s: State, u1) -> None:
        dt = self.dt
        v1 = 2 / dt * (u1 - s.u) - s.v
        s.a[:] = 4 / dt**2 * (u1 - s.u) - 4 / dt * s.v - s.a
        s.u[:], s.v[:] = u1, v1


INTEGRATORS = {"cr": ChenRicles, "central_difference": CentralDifference, "newmark": Newmark}
