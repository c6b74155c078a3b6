"""What an engine is built from: one validated, engine-neutral description of a crossing."""

from __future__ import annotations

from dataclasses import dataclass, field

from .bridge.spec import BridgeSpec
from .vehicle.builder import Vehicle


@dataclass(frozen=True)
class Setup:
    """A crossing: vehicle, bridge, speed (m/s), step (s), duration (s), roughness profile.

    At t = 0 the front contact is at the bridge entry (x = 0); contact c is at
    ``vehicle.contacts[c].x + speed * t`` (plus its carriage's longitudinal deviation).
    ``options``: each engine's own settings, {engine name: {key: value}} (the scenario's
    ``[handcoded]`` and ``[exudyn]`` sections); missing keys take the engine's defaults.
    ``tolerance``: the midspan-displacement accuracy (RMSD, %) a step must be fine enough for
    (``run.tolerance``); None: the engine's own (:data:`vbcs_mb.accuracy.TOLERANCE`).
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

    @property
    def n_steps(self) -> int:
        return int(round(self.t_end / self.dt))

    @property
    def crossing_time(self) -> float:
        """Time (s) until the last contact leaves the bridge."""
        return (self.bridge.length + self.vehicle.length) / self.speed
