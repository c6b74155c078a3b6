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
    costs its call from Python ~0.4 us, a nested tuple more). The buffer is a structure of arrays:
    each quantity is one row (a spring's or a contact's value in its column), so the kernels' loops
    over springs and contacts read and write contiguous rows, and accepting a step copies whole rows
    (:func:`_accept`). The parts are blocks of its rows, sliced, not reshaped (a reshape in a kernel
    makes its cached code import numba's array module when it loads, ~60 ms a process):

    - ``tm`` = (accepted time, touchdowns in the last evaluation, springs off the rail in it, recorded
      flights, springs off at the accepted time, the number of contacts, -, -);
    - ``sg[0:2, s]``, ``sg[2:4, s]``: (g, F) of spring s at the accepted time and at the last evaluation;
      ``sg[4, s]``: after an evaluation with a touchdown, its point force minus its step force;
    - ``cf[:, k]`` per contact: the track position at the accepted time and at the last evaluation,
      ``has`` (1: it can leave the rail), ``air`` (1: airborne at the accepted time), ``nsep``,
      ``toff``, ``xoff`` (the last separation), ``tair`` (total airborne time of the finished
      flights), ``tmax`` (the longest), ``dR`` (the step forces' excess at the contact), 3 scratch;
    - ``rec[:, i]``: the first FLIGHTS flights (contact, t_off, t_on, x_off, x_on).
    """

    law: int
    sc: np.ndarray
    buf: np.ndarray


XM, XC, HAS, AIR, NSEP, TOFF, XOFF, TAIR, TMAX, DR, SCR = range(11)  # rows of cf
T_MEM, TOUCH, OFF, NREC, OFF_MEM, NC = range(6)  # entries of tm
_TM, _SG, _CF, _REC = 8, 5, SCR + 3, 5  # rows: tm's entries (one row), sg, cf, rec
SG0 = 1  # the buffer's first row of sg; then cf's, then rec's
CF0 = SG0 + _SG
REC0 = CF0 + _CF
_ROWS = REC0 + _REC


def law_code(name: str) -> int:
    if name not in LAWS:
        raise ValueError(f"unknown contact law {name!r}, expected one of {', '.join(LAWS)}")
    return LAWS[name]


def make_state(law: str, spring_contact, loads) -> ContactState:
    """A fresh :class:`ContactState` for springs on ``spring_contact`` and contacts with dead ``loads`` (N)."""
    sc = np.ascontiguousarray(spring_contact, dtype=np.int64)
    nc, ns = len(loads), len(sc)
    cs = ContactState(law_code(law), sc, np.zeros((_ROWS, max(_TM, ns, nc, FLIGHTS))))
    cs.buf[0, NC] = nc
    tm, sg, cf, rec = python(views)(sc, cs.buf)  # from Python: nothing to compile
    cf[HAS] = (np.bincount(sc, minlength=nc) > 0) & (np.asarray(loads, dtype=float) == 0.0)
    return cs


@kernel(inline="always")
def views(sc, b):
    """(tm, sg, cf, rec): the parts of the state's buffer ``b`` (:class:`ContactState`, springs on
    contacts ``sc``), views of it (2-D blocks of rows: :func:`rows` gives one quantity's row)."""
    nc = int(b[0, NC])
    return b[0, :_TM], b[SG0:CF0, :sc.size], b[CF0:REC0, :nc], b[REC0:_ROWS, :FLIGHTS]


@kernel(inline="always")
def spring_row(sc, b, q):
    """Row ``q`` of ``sg`` in the buffer ``b`` as a contiguous 1-D view (a loop over it can vectorise; a row
    of the 2-D block :func:`views` gives has a stride the compiler does not know)."""
    return b[SG0 + q, :sc.size]


@kernel(inline="always")
def contact_row(b, q):
    """Row ``q`` of ``cf`` in the buffer ``b`` as a contiguous 1-D view (:func:`spring_row`)."""
    return b[CF0 + q, :int(b[0, NC])]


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
        sg[2, s], sg[3, s] = g[s], F[s]
        if not _on(law, g[s], F[s]):
            off += 1
    for k in range(cf.shape[1]):
        cf[XC, k] = x[k]
    tm[TOUCH], tm[OFF] = 0.0, off


@kernel(inline="always")
def _accept(sc, b):
    """The last evaluation becomes the accepted state: three contiguous rows copied."""
    g0, F0, g1, F1 = spring_row(sc, b, 0), spring_row(sc, b, 1), spring_row(sc, b, 2), spring_row(sc, b, 3)
    for s in range(sc.size):
        g0[s] = g1[s]
    for s in range(sc.size):
        F0[s] = F1[s]
    xm, xc = contact_row(b, XM), contact_row(b, XC)
    for k in range(xm.size):
        xm[k] = xc[k]
    b[0, OFF_MEM] = b[0, OFF]


@kernel
def init(law, sc, buf, t):
    """Take the last evaluation as the start at time t (no event is logged: a contact may start airborne)."""
    tm, sg, cf, rec = views(sc, buf)
    for k in range(cf.shape[1]):
        cf[SCR, k] = 0.0
    for s in range(sc.size):
        if _on(law, sg[2, s], sg[3, s]):
            cf[SCR, sc[s]] = 1.0
    for k in range(cf.shape[1]):
        cf[AIR, k] = 1.0 if (cf[HAS, k] > 0.0 and cf[SCR, k] == 0.0) else 0.0
        cf[TOFF, k], cf[XOFF, k] = t, cf[XC, k]
    _accept(sc, buf)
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
        _accept(sc, buf)
        return False
    for k in range(cf.shape[1]):
        cf[SCR, k], cf[SCR + 1, k], cf[SCR + 2, k] = 0.0, 0.0, 1.0  # on now, separation (max), landing (min)
    for s in range(sc.size):
        k = sc[s]
        g0, F0, g1, F1 = sg[0, s], sg[1, s], sg[2, s], sg[3, s]
        on0, on1 = _on(law, g0, F0), _on(law, g1, F1)
        if on1:
            cf[SCR, k] = 1.0
        if on0 and not on1:  # the earlier crossing of g or F downwards
            th = 1.0
            if law != LINEAR and g1 <= 0.0 < g0:
                th = min(th, g0 / (g0 - g1))
            if F1 <= 0.0 < F0:
                th = min(th, F0 / (F0 - F1))
            cf[SCR + 1, k] = max(cf[SCR + 1, k], th)
        elif on1 and not on0:  # the later crossing upwards
            th = 0.0
            if law != LINEAR and g0 <= 0.0:
                th = max(th, g0 / (g0 - g1))
            if F0 <= 0.0:
                th = max(th, F0 / (F0 - F1))
            cf[SCR + 2, k] = min(cf[SCR + 2, k], th)
    for k in range(cf.shape[1]):
        if cf[HAS, k] > 0.0:
            air = 1.0 - cf[SCR, k]
            if air != cf[AIR, k]:
                th = cf[SCR + 1, k] if air > 0.0 else cf[SCR + 2, k]
                te, xe = t0 + th * (t - t0), cf[XM, k] + th * (cf[XC, k] - cf[XM, k])
                if air > 0.0:
                    cf[NSEP, k] += 1.0
                    cf[TOFF, k], cf[XOFF, k] = te, xe
                else:
                    dur = te - cf[TOFF, k]
                    cf[TAIR, k] += dur
                    cf[TMAX, k] = max(cf[TMAX, k], dur)
                    i = int(tm[NREC])
                    if i < rec.shape[1]:
                        rec[0, i], rec[1, i], rec[2, i] = k, cf[TOFF, k], te
                        rec[3, i], rec[4, i] = cf[XOFF, k], xe
                        tm[NREC] = i + 1
                cf[AIR, k] = air
    _accept(sc, buf)
    return tm[TOUCH] > 0.0


def flight_log(cs: ContactState, names, t: float) -> dict:
    """{contact name: its loss of contact up to time t} for every contact that can leave the rail:
    ``separations`` (count), ``airborne_time`` and ``longest_flight`` (s, a flight still open at t
    counted to t), ``flights``: [t_off, t_on, x_off, x_on] (s, m along the track; t_on and x_on None
    while airborne), the first :data:`FLIGHTS` of them."""
    out = {}
    tm, sg, cf, rec = python(views)(cs.sc, cs.buf)  # from Python: nothing to compile
    nrec = int(tm[NREC])
    rec = rec[:, :nrec].T  # a flight a row
    for k, name in enumerate(names):
        if not cf[HAS, k]:
            continue
        flights = [[float(r[1]), float(r[2]), float(r[3]), float(r[4])] for r in rec if int(r[0]) == k]
        total, longest = float(cf[TAIR, k]), float(cf[TMAX, k])
        if cf[AIR, k]:
            open_ = t - float(cf[TOFF, k])
            total, longest = total + open_, max(longest, open_)
            if nrec < FLIGHTS:
                flights.append([float(cf[TOFF, k]), None, float(cf[XOFF, k]), None])
        out[name] = {"separations": int(cf[NSEP, k]), "airborne_time": total, "longest_flight": longest,
                     "flights": flights}
    return out
