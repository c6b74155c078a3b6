"""The virtual lab's site, in process: :class:`LocalSite` runs a :class:`Plant` (actuators and
specimen together), or a :class:`Chain` of an :class:`ActuatorBank` driving a :class:`Specimen`.

The three protocols are the virtual lab's abstract bases: an actuator model is an
``ActuatorBank`` (:mod:`.actuator`) or a ``Plant`` (:mod:`.csi`); the specimen is a
``Specimen`` (:mod:`.specimen`). Units and signs: :mod:`vbcs_mb.hybrid.site`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..site import Daq


class ActuatorBank(Protocol):
    """The servo-hydraulic actuators' dynamics (command -> achieved), discrete at ``dt``."""

    dt: float

    def reset(self, achieved0: np.ndarray) -> None: ...

    def step(self, command: np.ndarray) -> np.ndarray:
        """Advance one dt under ``command``; return what the actuators achieved at the end of the step."""


class Specimen(Protocol):
    """The experimental substructure, loaded through the actuators."""

    actuators: tuple  # of ActuatorSpec

    def reset(self) -> None: ...

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """The current measured (disp m, force N) per actuator."""

    def step(self, applied: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance dt with the actuators' achieved values (disp for "disp" control, force for "force");
        return the measured (disp m, force N) per actuator at the end of the step."""


class Plant(Protocol):
    """What a virtual lab runs: actuators and specimen together, command -> measurements, at ``dt``."""

    dt: float

    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        """Start at rest; return the measured (disp m, force N) per actuator."""

    def step(self, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one dt under ``command``; return the measured (disp m, force N) at the end of the step."""


class Chain:
    """A :class:`Plant` of an actuator bank driving a specimen that does not load it back (paper Eq. 15)."""

    def __init__(self, actuators: tuple, bank: ActuatorBank, specimen: Specimen):
        self.actuators, self.bank, self.specimen, self.dt = tuple(actuators), bank, specimen, bank.dt

    def reset(self):
        self.specimen.reset()
        disp, force = self.specimen.measure()
        self.bank.reset(np.where([a.control == "force" for a in self.actuators], force, disp))
        return disp, force

    def step(self, command):
        return self.specimen.step(self.bank.step(np.asarray(command, dtype=float)), self.dt)


REHEARSAL = 20  # steps LocalSite.arm() runs at rest before the test


class LocalSite:
    """The virtual lab, in process: a :class:`Plant`, or an actuator bank and a specimen (a :class:`Chain`)."""

    def __init__(self, actuators: tuple, plant, specimen: Specimen | None = None):
        self.actuators = tuple(actuators)
        self.plant = plant if specimen is None else Chain(actuators, plant, specimen)
        self.specimen, self.dt = getattr(self.plant, "specimen", None), self.plant.dt
        self._daq = None

    def connect(self) -> None:
        disp, force = self.plant.reset()
        self._daq = Daq(0, 0.0, disp, force)

    def arm(self, steps: int = REHEARSAL) -> None:
        """Rehearse ``steps`` steps holding the rest position, then reset to rest (:meth:`connect`): the
        first use of what a step runs (compiled kernels loaded, the integrator built, caches filled:
        0.3-1.5 s in a fresh process on a loaded machine) happens now, not in the test's first step.
        The plant's reset restores its state exactly, so an armed site gives the same results, bit
        for bit (tests/test_start_ramp.py)."""
        if self._daq is None:
            self.connect()
        force = np.array([a.control == "force" for a in self.actuators])
        rest = np.where(force, self._daq.force, self._daq.disp)
        for _ in range(int(steps)):
            self.plant.step(rest)
        self.connect()

    def set_trial(self, k: int, t: float, command: np.ndarray) -> None:
        disp, force = self.plant.step(np.asarray(command, dtype=float))
        self._daq = Daq(k, t, disp, force)

    def get_daq(self) -> Daq:
        return self._daq

    def channels(self) -> list:
        """The specimen's own measured channels, (name, getter) pairs (none if it has none)."""
        return list(self.specimen.channels()) if hasattr(self.specimen, "channels") else []

    def close(self) -> None:
        pass
