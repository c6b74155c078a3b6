"""The command gate: every command that leaves the loop passes here, during the test and
during the safe ramp, and is written to the audit log before it is sent.

Limits per displacement-controlled actuator (m, from its start position c_0; backward
differences of the accepted commands at the loop's dt, v_k = (c_k - c_{k-1}) / dt):

    |c_k - c_0| <= stroke,   |v_k| <= velocity,   |c_k - 2 c_{k-1} + c_{k-2}| / dt^2 <= acceleration,
    |c_k - c_0 + v_k |v_k| / (2 BRAKE acceleration)| <= stroke

(the last, the braking envelope: from every accepted command the actuator can come to rest
inside the stroke braking at BRAKE = 1/2 of the acceleration limit, so the safe ramp can
always stop it), and |c_k| <= force for a force-controlled one. A command that is not
finite (or beyond 1e30, an overflow inside the controller) or outside a limit is refused:
nothing is sent,
:class:`Trip` (a :class:`~vbcs_mb.pacing.StopRun`) names the actuator, the value and the
limit, and the last accepted command stays the actuators' state. The safe ramp
(:func:`ramp_to_safe`) starts from that last accepted command and its commands pass the
same gate, so a tripped interlock can never cause a larger command than the one it
refused.

Measured signals (:meth:`CommandGate.check_measurement`): not finite, |measured - start|
beyond the stroke, |measured - command| beyond ``tracking`` (an actuator that does not
follow, a broken sensor or a lab reporting the wrong actuator), or a measured force more
than ``force`` from its start value, also trip.

>>> from vbcs_mb.hybrid.site import ActuatorSpec
>>> g = CommandGate((ActuatorSpec("act1", "vertical"),), Limits(0.1, 1.0, 100.0, 1e5), dt=1e-3)
>>> g.arm(np.zeros(1), np.zeros(1))
>>> g.admit(0.001, 1, "test", np.array([0.0005])).tolist()        # 0.5 m/s, 500 m/s^2 from rest
Traceback (most recent call last):
...
vbcs_mb.hybrid.gate.Trip: interlock at t = 0.0010 s: act1 command acceleration 500 m/s^2 exceeds the acceleration limit 100 m/s^2
>>> g.admit(0.001, 1, "test", np.array([0.00005])).tolist()       # 0.05 m/s, 50 m/s^2: accepted
[5e-05]
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass

import numpy as np

from ..errors import OutputError
from ..output import AppendFile
from ..pacing import Pacer, StopRun

OVERFLOW = 1e30  # a command beyond this is an overflow inside the controller
BRAKE = 0.5  # the braking envelope: accepted commands can stop within the stroke at this x the acceleration limit
MARGIN = 0.4  # the ramp's own rate and acceleration: this x the limits


class Trip(StopRun):
    """An interlock tripped: the test stops safely; the message is recorded."""


@dataclass(frozen=True)
class Limits:
    stroke: float = np.inf  # m, |command - start| and |measured - start| of a displacement-controlled actuator
    velocity: float = np.inf  # m/s, |command rate|
    acceleration: float = np.inf  # m/s^2, |command acceleration|
    force: float = np.inf  # N, |force command| and |measured force - start|
    tracking: float = np.inf  # m, |measured - command| of a displacement-controlled actuator


class AuditFailed(StopRun):
    """The audit log could not be written during the test: the command is not sent and the test stops
    (the safe ramp follows, its lines kept in memory)."""


class AuditLog:
    """``commands.csv``: t, k, phase and every actuator's command, one line per command sent, each
    written whole before the command is sent (a lab can prove what was sent, up to the last line
    before a crash).

    When a line cannot be written (a full disk, a file-size limit) the file keeps its whole lines and
    :attr:`failed` says why; from then on lines are kept in memory (:attr:`unwritten`, written at
    :meth:`close` if the disk has room again). During the test that stops it (:class:`AuditFailed`,
    the command not sent); during the safe ramp it never does: the ramp must run whatever the disk."""

    def __init__(self, path, actuators):
        self.path = path
        self._f = AppendFile(path, ",".join(["t", "k", "phase"] + [f"{a.name}.cmd" for a in actuators]) + "\n")
        self.rows, self.failed, self.unwritten = 0, None, []

    def write(self, t, k, phase, cmd) -> None:
        line = f"{t:.10g},{k},{phase}," + ",".join(f"{c:.10g}" for c in cmd) + "\n"
        if self.failed is None:
            try:
                self._f.append(line)
                self.rows += 1
                return
            except OutputError as e:
                self.failed = f"{e} at k = {k}"
        if phase == "test":
            raise AuditFailed(f"the audit log failed: {self.failed}: command k = {k} not sent")
        self.unwritten.append(line)

    def close(self) -> None:
        if self.unwritten:
            try:
                self._f.append("".join(self.unwritten))
                self.rows, self.unwritten = self.rows + len(self.unwritten), []
            except OutputError:
                pass
        self._f.close(sync=True)

    def state(self) -> dict:
        """For the summary: lines written, why writing failed, and how many lines (the ramp's) are not in the file."""
        return {"lines": self.rows, "failed": self.failed, "unwritten": len(self.unwritten)}


class CommandGate:
    """The one gate between the controller (or the ramp) and the site."""

    def __init__(self, actuators, limits: Limits, dt: float, audit: AuditLog | None = None):
        self.actuators, self.limits, self.dt, self.audit = tuple(actuators), limits, float(dt), audit
        self.disp = np.array([a.control == "disp" for a in self.actuators])
        self.start = self.last = self.prev = self.start_force = None
        self.sent, self.k, self.t = 0, 0, 0.0  # commands sent; step and time of the last one

    def arm(self, cmd0, force0) -> None:
        """The actuators' state before the first command: at rest at ``cmd0`` with ``force0``."""
        self.start = np.asarray(cmd0, dtype=float).copy()
        self.last, self.prev = self.start.copy(), self.start.copy()
        self.start_force = np.asarray(force0, dtype=float).copy()
        self.k, self.t = 0, 0.0

    def _refuse(self, t, a, what):
        raise Trip(f"interlock at t = {t:.4f} s: {self.actuators[a].name} {what}")

    def check(self, t, cmd) -> None:
        """Raise :class:`Trip` unless ``cmd`` is inside every limit (nothing is changed)."""
        cmd = np.asarray(cmd, dtype=float)
        L, dt = self.limits, self.dt
        with np.errstate(all="ignore"):
            bad = ~np.isfinite(cmd) | (np.abs(cmd) > OVERFLOW)
            if bad.any():
                a = int(np.argmax(bad))
                self._refuse(t, a, f"command {cmd[a]:.4g} is not finite or beyond {OVERFLOW:g} (an overflow or NaN "
                                   "in the controller)")
            rate = (cmd - self.last) / dt
            acc = (cmd - 2 * self.last + self.prev) / (dt * dt)
            x = cmd - self.start
            rest = x + rate * np.abs(rate) / (2 * BRAKE * L.acceleration)  # where it stops braking at BRAKE x limit
        d, f = self.disp, ~self.disp
        stroke = d & (np.abs(x) > L.stroke)
        fast = d & (np.abs(rate) > L.velocity)
        jerk = d & (np.abs(acc) > L.acceleration)
        coast = d & (np.abs(rest) > L.stroke)
        force = f & (np.abs(cmd) > L.force)
        if (stroke | fast | jerk | coast | force).any():  # name the first actuator and limit
            for a in range(len(cmd)):
                if stroke[a]:
                    self._refuse(t, a, f"command {cmd[a]:.4g} m ({abs(x[a]):.4g} m from its start) exceeds the "
                                       f"stroke limit {L.stroke:g} m")
                if fast[a]:
                    self._refuse(t, a, f"command rate {rate[a]:.4g} m/s exceeds the velocity limit {L.velocity:g} m/s")
                if jerk[a]:
                    self._refuse(t, a, f"command acceleration {acc[a]:.4g} m/s^2 exceeds the acceleration limit "
                                       f"{L.acceleration:g} m/s^2")
                if coast[a]:
                    self._refuse(t, a, f"command {cmd[a]:.4g} m at {rate[a]:.4g} m/s cannot stop within the stroke "
                                       f"limit {L.stroke:g} m braking at {BRAKE:g} x the acceleration limit "
                                       f"{L.acceleration:g} m/s^2")
                if force[a]:
                    self._refuse(t, a, f"force command {cmd[a]:.4g} N exceeds the force limit {L.force:g} N")

    def admit(self, t, k, phase, cmd) -> np.ndarray:
        """Check ``cmd``; if accepted, log it and make it the last accepted command. Returns the
        command to send (a copy); the caller sends exactly that."""
        if self.start is None:
            self.arm(cmd, np.zeros(len(cmd)))
        self.check(t, cmd)
        cmd = np.array(cmd, dtype=float)
        if self.audit is not None:
            self.audit.write(t, k, phase, cmd)
        self.prev, self.last = self.last, cmd.copy()
        self.sent, self.k, self.t = self.sent + 1, k, t
        return cmd

    def check_measurement(self, t, disp, force, reference=None, of="its command") -> None:
        """Raise :class:`Trip` if a measurement is not finite, a displacement is beyond the stroke
        from the start or beyond the tracking limit from ``reference`` (default: the last
        command; ``of`` names it in the message), or a force is beyond the force limit from its
        start value."""
        L = self.limits
        ref = self.last if reference is None else np.asarray(reference, dtype=float)
        for name, x in (("displacement", disp), ("force", force)):
            bad = ~np.isfinite(x)
            if bad.any():
                self._refuse(t, int(np.argmax(bad)), f"measured {name} is not finite")
        out = self.disp & (np.abs(disp - self.start) > L.stroke)
        lag = self.disp & (np.abs(disp - ref) > L.tracking)
        for a in np.flatnonzero(out | lag):
            if out[a]:
                self._refuse(t, a, f"measured displacement {disp[a]:.4g} m is beyond the stroke limit {L.stroke:g} m "
                                   f"from its start")
            self._refuse(t, a, f"measured displacement {disp[a]:.4g} m is {abs(disp[a] - ref[a]):.4g} m "
                               f"from {of}, beyond the tracking limit {L.tracking:g} m")
        excess = np.abs(force - self.start_force) > L.force
        if excess.any():
            a = int(np.argmax(excess))
            self._refuse(t, a, f"measured force {force[a]:.4g} N is more than {L.force:g} N from its start value")


class RampPlan:
    """The safe ramp's commands, planned lazily: iterate for one row (n_act,) per step, from the last
    accepted command to ``safe`` (the start, where the stroke is measured from), each admitted by the
    gate when the gate accepted ``last``; at most :attr:`max_steps` rows, known before the first
    (:func:`ramp_bound`), so nothing of the ramp is ever held in memory and a caller can stop it
    between any two steps (a third Ctrl-C). The one ramp of the toolkit: the client's safe ramp
    (:func:`ramp_to_safe`) and the lab's ramp to rest (:meth:`~vbcs_mb.hybrid.link.limits.Envelope.ramp`).

    A displacement-controlled actuator starts at its current rate v0 = (last - prev) / dt. Each
    step its rate moves by at most a_r dt towards sign(e) min(v_r, a_r dt (sqrt(1/4 + 2 |e| /
    (a_r dt^2)) - 1/2)) (e: its distance to ``safe``; the largest rate from which steps of a_r dt
    less still stop within |e|: a trapezoidal profile), and it lands on ``safe`` once within
    s dt at a rate below s = min(a_r dt, v_r) (the landing at most doubles a step's rate and
    acceleration). v_r = min(margin x the velocity limit, d / ramp_time), d = |last - safe| +
    v0^2 / (2 a_r) (at least its distance to ``safe`` from where it comes to rest); a_r =
    margin x the acceleration limit (without one: max(|v0| / (10 dt), |last - safe| / (0.1
    ramp_time^2))), or harder (up to 0.95 x the limit) where the motion must stop within the
    stroke (:func:`_braking`; the gate's braking envelope leaves it room at BRAKE x the limit).
    So it takes ``ramp_time`` unless the limits need longer. A force-controlled actuator ramps
    linearly to ``safe`` over ``ramp_time``.

    >>> plan = RampPlan([0.01], [0.01], [0.0], [True], Limits(0.1, 1.0, 250.0), 1e-3, 0.5)
    >>> plan.max_steps, len(rows := list(plan)), rows[-1].tolist()
    (506, 500, [0.0])
    >>> RampPlan([0.01], [0.01], [0.0], [True], Limits(0.1, 1.0, 250.0), 1e-3, 1e9).max_steps  # planned at once
    1000000000005
    """

    def __init__(self, last, prev, safe, disp, limits: Limits, dt: float, ramp_time: float,
                 margin: float = MARGIN):
        self.last, self.prev, self.safe = (np.array(a, dtype=float).ravel() for a in (last, prev, safe))
        self.disp = np.asarray(disp, dtype=bool).ravel()
        self.limits, self.dt, self.ramp_time = limits, float(dt), float(ramp_time)
        if not (self.dt > 0 and self.ramp_time > 0 and np.isfinite(self.dt * self.ramp_time)):
            raise ValueError(f"a ramp needs dt > 0 and ramp_time > 0, got {dt!r} and {ramp_time!r}")
        disp, dt = self.disp, self.dt
        self.v0 = np.where(disp, (self.last - self.prev) / dt, 0.0)
        e0 = self.safe - self.last
        if np.isfinite(limits.acceleration):
            self.a_norm, self.a_max = margin * limits.acceleration, 0.95 * limits.acceleration
        else:  # no acceleration limit: stop the start rate within 10 steps, reach the ramp's within a tenth of it
            self.a_norm = max(float(np.abs(self.v0).max(initial=0.0)) / (10 * dt),
                              float(np.abs(e0).max(initial=0.0)) / (0.1 * self.ramp_time ** 2), 1e-9)
            self.a_max = np.inf
        d = np.maximum(np.abs(e0) + self.v0 * self.v0 / (2 * self.a_norm), 1e-9)  # the way back from rest
        self.v_r = np.minimum(margin * limits.velocity, d / self.ramp_time)
        self.n_force = max(1, int(round(self.ramp_time / dt)))
        #: the most steps it takes (the loop below never runs longer)
        self.max_steps = max(ramp_bound(d[disp], self.v0[disp], self.v_r[disp], self.a_norm, dt), self.n_force)

    def __iter__(self):
        last, safe, disp, dt = self.last, self.safe, self.disp, self.dt
        c, v = last.copy(), self.v0.copy()
        slow = np.minimum(self.a_norm * dt, self.v_r)  # landing: within slow dt of safe at a rate below slow
        for i in range(1, self.max_steps + 1):
            e = safe - c
            a_r = _braking(c, v, safe, self.limits.stroke, dt, self.a_norm, self.a_max)
            # the discrete braking curve: the largest rate that still stops within |e| decelerating a_r dt a step
            v_des = np.sign(e) * np.minimum(self.v_r, a_r * dt * (np.sqrt(0.25 + 2 * np.abs(e) / (a_r * dt * dt)) - 0.5))
            v = v + np.clip(v_des - v, -a_r * dt, a_r * dt)
            nxt = c + v * dt
            land = (np.abs(safe - nxt) <= slow * dt) & (np.abs(v) <= slow)
            nxt, v = np.where(land, safe, nxt), np.where(land, 0.0, v)
            n_f = self.n_force
            c = np.where(disp, nxt, safe if i >= n_f else last + (safe - last) * (i / n_f))
            yield c.copy()
            if i >= n_f and np.all(c[disp] == safe[disp]) and np.all(v[disp] == 0.0):
                return


def ramp_plan(last, prev, safe, disp, limits: Limits, dt: float, ramp_time: float,
              margin: float = MARGIN) -> np.ndarray:
    """The whole :class:`RampPlan` as an array (n_steps, n_act): for tests and plots of short ramps."""
    return np.array(list(RampPlan(last, prev, safe, disp, limits, dt, ramp_time, margin))).reshape(-1, len(
        np.atleast_1d(last)))


def _braking(c, v, start, stroke, dt, a_norm, a_max):
    """The ramp's deceleration: a_norm, or what stops the motion within 0.9 x the room left to the
    stroke's end in its direction (up to a_max; no room left: at once)."""
    room = stroke - np.sign(v) * (c - start)
    need = np.where(room > 0, v * v / (1.8 * np.maximum(room, 1e-300)), np.abs(v) / dt)
    return np.clip(need, a_norm, a_max)


def ramp_bound(d, v0, v_r, a_r, dt) -> int:
    """Steps the ramp takes at most: max over actuators of d / v_r (cruising; = max(ramp_time,
    d / (margin x velocity limit))) + (|v0| + 2 v_r) / a_r (braking the start rate, reaching and
    leaving v_r), plus 5 steps (the discrete landing); d = |last - safe| + v0^2 / (2 a_r). Computed
    in floating point and capped at 2^62 (a bound that large is a configuration that never ends)."""
    t = np.asarray(d) / np.asarray(v_r) + (np.abs(v0) + 2 * np.asarray(v_r)) / a_r
    steps = np.ceil(float(np.max(t, initial=0.0)) / dt)
    return int(min(steps, 2.0 ** 62)) + 5


def ramp_to_safe(site, gate: CommandGate, safe, ramp_time: float, should_abort=None, realtime=False) -> dict:
    """Send the :class:`RampPlan` from the gate's last accepted command through the gate to the
    site, as steps k + 1, k + 2, ... after the last command sent (paced to dt with ``realtime``);
    returns what happened: {"steps", "completed", "reason", "duration_s", "max_steps"}.
    ``should_abort(i, n)`` (before step i of at most n; a third Ctrl-C) ends it early; a gate refusal
    or a site error ends it too (the actuators then hold the last accepted command). A failing audit
    log does not: its lines are kept in memory (:class:`AuditLog`) and the ramp goes on."""
    if gate.sent == 0:  # nothing was sent: the actuators are where they started
        return {"steps": 0, "completed": True, "reason": "no command had been sent", "duration_s": 0.0,
                "max_steps": 0}
    plan = RampPlan(gate.last, gate.prev, safe, gate.disp, gate.limits, gate.dt, ramp_time)
    k0, t0, dt, n = gate.k, gate.t, gate.dt, plan.max_steps
    out = {"steps": 0, "completed": False, "reason": None, "duration_s": 0.0, "max_steps": n}
    with Pacer(dt, n) if realtime else nullcontext() as pacer:
        for i, cmd in enumerate(plan, start=1):
            if should_abort is not None and should_abort(i, n):
                out["reason"] = "forced exit (a third Ctrl-C or SIGTERM)"
                break
            started = pacer.wait(i) if pacer else 0.0
            try:
                site.set_trial(k0 + i, t0 + i * dt, gate.admit(t0 + i * dt, k0 + i, "ramp", cmd))
                site.get_daq()
            except StopRun as e:
                out["reason"] = f"the gate refused a ramp command: {e}"
                break
            except Exception as e:  # noqa: BLE001 - any site failure ends the ramp; the lab's own watchdog holds
                out["reason"] = f"site error: {type(e).__name__}: {e}"
                break
            if pacer:
                pacer.done(i, started)
            out["steps"], out["duration_s"] = i, i * dt
        else:
            out["completed"] = bool(np.all(gate.last == np.asarray(safe)))
            if not out["completed"]:
                out["reason"] = "the ramp ended away from the safe position (a defect: please report it)"
    if pacer:
        out["overruns"] = pacer.overruns
    return out
