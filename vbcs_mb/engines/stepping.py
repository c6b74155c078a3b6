"""The hand-coded engine's time loop in compiled code: a block of steps in one call.

:data:`ADVANCE` (one kernel per integrator) takes ``m`` steps of central differences or Chen-Ricles (the
arithmetic of :class:`~vbcs_mb.engines.integrators.CentralDifference` and
:class:`~vbcs_mb.engines.integrators.ChenRicles` with the engine's force function: Chen-Ricles' in the same
order, bit-identical; central differences' products reordered for speed, :func:`~.banded.sparse_step`,
within 1e-12 of every channel's peak, tests/test_blocks.py), samples the output channels after each
step (:func:`fill_row`), accepts the contact law's state (:func:`~.contact.commit`: the flight log,
and the point forces after a step with a touchdown, :func:`touchdown_central_difference` /
:func:`touchdown_chen_ricles`) and checks every ``every``-th row as the engine's divergence guard does (``|x| <= limit`` per channel, NaN failing). It returns how many steps it took
and the first failing channel (-1: none); the engine turns a failure into the same
:class:`~vbcs_mb.errors.DivergedError` as step-by-step stepping.

The arguments are few arrays (built once by the engine; each array a compiled call takes from Python
costs the call ~0.5 us to unbox, which the step-by-step path pays every step):

- ``S`` (7, n) = rows u, v, a, z, r, tmp, vp: the state (z: Chen-Ricles' alpha a) and scratch;
- ``fx`` = (FX, car_idx, car_f): FX (4, contacts) = rows fext, w, wd, R, the injected contact forces,
  the contact kinematics and forces written by the step; the longitudinal carriage forces
  (``car_f[i]`` at unknown ``car_idx[i]``; both empty when none are applied);
- ``bands`` = (AB, LO, HI, SPI, SPX): the (ab, lo, hi) of C, K, M and the factors of the step's matrices
  stacked, in that order (central differences: M + dt/2 C twice, on the rows its explicit inverse leaves;
  Chen-Ricles: the factor of M, then of 4M + 2dt C + dt^2 K; all of one bandwidth), then central
  differences' compressed rows (:func:`~.banded.sparse_step`; empty for Chen-Ricles);
- ``smp`` = (mid, body_dofs, car_x0, car_dof): what :func:`fill_row` needs (mid: compressed rows) (the motion table ``cpl.mot``
  gives, by :func:`~vbcs_mb.engines.coupling.travel`, the front's travel s(t) the carriages follow).

A Case 2 step (70 unknowns, 80 contacts) takes a few microseconds this way; through
Python, one call per operation, it took 17-26 us (docs/performance.md).
"""

from __future__ import annotations

from .jit import kernel

from .banded import _U0, _U1, _U2, _U3, _matvec, _solve, _sparse_residual, _sparse_solve
from .contact import commit
from .coupling import contact_forces, touchdown_correction, travel


# The contact kernel inlined into the steps (the same code; its own compiled copy serves the engine's Python
# callers): a compiled call re-derives its ~20 views of the Coupling's arrays (reference counts included) each
# step, which inlined are hoisted out of the loop, ~1 us of a Case 2 step (docs/performance.md). It costs the
# compile of a second copy (~10 s CPU on a 2-core machine, the first run's background compile).
_contact_forces = kernel(inline="always")(contact_forces.py_func)

CENTRAL_DIFFERENCE, CHEN_RICLES = 0, 1


