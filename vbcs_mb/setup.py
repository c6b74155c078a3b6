"""What an engine is built from: one validated, engine-neutral description of a crossing."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

from .bridge.spec import BridgeSpec
from .vehicle.builder import Vehicle


@dataclass(frozen=True)
class Setup:
    """A crossing: vehicle, bridge, speed (m/s), step (s), duration (s), roughness profile.

    At t = 0 the front contact is at the bridge entry (x = 0); contact c is at
    ``vehicle.contacts[c].x + s(t)`` (plus its carriage's longitudinal deviation), s(t) the
    motion law :attr:`law` (``motion``, a :class:`~vbcs_mb.motion.Motion`; None: the constant
    ``speed``, s = speed t). ``speed`` is the speed at t = 0 (the entry speed).
    ``options``: each engine's own settings, {engine name: {key: value}} (the scenario's
    ``[handcoded]`` and ``[exudyn]`` sections); missing keys take the engine's defaults.
    ``tolerance``: the midspan-displacement accuracy (RMSD, %) a step must be fine enough for
    (``run.tolerance``); None: the engine's own (:data:`vbcs_mb.accuracy.TOLERANCE`).
    ``contact_law``: the wheel-rail law of every contact spring, ``"unilateral"`` (it only pushes: a
    wheel may lift off) or ``"linear"`` (tied to the rail), ``[contact] law`` (:mod:`vbcs_mb.engines.contact`).
    ``verify``: ``run.verify`` (:mod:`vbcs_mb.verified`); with "on" or "refuse" the a-priori rules
    only refuse hopeless steps (:data:`vbcs_mb.accuracy.SLACK`), the run's measured error decides.
    """

    vehicle: Vehicle
    bridge: BridgeSpec
    speed: float
    dt: float
    t_end: float
    profile: object  # vbcs_mb.roughness.Profile: r(x), slope(x)
    options: dict = field(default_factory=dict)
    source: str = "<setup>"
    tolerance: float | None = None
    dt_auto: bool = False  # run.dt = "auto": dt is the verification's starting step (verified.py)
    verify: str = "off"  # run.verify: "on" (measure the error, refine until it holds), "refuse", "off"
    contact_law: str = "unilateral"
    motion: object = None  # vbcs_mb.motion.Motion, or None: constant speed
    stations: tuple = ()  # vbcs_mb.bridge.stations.Station of output.stations: extra channels

    @cached_property
    def law(self):
        """The motion law s(t), v(t) (:class:`~vbcs_mb.motion.Motion`) every consumer uses."""
        from .motion import Motion

        return Motion.constant(self.speed) if self.motion is None else self.motion

    @property
    def v_max(self) -> float:
        """The highest speed (m/s) of the run (0 <= t <= t_end; the entry speed when t_end is not known)."""
        if self.motion is None:
            return self.speed
        return self.motion.speed_range(self.t_end if self.t_end != "auto" else 0.0)[1]

    def travelled(self, t) -> float:
        """How far (m) the front contact has travelled at time t: s(t)."""
        return float(self.law.position(t))

    @property
    def n_steps(self) -> int:
        return int(round(self.t_end / self.dt))

    @property
    def crossing_time(self) -> float:
        """Time (s) until the last contact leaves the bridge (inf: it comes to rest before)."""
        if self.motion is None:
            return (self.bridge.length + self.vehicle.length) / self.speed
        return self.motion.time_at(self.bridge.length + self.vehicle.length)
