"""The virtual specimen: the removed carriage's own model, loaded through its actuators.

The carriage (:meth:`Vehicle.without_car`) keeps its bodies and suspensions; its
contacts are driven by the vertical actuators (each actuator imposes one
displacement on all the contacts it drives) and its longitudinal DOF by the
horizontal ones (force control at the couplers). It is integrated on its own with
Newmark's average acceleration (the engines' :class:`~vbcs_mb.engines.integrators.Newmark`)
at the loop's dt, base velocities by backward differences. Measured per actuator: vertical, the displacement and the sum of the
driven contacts' forces (N, pressing down, static weight included); horizontal,
the carriage's longitudinal displacement and the applied force.

Each wheel rests on its actuator's rail segment through the run's contact law
(:mod:`vbcs_mb.engines.contact`): under ``"unilateral"`` a wheel whose spring would pull the
segment lifts off it, as on a rig where the wheels stand on rail segments carried by the
actuators: it carries nothing (its actuator measures the other wheels' forces only) while the
bodies above fly, and lands by the same law; :meth:`VehicleSpecimen.flights` logs it (times;
the loop adds the track positions). The force then depends on the state, so the Newmark step
iterates (the fixed point of the engines' Newmark).

>>> from vbcs_mb.vehicle.presets import PRESETS
>>> t, build = PRESETS["sdof"]
>>> car = build({k: p.default for k, p in t.items()})
>>> spec = VehicleSpecimen(car, layout(car, 1))
>>> spec.reset(); spec.measure()[1].round(1).tolist()  # static weight, N
[56407.5]
"""

from __future__ import annotations

import numpy as np

from ...engines import contact
from ...engines.integrators import State
from ...vehicle.matrices import vehicle_system
from ...vehicle.statics import static_start
from ..rig import drive_matrix, layout  # noqa: F401 - layout: the doctest's and callers' way to make one


