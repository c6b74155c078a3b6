"""The hand-coded engine's station channels (:mod:`vbcs_mb.bridge.stations`), from its compiled rows.

The compiled loop samples ``mid @ u``, ``mid @ v``, ``mid @ a`` for every row of ``mid`` (the
midspans' deflection rows). With stations, :class:`StationRows` appends its probe rows to ``mid``
(a "wide" row: midspans, then three values per probe, then bodies, cars and contacts) and maps a
block of wide rows to the output rows of :func:`~vbcs_mb.engines.base.channel_names`:

- a span station's deflection row gives ``disp``, ``vel``, ``acc``; on the full FE its curvature row
  ``EI N''`` gives ``M`` (the first of its three values);
- a support's rows of the unreduced K, C = a0 M + a1 K and M give ``K_s u``, ``C_s v``, ``M_s a``
  (one value of each row's three), and ``R = K_s u + C_s v + M_s a + sum_c F_c N_s(x_c)``;
- with a modal cut-off, moments and reactions by the mode-acceleration method (:class:`StationRows`).

Without stations nothing changes (the engine keeps its own ``mid`` and rows: bit-identical).
"""

from __future__ import annotations

import numpy as np

from ..bridge import stations as stn
from ..bridge.geometry import hermite, locate


def _row(beam, parts) -> np.ndarray:
    """A dense row over the free DOFs from [(element, weights (4,))] (removed DOFs dropped)."""
    r = np.zeros(beam.n + 1)
    for e, w in parts:
        np.add.at(r, beam.elem_dofs[e], w)
    return r[:-1]


