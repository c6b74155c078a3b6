"""The experimental setup: which actuator drives which contacts (OpenFresco's ExperimentalSetup).

It maps the numerical substructure's coupling points to the actuators and back, and is
the only place that knows the layout:

- a vertical actuator drives ``per`` adjacent contacts of the specimen carriage with one
  displacement, their mean (docs/paper-readings.md: 8 actuators for 16 wheels), and its measured
  force is shared equally among them;
- a horizontal actuator (force control) acts at one of the specimen's couplers: its
  target is the coupler force from the numerical neighbour, and its measured force loads
  that neighbour.

>>> from vbcs_mb.vehicle.presets import PRESETS
>>> t, build = PRESETS["train"]
>>> v = build({**{k: p.default for k, p in t.items()}, "cars": 3})
>>> xs = ExperimentalSetup.for_car(v, 2, per=2, horizontal=True)
>>> [a.name for a in xs.actuators][:2], len(xs.actuators), xs.contacts[:3].tolist()
(['act1', 'act2'], 10, [16, 17, 18])
>>> xs.drive[0, :4].tolist()          # act1 drives the specimen's first two contacts
[1.0, 1.0, 0.0, 0.0]
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .site import ActuatorSpec


def layout(car_vehicle, per_actuator: int = 2, horizontal: bool = False, car: int = 0) -> tuple:
    """Actuators for a carriage: vertical ones driving ``per_actuator`` adjacent contacts,
    plus front and rear horizontal ones (force control)."""
    idx = list(range(len(car_vehicle.contacts)))
    acts = [ActuatorSpec(f"act{i + 1}", "vertical", "disp", tuple(idx[j: j + per_actuator]))
            for i, j in enumerate(range(0, len(idx), per_actuator))]
    if horizontal:
        n = len(acts)
        acts += [ActuatorSpec(f"act{n + 1}", "horizontal", "force", (), car, "front"),
                 ActuatorSpec(f"act{n + 2}", "horizontal", "force", (), car, "rear")]
    return tuple(acts)


def drive_matrix(actuators, n_contacts) -> np.ndarray:
    """A[a, c] = 1 where vertical actuator a drives contact c (each contact by one actuator at most)."""
    A = np.zeros((len(actuators), n_contacts))
    for a, act in enumerate(actuators):
        if act.kind == "vertical":
            A[a, list(act.contacts)] = 1.0
    return A


@dataclass(frozen=True)
class ExperimentalSetup:
    """``actuators``: the ActuatorSpecs (their ``contacts`` index the specimen's own contacts);
    ``contacts``: the engine's contact index of each specimen contact; ``couplers``: per
    actuator, (neighbour car 0-based, k, c, sign) for a horizontal actuator at a coupler, else None;
    ``car``: the specimen carriage (1-based)."""

    actuators: tuple
    contacts: np.ndarray
    couplers: tuple
    car: int

    @classmethod
    def for_car(cls, vehicle, car: int, per: int = 2, horizontal: bool = True) -> "ExperimentalSetup":
        """The layout for testing carriage ``car`` of ``vehicle`` (the full vehicle)."""
        rest, own = vehicle.without_car(car)
        names = [c.name for c in rest.contacts]
        contacts = np.array([names.index(c.name) for c in own.contacts], dtype=int)
        per = min(per, len(own.contacts))
        has = horizontal and any(car in (k.front_car, k.rear_car) for k in vehicle.couplers)
        acts = layout(own, per, has, car)
        if not has:
            return cls(acts, contacts, (None,) * len(acts), car)
        ends = {"front": [k for k in vehicle.couplers if k.rear_car == car],
                "rear": [k for k in vehicle.couplers if k.front_car == car]}
        keep, links = [], []
        for act in acts:
            if act.kind == "vertical":
                keep.append(act)
                links.append(None)
            elif ends[act.end]:
                k = ends[act.end][0]
                other = k.front_car if act.end == "front" else k.rear_car
                keep.append(ActuatorSpec(f"act{len(keep) + 1}", act.kind, act.control, act.contacts, act.car, act.end))
                links.append((other - 1, k.k, k.c, 1.0))
        return cls(tuple(keep), contacts, tuple(links), car)

    @cached_property
    def drive(self) -> np.ndarray:
        return drive_matrix(self.actuators, len(self.contacts))

    @cached_property
    def vertical(self) -> np.ndarray:
        return np.array([a.kind == "vertical" for a in self.actuators])

    @cached_property
    def force_controlled(self) -> np.ndarray:
        return np.array([a.control == "force" for a in self.actuators])

    @cached_property
    def _mean(self) -> np.ndarray:
        A = self.drive
        return A / np.maximum(A.sum(axis=1, keepdims=True), 1)

    def mean(self) -> np.ndarray:
        """(n_act, n_specimen_contacts): a vertical actuator's target = the mean of its contacts."""
        return self._mean

    def targets(self, w, car_x=None, car_xd=None, meas=None) -> np.ndarray:
        """Per actuator: the mean predicted displacement of its contacts (``w``: every engine
        contact), or for a horizontal one the coupler force from the neighbour's deviation
        ``car_x`` / rate ``car_xd`` against the actuator's measured displacement ``meas``."""
        out = self.mean() @ np.asarray(w)[self.contacts]
        for a, link in enumerate(self.couplers):
            if link is not None:
                car, k, c, sign = link
                out[a] = sign * (k * (car_x[car] - meas[a]) + c * car_xd[car])
        return out

    def contact_forces(self, force, n_contacts: int) -> np.ndarray:
        """Engine contact forces (N, pressing down) from the actuators' measured forces."""
        f = np.zeros(n_contacts)
        f[self.contacts] = self.mean().T @ np.where(self.vertical, force, 0.0)
        return f

    def car_forces(self, force, n_cars: int) -> np.ndarray | None:
        """Longitudinal forces on the numerical carriages (N, forward) from the horizontal
        actuators' forces, or None when there are no horizontal actuators."""
        if all(link is None for link in self.couplers):
            return None
        f = np.zeros(n_cars)
        for a, link in enumerate(self.couplers):
            if link is not None:
                f[link[0]] -= force[a]
        return f
