"""The start ramp: the actuators from where the lab rests to the test's first target, before step 1.

A lab knows nothing of the track: its actuators rest where they rest (a real rig at its home
position; the virtual lab on the track under it, or level with ``hybrid.lab_rest = "level"``), while
the numerical substructure starts with its contacts on the roughness (and the bridge's deflection)
under the specimen. The first command of the test must not be that jump (a 4 mm offset is 4 m/s in
one 1 ms step). So before step 1 the loop moves every displacement-controlled actuator from its
rest r to its first target c_0 along the same plan as the safe ramp (:func:`~.gate.ramp_plan`, the
trapezoidal velocity profile that lands at rest: from (r, rate 0) to c_0 in about 1.2 x
``hybrid.start_ramp_time``, gentler: :func:`start_plan`), every command through the
:class:`~.gate.CommandGate` (the stroke,
velocity, acceleration and braking limits from the rest, which stays the gate's start: the safe
ramp at the end goes back there) and into the audit log as phase ``start``, every measurement
checked like the test's, paced to dt with ``--realtime``. A force-controlled actuator's first
target is its measured force: it holds.

Its commands are steps k = 1 .. R of the site, at t = (k - R) dt (the ramp ends at t = 0, where
the test starts); the test's step j is then site step R + j at t = j dt. It is not in the time
series (which starts at t = 0) but in ``commands.csv`` and in ``summary.json`` as
``hybrid.start_ramp``. No ramp where every actuator already rests within ``TOLERANCE`` of its first
target (the virtual lab on the track: the local site starts exactly there, so its results are
unchanged). Before it, a rest farther than ``hybrid.tracking_limit`` from the start stops the test
with nothing sent (the wrong actuator or a lab set up for another test, not an offset to bridge).

>>> import numpy as np
>>> from vbcs_mb.hybrid.gate import CommandGate, Limits
>>> from vbcs_mb.hybrid.site import ActuatorSpec
>>> gate = CommandGate((ActuatorSpec("act1", "vertical"),), Limits(0.1, 1.0, 250.0), dt=1e-3)
>>> gate.arm(np.array([0.0013]), np.zeros(1))          # at rest 1.3 mm up; the test starts at -2.7 mm
>>> rows = start_plan(gate, np.array([-0.0027]), ramp_time=2.0)
>>> len(rows), rows[-1].tolist(), round(float(np.abs(np.diff(rows[:, 0])).max() / 1e-3), 4)   # steps, end, m/s
(2444, [-0.0027], 0.002)
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import replace

import numpy as np

from ..errors import VbcsError
from ..pacing import Pacer, StopRun
from .gate import MARGIN, CommandGate, ramp_plan

TOLERANCE = 1e-6  # m: a rest this close to the first target is the start (an actuator's resolution)
SOFT = 4.5  # the start ramp's acceleration, x d / T^2: the rate builds up over about a third of the ramp


def start_plan(gate: CommandGate, target, ramp_time: float) -> np.ndarray:
    """The commands (steps, actuators) from the gate's start at rest to ``target``, landing there at rest;
    empty when every displacement-controlled actuator is within TOLERANCE of it.

    :func:`~.gate.ramp_plan` with its acceleration softened to a_s = SOFT d / T^2 (d the longest distance,
    T = ``ramp_time``; never above the gate's): the rate then builds up over about a third of the ramp,
    which lasts about 1.2 T. So the ramp leaves a lightly damped specimen nearly at rest: in an undamped
    one between 1.5 and 20 Hz, moved 4 mm over T = 2 s, the residual vibration is 0.03 % of the distance
    (median; 1.8 % at worst, at 1.8 Hz), against 1 % (8 %) at the gate's full acceleration."""
    target = np.where(gate.disp, np.asarray(target, dtype=float), gate.start)
    d = float(np.abs(target - gate.start)[gate.disp].max(initial=0.0))
    if not d > TOLERANCE:
        return np.zeros((0, len(target)))
    soft = replace(gate.limits, acceleration=min(gate.limits.acceleration, SOFT * d / ramp_time ** 2 / MARGIN))
    return ramp_plan(gate.last, gate.prev, target, gate.disp, soft, gate.dt, ramp_time)


def ramp_to_start(site, gate: CommandGate, target, ramp_time: float, should_abort=None, realtime=False):
    """Send the :func:`start_plan` through ``gate`` to ``site`` (steps 1 .. R, t = (k - R) dt); check each
    measurement. Returns (report, last Daq or None, why it stopped or None): the report is
    ``hybrid.start_ramp``: steps, duration_s, completed, distance_m (the largest |target - rest|),
    peak_rate_m_s, reason, and with ``realtime`` overruns. ``should_abort()``, asked before each step, ends it
    when it returns a reason (a signal's name)."""
    plan = start_plan(gate, target, ramp_time)
    dist = np.abs(np.where(gate.disp, np.asarray(target, dtype=float) - gate.start, 0.0))
    out = {"steps": 0, "duration_s": 0.0, "completed": True, "distance_m": float(dist.max(initial=0.0)),
           "peak_rate_m_s": 0.0, "reason": None}
    if not len(plan):
        out["reason"] = f"the actuators rest at the test's start (within {TOLERANCE * 1e6:g} um)"
        return out, None, None
    n, dt, daq, stop = len(plan), gate.dt, None, None
    rates = np.abs(np.diff(np.vstack([gate.start, plan]), axis=0))[:, gate.disp] / dt
    out["peak_rate_m_s"] = float(rates.max(initial=0.0))
    with Pacer(dt, n) if realtime else nullcontext() as pacer:
        for i, cmd in enumerate(plan, start=1):
            stop = should_abort() if should_abort is not None else None
            if stop:
                break
            started = pacer.wait(i) if pacer else 0.0
            t = (i - n) * dt
            try:
                site.set_trial(i, t, gate.admit(t, i, "start", cmd))
                daq = site.get_daq()
                gate.check_measurement(t, daq.disp, daq.force)
            except StopRun as e:
                stop = f"start ramp: {e}"
                break
            except VbcsError as e:
                stop = f"lab link lost in the start ramp at t = {t:.4f} s: {e}"
                break
            if pacer:
                pacer.done(i, started)
            out["steps"], out["duration_s"] = i, i * dt
    out["completed"] = stop is None
    out["reason"] = stop
    if pacer:
        out["overruns"] = pacer.overruns
    return out, daq, stop
