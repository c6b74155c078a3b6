"""The lab's own envelope (defence in depth, as a real actuator controller has): limits the lab
enforces on every command it is sent, whatever the client checked, and the ramp to rest it
moves its actuators along when a session ends.

Per displacement-controlled actuator a, command c_k, the position at rest r (measured when the
session opened), dt the lab's step:

* stroke: |c_k - r| <= stroke;
* velocity: |c_k - c_{k-1}| / dt <= velocity (the jump the actuator really makes in one step: after
  missing steps the lab has held c_{k-1} through them);
* acceleration: |(c_k - c_{k-1}) / dt - v_{k-1}| / dt <= acceleration at every step the lab applies,
  v_{k-1} the rate the actuator had: the last step's, or 0 at the first step (it starts at rest)
  and after missing steps (the lab held the set-point through them: the actuator is at rest there);
* braking: |c_k - r + v_k |v_k| / (2 BRAKE acceleration)| <= stroke, v_k = (c_k - c_{k-1}) / dt: from
  every command it applies the lab can still stop inside its stroke (the client gate's braking
  envelope, :mod:`vbcs_mb.hybrid.gate`), so its ramp to rest never leaves the stroke.

Per force-controlled actuator: |c_k| <= force. Per actuator, measured: |f_k - f_rest| <= force.

>>> env = Envelope(stroke=0.1, velocity=1.0)
>>> acts = (ActuatorSpec("act1", "vertical"),)
>>> env.refuse([0.0005], [0.0], [0.0], 1e-3, [0.0], acts)
''
>>> env.refuse([0.002], [0.0], [0.0], 1e-3, [0.0], acts)
"act1 command rate 2 m/s is beyond this lab's velocity limit 1 m/s"
>>> Envelope(stroke=0.1, velocity=1.0, acceleration=250.0).refuse([0.0009], [0.0], [0.0], 1e-3, [0.0], acts)
"act1 command acceleration 900 m/s^2 is beyond this lab's acceleration limit 250 m/s^2"
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..gate import BRAKE, Limits, RampPlan
from ..site import ActuatorSpec

INF = math.inf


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

    def refuse(self, cmd, last, last_rate, dt, rest, acts: tuple[ActuatorSpec, ...]) -> str:
        """Why command ``cmd`` after ``last`` (reached at rate ``last_rate``, m/s: 0 at rest, after a
        held set-point) is outside, or ""."""
        for a, act in enumerate(acts):
            c = float(cmd[a])
            if act.control != "disp":
                if abs(c) > self.force:
                    return f"{act.name} force command {c:.6g} N is beyond this lab's force limit {self.force:g} N"
                continue
            x = c - rest[a]
            if abs(x) > self.stroke:
                return (f"{act.name} command {c:.6g} m is {abs(x):.4g} m from rest, beyond this lab's "
                        f"stroke limit {self.stroke:g} m")
            rate = (c - last[a]) / dt
            if abs(rate) > self.velocity:
                return (f"{act.name} command rate {abs(rate):.4g} m/s is beyond this lab's velocity limit "
                        f"{self.velocity:g} m/s")
            acc = (rate - last_rate[a]) / dt
            if abs(acc) > self.acceleration:
                return (f"{act.name} command acceleration {abs(acc):.4g} m/s^2 is beyond this lab's acceleration "
                        f"limit {self.acceleration:g} m/s^2")
            if abs(x + rate * abs(rate) / (2 * BRAKE * self.acceleration)) > self.stroke:
                return (f"{act.name} command {c:.6g} m at {rate:.4g} m/s cannot stop within this lab's stroke "
                        f"limit {self.stroke:g} m braking at {BRAKE:g} x its acceleration limit "
                        f"{self.acceleration:g} m/s^2")
        return ""

    def refuse_measurement(self, force, rest_force, acts) -> str:
        for a, act in enumerate(acts):
            if not abs(force[a] - rest_force[a]) <= self.force:  # NaN is refused too
                return (f"{act.name} measured force {force[a]:.6g} N is {abs(force[a] - rest_force[a]):.4g} N from "
                        f"its rest value, beyond this lab's force limit {self.force:g} N")
        return ""

    def ramp(self, start, rate, rest, dt, acts, min_time: float) -> RampPlan:
        """The commands (one row per step, planned lazily) from ``start``, moving at ``rate`` (m/s), to
        ``rest`` within the envelope: the client's safe ramp (:class:`~vbcs_mb.hybrid.gate.RampPlan`,
        at 0.4 x the velocity and acceleration limits, braking harder, up to 0.95 x, where the stroke
        needs it) over ``min_time`` at least; ``len``: at most ``.max_steps`` rows."""
        disp = np.array([a.control == "disp" for a in acts])
        start = np.asarray(start, dtype=float)
        prev = np.where(disp, start - np.asarray(rate, dtype=float) * dt, start)
        return RampPlan(start, prev, rest, disp, Limits(self.stroke, self.velocity, self.acceleration, self.force),
                        dt, min_time)
