"""The benchmark's actuator (:mod:`.vrths`) under a carriage: ``hybrid.actuator = "vrths"``.

Each vertical actuator is a piston (``hybrid.vrths_piston_mass``) rigidly attached to the
contacts it drives; the contact springs join the pistons to the carriage, as for the
servo-hydraulic actuator (:func:`~.csi.mechanics`, :func:`~.csi.specimen_matrices`). The
chamber force F of :mod:`.vrths` pushes the piston; the load cell between piston and
carriage measures the contact springs' force (static weight included); the LVDT the piston.
The static weight is held at the start (F_start, the load cell's reading at rest), so the
actuator's capacity is on F_start + F: a carriage whose static load per actuator is beyond
``hybrid.vrths_capacity`` is refused before anything moves (the benchmark's actuator, 8.9 kN,
carries its 29 kg frame floor; Case 1's actuator holds 56 kN at rest).

The benchmark has one actuator and no horizontal one: ``hybrid.horizontal = true`` is refused.
"""

from __future__ import annotations

import numpy as np

from ...errors import VbcsError
from .csi import mechanics, specimen_matrices

__all__ = ["VehicleLoad"]


class VehicleLoad:
    """A :class:`~.specimen.VehicleSpecimen` (the removed carriage) on pistons of mass ``piston_mass``:
    the load of a :class:`~.vrths.VrthsPlant`."""

    def __init__(self, specimen, piston_mass: float):
        if not np.all(specimen.vertical):
            raise VbcsError("hybrid.actuator = \"vrths\" drives vertical actuators only (the benchmark has one "
                            "actuator, displacement-controlled): set hybrid.horizontal = false")
        if not piston_mass > 0:
            raise VbcsError(f"hybrid.vrths_piston_mass: a piston under a carriage needs a positive mass, got "
                            f"{piston_mass!r}")
        self.specimen, self.actuators = specimen, specimen.actuators
        self.D, mats = specimen_matrices(specimen)
        self.n, self.m = self.D.shape[0], specimen.M.shape[0]
        self.n_driven = np.maximum(self.D.sum(axis=1), 1.0)
        self.M, self.C, self.K = mechanics(piston_mass, 0.0, self.n, **mats)
        self.x0, self.f0 = np.zeros(self.n), np.zeros(self.n)

    def start(self) -> None:
        """The carriage at rest on the pistons, each at the mean of the contacts it drives."""
        spec = self.specimen
        spec.reset()
        self.x0 = self.D @ spec.w / self.n_driven
        w = spec.w.copy()
        driven = self.D.sum(axis=0) > 0
        w[driven] = (self.D.T @ self.x0)[driven]
        spec.reset(w)
        self.q0 = spec.q.copy()
        _, self.f0 = spec.measure()

    def measure(self, X, V, F):
        """(LVDT m, load cell N) per actuator for the deviations X, X' (pistons, then the carriage's DOFs)."""
        spec, n = self.specimen, self.n
        spec.q, spec.qd = self.q0 + X[n:], V[n:].copy()
        spec.w = self.D.T @ (self.x0 + X[:n])
        spec.wd = self.D.T @ V[:n]
        return spec.measure()

    def channels(self) -> list:
        return list(self.specimen.channels())