@kernel(error_model="numpy")
def fill_row(row, mid, u, v, a, body_dofs, car_x0, car_dof, s, w, R):
    """Channel values in the order of :func:`~vbcs_mb.engines.base.channel_names`; ``mid``: the midspan
    operator's nonzeros (:func:`~.banded.compressed_rows`; a modal bridge's midspan sees its own span's
    modes only: 15 of Case 2's 75 entries)."""
    MI, MX = mid
    ns = MI[0]
    base = ns + _U2
    for j in range(ns):
        d, dv, da = 0.0, 0.0, 0.0
        for q in range(MI[_U1 + j], MI[_U2 + j]):
            m, i = MX[q], MI[base + q]
            d += m * u[i]
            dv += m * v[i]
            da += m * a[i]
        row[3 * j], row[3 * j + 1], row[3 * j + 2] = d, dv, da
    i = _U3 * ns  # unsigned row indices: no wrap-around test per store (``banded._U1``)
    for k in range(_U0 + body_dofs.size):
        row[i + k] = u[body_dofs[k]]
    i += _U0 + body_dofs.size
    for k in range(_U0 + car_x0.size):
        row[i + k] = car_x0[k] + s + (u[car_dof[k]] if car_dof[k] >= 0 else 0.0)
    i += _U0 + car_x0.size
    for c in range(_U0 + w.size):
        row[i + _U2 * c], row[i + _U2 * c + _U1] = w[c], R[c]


@kernel(inline="always")
def _force(cpl, t, u, v, fx, out):
    FX, car_idx, car_f = fx
    _contact_forces(cpl, t, u, v, FX[0], FX[1], FX[2], FX[3], out)
    for i in range(car_idx.size):
        out[car_idx[i]] += car_f[i]


@kernel(inline="always")
def _residual(cpl, t, u, vf, v, fx, bands, r, tmp):
    """r = f(t, u, vf) - C v - K u (as BandedSystem.residual; vf: the velocity the contacts see)."""
    AB, HI = bands[0], bands[2]
    _force(cpl, t, u, vf, fx, r)
    _matvec(AB[0], HI[0], v, tmp)
    for i in range(r.size):
        r[i] -= tmp[i]
    _matvec(AB[1], HI[1], u, tmp)
    for i in range(r.size):
        r[i] -= tmp[i]


@kernel(error_model="numpy")
def step_central_difference(t1, dt, S, cpl, fx, bands):
    """One step of :class:`~vbcs_mb.engines.integrators.CentralDifference`, its products in compressed
    rows (``bands[3:]``, :func:`~.banded.sparse_step`)."""
    u, v, a, r, vp = S[0], S[1], S[2], S[4], S[6]
    AB, LO, HI, SPI, SPX = bands
    h = 0.5 * dt * dt
    hd = 0.5 * dt
    for i in range(u.size):
        u[i] += dt * v[i] + h * a[i]
    for i in range(u.size):
        vp[i] = v[i] + dt * a[i]
    for i in range(u.size):
        v[i] += hd * a[i]
    _force(cpl, t1, u, vp, fx, r)  # contacts at the predicted velocity, damping at v
    _sparse_residual(SPI, SPX, v, u, r)
    _sparse_solve(SPI, SPX, AB[3], LO[3], HI[3], r, a)  # M + dt/2 C
    for i in range(u.size):
        v[i] += hd * a[i]


@kernel(error_model="numpy")
def step_chen_ricles(t1, dt, S, cpl, fx, bands):
    """One step of :class:`~vbcs_mb.engines.integrators.ChenRicles` (z = alpha a)."""
    u, v, a, z, r, tmp = S[0], S[1], S[2], S[3], S[4], S[5]
    AB, LO, HI = bands[0], bands[1], bands[2]
    dt2 = dt * dt
    for i in range(u.size):
        u[i] += dt * v[i] + dt2 * z[i]
    for i in range(u.size):
        v[i] += dt * z[i]
    _residual(cpl, t1, u, v, v, fx, bands, r, tmp)
    _solve(AB[3], LO[3], HI[3], r, a)  # M
    _matvec(AB[2], HI[2], a, z)
    for i in range(z.size):
        tmp[i] = 4.0 * z[i]
    _solve(AB[4], LO[4], HI[4], tmp, z)  # 4M + 2dt C + dt^2 K


