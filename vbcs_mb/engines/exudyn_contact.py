"""The Exudyn engine's wheel-rail contact: the contact law in the staggered exchange, or Exudyn's own.

**Staggered** (``exudyn.contact = "staggered"``, the default). The wheel points are tied to the
track and the connectors are linear; the law of :mod:`.contact` is applied to the predicted
spring forces: the bridge receives the law's forces, and the difference from the linear connector
(zero while the wheel is on the rail, minus its pull while it is off) is applied at the spring's
top point through one force vector (:func:`law_forces`). :func:`check_exchange` stops a run whose
explicit exchange is unstable (under the unilateral law it would chatter instead of diverging).

**Monolithic** (``exudyn.contact = "monolithic"``). Each spring that ends on a contact is a unilateral
connector in the multibody model (:func:`unilateral_force`: the connector's own force, zero where
it would pull), so the law acts inside Exudyn's Newton iteration at the end-of-step state Exudyn
converges to, not through our prediction of it; the wheel point is tied to the track and the
bridge loaded with the predicted contact forces as in the staggered mode. What the two modes share
is the bridge exchange (checked against the independent modal reference); what differs is where
the law is applied (explicitly from a Taylor prediction, or implicitly in the solve), which is
what lift-off and landing test. Exudyn's own contact elements were tried first (docs/exudyn.md)
and fail on this problem: ``GeneralContact``'s circle-on-cable contact keeps the contact chord of
its last contact search, so a wheel that moves more than that chord in a step (2.8 cm at 100 km/h
and 1 ms, against 7 mm) sinks 0.8 mm and loads the span wrongly (Case 1's moving force: midspan
15 mm instead of 2.4 mm; right at 0.25 ms); ``ObjectContactFrictionCircleCable2D`` couples one
circle with one element (25 000 objects for Case 2) and its markers cannot be moved to the next
element during a run; ``ObjectContactCoordinate`` between a massless wheel point and a track point
agrees with the staggered mode to 0.008 % while the wheel stays on, but at the first separation its
active set (which compares with the start of the step only) accepts the wheel point 9 mm inside the
track (a massless point snaps to its spring's free length when the contact is off), and with wheel
masses of 1-100 kg Newton fails within steps at dt = 0.9 ms.
"""

from __future__ import annotations

import numpy as np

from .exudyn_exchange import worst_miss
from .exudyn_solver import ExudynDiverged

EXCHANGE_ERROR = 0.1  # largest miss of a contact spring's predicted force, in static loads (check_exchange)
MISSES = 3  # steps in a row


def check_exchange(engine, sF) -> None:
    """Stop when the contact springs' forces miss their prediction of the step before by more than
    :data:`EXCHANGE_ERROR` of their static load :data:`MISSES` steps in a row: the explicit exchange
    is unstable. A stable one misses by ~1e-3 even where wheels lift off (Case 1 on class D at
    300 km/h: 2.7e-3), more at a single step where Exudyn's own contact (monolithic) lands a wheel
    within it; an unstable one grows past 1 within steps (a 1e10 N/m suspension at 1 ms: 0.1 after
    18 steps, 18 at 20)."""
    if not engine.k or not len(sF):
        return
    worst, i = worst_miss(sF, engine._sF_next, engine._sF_scale)
    engine._misses = engine._misses + 1 if not worst <= EXCHANGE_ERROR else 0
    if engine._misses >= MISSES:
        miss = abs(sF[i] - engine._sF_next[i]) / engine._sF_scale[i]
        raise ExudynDiverged(
            f"Exudyn engine: the solution diverged at t = {engine.t:.4f} s (the force of the spring on "
            f"contact{engine.vm.cs_contact[i] + 1} missed its prediction by {miss:.3g} x its static load): "
            f"dt = {engine.dt:g} s is too large for the staggered wheel-bridge exchange with these suspension "
            "stiffnesses - reduce dt")


def law_forces(engine, top) -> bool:
    """Fill the force vector ``top`` of the springs' top bodies: per spring, the law's force minus the
    linear connector's (``dlt``, up) at its top point. Returns whether anything is non-zero."""
    vm, q = engine.vm, engine.q
    d = engine._buf["dlt"]
    top[:] = 0.0
    if not d.any():
        return False
    idx = vm.top_index
    np.add.at(top, idx[:, 0], d)
    th = idx[:, 1] >= 0
    np.add.at(top, idx[th, 1], vm.cs_offset[th] * np.cos(q[vm.cs_theta[th]]) * d[th])
    return True


def unilateral_force():
    """The force function of a contact spring's connector that only pushes (Exudyn's
    ``springForceUserFunction``, which receives u = p_top - p_bottom - offset): the connector's own
    k u + d v (its whole tension, the static preload included through the offset), zero where the
    spring part or the whole would pull (the law of :mod:`.contact`: g = -k u > 0 and F = -(k u + d v) > 0)."""

    def force(mbs, t, itemNumber, u, v, k, d, offset):
        spring = k[1] * u[1]
        total = spring + d[1] * v[1]
        return [0.0, total if (spring < 0.0 or k[1] == 0.0) and total < 0.0 else 0.0, 0.0]

    return force
