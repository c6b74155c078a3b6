"""Wheel-bridge coupling of the hand-coded engine: one compiled kernel per step.

For each contact c at track position ``x_c`` on element e (local ``xi``), with the
Hermite shape functions N and their slopes N_x (the element lookup and the shape
functions are :mod:`vbcs_mb.bridge.geometry`'s, compiled here)::

    w_c   = N u_e + r(x_c)                       track point, m (up)
    w_c'  = N u_e' + V (N_x u_e + r'(x_c))       its rate along the moving contact
    e_s   = B_s q - w_c(s),  F_s = k_s e_s + c_s (B_s q' - w_c(s)')   spring tension
    R_c   = P_c + f_c - sum_{s at c} F_s         force pressing the bridge down (N)

The bridge receives ``-R_c N`` at the element's DOFs; the vehicle the part of the
spring forces that :mod:`vbcs_mb.vehicle.matrices` leaves out of K and C,
``B^T (k w + c w')``. A contact off the bridge (element -1) rides on rigid ground.
Roughness comes from a table: :class:`RoughnessTable` samples r and r' of a profile
on a fine grid once and interpolates with cubic Hermite polynomials. Everything of a
step is one compiled call, :func:`contact_forces` (about 5 us for 80 contacts).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from .jit import kernel

from ..bridge import geometry


class RoughnessTable:
    """r(x), r'(x) of a profile on [x_min, x_max] at spacing dx, cubic Hermite in between.

    ``travel`` (m, the contact's travel in one step, V dt): the table holds the profile
    box-averaged over it (:func:`vbcs_mb.travel.averaged`), so a step never samples a slope
    that varies within its own travel. The spacing is dx or the profile's own resolution
    (half its point spacing for a table of points), whichever is finer. With dx = 0.02 m
    and the shortest wavelength 1/2.83 m, the interpolation error is about
    (2 pi dx / lambda)^4 / 384 = 4e-5 of the amplitude.
    """

    def __init__(self, profile, x_min, x_max, dx=0.02, travel=0.0):
        from ..travel import averaged, resolution

        dx = min(dx, resolution(profile))
        profile = averaged(profile, travel)
        n = int(np.ceil((x_max - x_min) / dx)) + 2
        self.x0, self.dx = float(x_min), float(dx)
        x = self.x0 + dx * np.arange(n)
        self.r = np.ascontiguousarray(profile(x), dtype=float)  # contiguous: one compiled specialisation
        self.rx = np.ascontiguousarray(profile.slope(x), dtype=float)

    def evaluate(self, x):
        """(r, r') at positions x (numpy; the compiled loop uses :func:`table_at`)."""
        s = (np.asarray(x, dtype=float) - self.x0) / self.dx
        k = np.clip(np.floor(s).astype(np.int64), 0, self.r.size - 2)
        t = np.clip(s - k, 0.0, 1.0)
        t2, t3 = t * t, t * t * t
        r0, r1, d0, d1 = self.r[k], self.r[k + 1], self.rx[k] * self.dx, self.rx[k + 1] * self.dx
        r = (1 - 3 * t2 + 2 * t3) * r0 + (t - 2 * t2 + t3) * d0 + (3 * t2 - 2 * t3) * r1 + (t3 - t2) * d1
        rx = ((-6 * t + 6 * t2) * (r0 - r1) + (1 - 4 * t + 3 * t2) * d0 + (3 * t2 - 2 * t) * d1) / self.dx
        return r, rx


@kernel(inline="always")
def table_at(x, x0, dx, r, rx):
    """(r, r') at position x by cubic Hermite interpolation of the roughness table."""
    n = r.size
    s = (x - x0) / dx
    k = min(max(int(np.floor(s)), 0), n - 2)
    t = min(max(s - k, 0.0), 1.0)
    t2, t3 = t * t, t * t * t
    h00, h10 = 1 - 3 * t2 + 2 * t3, t - 2 * t2 + t3
    h01, h11 = 3 * t2 - 2 * t3, t3 - t2
    d00, d10 = (-6 * t + 6 * t2) / dx, 1 - 4 * t + 3 * t2
    d01, d11 = (6 * t - 6 * t2) / dx, 3 * t2 - 2 * t
    return (h00 * r[k] + h10 * dx * rx[k] + h01 * r[k + 1] + h11 * dx * rx[k + 1],
            d00 * r[k] + d10 * rx[k] + d01 * r[k + 1] + d11 * rx[k + 1])


element_at = kernel(inline="always")(geometry.element_at)
hermite_terms = kernel(inline="always")(geometry.hermite_terms)


class Coupling(NamedTuple):
    """The constants of :func:`contact_forces` (built by :func:`make_coupling`), and its scratch.

    ``geo`` = (pitch, L, elements_per_span, spans, h); ``elem_dofs`` (n_elem, 4) with -1 for a
    removed DOF; with modes (``modal``), element e's four DOFs are ``PE[e] @ x[elo[e]:elo[e] +
    ew[e]]`` (its span's modes: ``PE[e, i, m] = Phi[elem_dofs[e, i], elo[e] + m]``, 0 for a removed
    DOF); ``tab`` = (x0, dx) of the roughness table ``rr``, ``rrx`` (``rough``: not all zero, else
    the table is skipped: r = r' = 0 exactly as the table would give); contacts at ``cx + V t`` plus
    their carriage's longitudinal DOF ``cxdof`` (-1: none); ``Bi``, ``Bv``: the spring rows B
    as (index, value) pairs, ``sc``, ``sk``, ``scc``: each contact spring's contact, k, c;
    ``P``: the contacts' static loads (N); ``nb``: the number of bridge unknowns. ``el``, ``Nk``,
    ``psi``: per-step scratch (each contact's element, shape functions and mode weights).
    """

    nb: int
    cx: np.ndarray
    cxdof: np.ndarray
    V: float
    geo: np.ndarray
    elem_dofs: np.ndarray
    modal: bool
    PE: np.ndarray
    elo: np.ndarray
    ew: np.ndarray
    rough: bool
    tab: np.ndarray
    rr: np.ndarray
    rrx: np.ndarray
    Bi: np.ndarray
    Bv: np.ndarray
    sc: np.ndarray
    sk: np.ndarray
    scc: np.ndarray
    P: np.ndarray
    el: np.ndarray
    Nk: np.ndarray
    psi: np.ndarray


def make_coupling(nb, cx, cxdof, V, geo, elem_dofs, Phi, mlo, mhi, modal, tab, rr, rrx, Bi, Bv, sc, sk, scc, P):
    """A :class:`Coupling` from the bridge basis (``Phi`` with each physical DOF's mode range
    ``mlo:mhi``, block-diagonal per span) and the vehicle's spring rows; every array contiguous,
    so the kernel compiles once."""
    ne_all = elem_dofs.shape[0]
    nc = len(cx)
    if modal:
        d0 = np.where(elem_dofs[:, 0] >= 0, elem_dofs[:, 0], elem_dofs[:, 1])
        elo, ew = mlo[d0], mhi[d0] - mlo[d0]
        W = max(1, int(ew.max()))
        PE = np.zeros((ne_all, 4, W))
        for e in range(ne_all):
            for i in range(4):
                d = elem_dofs[e, i]
                if d >= 0:
                    PE[e, i, : ew[e]] = Phi[d, elo[e]: elo[e] + ew[e]]
    else:
        elo, ew, W, PE = np.zeros(ne_all, np.int64), np.zeros(ne_all, np.int64), 1, np.zeros((0, 4, 1))
    c = np.ascontiguousarray
    return Coupling(int(nb), c(cx, float), c(cxdof, np.int64), float(V), c(geo, float), c(elem_dofs, np.int64),
                    bool(modal), PE, c(elo, np.int64), c(ew, np.int64), bool(np.any(rr != 0) or np.any(rrx != 0)),
                    c(tab, float), c(rr, float), c(rrx, float),
                    c(Bi, np.int64), c(Bv, float), c(sc, np.int64), c(sk, float), c(scc, float), c(P, float),
                    np.zeros(nc, np.int64), np.zeros((nc, 4)), np.zeros((nc, W)))


@kernel
def contact_forces(c, t, x, v, fext, w, wd, R, out):
    """Contact positions, kinematics and forces for all contacts (see module docstring).

    ``c``: the :class:`Coupling` constants; ``x``, ``v``: the unknowns [bridge (c.nb
    generalised DOFs), vehicle] at time t; ``fext``: extra forces at the contacts (N, pressing
    down). Writes ``w``, ``wd``, ``R`` (per contact) and the force vector ``out``.
    """
    nb, V = c.nb, c.V
    pitch, L, ne, spans, h = c.geo[0], c.geo[1], int(c.geo[2]), int(c.geo[3]), c.geo[4]
    elem_dofs, PE, elo, ew, modal = c.elem_dofs, c.PE, c.elo, c.ew, c.modal
    el, N, psi = c.el, c.Nk, c.psi
    nc = c.cx.size
    for i in range(out.size):
        out[i] = 0.0
    for k in range(nc):
        xc = c.cx[k] + V * t + (x[c.cxdof[k]] if c.cxdof[k] >= 0 else 0.0)
        r0, r1 = table_at(xc, c.tab[0], c.tab[1], c.rr, c.rrx) if c.rough else (0.0, 0.0)
        on, ef, xi = element_at(xc, pitch, L, ne, spans, h)
        e = int(ef) if on else -1
        el[k] = e
        wk, wdk = r0, V * r1
        R[k] = c.P[k] + fext[k]
        if e >= 0:
            N0, N1, N2, N3, X0, X1, X2, X3 = hermite_terms(xi, h)
            N[k, 0], N[k, 1], N[k, 2], N[k, 3] = N0, N1, N2, N3
            if not modal:
                Nx = (X0, X1, X2, X3)
                for i in range(4):
                    d = elem_dofs[e, i]
                    if d >= 0:
                        wk += N[k, i] * x[d]
                        wdk += N[k, i] * v[d] + V * Nx[i] * x[d]
            else:
                lo = elo[e]
                for m in range(ew[e]):  # the contact's mode weights psi_m = N Phi_e[:, m]
                    p = N0 * PE[e, 0, m] + N1 * PE[e, 1, m] + N2 * PE[e, 2, m] + N3 * PE[e, 3, m]
                    px = X0 * PE[e, 0, m] + X1 * PE[e, 1, m] + X2 * PE[e, 2, m] + X3 * PE[e, 3, m]
                    psi[k, m] = p
                    wk += p * x[lo + m]
                    wdk += p * v[lo + m] + V * px * x[lo + m]
        w[k], wd[k] = wk, wdk
    Bi, Bv = c.Bi, c.Bv
    for s in range(c.sc.size):
        k = c.sc[s]
        yq, yqd = 0.0, 0.0
        for i in range(Bi.shape[1]):
            yq += Bv[s, i] * x[nb + Bi[s, i]]
            yqd += Bv[s, i] * v[nb + Bi[s, i]]
        R[k] -= c.sk[s] * (yq - w[k]) + c.scc[s] * (yqd - wd[k])
        g = c.sk[s] * w[k] + c.scc[s] * wd[k]
        for i in range(Bi.shape[1]):
            out[nb + Bi[s, i]] += Bv[s, i] * g
    for k in range(nc):
        e = el[k]
        if e < 0:
            continue
        if not modal:
            for i in range(4):
                d = elem_dofs[e, i]
                if d >= 0:
                    out[d] -= R[k] * N[k, i]
            continue
        lo = elo[e]
        for m in range(ew[e]):
            out[lo + m] -= R[k] * psi[k, m]


@kernel
def influence_sum(cx, V, t, P, G, elem_dofs, geo, out):
    """out[k, j] = -sum_c P_c N(x_c) G[dofs(x_c), j] at x_c = cx_c + V t_k: loads P (N, down) on the
    influence lines G (n + 1, m), whose row n (a removed DOF) is 0 (the analysis's static crawl)."""
    pitch, L, ne, spans, h = geo[0], geo[1], int(geo[2]), int(geo[3]), geo[4]
    for k in range(t.size):
        for c in range(cx.size):
            on, ef, xi = element_at(cx[c] + V * t[k], pitch, L, ne, spans, h)
            if not on:
                continue
            e = int(ef)
            N0, N1, N2, N3, _, _, _, _ = hermite_terms(xi, h)
            d0, d1, d2, d3 = elem_dofs[e, 0], elem_dofs[e, 1], elem_dofs[e, 2], elem_dofs[e, 3]
            for j in range(G.shape[1]):
                out[k, j] -= P[c] * (N0 * G[d0, j] + N1 * G[d1, j] + N2 * G[d2, j] + N3 * G[d3, j])
