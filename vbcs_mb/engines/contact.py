"""The wheel-rail contact law, shared by both engines: a contact spring-damper that may only push.

A spring-damper that ends on a contact (``VehicleBuilder.spring_damper(..., bottom=contact)``)
is the element between the vehicle and the rail. Its compression force is

    F = F0 + k d + c d'          N, pushing (F0: its static compression on smooth ground;
                                 d: the track's rise against the spring's top point, m)

and ``g = F0 + k d`` (= k times the penetration, the spring's geometric part; 1 for k = 0)
says whether the element reaches the rail. The laws (``[contact] law``):

- ``linear``: F always, pulling included (the paper's tied wheel);
- ``unilateral``: F where g > 0 and F > 0, else 0: the spring does not pull, nor does the
  damper (a damper that would pull at a separating contact lets go). While a contact's springs
  are all open the body above flies under its own mass, gravity and the suspension above it; it
  lands by the same law (a damper's force jumps to c d' at the touchdown). While every wheel
  stays on the rail both laws are the same arithmetic, bit for bit.

**Events within a step.** The law at the step's end (the *point* force) is exact at that time;
the integrators add a step's forces with the trapezoidal rule (central differences and
Newmark: v1 = v0 + dt/2 (a0 + a1)). A separation is a kink of F (it falls to zero
continuously): the trapezoid stays second order. A touchdown with a damper is a jump: the
step's end force is replaced by the *step force* ``(1 - theta) (F* + F1)``, twice the mean of
the force over the part of the step in contact minus the start's zero, with the crossing at
``t0 + theta dt`` interpolated linearly from g and F at both ends and ``F*`` the force just
after it. The trapezoid of the step is then its impulse to second order; the next step
starts from the point force (the engine re-evaluates the acceleration after such a step).
Chen-Ricles uses the point force (its velocity update is first order anyway).

**The flight log.** :func:`commit` accepts an evaluation as the state at its time and
records, per contact, each separation and landing at the interpolated crossing (time and
track position, the position interpolated between the two ends: the law does not care how
the contact moves). A contact is airborne while all its springs are open; one without
springs, or with a dead load (``load=``, a force that presses it whatever the springs do),
never is. Under ``linear`` the log records where the tied wheel pulled the rail instead.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .jit import kernel

LINEAR, UNILATERAL = 0, 1
LAWS = {"linear": LINEAR, "unilateral": UNILATERAL}
DEFAULT = "unilateral"
FLIGHTS = 200  # flights recorded one by one (their count, durations and totals are kept whatever the number)


class ContactState(NamedTuple):
    """The contact law's state (built by :func:`make_state`); arrays the kernels update in place.

    Per spring s: ``sc`` its contact, ``mem[s]`` (g, F) at the accepted time ``tm[0]``,
    ``cur[s]`` (g, F, point force, step force) at the last evaluation; per contact: ``has`` (1: it can leave the rail), ``xm``, ``xc``
    the track positions at both, ``air`` (1: airborne at ``tm[0]``), ``nsep``, ``toff``, ``xoff``
    (the last separation), ``tair`` (total airborne time of finished flights), ``tmax`` (longest);
    ``rec`` the first FLIGHTS flights (contact, t_off, t_on, x_off, x_on), ``nrec`` their count;
    ``tm[1]``: 1 if the last evaluation found a touchdown within its step; ``scr``: scratch.
    """

    law: int
    sc: np.ndarray
    has: np.ndarray
    mem: np.ndarray
    cur: np.ndarray
    tm: np.ndarray
    xm: np.ndarray
    xc: np.ndarray
    air: np.ndarray
    nsep: np.ndarray
    toff: np.ndarray
    xoff: np.ndarray
    tair: np.ndarray
    tmax: np.ndarray
    rec: np.ndarray
    nrec: np.ndarray
    scr: np.ndarray


def law_code(name: str) -> int:
    if name not in LAWS:
        raise ValueError(f"unknown contact law {name!r}, expected one of {', '.join(LAWS)}")
    return LAWS[name]


def make_state(law: str, spring_contact, loads) -> ContactState:
    """A fresh :class:`ContactState` for springs on ``spring_contact`` and contacts with dead ``loads`` (N)."""
    sc = np.ascontiguousarray(spring_contact, dtype=np.int64)
    nc, ns = len(loads), len(sc)
    has = ((np.bincount(sc, minlength=nc) > 0) & (np.asarray(loads, dtype=float) == 0.0)).astype(np.int64)
    z = lambda *shape: np.zeros(shape)  # noqa: E731
    return ContactState(law_code(law), sc, has, z(ns, 2), z(ns, 4), z(3), z(nc), z(nc), z(nc), z(nc), z(nc), z(nc),
                        z(nc), z(nc), z(FLIGHTS, 5), np.zeros(1, np.int64), z(nc, 3))


@kernel(inline="always")
def spring_force(cs, s, t, g, F):
    """(point force, step force) in N of contact spring s, with g and F (module docstring) at time t.

    Records (g, F) for :func:`commit`. The step force differs from the point force only at a
    touchdown within (tm[0], t], which sets ``tm[1]``."""
    Fp, Fu = F, F
    if cs.law != LINEAR:
        if not (g > 0.0 and F > 0.0):
            Fp, Fu = 0.0, 0.0
        elif t > cs.tm[0]:
            g0, F0 = cs.mem[s, 0], cs.mem[s, 1]
            if not (g0 > 0.0 and F0 > 0.0):  # it touched down within the step: at the later of both crossings
                th = 0.0
                if g0 <= 0.0:
                    th = max(th, g0 / (g0 - g))
                if F0 <= 0.0:
                    th = max(th, F0 / (F0 - F))
                Fu = (1.0 - th) * (max(0.0, F0 + th * (F - F0)) + F)
                cs.tm[1] = 1.0
    cs.cur[s, 0], cs.cur[s, 1], cs.cur[s, 2], cs.cur[s, 3] = g, F, Fp, Fu
    return Fp, Fu


@kernel
def observe(cs, g, F, x):
    """Record the springs' g and F and the contacts' positions x of a state evaluated elsewhere (the
    Exudyn engine's exchange), for :func:`init` or :func:`commit`."""
    for s in range(cs.sc.size):
        Fp = F[s] if _on(cs.law, g[s], F[s]) or cs.law == LINEAR else 0.0
        cs.cur[s, 0], cs.cur[s, 1], cs.cur[s, 2], cs.cur[s, 3] = g[s], F[s], Fp, Fp
    for k in range(cs.xc.size):
        cs.xc[k] = x[k]


@kernel(inline="always")
def _on(law, g, F):
    return F > 0.0 and (law == LINEAR or g > 0.0)


@kernel
def init(cs, t):
    """Take the last evaluation as the start at time t (no event is logged: a contact may start airborne)."""
    for s in range(cs.sc.size):
        cs.mem[s, 0], cs.mem[s, 1] = cs.cur[s, 0], cs.cur[s, 1]
    for k in range(cs.air.size):
        cs.scr[k, 0] = 0.0
    for s in range(cs.sc.size):
        if _on(cs.law, cs.cur[s, 0], cs.cur[s, 1]):
            cs.scr[cs.sc[s], 0] = 1.0
    for k in range(cs.air.size):
        cs.air[k] = 1.0 if (cs.has[k] and cs.scr[k, 0] == 0.0) else 0.0
        cs.toff[k], cs.xoff[k], cs.xm[k] = t, cs.xc[k], cs.xc[k]
    cs.tm[0], cs.tm[1] = t, 0.0


@kernel
def commit(cs, t):
    """Accept the last evaluation as the state at time t; log each contact's separation or landing
    within (tm[0], t] at the interpolated crossing. Returns True if a spring touched down within
    the step (then the step force was used: the caller re-evaluates the point force)."""
    t0, law = cs.tm[0], cs.law
    scr = cs.scr
    for k in range(cs.air.size):
        scr[k, 0], scr[k, 1], scr[k, 2] = 0.0, 0.0, 1.0  # on now, separation fraction (max), landing (min)
    for s in range(cs.sc.size):
        k = cs.sc[s]
        g0, F0, g1, F1 = cs.mem[s, 0], cs.mem[s, 1], cs.cur[s, 0], cs.cur[s, 1]
        on0, on1 = _on(law, g0, F0), _on(law, g1, F1)
        if on1:
            scr[k, 0] = 1.0
        if on0 and not on1:  # the earlier crossing of g or F downwards
            th = 1.0
            if law != LINEAR and g1 <= 0.0 < g0:
                th = min(th, g0 / (g0 - g1))
            if F1 <= 0.0 < F0:
                th = min(th, F0 / (F0 - F1))
            scr[k, 1] = max(scr[k, 1], th)
        elif on1 and not on0:  # the later crossing upwards
            th = 0.0
            if law != LINEAR and g0 <= 0.0:
                th = max(th, g0 / (g0 - g1))
            if F0 <= 0.0:
                th = max(th, F0 / (F0 - F1))
            scr[k, 2] = min(scr[k, 2], th)
        cs.mem[s, 0], cs.mem[s, 1] = g1, F1
    for k in range(cs.air.size):
        if cs.has[k]:
            air = 1.0 - scr[k, 0]
            if air != cs.air[k]:
                th = scr[k, 1] if air > 0.0 else scr[k, 2]
                te, xe = t0 + th * (t - t0), cs.xm[k] + th * (cs.xc[k] - cs.xm[k])
                if air > 0.0:
                    cs.nsep[k] += 1.0
                    cs.toff[k], cs.xoff[k] = te, xe
                else:
                    dur = te - cs.toff[k]
                    cs.tair[k] += dur
                    cs.tmax[k] = max(cs.tmax[k], dur)
                    i = cs.nrec[0]
                    if i < cs.rec.shape[0]:
                        cs.rec[i, 0], cs.rec[i, 1], cs.rec[i, 2] = k, cs.toff[k], te
                        cs.rec[i, 3], cs.rec[i, 4] = cs.xoff[k], xe
                        cs.nrec[0] = i + 1
                cs.air[k] = air
        cs.xm[k] = cs.xc[k]
    cs.tm[0] = t
    return cs.tm[1] > 0.0


def flight_log(cs: ContactState, names, t: float) -> dict:
    """{contact name: its loss of contact up to time t} for every contact that can leave the rail:
    ``separations`` (count), ``airborne_time`` and ``longest_flight`` (s, a flight still open at t
    counted to t), ``flights``: [t_off, t_on, x_off, x_on] (s, m along the track; t_on and x_on None
    while airborne), the first :data:`FLIGHTS` of them."""
    out = {}
    rec = cs.rec[: int(cs.nrec[0])]
    for k, name in enumerate(names):
        if not cs.has[k]:
            continue
        flights = [[float(r[1]), float(r[2]), float(r[3]), float(r[4])] for r in rec if int(r[0]) == k]
        total, longest = float(cs.tair[k]), float(cs.tmax[k])
        if cs.air[k]:
            open_ = t - float(cs.toff[k])
            total, longest = total + open_, max(longest, open_)
            if cs.nrec[0] < FLIGHTS:
                flights.append([float(cs.toff[k]), None, float(cs.xoff[k]), None])
        out[name] = {"separations": int(cs.nsep[k]), "airborne_time": total, "longest_flight": longest,
                     "flights": flights}
    return out
