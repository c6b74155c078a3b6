"""The hybrid loop: numerical substructure <-> controller -> gate -> site, once per step.

Before step 1 the actuators are ramped from where the lab rests to the test's start, through the
gate (:mod:`.startramp`: a lab knows nothing of the track). Then for step k -> k+1 (explicit
coupling: the command is known before its force is measured, as a real lab requires):

1. the engine predicts its contact displacements at t_{k+1} (exact for the
   explicit integrators, whose displacement update does not need the new forces);
2. the experimental setup (:mod:`.rig`) turns them into the actuators' targets: the
   mean displacement (bridge + roughness) of the contacts a vertical actuator drives, the
   coupler force from the numerical neighbour for a horizontal one;
3. the controller turns targets into commands (delay compensation + PID);
4. the command gate (:mod:`.gate`) checks them against the limits and logs them; only an
   accepted command is sent;
5. the site applies them and returns what it measured, which the gate checks too (before
   the first step it also checks the lab's start against the numerical substructure's);
6. the (filtered) measured forces load the removed carriage's contacts, and the engine
   takes its step.
"""

from __future__ import annotations

import numpy as np

from ..errors import VbcsError
from ..pacing import StopRun
from .gate import CommandGate
from .startramp import ramp_to_start


class HybridDriver:
    """Plugs into :func:`vbcs_mb.run.simulate` as its ``driver``.

    ``setup``: the :class:`~.rig.ExperimentalSetup`; ``gate``: the
    :class:`~.gate.CommandGate`; ``specimen_channels``: extra (name, getter) channels of the
    virtual specimen (what a lab would measure on its own)."""

    def __init__(self, engine, site, controller, setup, gate: CommandGate, specimen_channels=()):
        self.site, self.controller, self.setup, self.gate = site, controller, setup, gate
        self.acts = site.actuators
        self.n = len(self.acts)
        self.specimen_channels = tuple(specimen_channels)
        self.names = [f"{a.name}.{q}" for a in self.acts for q in ("target", "cmd", "meas", "force")]
        self.names += [name for name, _ in self.specimen_channels]
        self._out = np.empty(len(self.names))  # sample()'s row: the actuators' (n, 4) block, then the specimen's
        self._acts = self._out[:4 * self.n].reshape(self.n, 4)
        self._coupled = any(link is not None for link in setup.couplers)
        self.n_contacts, self.n_cars = len(engine.setup.vehicle.contacts), engine.setup.vehicle.n_cars
        daq = site.get_daq()
        self.meas, self.force = np.array(daq.disp, dtype=float), np.array(daq.force, dtype=float)
        self.target = np.where(setup.force_controlled, self.force, self.meas)
        self.cmd = self.target.copy()
        self.gate.arm(self.cmd, self.force)
        w, wd, _ = engine.contact_state()
        self.expected0 = np.where(setup.force_controlled, self.force, setup.targets(w, *self._cars(engine), self.meas))
        self.rate0 = np.where(setup.vertical, setup.mean() @ wd[setup.contacts], 0.0)
        if hasattr(controller, "prime"):
            controller.prime(self.target, self.rate0)
        self._names = [c.name for c in engine.setup.vehicle.contacts]
        self._track = [(engine.t, engine.contact_state()[2])]  # (t, contact positions): where the lab's flights were
        self._apply(engine)
        self.k0, self.stopped, self.start_ramp = 0, None, None  # site steps of the start ramp; why it stopped

    def start(self, engine, ramp_time: float, realtime=False, should_abort=None) -> dict:
        """Before step 1: check the lab's rest against the numerical substructure's start (a trip sends
        nothing), then ramp the actuators there (:mod:`.startramp`); a stop is raised at step 1
        (:meth:`before_step`), so the run ends with its t = 0 row and the reason."""
        try:
            self.gate.check_measurement(engine.t, self.meas, self.force, self.expected0,
                                        "the numerical substructure's start")
        except StopRun as e:
            self.stopped = str(e)
            self.start_ramp = {"steps": 0, "duration_s": 0.0, "completed": False, "reason": self.stopped}
            return self.start_ramp
        self.start_ramp, daq, self.stopped = ramp_to_start(self.site, self.gate, self.expected0, ramp_time,
                                                           should_abort, realtime)
        self.k0 = self.start_ramp["steps"]
        if daq is not None and self.stopped is None:  # at the start now: begin from there, as if at rest there
            self.meas, self.force = np.array(daq.disp, dtype=float), np.array(daq.force, dtype=float)
            self.cmd = self.gate.last.copy()
            self.target = np.where(self.setup.force_controlled, self.force, self.cmd)
            if hasattr(self.controller, "prime"):
                self.controller.prime(self.target, self.rate0)
            self._apply(engine)
        return self.start_ramp

    def _cars(self, engine):
        return engine.car_state() if self._coupled else (None, None)

    def targets(self, engine) -> np.ndarray:
        w, _ = engine.predict_contacts()
        return self.setup.targets(w, *self._cars(engine), self.meas)

    def before_step(self, engine, k: int) -> None:
        t1 = engine.t + engine.setup.dt
        if k == 1:  # the lab's start against the numerical substructure's, before the test's first command
            if self.stopped is not None:  # the start ramp (or the check before it) stopped the test
                raise StopRun(self.stopped)
            self.gate.check_measurement(engine.t, self.meas, self.force, self.expected0,
                                        "the numerical substructure's start")
        self.target = self.targets(engine)
        with np.errstate(all="ignore"):  # an overflow in the controller is a trip, not a warning
            cmd = self.controller.command(self.target, self.meas, k)
        self.cmd = self.gate.admit(t1, self.k0 + k, "test", cmd)
        try:
            self.site.set_trial(self.k0 + k, t1, self.cmd)
            daq = self.site.get_daq()
        except VbcsError as e:
            raise StopRun(f"lab link lost at t = {engine.t:.4f} s: {e}") from None
        self.gate.check_measurement(t1, daq.disp, daq.force)
        self.meas, self.force = self.controller.measured(daq.disp, daq.force)
        self._apply(engine)
        if k > 1:
            self._track.append((engine.t, engine.contact_state()[2]))

    def flights(self) -> dict:
        """The specimen's wheels' loss of contact in the lab (a virtual lab's specimen logs it,
        :meth:`~.lab.specimen.VehicleSpecimen.flights`), with the track positions of its flights from
        the numerical substructure's contacts; {} for a lab that reports none."""
        specimen = getattr(self.site, "specimen", None)
        if not hasattr(specimen, "flights"):
            return {}
        t = np.array([p[0] for p in self._track])
        x = np.array([p[1] for p in self._track])
        out = specimen.flights()
        for name, w in out.items():
            c = self._names.index(name)
            at = lambda tt: None if tt is None else float(np.interp(tt, t, x[:, c]))  # noqa: E731
            w["flights"] = [[a, b, at(a), at(b)] for a, b, _, _ in w["flights"]]
        return out

    def _apply(self, engine) -> None:
        engine.set_contact_forces(self.setup.contact_forces(self.force, self.n_contacts))
        f = self.setup.car_forces(self.force, self.n_cars)
        if f is not None:
            engine.set_car_forces(f)

    def sample(self, engine) -> np.ndarray:
        """[target, cmd, meas, force] of each actuator, then the specimen's channels (``names``): a buffer the
        next call overwrites."""
        acts = self._acts
        acts[:, 0], acts[:, 1], acts[:, 2], acts[:, 3] = self.target, self.cmd, self.meas, self.force
        for i, (_, get) in enumerate(self.specimen_channels, 4 * self.n):
            self._out[i] = get()
        return self._out