class StationRows:
    """Probe rows of ``setup.stations`` on ``beam`` and the map from wide rows to output rows.

    Each station quantity (a moment, a reaction) is ``Q = p u + c v + m a + d`` on the full FE (``p``, ``c``,
    ``m`` rows over the free DOFs; ``d``: a reaction's direct share of the contact forces). On the full FE
    (``Phi`` None) the probes are p, c, m themselves. In a modal basis (Phi, Lambda mass-normalised) the
    quantity is recovered by the mode-acceleration method: u = K^-1 (f - M a - C v), so

        Q = sum_c F_c IL(x_c) + (m Phi - p Phi Lambda^-1) q'' + (c Phi - p Phi (a0 Lambda^-1 + a1)) q'

    with ``IL`` the quantity's static influence line on the full FE (exact static part: the dropped modes
    answer quasi-statically), the kept modes adding only their inertia and damping: probes ``rA``
    (read on q'') and ``rB`` (on q').
    """

    def __init__(self, setup, beam, vs, Phi=None, lam=None):
        self.setup, self.bridge, self.vs, self.beam = setup, setup.bridge, vs, beam
        b = self.bridge
        a0, a1 = b.rayleigh()
        self.modal = Phi is not None and Phi.size > 0
        rows, self.plan = [], []  # plan: (channel, first probe, quantity (p, c, m, direct) or None)
        for st in setup.stations:
            quantities = []
            if st.support < 0:
                on, e, xi = locate(b, [st.x])
                N, _ = hermite(xi, beam.h)
                self.plan.append((st, len(rows), None))  # disp, vel, acc: the deflection row's three values
                w = _row(beam, [(int(e[0]), N[0])])
                rows.append(w @ Phi if self.modal else w)
            else:
                parts = stn.support_rows(b, st)
                K = _row(beam, [(e, kr) for e, kr, _, _ in parts])
                M = _row(beam, [(e, mr) for e, _, mr, _ in parts])
                quantities.append(("R", K, a0 * M + a1 * K, M, [(e, l) for e, _, _, l in parts]))
            if stn.has_moment(st, b):
                quantities.append(("M", _row(beam, stn.curvature_weights(b, st.x)), None, None, None))
            for name, p, c, m, direct in quantities:
                self.plan.append((st, len(rows), (name, p, c, m, direct)))
                if not self.modal:
                    rows += [p] + [r for r in (c, m) if r is not None]
                    continue
                pP = p @ Phi
                rA = (m @ Phi if m is not None else 0.0) - pP / lam
                rB = (c @ Phi if c is not None else 0.0) - pP * (a0 / lam + a1)
                rows += [rA, rB]
        self.probes = np.array(rows)  # in the engine's unknowns (free FE DOFs, or modal coordinates)
        self.n_probes = len(rows)
        self._il = {}  # modal: (station, quantity) -> its column of G
        self._G = None  # modal: -K^-1 p of every quantity, gathered per element (n_elements, 4, quantities)
        if self.modal:
            import scipy.sparse.linalg as sla

            qs = [(st.name, q) for st, _, q in self.plan if q is not None]
            g = sla.spsolve(beam.K.tocsc(), np.array([q[1] for _, q in qs]).T).reshape(beam.n, len(qs))
            self._G = -np.vstack([g, np.zeros((1, len(qs)))])[beam.elem_dofs]
            self._il = {(name, q[0]): j for j, (name, q) in enumerate(qs)}

    def operator(self, mid) -> np.ndarray:
        """``mid`` with the probe rows appended (the compiled loop's ``mid``)."""
        return np.ascontiguousarray(np.vstack([mid, self.probes]))

    def static_parts(self, geo, F) -> np.ndarray:
        """(rows, quantities): sum_c F_c IL(x_c), each quantity's full-FE static influence line
        ``IL(x) = -N(x) K^-1 p`` at the contacts on the bridge (``geo`` = (row, contact, e, N) of those;
        F pressing down)."""
        r, c, e, N = geo
        w = F[r, c][:, None] * np.einsum("ik,ikq->iq", N, self._G[e])
        return np.stack([np.bincount(r, w[:, j], minlength=F.shape[0]) for j in range(w.shape[1])], axis=1)

    @staticmethod
    def share(q, geo, F) -> np.ndarray:
        """sum_c F_c N_s(x_c) (rows): the contact forces put on the support's DOF directly."""
        r, c, e, N = geo
        out = np.zeros(F.shape[0])
        for el, l in q[4]:
            hit = e == el
            out += np.bincount(r[hit], F[r[hit], c[hit]] * N[hit, l], minlength=F.shape[0])
        return out

    def layout(self, n_mid: int, n_rest: int, car_x0, car_dof, cxdof) -> None:
        """Where things are in a wide row (without t): ``n_mid`` midspan values, the probes, ``n_rest``
        values (bodies, cars, contacts); the carriages' x channels (``car_x0``, their unknowns ``car_dof``)
        place the contacts whose carriage moves along (unknown ``cxdof[c] >= 0``)."""
        self.n_mid, self.n_rest = n_mid, n_rest
        self.wide = n_mid + 3 * self.n_probes + n_rest
        v = self.setup.vehicle
        nc = len(v.contacts)
        self.force_cols = n_mid + 3 * self.n_probes + n_rest - 2 * nc + 1 + 2 * np.arange(nc)
        cars_at = n_mid + 3 * self.n_probes + n_rest - 2 * nc - len(car_x0)
        self.car_col = np.full(nc, -1, np.int64)
        self.car_x0 = np.zeros(nc)
        for c in range(nc):
            hit = np.flatnonzero(np.asarray(car_dof) == cxdof[c]) if cxdof[c] >= 0 else []
            if len(hit):
                self.car_col[c], self.car_x0[c] = cars_at + hit[0], car_x0[hit[0]]
        self._moves = np.flatnonzero(self.car_col >= 0)  # contacts whose carriage moves along on its own

    def contact_x(self, t, W) -> np.ndarray:
        """Track positions (rows, contacts) of the contacts at the rows' times (wide rows W, t apart)."""
        x = self.vs.contact_x[None, :] + np.asarray(self.setup.law.position(t), dtype=float)[:, None]
        has = self._moves
        x[:, has] = self.vs.contact_x[has] + W[:, self.car_col[has]] - self.car_x0[has]
        return x

    def narrow(self, t, W) -> np.ndarray:
        """Output rows (without t) from wide rows W (rows, wide) at times t."""
        p0 = self.n_mid
        cols = [W[:, :p0]]
        geo = F = None
        for st, first, q in self.plan:
            i = p0 + 3 * first  # the probe's three values: on u, v, a
            if q is None:
                cols.append(W[:, i:i + 3])
                continue
            if geo is None and (self.modal or q[4] is not None):  # the contacts on the bridge, once per block
                x = self.contact_x(t, W)
                on, e, xi = locate(self.bridge, x)
                r, c = np.nonzero(on)
                geo, F = (r, c, e[r, c], hermite(xi[r, c], self.beam.h)[0]), W[:, self.force_cols]
                static = self.static_parts(geo, F) if self.modal else None
            if self.modal:
                value = W[:, i + 2] + W[:, i + 4] + static[:, self._il[(st.name, q[0])]]
                if q[4] is not None:
                    value += self.share(q, geo, F)
            elif q[4] is not None:  # a reaction: K_s u + C_s v + M_s a + the contacts' direct share
                value = W[:, i] + W[:, i + 4] + W[:, i + 8] + self.share(q, geo, F)
            else:
                value = W[:, i]
            cols.append(value[:, None])
        cols.append(W[:, p0 + 3 * self.n_probes:])
        return np.hstack(cols)

    def limits(self, narrow_limits) -> np.ndarray:
        """The divergence guard's limits per wide column (the probes unlimited: the guard checks the
        station channels by name when the engine re-checks a failing row)."""
        n_out = len(narrow_limits) - self.n_mid - self.n_rest
        lim = np.asarray(narrow_limits, dtype=float)
        return np.concatenate([lim[:self.n_mid], np.full(3 * self.n_probes, np.inf), lim[self.n_mid + n_out:]])

    def rows(self, W) -> np.ndarray:
        """Output rows [t, channels] from wide rows [t, wide]."""
        return np.column_stack([W[:, 0], self.narrow(W[:, 0], W[:, 1:])])

    @classmethod
    def attach(cls, eng):
        """Give the hand-coded engine ``eng`` its stations: the wide ``mid`` and sampling row."""
        b = eng.basis
        st = cls(eng.setup, eng.beam, eng.vs, b.Phi if b.modal else None, np.diag(b.K) if b.modal else None)
        n_mid = 3 * eng.setup.bridge.spans
        eng._mid = st.operator(eng._mid)
        n_rest = eng._body_dofs.size + eng._car_x0.size + 2 * len(eng.setup.vehicle.contacts)
        st.layout(n_mid, n_rest, eng._car_x0, eng._car_dof, eng._cxdof)
        eng._row = np.empty(st.wide)
        eng.station_warnings = stn.mesh_warnings(eng.setup)  # modal: the static part is the full FE's
        return st
