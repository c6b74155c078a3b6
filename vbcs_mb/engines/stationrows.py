"""The hand-coded engine's station channels (:mod:`vbcs_mb.bridge.stations`), from its compiled rows.

The compiled loop samples ``mid @ u``, ``mid @ v``, ``mid @ a`` for every row of ``mid`` (the
midspans' deflection rows). With stations, :class:`StationRows` appends its probe rows to ``mid``
(a "wide" row: midspans, then three values per probe, then bodies, cars and contacts) and maps a
block of wide rows to the output rows of :func:`~vbcs_mb.engines.base.channel_names`:

- a span station's deflection row gives ``disp``, ``vel``, ``acc``; its curvature row ``EI N''`` gives
  ``M`` (the first of its three values);
- a support's rows of the unreduced K, C = a0 M + a1 K and M give ``K_s u``, ``C_s v``, ``M_s a``
  (one value of each row's three), and ``R = K_s u + C_s v + M_s a + sum_c F_c N_s(x_c)``.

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
    """Probe rows of ``setup.stations`` on ``beam`` and the map from wide rows to output rows."""

    def __init__(self, setup, beam, vs):
        self.setup, self.bridge, self.vs = setup, setup.bridge, vs
        b = self.bridge
        a0, a1 = b.rayleigh()
        rows, self.plan = [], []  # plan: (kind, station, first probe index)
        for st in setup.stations:
            first = len(rows)
            if st.support < 0:
                on, e, xi = locate(b, [st.x])
                N, _ = hermite(xi, beam.h)
                rows += [_row(beam, [(int(e[0]), N[0])]), _row(beam, stn.curvature_weights(b, st.x))]
                self.plan.append(("span", st, first))
            else:
                parts = stn.support_rows(b, st)
                K = _row(beam, [(e, kr) for e, kr, _, _ in parts])
                M = _row(beam, [(e, mr) for e, _, mr, _ in parts])
                rows += [K, a0 * M + a1 * K, M]
                if stn.has_moment(st, b):
                    rows.append(_row(beam, stn.curvature_weights(b, st.x)))
                self.plan.append(("support", st, first))
        self.physical = np.array(rows)
        self.n_probes = len(rows)

    def operator(self, mid, Phi, modal) -> np.ndarray:
        """``mid`` with the probe rows appended, in the engine's unknowns (modal: times Phi)."""
        P = self.physical @ Phi if modal else self.physical
        return np.ascontiguousarray(np.vstack([mid, P]))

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

    def contact_x(self, t, W) -> np.ndarray:
        """Track positions (rows, contacts) of the contacts at the rows' times (wide rows W, t apart)."""
        s = np.asarray(self.setup.law.position(t), dtype=float)
        x0 = self.vs.contact_x
        x = x0[None, :] + s[:, None]
        for c in np.flatnonzero(self.car_col >= 0):
            x[:, c] = x0[c] + W[:, self.car_col[c]] - self.car_x0[c]
        return x

    def narrow(self, t, W) -> np.ndarray:
        """Output rows (without t) from wide rows W (rows, wide) at times t."""
        n_mid, p0 = self.n_mid, self.n_mid
        cols = [W[:, :n_mid]]
        x = F = None
        for kind, st, first in self.plan:
            i = p0 + 3 * first
            if kind == "span":
                cols.append(W[:, i:i + 3])
                cols.append(W[:, i + 3:i + 4])
                continue
            if x is None:
                x, F = self.contact_x(t, W), W[:, self.force_cols]
            R = W[:, i] + W[:, i + 4] + W[:, i + 8] + stn.load_share(self.bridge, st, x, F)
            cols.append(R[:, None])
            if stn.has_moment(st, self.bridge):
                cols.append(W[:, i + 9:i + 10])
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
        st = cls(eng.setup, eng.beam, eng.vs)
        n_mid = 3 * eng.setup.bridge.spans
        eng._mid = st.operator(eng._mid, eng.basis.Phi, eng.basis.modal)
        n_rest = eng._body_dofs.size + eng._car_x0.size + 2 * len(eng.setup.vehicle.contacts)
        st.layout(n_mid, n_rest, eng._car_x0, eng._car_dof, eng._cxdof)
        eng._row = np.empty(st.wide)
        b = eng.basis
        eng.station_warnings = stn.mesh_warnings(eng.setup, b.Phi if b.modal else None,
                                                 f", modes below {eng.cutoff_hz:g} Hz" if b.modal else "")
        return st
