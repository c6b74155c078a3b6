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

from .jit import kernel, python

LINEAR, UNILATERAL = 0, 1
LAWS = {"linear": LINEAR, "unilateral": UNILATERAL}
DEFAULT = "unilateral"
FLIGHTS = 200  # flights recorded one by one (their count, durations and totals are kept whatever the number)


class ContactState(NamedTuple):
    """The contact law's state (built by :func:`make_state`): ``law``, ``sc`` (each spring's contact) and
    one 2-D buffer the kernels update in place, whose parts :func:`views` gives (one array, and the
    kernels take the three as arguments, not the tuple: each array of a compiled call's arguments
    costs its call from Python ~0.4 us, a nested tuple more). The parts are blocks of its rows,
    sliced, not reshaped (a reshape in a kernel makes its cached code import numba's array module
    when it loads, ~60 ms a process):

    - ``tm`` = (accepted time, touchdowns in the last evaluation, springs off the rail in it, recorded
      flights, springs off at the accepted time, -, -, -);
    - ``sg[s, 0:2]``, ``sg[s, 2:4]``: (g, F) of spring s at the accepted time and at the last evaluation;
      ``sg[s, 4:6]``: its static compression S0 (N) and, after an evaluation with a touchdown, its point
      force minus its step force;
    - ``cf[k]`` per contact: the track position at the accepted time and at the last evaluation,
      ``has`` (1: it can leave the rail), ``air`` (1: airborne at the accepted time), ``nsep``,
      ``toff``, ``xoff`` (the last separation), ``tair`` (total airborne time of the finished
      flights), ``tmax`` (the longest), ``dR`` (the step forces' excess at the contact), 3 scratch;
    - ``rec``: the first FLIGHTS flights (contact, t_off, t_on, x_off, x_on).
    """

    law: int
    sc: np.ndarray
    buf: np.ndarray


XM, XC, HAS, AIR, NSEP, TOFF, XOFF, TAIR, TMAX, DR, SCR = range(11)  # columns of cf
T_MEM, TOUCH, OFF, NREC, OFF_MEM = range(5)  # entries of tm
_TM, _CF = 8, SCR + 3  # sizes: tm, a row of cf
_W = max(_TM, 6, _CF, 5)  # the buffer's width: its widest part


def law_code(name: str) -> int:
    if name not in LAWS:
        raise ValueError(f"unknown contact law {name!r}, expected one of {', '.join(LAWS)}")
    return LAWS[name]


def make_state(law: str, spring_contact, loads, static=None) -> ContactState:
    """A fresh :class:`ContactState` for springs on ``spring_contact`` (with static compressions ``static``,
    N) and contacts with dead ``loads`` (N)."""
    sc = np.ascontiguousarray(spring_contact, dtype=np.int64)
    nc, ns = len(loads), len(sc)
    cs = ContactState(law_code(law), sc, np.zeros((1 + ns + nc + FLIGHTS, _W)))
    tm, sg, cf, rec = python(views)(sc, cs.buf)  # from Python: nothing to compile
    cf[:, HAS] = (np.bincount(sc, minlength=nc) > 0) & (np.asarray(loads, dtype=float) == 0.0)
    if static is not None:
        sg[:, 4] = static
    return cs


@kernel(inline="always")
def views(sc, b):
    """(tm, sg, cf, rec): the parts of the state's buffer ``b`` (:class:`ContactState`, springs on
    contacts ``sc``), views of it."""
    o = 1 + sc.size
    nc = b.shape[0] - o - FLIGHTS
    return b[0, :_TM], b[1:o, :6], b[o:o + nc, :_CF], b[o + nc:, :5]


@kernel(inline="always")
def _on(law, g, F):
    return F > 0.0 and (law == LINEAR or g > 0.0)


@kernel(inline="always")
def touchdown(g0, F0, g, F):
    """The step force (N) of a spring that was off the rail with (g0, F0) at the step's start and is on
    it with (g, F) at its end: (1 - theta) (F* + F), theta at the later crossing of g and F."""
    th = 0.0
    if g0 <= 0.0:
        th = max(th, g0 / (g0 - g))
    if F0 <= 0.0:
        th = max(th, F0 / (F0 - F))
    return (1.0 - th) * (max(0.0, F0 + th * (F - F0)) + F)


@kernel
def observe(law, sc, buf, g, F, x):
    """Record the springs' g and F and the contacts' positions x of a state evaluated elsewhere (the
    Exudyn engine's exchange: the point law), for :func:`init` or :func:`commit`."""
    tm, sg, cf, rec = views(sc, buf)
    off = 0
    for s in range(sc.size):
        sg[s, 2], sg[s, 3] = g[s], F[s]
        if not _on(law, g[s], F[s]):
            off += 1
    for k in range(cf.shape[0]):
        cf[k, XC] = x[k]
    tm[TOUCH], tm[OFF] = 0.0, off


@kernel(inline="always")
def _accept(tm, sg, cf):
    """The last evaluation becomes the accepted state."""
    for s in range(sg.shape[0]):
        sg[s, 0], sg[s, 1] = sg[s, 2], sg[s, 3]
    for k in range(cf.shape[0]):
        cf[k, XM] = cf[k, XC]
    tm[OFF_MEM] = tm[OFF]


