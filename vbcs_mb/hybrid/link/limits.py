"""The lab's own envelope (defence in depth, as a real actuator controller has): limits the lab
enforces on every command it is sent, whatever the client checked, and the ramp to rest it
moves its actuators along when a session ends.

Per displacement-controlled actuator a, command c_k, the position at rest r (measured when the
session opened), dt the lab's step:

* stroke: |c_k - r| <= stroke;
* velocity: |c_k - c_{k-1}| / dt <= velocity (the jump the actuator really makes in one step: after
  missing steps the lab has held c_{k-1} through them);
* acceleration: |(c_k - c_{k-1}) / dt - (c_{k-1} - c_{k-2}) / dt| / dt <= acceleration, over three
  consecutive commands of the client (not at the first step, whose rate from rest is the test's own
  start, nor across missing steps, where the held set-point has already stopped the actuator).

Per force-controlled actuator: |c_k| <= force. Per actuator, measured: |f_k - f_rest| <= force.

>>> env = Envelope(stroke=0.1, velocity=1.0)
>>> acts = (ActuatorSpec("act1", "vertical"),)
>>> env.refuse([0.0005], [0.0], [0.0], 1e-3, [0.0], acts)
''
>>> env.refuse([0.002], [0.0], [0.0], 1e-3, [0.0], acts)
"act1 command rate 2 m/s is beyond this lab's velocity limit 1 m/s"
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..site import ActuatorSpec

INF = math.inf
BRAKE_STEPS = 100_000  # at most, then the actuators are stopped where they are


@dataclass(frozen=True)
class Envelope:
    stroke: float = INF  # m, |command - rest| of a displacement-controlled actuator
    velocity: float = INF  # m/s, |command step| / dt
    acceleration: float = INF  # m/s^2, |change of the command rate| / dt
    force: float = INF  # N, |force command| (force control) and |measured force - rest force| (any)

    def __post_init__(self):
        for name in ("stroke", "velocity", "acceleration", "force"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Envelope.{name} must be > 0 (inf: no limit), not {getattr(self, name)}")

    def describe(self) -> str:
        parts = [f"stroke {self.stroke:g} m", f"velocity {self.velocity:g} m/s",
                 f"acceleration {self.acceleration:g} m/s^2", f"force {self.force:g} N"]
        return ", ".join(p for p in parts if "inf" not in p) or "none"

    def refuse(self, cmd, last, last_rate, dt, rest, acts: tuple[ActuatorSpec, ...],
               consecutive: bool = True) -> str:
        """Why command ``cmd`` after ``last`` (applied at rate ``last_rate``, m/s) is outside, or ""."""
        for a, act in enumerate(acts):
            c = float(cmd[a])
            if act.control != "disp":
                if abs(c) > self.force:
                    return f"{act.name} force command {c:.6g} N is beyond this lab's force limit {self.force:g} N"
                continue
            if abs(c - rest[a]) > self.stroke:
                return (f"{act.name} command {c:.6g} m is {abs(c - rest[a]):.4g} m from rest, beyond this lab's "
                        f"stroke limit {self.stroke:g} m")
            rate = (c - last[a]) / dt
            if abs(rate) > self.velocity:
                return (f"{act.name} command rate {abs(rate):.4g} m/s is beyond this lab's velocity limit "
                        f"{self.velocity:g} m/s")
            acc = (rate - last_rate[a]) / dt
            if consecutive and abs(acc) > self.acceleration:
                return (f"{act.name} command acceleration {abs(acc):.4g} m/s^2 is beyond this lab's acceleration "
                        f"limit {self.acceleration:g} m/s^2")
        return ""

    def refuse_measurement(self, force, rest_force, acts) -> str:
        for a, act in enumerate(acts):
            if not abs(force[a] - rest_force[a]) <= self.force:  # NaN is refused too
                return (f"{act.name} measured force {force[a]:.6g} N is {abs(force[a] - rest_force[a]):.4g} N from "
                        f"its rest value, beyond this lab's force limit {self.force:g} N")
        return ""

    def ramp(self, start, rate, rest, dt, acts, min_time: float) -> np.ndarray:
        """Commands (rows: steps) from ``start``, moving at ``rate`` (m/s), to ``rest``, within the envelope:
        displacement-controlled actuators first brake at the acceleration limit, then all follow a cosine
        ramp long enough for the velocity and acceleration limits (and at least ``min_time``). Braking may
        overshoot ``start`` by rate^2 / (2 acceleration)."""
        x = np.array(start, dtype=float)
        v = np.where([a.control == "disp" for a in acts], np.asarray(rate, dtype=float), 0.0)
        rows = []
        if math.isfinite(self.acceleration):
            for _ in range(BRAKE_STEPS):
                if not np.any(v != 0.0):
                    break
                dv = np.minimum(np.abs(v), self.acceleration * dt)
                v = v - np.sign(v) * dv
                x = x + v * dt * np.array([a.control == "disp" for a in acts])
                rows.append(x.copy())
        rest = np.asarray(rest, dtype=float)
        span = max([abs(rest[i] - x[i]) for i, a in enumerate(acts) if a.control == "disp"] or [0.0])
        t = max(min_time, math.pi * span / (2 * self.velocity) if math.isfinite(self.velocity) else 0.0,
                math.pi * math.sqrt(span / (2 * self.acceleration)) if math.isfinite(self.acceleration) else 0.0)
        n = max(1, math.ceil(t / dt - 1e-9))
        s = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, n + 1) / n)
        rows.extend(x + si * (rest - x) for si in s)
        rows[-1] = rest.copy()  # exactly at rest
        return np.array(rows)