class VehicleSpecimen:
    """The removed carriage; ``w0`` (m, per contact) is where its contacts start (default 0); ``law``: the
    wheels' contact with their rail segments (:mod:`vbcs_mb.engines.contact`)."""

    def __init__(self, car_vehicle, actuators, dt_hint: float = 1e-3, w0=None, law: str = "unilateral"):
        self.vehicle, self.actuators = car_vehicle, tuple(actuators)
        self.w0 = None if w0 is None else np.asarray(w0, dtype=float)
        vs = vehicle_system(car_vehicle)
        vert = [i for i, n in enumerate(vs.dof_names) if not n.endswith(".x")]
        self.vs, self.vert = vs, np.array(vert, dtype=int)
        self.M, self.C, self.K = (A[np.ix_(vert, vert)] for A in (vs.M, vs.C, vs.K))
        self.B = vs.B[:, vert]
        self.mass = car_vehicle.car_mass(car_vehicle.bodies[0].car) if car_vehicle.bodies else 0.0
        self.nc = len(car_vehicle.contacts)
        self._integrators = {}  # dt -> Newmark
        self.vertical = np.array([a.kind == "vertical" for a in self.actuators])
        self.A = drive_matrix(self.actuators, self.nc)
        self.law, self._tied = law, False
        self.loads = np.array([c.load for c in car_vehicle.contacts], dtype=float)
        self.unilateral = contact.law_code(law) != contact.LINEAR

    def reset(self, w0=None) -> None:
        """At rest in static equilibrium with the contacts at ``w0`` (m; default: the constructor's, else 0)."""
        n = len(self.vert)
        w0 = self.w0 if w0 is None else w0
        self.w = np.zeros(self.nc) if w0 is None else np.asarray(w0, dtype=float).copy()
        self.wd = np.zeros(self.nc)
        self.q = static_start(self.vs, self.w, self.vert)
        self.qd, self.qdd = np.zeros(n), np.zeros(n)
        self.x = self.xd = 0.0
        self.h_force = np.zeros(len(self.actuators))
        self.time = 0.0
        self.contacts = contact.make_state(self.law, self.vs.spring_contact, self.loads)
        self._observe()
        cs = self.contacts
        contact.init(cs.law, cs.sc, cs.buf, 0.0)

    def channels(self) -> list:
        """(name, getter) of what the lab measures on the specimen itself: each body's bounce (m)."""
        idx = [self.vs.dof_names.index(f"{b.name}.y") for b in self.vehicle.bodies]
        pos = {int(d): i for i, d in enumerate(self.vert)}
        return [(f"{b.name}.disp", lambda j=pos[j]: self.q[j]) for b, j in zip(self.vehicle.bodies, idx)]

    def _springs(self, u, v):
        """(g, F, the law's force) of every contact spring at the state (u, v) (:mod:`vbcs_mb.engines.contact`)."""
        vs = self.vs
        ek = vs.spring_k * (self.B @ u - self.w[vs.spring_contact])
        F = vs.spring_static - ek - vs.spring_c * (self.B @ v - self.wd[vs.spring_contact])
        g = np.where(vs.spring_k > 0, vs.spring_static - ek, 1.0)
        law = np.where((F > 0) & (g > 0), F, 0.0) if self.unilateral else F
        return g, F, law

    def _contact_forces(self) -> np.ndarray:
        vs = self.vs
        e = self.B @ self.q - self.w[vs.spring_contact]
        ed = self.B @ self.qd - self.wd[vs.spring_contact]
        R = vs.static_loads - np.bincount(vs.spring_contact, weights=vs.spring_k * e + vs.spring_c * ed,
                                          minlength=self.nc)
        if self.unilateral:  # a wheel off its rail segment carries nothing
            _, F, law = self._springs(self.q, self.qd)
            R -= np.bincount(vs.spring_contact, weights=F - law, minlength=self.nc)
        return R

    def _observe(self) -> None:
        g, F, _ = self._springs(self.q, self.qd)
        cs = self.contacts
        contact.observe(cs.law, cs.sc, cs.buf, g, F, np.zeros(self.nc))

    def flights(self) -> dict:
        """The specimen's wheels' loss of contact so far (:func:`~vbcs_mb.engines.contact.flight_log`;
        positions 0: the lab knows no track)."""
        return contact.flight_log(self.contacts, [c.name for c in self.vehicle.contacts], self.time)

    def measure(self):
        R = self._contact_forces()
        n_driven = np.maximum(self.A.sum(axis=1), 1)
        disp = np.where(self.vertical, self.A @ self.w / n_driven, self.x)
        force = np.where(self.vertical, self.A @ R, self.h_force)
        return disp, force

    def step(self, applied, dt):
        applied = np.asarray(applied, dtype=float)
        w_new = self.A[self.vertical].T @ applied[self.vertical]
        self.h_force = np.where(self.vertical, 0.0, applied)
        if dt > 0:
            self.wd = (w_new - self.w) / dt
            self.w = w_new
            self._newmark(dt)
            self.advance_longitudinal(dt)
            self.time += dt
            self._observe()
            cs = self.contacts
            contact.commit(cs.law, cs.sc, cs.buf, self.time)
        return self.measure()

    def advance_longitudinal(self, dt) -> None:
        """The carriage's longitudinal DOF, a rigid mass under the horizontal actuators' forces."""
        if self.mass > 0:
            xdd = self.h_force.sum() / self.mass
            self.x += dt * self.xd + 0.5 * dt * dt * xdd
            self.xd += dt * xdd

    def _newmark(self, dt):
        """One step of :class:`~vbcs_mb.engines.integrators.Newmark` (average acceleration) under the
        contacts' new position w and rate wd (the force B^T (k w + c w') does not depend on q, unless
        a unilateral contact lets a wheel go: then it iterates)."""
        if not len(self.vert):
            return
        if dt not in self._integrators:
            from ...engines import banded as bd
            from ...engines.integrators import BandedSystem, Newmark

            sys = BandedSystem(bd.band(self.M), bd.band(self.C), bd.band(self.K), self._force)
            self._integrators[dt] = Newmark(sys, dt, state_dependent=False), Newmark(sys, dt)
        linear, iterated = self._integrators[dt]
        was_off = self.unilateral and self._off(self.q, self.qd)
        state = State(self.q.copy(), self.qd.copy(), self.qdd.copy())
        self._tied = True
        linear.step(state, 0.0)  # every wheel on its segment: one solve, as with the linear contact
        self._tied = False
        if was_off or (self.unilateral and self._off(state.u, state.v)):
            state = State(self.q.copy(), self.qd.copy(), self.qdd.copy())
            iterated.step(state, 0.0)
        self.q, self.qd, self.qdd = state.u, state.v, state.a

    def _off(self, u, v) -> bool:
        """Whether any wheel is off its rail segment at the state (u, v)."""
        _, F, law = self._springs(u, v)
        return bool(np.any(law != F))

    def _force(self, t, u, v, out) -> None:
        vs = self.vs
        f = vs.spring_k * self.w[vs.spring_contact] + vs.spring_c * self.wd[vs.spring_contact]
        if self.unilateral and not self._tied:  # a wheel off its rail segment: its spring's force is taken back
            _, F, law = self._springs(u, v)
            f = f + (law - F)
        out[:] = self.B.T @ f
