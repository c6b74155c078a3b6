"""The hand-coded engine's time loop in compiled code: a block of steps in one call.

:data:`ADVANCE` (one kernel per integrator) takes ``m`` steps of central differences or Chen-Ricles (the same
arithmetic, in the same order, as :class:`~vbcs_mb.engines.integrators.CentralDifference`
and :class:`~vbcs_mb.engines.integrators.ChenRicles` with the engine's force function:
bit-identical results, tests/test_stepping.py), samples the output channels after each
step (:func:`fill_row`) and checks every ``every``-th row as the engine's divergence
guard does (``|x| <= limit`` per channel, NaN failing). It returns how many steps it took
and the first failing channel (-1: none); the engine turns a failure into the same
:class:`~vbcs_mb.errors.DivergedError` as step-by-step stepping.

The arguments are tuples of arrays (built once by the engine: :func:`pack`):

- ``st`` = (u, v, a, z, r, tmp, vp): the state (z: Chen-Ricles' alpha a) and scratch;
- ``fx`` = (fext, w, wd, R, car_idx, car_f): the injected contact forces, the contact
  kinematics and forces written by the step, and the longitudinal carriage forces
  (``car_f[i]`` at unknown ``car_idx[i]``; both empty when none are applied);
- ``bands`` = the (ab, lo, hi) of C, K, M and the factor of the step's matrix
  (central differences: M + dt/2 C; Chen-Ricles: the factor of M, then of 4M + 2dt C + dt^2 K);
- ``smp`` = (mid, body_dofs, car_x0, car_dof, V): what :func:`fill_row` needs.

A Case 2 step (70 unknowns, 80 contacts) takes a few microseconds this way; through
Python, one call per operation, it took 17-26 us (docs/performance.md).
"""

from __future__ import annotations

from .jit import kernel

from .banded import _matvec, _solve
from .coupling import contact_forces

CENTRAL_DIFFERENCE, CHEN_RICLES = 0, 1


@kernel
def fill_row(row, mid, u, v, a, body_dofs, car_x0, car_dof, s, w, R):
    """Channel values in the order of :func:`~vbcs_mb.engines.base.channel_names`."""
    ns, nb = mid.shape
    for j in range(ns):
        d, dv, da = 0.0, 0.0, 0.0
        for i in range(nb):
            d += mid[j, i] * u[i]
            dv += mid[j, i] * v[i]
            da += mid[j, i] * a[i]
        row[3 * j], row[3 * j + 1], row[3 * j + 2] = d, dv, da
    i = 3 * ns
    for k in range(body_dofs.size):
        row[i + k] = u[body_dofs[k]]
    i += body_dofs.size
    for k in range(car_x0.size):
        row[i + k] = car_x0[k] + s + (u[car_dof[k]] if car_dof[k] >= 0 else 0.0)
    i += car_x0.size
    for c in range(w.size):
        row[i + 2 * c], row[i + 2 * c + 1] = w[c], R[c]


@kernel(inline="always")
def _force(cpl, t, u, v, fx, out):
    fext, w, wd, R, car_idx, car_f = fx
    contact_forces(cpl, t, u, v, fext, w, wd, R, out)
    for i in range(car_idx.size):
        out[car_idx[i]] += car_f[i]


@kernel(inline="always")
def _residual(cpl, t, u, vf, v, fx, C, K, r, tmp):
    """r = f(t, u, vf) - C v - K u (as BandedSystem.residual; vf: the velocity the contacts see)."""
    _force(cpl, t, u, vf, fx, r)
    _matvec(C[0], C[2], v, tmp)
    for i in range(r.size):
        r[i] -= tmp[i]
    _matvec(K[0], K[2], u, tmp)
    for i in range(r.size):
        r[i] -= tmp[i]


@kernel
def step_central_difference(t1, dt, st, cpl, fx, bands):
    """One step of :class:`~vbcs_mb.engines.integrators.CentralDifference`."""
    u, v, a, z, r, tmp, vp = st
    C, K, M, F, F2 = bands
    h = 0.5 * dt * dt
    hd = 0.5 * dt
    for i in range(u.size):
        u[i] += dt * v[i] + h * a[i]
    for i in range(u.size):
        vp[i] = v[i] + dt * a[i]
    for i in range(u.size):
        v[i] += hd * a[i]
    _residual(cpl, t1, u, vp, v, fx, C, K, r, tmp)  # contacts at the predicted velocity, damping at v
    _solve(F[0], F[1], F[2], r, a)
    for i in range(u.size):
        v[i] += hd * a[i]


@kernel
def step_chen_ricles(t1, dt, st, cpl, fx, bands):
    """One step of :class:`~vbcs_mb.engines.integrators.ChenRicles` (z = alpha a)."""
    u, v, a, z, r, tmp, vp = st
    C, K, M, Mf, Df = bands
    dt2 = dt * dt
    for i in range(u.size):
        u[i] += dt * v[i] + dt2 * z[i]
    for i in range(u.size):
        v[i] += dt * z[i]
    _residual(cpl, t1, u, v, v, fx, C, K, r, tmp)
    _solve(Mf[0], Mf[1], Mf[2], r, a)
    _matvec(M[0], M[2], a, z)
    for i in range(z.size):
        tmp[i] = 4.0 * z[i]
    _solve(Df[0], Df[1], Df[2], tmp, z)


@kernel(inline="always")
def _advance(step, k0, m, dt, st, cpl, fx, bands, smp, rows, keep, limits, every):
    """Take ``m`` steps of ``step`` from step ``k0`` (t = k0 dt), unless the guard stops them; see the
    module docstring. Inlined into one kernel per integrator (:data:`ADVANCE`), so a run compiles
    only its own integrator's step.

    With ``keep``, ``rows[i]`` (m, 1 + channels) receives [t, channels] after step i (the run's
    rows: time, then :func:`fill_row`); otherwise nothing is sampled but the rows the guard checks,
    into ``rows[0]`` (the kernel allocates nothing: an allocation would make its cached code load
    numba's array module, ~60 ms a process).
    Every step k with ``every > 0`` and ``k % every == 0`` is checked. Returns (steps taken,
    failing channel or -1); after a failure the state is the failing step's."""
    u, v, a = st[0], st[1], st[2]
    w, R = fx[1], fx[3]
    mid, body_dofs, car_x0, car_dof, V = smp
    for i in range(m):
        k = k0 + i + 1
        t1 = k * dt
        step(t1, dt, st, cpl, fx, bands)
        check = every > 0 and k % every == 0
        if keep or check:
            row = rows[i] if keep else rows[0]
            row[0] = t1
            fill_row(row[1:], mid, u, v, a, body_dofs, car_x0, car_dof, V * t1, w, R)
            if check:
                for j in range(limits.size):
                    if not (abs(row[j + 1]) <= limits[j]):
                        return i + 1, j
    return m, -1


@kernel
def advance_central_difference(k0, m, dt, st, cpl, fx, bands, smp, rows, keep, limits, every):
    """:func:`_advance` by :func:`step_central_difference`."""
    return _advance(step_central_difference, k0, m, dt, st, cpl, fx, bands, smp, rows, keep, limits, every)


@kernel
def advance_chen_ricles(k0, m, dt, st, cpl, fx, bands, smp, rows, keep, limits, every):
    """:func:`_advance` by :func:`step_chen_ricles`."""
    return _advance(step_chen_ricles, k0, m, dt, st, cpl, fx, bands, smp, rows, keep, limits, every)


ADVANCE = {CENTRAL_DIFFERENCE: advance_central_difference, CHEN_RICLES: advance_chen_ricles}
