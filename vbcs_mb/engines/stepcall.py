"""The step-by-step path in one compiled call of one argument: what the hybrid loop calls each step.

A compiled call from Python pays for each argument: numba's dispatcher types it, then its wrapper
unboxes it (an array: a reference-counted record of its own, ~0.2 us idle, ~0.5 us at load). The
stepping loop of :mod:`.stepping` takes 28 arrays, so one step through it cost ~11 us of call on top
of ~9 us of arithmetic (Case 2, an idle 2-core AMD EPYC). :class:`Step` packs the loop's arguments
once into one numba structure (``numba.experimental.structref``: its fields are the engine's own
arrays, shared, not copied), and the engine calls the compiled overload of :data:`STEP` directly
with the signature resolved once (:func:`entry`): a call unboxes one pointer and one integer.

- :data:`STEP` [method](p, k0, every): one step of :data:`~.stepping.ADVANCE` from step ``k0``,
  its row into ``p.rows[0]``, checked as the loop checks when ``every`` divides k0 + 1; returns
  the failing channel or -1. The loop of ``advance`` (:func:`~.stepping._advance`, inlined), one
  step of it: the same numbers to the bit.
- :data:`PREDICT` [method](p, t1): the contacts' (w, w_dot) at the end of the next step into
  ``p.W[0]``, ``p.W[1]`` (``p.W[2]`` the forces), from the predicted (u, v) in ``p.P`` by
  :func:`~.coupling.contact_forces`: the arithmetic of the integrators' ``predict`` and of the
  engine's force function, in the same order.

The carriage forces (``fx`` of :mod:`.stepping`) are ``p.fx_on`` when ``p.ctl[0]`` is 1, else
``p.fx_off`` (no carriage forces): the engine switches them by writing ``ctl`` (shared) and fills
``fx_on``'s force buffer in place.
"""

from __future__ import annotations

import numpy as np
from numba import types
from numba.core.extending import overload
from numba.experimental import structref

from .coupling import contact_forces
from .jit import kernel
from .stepping import (CENTRAL_DIFFERENCE, CHEN_RICLES, _advance, step_central_difference as _cd,
                       step_chen_ricles as _cr, touchdown_central_difference as _cd_touchdown,
                       touchdown_chen_ricles as _cr_touchdown)

FIELDS = ("S", "cpl", "fx_off", "fx_on", "bands", "smp", "rows", "limits", "dt", "ctl", "P", "W")


@structref.register
class StepType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class Step(structref.StructRefProxy):
    """The step-by-step call's arguments (:data:`FIELDS`), made by :func:`pack`."""


structref.define_boxing(StepType, Step)


def _new(S, cpl, fx_off, fx_on, bands, smp, rows, limits, dt, ctl, P, W):  # typed by _new_overload
    raise NotImplementedError("compiled code only")


@overload(_new)
def _new_overload(S, cpl, fx_off, fx_on, bands, smp, rows, limits, dt, ctl, P, W):
    typ = StepType(list(zip(FIELDS, (S, cpl, fx_off, fx_on, bands, smp, rows, limits, dt, ctl, P, W))))

    def make(S, cpl, fx_off, fx_on, bands, smp, rows, limits, dt, ctl, P, W):
        p = structref.new(typ)
        p.S, p.cpl, p.fx_off, p.fx_on, p.bands, p.smp = S, cpl, fx_off, fx_on, bands, smp
        p.rows, p.limits, p.dt, p.ctl, p.P, p.W = rows, limits, dt, ctl, P, W
        return p

    return make


@kernel(error_model="numpy")
def pack(S, cpl, fx_off, fx_on, bands, smp, rows, limits, dt, ctl, P, W):
    """A :class:`Step` of these (the arrays shared with the caller)."""
    return _new(S, cpl, fx_off, fx_on, bands, smp, rows, limits, dt, ctl, P, W)


@kernel(error_model="numpy")
def step_central_difference(p, k0, every):
    """One step of central differences from step ``k0`` (:data:`STEP`)."""
    fx = p.fx_on if p.ctl[0] else p.fx_off
    return _advance(_cd, _cd_touchdown, k0, 1, p.dt, p.S, p.cpl, fx, p.bands, p.smp, p.rows, True, p.limits, every)[1]


@kernel(error_model="numpy")
def step_chen_ricles(p, k0, every):
    """One step of Chen-Ricles from step ``k0`` (:data:`STEP`)."""
    fx = p.fx_on if p.ctl[0] else p.fx_off
    return _advance(_cr, _cr_touchdown, k0, 1, p.dt, p.S, p.cpl, fx, p.bands, p.smp, p.rows, True, p.limits, every)[1]


@kernel(error_model="numpy")
def predict_central_difference(p, t1):
    """u1 = u + dt v + (dt^2/2) a, v1 = v + dt a (as ``CentralDifference.predict``), then the contacts at t1."""
    u, v, a, P, dt = p.S[0], p.S[1], p.S[2], p.P, p.dt
    h = 0.5 * dt * dt
    for i in range(u.size):
        P[0, i] = u[i] + dt * v[i] + h * a[i]
        P[1, i] = v[i] + dt * a[i]
    FX, W = p.fx_off[0], p.W
    contact_forces(p.cpl, t1, P[0], P[1], FX[0], W[0], W[1], W[2], P[2])


@kernel(error_model="numpy")
def predict_chen_ricles(p, t1):
    """u1 = u + dt v + dt^2 z, v1 = v + dt z (z = alpha a, as ``ChenRicles.predict``), then the contacts at t1."""
    u, v, z, P, dt = p.S[0], p.S[1], p.S[3], p.P, p.dt
    h = dt * dt
    for i in range(u.size):
        P[0, i] = u[i] + dt * v[i] + h * z[i]
        P[1, i] = v[i] + dt * z[i]
    FX, W = p.fx_off[0], p.W
    contact_forces(p.cpl, t1, P[0], P[1], FX[0], W[0], W[1], W[2], P[2])


STEP = {CENTRAL_DIFFERENCE: step_central_difference, CHEN_RICLES: step_chen_ricles}
PREDICT = {CENTRAL_DIFFERENCE: predict_central_difference, CHEN_RICLES: predict_chen_ricles}


def entry(d, *args):
    """Kernel ``d``'s compiled overload for exactly the types of ``args`` (loaded from numba's cache or
    compiled now, not called): a callable that skips the dispatcher's typing of each argument, for
    arguments of these types only."""
    from numba import typeof

    return d.compile(tuple(typeof(a) for a in args))


def attach(engine) -> None:
    """Give a hand-coded engine with a compiled loop its step-by-step calls: ``_step1(pack, k0, every)``
    (-> the failing channel or -1) and ``_predict1(pack, t1)`` (``None`` where the kernels run as plain
    Python: then ``_step1`` is the plain-Python loop, one step a call, and the engine predicts in Python)."""
    e = engine
    if e.python:
        dt = e.setup.dt
        e._step1 = lambda _, k0, every: e._advance(k0, 1, dt, e._S, e.coupling, e._fx(), e._bands, e._smp,
                                                   e._step_row, True, e._limits, every)[1]
        return
    nc = e.w.size
    e._pack_W = W = np.zeros((3, nc))
    e._pack = p = pack(e._S, e.coupling, e._fx_off, e._fx_on, e._bands, e._smp, e._step_row, e._limits,
                       float(e.setup.dt), e._ctl, np.zeros((3, e.n)), W)
    e._step1 = entry(STEP[e._method], p, 0, 0)
    e._predict1 = entry(PREDICT[e._method], p, 0.0)