@kernel(inline="always")
def _touchdown(cpl, S, bands):
    """After a step whose forces had a touchdown within it (:mod:`.contact`): the acceleration at its end
    from the point forces, as :meth:`~vbcs_mb.engines.integrators.CentralDifference.step` corrects it
    (the same arithmetic)."""
    a, r, tmp = S[2], S[4], S[5]
    AB, LO, HI = bands[0], bands[1], bands[2]
    touchdown_correction(cpl, r)
    _sparse_solve(bands[3], bands[4], AB[3], LO[3], HI[3], r, tmp)  # central differences: M + dt/2 C; Chen-Ricles: M
    for i in range(a.size):
        a[i] += tmp[i]


@kernel(error_model="numpy")
def touchdown_central_difference(cpl, S, bands):
    """:func:`_touchdown` for central differences."""
    _touchdown(cpl, S, bands)


@kernel(error_model="numpy")
def touchdown_chen_ricles(cpl, S, bands):
    """:func:`_touchdown`, then Chen-Ricles' z = alpha a from the corrected a, as
    :meth:`~vbcs_mb.engines.integrators.ChenRicles.step` does."""
    a, z, tmp = S[2], S[3], S[5]
    AB, LO, HI = bands[0], bands[1], bands[2]
    _touchdown(cpl, S, bands)
    _matvec(AB[2], HI[2], a, z)
    for i in range(z.size):
        tmp[i] = 4.0 * z[i]
    _solve(AB[4], LO[4], HI[4], tmp, z)


@kernel(inline="always")
def _advance(step, touchdown, k0, m, dt, S, cpl, fx, bands, smp, rows, keep, limits, every):
    """Take ``m`` steps of ``step`` from step ``k0`` (t = k0 dt), unless the guard stops them; see the
    module docstring. Inlined into one kernel per integrator (:data:`ADVANCE`), so a run compiles
    only its own integrator's step (and ``touchdown``, its correction after a step with a landing).

    With ``keep``, ``rows[i]`` (m, 1 + channels) receives [t, channels] after step i (the run's
    rows: time, then :func:`fill_row`); otherwise nothing is sampled but the rows the guard checks,
    into ``rows[0]`` (the kernel allocates nothing: an allocation would make its cached code load
    numba's array module, ~60 ms a process).
    Every step k with ``every > 0`` and ``k % every == 0`` is checked. Returns (steps taken,
    failing channel or -1); after a failure the state is the failing step's."""
    u, v, a = S[0], S[1], S[2]
    w, R = fx[0][1], fx[0][3]
    mid, body_dofs, car_x0, car_dof = smp
    for i in range(m):
        k = k0 + i + 1
        t1 = k * dt
        step(t1, dt, S, cpl, fx, bands)
        if commit(cpl.law, cpl.sc, cpl.cbuf, t1):
            touchdown(cpl, S, bands)
        check = every > 0 and k % every == 0
        if keep or check:
            row = rows[i] if keep else rows[0]
            row[0] = t1
            fill_row(row[1:], mid, u, v, a, body_dofs, car_x0, car_dof, travel(cpl.mot, t1)[0], w, R)
            if check:
                for j in range(limits.size):
                    if not (abs(row[j + 1]) <= limits[j]):
                        return i + 1, j
    return m, -1


@kernel(error_model="numpy", nogil=True)  # no GIL: the CSV text is formatted beside it (csvqueue)
def advance_central_difference(k0, m, dt, S, cpl, fx, bands, smp, rows, keep, limits, every):
    """:func:`_advance` by :func:`step_central_difference`."""
    return _advance(step_central_difference, touchdown_central_difference, k0, m, dt, S, cpl, fx, bands, smp, rows, keep, limits,
                    every)


@kernel(error_model="numpy", nogil=True)  # no GIL: the CSV text is formatted beside it (csvqueue)
def advance_chen_ricles(k0, m, dt, S, cpl, fx, bands, smp, rows, keep, limits, every):
    """:func:`_advance` by :func:`step_chen_ricles`."""
    return _advance(step_chen_ricles, touchdown_chen_ricles, k0, m, dt, S, cpl, fx, bands, smp, rows, keep, limits,
                    every)


ADVANCE = {CENTRAL_DIFFERENCE: advance_central_difference, CHEN_RICLES: advance_chen_ricles}
