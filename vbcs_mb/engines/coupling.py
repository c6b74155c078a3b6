"""Wheel-bridge coupling of the hand-coded engine: one compiled kernel per step.

For each contact c at track position ``x_c`` on element e (local ``xi``), with the
Hermite shape functions N and their slopes N_x (the element lookup and the shape
functions are :mod:`vbcs_mb.bridge.geometry`'s, compiled here)::

    x_c   = x_c0 + s(t)                          the contact's track position (s: the motion law)
    w_c   = N u_e + r(x_c)                       track point, m (up)
    w_c'  = N u_e' + v(t) (N_x u_e + r'(x_c))    its rate along the contact moving at v(t) = s'(t)
    e_s   = B_s q - w_c(s),  F_s = k_s e_s + c_s (B_s q' - w_c(s)')   spring tension
    R_c   = P_c + f_c - sum_{s at c} F_s         force pressing the bridge down (N)

The bridge receives ``-R_c N`` at the element's DOFs; the vehicle the part of the
spring forces that :mod:`vbcs_mb.vehicle.matrices` leaves out of K and C,
``B^T (k w + c w')``. A contact off the bridge (element -1) rides on rigid ground.
Under the unilateral law (:mod:`.contact`) a spring's compression ``S0_s - F_s`` is
replaced by the law's force: R_c takes the point force, the vehicle and the bridge the
step force (they differ only at a touchdown within the step); the vehicle's difference
from the linear spring enters as ``B_s^T (F_law - F_linear)``.
Roughness comes from a table: :class:`RoughnessTable` samples r and r' of a profile
on a fine grid once and interpolates with cubic Hermite polynomials. Everything of a
step is one compiled call, :func:`contact_forces` (most of a Case 2 step's ~5 us, its 80 contacts: docs/performance.md).

The rate w_c' is d/dt of N(x_c(t)) u_e(t) + r(x_c(t)) with dx_c/dt = v(t): the local speed, so an
accelerating or braking train needs nothing else; the acceleration v' would first enter w_c''
(N u'' + 2 v N_x u' + v^2 (N_xx u + r'') + v' (N_x u + r')), which no scheme here uses (the contact
springs see w and w' only). :func:`travel` evaluates the motion law's table
(:meth:`vbcs_mb.motion.Motion.table`) once per call. The trailing carriages' longitudinal DOFs are
deviations from the prescribed motion, so in that accelerating frame each carries its d'Alembert force
``-m_k a(t)`` (``ix``, ``im``; the leader follows the law exactly): the couplers stretch under it as in
the Exudyn engine's absolute coordinates.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from .jit import impl, kernel

from ..bridge import geometry
from ..bridge.geometry import RoughnessTable  # noqa: F401  (the engines' import of it)
from .contact import (DR, LINEAR, OFF, OFF_MEM, T_MEM, TOUCH, XC, ContactState, commit, contact_row, make_state,
                      spring_row, touchdown)

table_at = kernel(inline="always")(geometry.table_at)  # the roughness table, compiled
element_at = kernel(inline="always")(geometry.element_at)
hermite_terms = kernel(inline="always")(geometry.hermite_terms)
_cubic_and_slope = kernel(inline="always")(geometry.cubic_and_slope)
_element_at = kernel(inline="always")(geometry.element_at_one)  # by reciprocals, no NaN tests: ~0.35 us of a Case 2 step


class Coupling(NamedTuple):
    """The constants of :func:`contact_forces` (built by :func:`make_coupling`), and its scratch.

    Arrays of one length share one array, a row each (each array a compiled call takes from Python
    costs the call ~0.5 us to unbox; the hybrid loop's step-by-step path pays it every step):

    - ``geo`` = (pitch, L, elements_per_span, spans, h, x0, dx): the bridge, then the roughness table's
      start and spacing; ``rr`` = (r, r') (2, points) the table (``rough``: not all zero, else the
      table is skipped: r = r' = 0 exactly as the table would give);
    - ``E`` (n_elem, 6) per element: its four DOFs (-1 for a removed one), ``elo``, ``ew``: with modes
      (``modal``), element e's four DOFs are ``Phi_e @ x[elo:elo + ew]`` (its span's modes:
      ``Phi_e[i, m] = Phi[E[e, i], elo + m]``, 0 for a removed DOF); ``PE[e, m]`` (n_elem, modes, 4): mode m's
      weight at local xi on element e, N(xi) Phi_e[:, m], as a cubic's coefficients (:func:`~vbcs_mb.bridge.geometry.mode_polynomials`;
      its slope comes from the same four by Horner's derivative);
    - ``cc`` (2, contacts) = (cx, P): contacts at ``cx + s(t)`` plus their carriage's longitudinal DOF
      ``ci[0]`` (-1: none), s(t) and v(t) by :func:`travel` of the motion table ``mot`` (4, segments);
      ``P``: the contacts' static loads (N); ``ci`` (2, contacts) = (cxdof, el), el: per-step
      scratch, each contact's element;
    - ``sj`` (springs, 1 + b) = [the spring's contact, the unknowns of its row B (nb + index)] and ``sp``
      (springs, 3 + b) = [k (N/m), c (N s/m), its static compression S0 (N), B's values]: a spring's constants
      in one row each (the spring pass reads one row, not ten arrays: fewer live pointers, no spills);
      ``sc``: each contact spring's contact (``sj[:, 0]``, contiguous for the contact law);
    - ``NP`` (contacts, :func:`scratch_columns`) scratch: each contact's xi, its shape functions N, then its mode
      weights psi (a contact's values side by side: the passes go contact by contact);
    - ``nb``: the number of bridge unknowns; ``law``, ``cbuf``: the contact law and its state's buffer
      (:class:`~.contact.ContactState` on the springs ``sc``);
      ``ix``, ``im``: the trailing carriages' longitudinal unknowns and masses (kg), loaded by ``-m a(t)``.
    """

    nb: int
    cc: np.ndarray
    ci: np.ndarray
    mot: np.ndarray
    geo: np.ndarray
    E: np.ndarray
    modal: bool
    PE: np.ndarray
    rough: bool
    rr: np.ndarray
    sj: np.ndarray
    sp: np.ndarray
    sc: np.ndarray
    NP: np.ndarray
    law: int
    cbuf: np.ndarray
    ix: np.ndarray
    im: np.ndarray

    @property
    def cs(self):
        """The contact law's state (:class:`~.contact.ContactState`)."""
        return ContactState(self.law, self.sc, self.cbuf)


def trailing(vs, nb):
    """(unknowns, masses in kg) of the trailing carriages' longitudinal DOFs of vehicle system ``vs``
    (:mod:`vbcs_mb.vehicle.matrices`) after ``nb`` bridge unknowns: where :func:`contact_forces` puts -m a(t)."""
    i = np.array([j for j, name in enumerate(vs.dof_names) if name.endswith(".x")], dtype=np.int64)
    return i + nb, np.array([vs.M[j, j] for j in i], dtype=float)


def make_coupling(nb, cx, cxdof, mot, geo, elem_dofs, Phi, mlo, mhi, modal, tab, rr, rrx, Bi, Bv, sc, sk, scc, P,
                  S0=None, law="linear", loads=None, ix=(), im=()):
    """A :class:`Coupling` from the bridge basis (``Phi`` with each physical DOF's mode range
    ``mlo:mhi``, block-diagonal per span) and the vehicle's spring rows; every array contiguous,
    so the kernel compiles once. ``S0``, ``law``, ``loads``: the contact springs' static compressions,
    the contact law and the contacts' dead loads (:func:`~.contact.make_state`)."""
    ne_all = elem_dofs.shape[0]
    nc = len(cx)
    if modal:
        d0 = np.where(elem_dofs[:, 0] >= 0, elem_dofs[:, 0], elem_dofs[:, 1])
        elo, ew = mlo[d0], mhi[d0] - mlo[d0]
        W = max(1, int(ew.max()))
        PE = np.zeros((ne_all, W, 4))  # element e's mode shapes at its DOFs: Phi_e[:, m] = PE[e, m]
        for e in range(ne_all):
            for i in range(4):
                d = elem_dofs[e, i]
                if d >= 0:
                    PE[e, : ew[e], i] = Phi[d, elo[e]: elo[e] + ew[e]]
        PE = geometry.mode_polynomials(PE, float(geo[4]))  # the slope: by Horner's derivative of the same four
    else:
        elo, ew, W, PE = np.zeros(ne_all, np.int64), np.zeros(ne_all, np.int64), 1, np.zeros((0, 1, 4))
    c = np.ascontiguousarray
    E = c(np.column_stack([elem_dofs, elo, ew]), np.int64)
    ci = np.zeros((2, nc), np.int64)
    ci[0] = cxdof
    return Coupling(int(nb), c(np.vstack([np.asarray(cx, float), np.asarray(P, float)])), ci, c(mot, float),
                    c(np.concatenate([np.asarray(geo, float), np.asarray(tab, float)])), E,
                    bool(modal), PE, bool(np.any(rr != 0) or np.any(rrx != 0)), c(np.vstack([rr, rrx]), float),
                    c(np.column_stack([sc, nb + np.asarray(Bi)]), np.int64),
                    c(np.column_stack([sk, scc, np.zeros(len(sc)) if S0 is None else S0, Bv]), float), c(sc, np.int64),
                    np.zeros((nc, scratch_columns(W))),
                    *_flat(make_state(law, c(sc, np.int64), np.zeros(nc) if loads is None else loads)), c(ix, np.int64), c(im, float))


def _flat(cs):
    return cs.law, cs.buf


# the columns of the per-step scratch NP (contacts, columns): each contact's local xi, its shape functions N0..N3
# (an FE bridge), its mode weights psi_m (a modal bridge, W of them), one contact's values side by side
_XI, _N = 0, 1
_PSI = _N + 4


def scratch_columns(W: int) -> int:
    """The columns of :class:`Coupling`'s ``NP`` for ``W`` modes per element."""
    return _PSI + W


@kernel(inline="always")
def _load4(out, lo, ew):
    """out[lo:lo + min(ew, 4)], zeros past it (a span's first modes into locals)."""
    return (out[lo] if ew > 0 else 0.0, out[lo + 1] if ew > 1 else 0.0, out[lo + 2] if ew > 2 else 0.0,
            out[lo + 3] if ew > 3 else 0.0)


@kernel(inline="always")
def _store4(out, lo, ew, a0, a1, a2, a3):
    """The inverse of :func:`_load4` (nothing for ew = 0: no span yet)."""
    if ew > 0:
        out[lo] = a0
    if ew > 1:
        out[lo + 1] = a1
    if ew > 2:
        out[lo + 2] = a2
    if ew > 3:
        out[lo + 3] = a3


@kernel(error_model="numpy")
def contact_forces(c, t, x, v, fext, w, wd, R, out):
    """Contact positions, kinematics and forces for all contacts (see module docstring).

    ``c``: the :class:`Coupling` constants; ``x``, ``v``: the unknowns [bridge (c.nb
    generalised DOFs), vehicle] at time t; ``fext``: extra forces at the contacts (N, pressing
    down). Writes ``w``, ``wd``, ``R`` (per contact) and the force vector ``out``.

    Its passes go contact by contact (the lookup, the mode weights, the springs, the forces back onto the
    bridge), each one's values side by side (``NP``'s columns, a spring's constants in one row of ``sp``):
    scalar code, which on this project's 2-core AMD EPYC (Zen 1: 128-bit vector units, slow gathers) beat
    the same passes as vectorised loops over structure-of-arrays rows (docs/performance.md).
    """
    st, V = travel(c.mot, t)
    pitch, L, ne, spans, h, x0, dx = c.geo[0], c.geo[1], int(c.geo[2]), int(c.geo[3]), c.geo[4], c.geo[5], c.geo[6]
    E, PE, modal, NP = c.E, c.PE, c.modal, c.NP
    cx, P, cxdof, el = c.cc[0], c.cc[1], c.ci[0], c.ci[1]
    nc = cx.size
    ip, ih = 1.0 / pitch, 1.0 / h
    law = c.law
    b = c.cbuf
    tm = b[0]
    dF = spring_row(c.sc, b, 4)
    xcr, dR = contact_row(b, XC), contact_row(b, DR)
    if tm[TOUCH] > 0.0:  # the last evaluation's step forces are stale
        for s in range(c.sc.size):
            dF[s] = 0.0
        for k in range(nc):
            dR[k] = 0.0
    touched, off, was_off, t_mem = 0, 0, tm[OFF_MEM] > 0.0, tm[T_MEM]
    for i in range(out.size):
        out[i] = 0.0
    if c.ix.size:
        A = acceleration(c.mot, t)
        for i in range(c.ix.size):  # d'Alembert in the carriages' frame (module docstring); 0 at constant speed
            out[c.ix[i]] -= c.im[i] * A
    for k in range(nc):
        xc = cx[k] + st + (x[cxdof[k]] if cxdof[k] >= 0 else 0.0)
        xcr[k] = xc
        r0, r1 = table_at(xc, x0, dx, c.rr[0], c.rr[1]) if c.rough else (0.0, 0.0)
        on, ef, xi = _element_at(xc, ip, pitch, L, ne, spans, ih)
        e = int(ef) if on else -1
        el[k] = e
        R[k] = P[k] + fext[k]
        NP[k, _XI] = xi
        w[k], wd[k] = r0, V * r1
    for k in range(0 if modal else nc):  # an FE bridge's shape functions and kinematics
        e = el[k]
        if e < 0:
            continue
        wk, wdk = w[k], wd[k]
        N0, N1, N2, N3, X0, X1, X2, X3 = hermite_terms(NP[k, _XI], h)
        NP[k, _N], NP[k, _N + 1], NP[k, _N + 2], NP[k, _N + 3] = N0, N1, N2, N3
        Nx = (X0, X1, X2, X3)
        for i in range(4):
            d = E[e, i]
            if d >= 0:
                wk += NP[k, _N + i] * x[d]
                wdk += NP[k, _N + i] * v[d] + V * Nx[i] * x[d]
        w[k], wd[k] = wk, wdk
    Vh = V * ih
    for k in range(nc if modal else 0):
        e = el[k]
        if e < 0:
            continue
        xi, lo, wk, wdk = NP[k, _XI], np.uint64(E[e, 4]), w[k], wd[k]  # unsigned: no wrap-around test
        for m in range(np.uint64(E[e, 5])):  # psi_m = N Phi_e[:, m] and its derivative in xi, dpsi/dxi = h psi', by one Horner
            p, dp = _cubic_and_slope(PE[e, m, 0], PE[e, m, 1], PE[e, m, 2], PE[e, m, 3], xi)
            NP[k, _PSI + m] = p
            q = x[lo + m]
            wk += p * q
            wdk += p * v[lo + m] + Vh * dp * q
        w[k], wd[k] = wk, wdk
    sj, sp = c.sj, c.sp
    nB = sj.shape[1] - 1
    g0r, F0r = spring_row(c.sc, b, 0), spring_row(c.sc, b, 1)
    g1r, F1r = spring_row(c.sc, b, 2), spring_row(c.sc, b, 3)
    for s in range(c.sc.size):  # values in locals: the compiler cannot tell the arrays apart, so each store reloads
        k = sj[s, 0]
        yq, yqd = 0.0, 0.0
        for i in range(nB):
            j, bv = sj[s, 1 + i], sp[s, 3 + i]
            yq += bv * x[j]
            yqd += bv * v[j]
        wk, wdk, ks, cs = w[k], wd[k], sp[s, 0], sp[s, 1]
        ek = ks * (yq - wk)
        e = ek + cs * (yqd - wdk)
        Rk = R[k] - e
        g = ks * wk + cs * wdk
        S0 = sp[s, 2]
        F = S0 - e  # the spring's compression force, linear
        gk = S0 - ek if ks > 0.0 else 1.0  # its geometric part: k times the penetration
        g1r[s], F1r[s] = gk, F
        if not (F > 0.0 and (law == LINEAR or gk > 0.0)):  # the spring would pull: under the law it lets go
            off += 1
            if law != LINEAR:
                Rk -= F
                g -= F
        elif law != LINEAR and was_off and t > t_mem and not (g0r[s] > 0.0 and F0r[s] > 0.0):
            Fu = touchdown(g0r[s], F0r[s], gk, F)  # it landed within the step: its step force
            dF[s] = F - Fu
            dR[k] += Fu - F
            g += Fu - F
            touched += 1
        R[k] = Rk
        for i in range(nB):
            out[sj[s, 1 + i]] += sp[s, 3 + i] * g
    for k in range(0 if modal else nc):
        e = el[k]
        if e < 0:
            continue
        for i in range(4):
            d = E[e, i]
            if d >= 0:
                out[d] -= (R[k] + dR[k]) * NP[k, _N + i] if touched else R[k] * NP[k, _N + i]
    lo0, ew0, a0, a1, a2, a3 = -1, 0, 0.0, 0.0, 0.0, 0.0  # a span's first 4 modes summed in locals
    for k in range(nc if modal else 0):  # onto the modes: contacts on one span follow each other
        e = el[k]
        if e < 0:
            continue
        lo, ew = E[e, 4], E[e, 5]
        if lo != lo0 or ew != ew0:
            _store4(out, lo0, ew0, a0, a1, a2, a3)
            lo0, ew0 = lo, ew
            a0, a1, a2, a3 = _load4(out, lo, ew)
        f = R[k] + dR[k] if touched else R[k]
        a0 -= f * NP[k, _PSI] if ew > 0 else 0.0
        a1 -= f * NP[k, _PSI + 1] if ew > 1 else 0.0
        a2 -= f * NP[k, _PSI + 2] if ew > 2 else 0.0
        a3 -= f * NP[k, _PSI + 3] if ew > 3 else 0.0
        for m in range(4, ew):
            out[lo + m] -= f * NP[k, _PSI + m]
    _store4(out, lo0, ew0, a0, a1, a2, a3)
    tm[TOUCH], tm[OFF] = touched, off


@kernel(error_model="numpy")
def touchdown_correction(c, out):
    """out = f(point) - f(step) of the last :func:`contact_forces` call: what the forces of a step with a
    touchdown (:mod:`.contact`) lack of the point forces at its end, for the next step's start."""
    sj, sp = c.sj, c.sp
    dF = spring_row(c.sc, c.cbuf, 4)
    for i in range(out.size):
        out[i] = 0.0
    for s in range(c.sc.size):
        d = dF[s]
        if d == 0.0:
            continue
        k = c.sc[s]
        for i in range(sj.shape[1] - 1):
            out[sj[s, 1 + i]] += sp[s, 3 + i] * d
        e = c.ci[1, k]
        if e < 0:
            continue
        if not c.modal:
            for i in range(4):
                j = c.E[e, i]
                if j >= 0:
                    out[j] -= d * c.NP[k, _N + i]
        else:
            lo = c.E[e, 4]
            for m in range(c.E[e, 5]):
                out[lo + m] -= d * c.NP[k, _PSI + m]


@kernel(inline="always")
def travel(mot, t):
    """(s(t), v(t)) of the motion table ``mot`` = [t_i; s_i; v_i; a_i] (:class:`vbcs_mb.motion.Motion`):
    s_i + v_i tau + a_i tau^2 / 2 and v_i + a_i tau, tau = t - t_i in the segment holding t."""
    i = 0
    while i + 1 < mot.shape[1] and t >= mot[0, i + 1]:
        i += 1
    tau = t - mot[0, i]
    return mot[1, i] + mot[2, i] * tau + 0.5 * mot[3, i] * tau * tau, mot[2, i] + mot[3, i] * tau


@kernel(inline="always")
def acceleration(mot, t):
    """a(t) (m/s^2) of the motion table ``mot``: the acceleration of the segment holding t."""
    i = 0
    while i + 1 < mot.shape[1] and t >= mot[0, i + 1]:
        i += 1
    return mot[3, i]


@kernel
def influence_sum(cx, s, P, G, elem_dofs, geo, out):
    """out[k, j] = -sum_c P_c N(x_c) G[dofs(x_c), j] at x_c = cx_c + s_k (s_k: the front's travel at
    sample k): loads P (N, down) on the influence lines G (n + 1, m), whose row n (a removed DOF) is 0
    (the analysis's static crawl)."""
    pitch, L, ne, spans, h = geo[0], geo[1], int(geo[2]), int(geo[3]), geo[4]
    for k in range(s.size):
        for c in range(cx.size):
            on, ef, xi = element_at(cx[c] + s[k], pitch, L, ne, spans, h)
            if not on:
                continue
            e = int(ef)
            N0, N1, N2, N3, _, _, _, _ = hermite_terms(xi, h)
            d0, d1, d2, d3 = elem_dofs[e, 0], elem_dofs[e, 1], elem_dofs[e, 2], elem_dofs[e, 3]
            for j in range(G.shape[1]):
                out[k, j] -= P[c] * (N0 * G[d0, j] + N1 * G[d1, j] + N2 * G[d2, j] + N3 * G[d3, j])


class ContactEvents:
    """The contact law's hooks for the Python integrators (:class:`~.integrators.BandedSystem`) of an engine
    with a :class:`Coupling` (``engine.coupling``): accept a step (:func:`~.contact.commit`), and the
    touchdown correction after a step with a landing (:func:`touchdown_correction`)."""

    def __init__(self, engine):
        self.engine = engine

    def commit(self, t) -> bool:
        c = self.engine.coupling
        return bool(impl(commit)(c.law, c.sc, c.cbuf, t))

    def correction(self, out) -> None:
        impl(touchdown_correction)(self.engine.coupling, out)