@kernel
def init(law, sc, buf, t):
    """Take the last evaluation as the start at time t (no event is logged: a contact may start airborne)."""
    tm, sg, cf, rec = views(sc, buf)
    for k in range(cf.shape[0]):
        cf[k, SCR] = 0.0
    for s in range(sc.size):
        if _on(law, sg[s, 2], sg[s, 3]):
            cf[sc[s], SCR] = 1.0
    for k in range(cf.shape[0]):
        cf[k, AIR] = 1.0 if (cf[k, HAS] > 0.0 and cf[k, SCR] == 0.0) else 0.0
        cf[k, TOFF], cf[k, XOFF] = t, cf[k, XC]
    _accept(tm, sg, cf)
    tm[T_MEM] = t


@kernel(error_model="numpy")
def commit(law, sc, buf, t):
    """Accept the last evaluation as the state at time t; log each contact's separation or landing
    within (tm[0], t] at the interpolated crossing. Returns True if a spring touched down within
    the step (then its step force was used: the caller restarts from the point force). While every
    spring stays on the rail it only keeps the evaluation."""
    tm, sg, cf, rec = views(sc, buf)
    t0 = tm[T_MEM]
    tm[T_MEM] = t
    if tm[OFF] == 0.0 and tm[OFF_MEM] == 0.0:
        _accept(tm, sg, cf)
        return False
    for k in range(cf.shape[0]):
        cf[k, SCR], cf[k, SCR + 1], cf[k, SCR + 2] = 0.0, 0.0, 1.0  # on now, separation (max), landing (min)
    for s in range(sc.size):
        k = sc[s]
        g0, F0, g1, F1 = sg[s, 0], sg[s, 1], sg[s, 2], sg[s, 3]
        on0, on1 = _on(law, g0, F0), _on(law, g1, F1)
        if on1:
            cf[k, SCR] = 1.0
        if on0 and not on1:  # the earlier crossing of g or F downwards
            th = 1.0
            if law != LINEAR and g1 <= 0.0 < g0:
                th = min(th, g0 / (g0 - g1))
            if F1 <= 0.0 < F0:
                th = min(th, F0 / (F0 - F1))
            cf[k, SCR + 1] = max(cf[k, SCR + 1], th)
        elif on1 and not on0:  # the later crossing upwards
            th = 0.0
            if law != LINEAR and g0 <= 0.0:
                th = max(th, g0 / (g0 - g1))
            if F0 <= 0.0:
                th = max(th, F0 / (F0 - F1))
            cf[k, SCR + 2] = min(cf[k, SCR + 2], th)
    for k in range(cf.shape[0]):
        if cf[k, HAS] > 0.0:
            air = 1.0 - cf[k, SCR]
            if air != cf[k, AIR]:
                th = cf[k, SCR + 1] if air > 0.0 else cf[k, SCR + 2]
                te, xe = t0 + th * (t - t0), cf[k, XM] + th * (cf[k, XC] - cf[k, XM])
                if air > 0.0:
                    cf[k, NSEP] += 1.0
                    cf[k, TOFF], cf[k, XOFF] = te, xe
                else:
                    dur = te - cf[k, TOFF]
                    cf[k, TAIR] += dur
                    cf[k, TMAX] = max(cf[k, TMAX], dur)
                    i = int(tm[NREC])
                    if i < rec.shape[0]:
                        rec[i, 0], rec[i, 1], rec[i, 2] = k, cf[k, TOFF], te
                        rec[i, 3], rec[i, 4] = cf[k, XOFF], xe
                        tm[NREC] = i + 1
                cf[k, AIR] = air
    _accept(tm, sg, cf)
    return tm[TOUCH] > 0.0


def flight_log(cs: ContactState, names, t: float) -> dict:
    """{contact name: its loss of contact up to time t} for every contact that can leave the rail:
    ``separations`` (count), ``airborne_time`` and ``longest_flight`` (s, a flight still open at t
    counted to t), ``flights``: [t_off, t_on, x_off, x_on] (s, m along the track; t_on and x_on None
    while airborne), the first :data:`FLIGHTS` of them."""
    out = {}
    tm, sg, cf, rec = python(views)(cs.sc, cs.buf)  # from Python: nothing to compile
    nrec = int(tm[NREC])
    rec = rec[:nrec]
    for k, name in enumerate(names):
        if not cf[k, HAS]:
            continue
        flights = [[float(r[1]), float(r[2]), float(r[3]), float(r[4])] for r in rec if int(r[0]) == k]
        total, longest = float(cf[k, TAIR]), float(cf[k, TMAX])
        if cf[k, AIR]:
            open_ = t - float(cf[k, TOFF])
            total, longest = total + open_, max(longest, open_)
            if nrec < FLIGHTS:
                flights.append([float(cf[k, TOFF]), None, float(cf[k, XOFF]), None])
        out[name] = {"separations": int(cf[k, NSEP]), "airborne_time": total, "longest_flight": longest,
                     "flights": flights}
    return out
