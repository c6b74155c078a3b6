"""A linear bridge under moving forces as independent modal oscillators, advanced exactly.

With no vehicle dynamics, the bridge's modal equations (the hand-coded engine's basis,
:class:`vbcs_mb.engines.handcoded.BridgeBasis`: mass-normalised FE modes per span
block up to ``handcoded.modal_cutoff_hz``, Rayleigh damping ``a0 + a1 w_m^2``) do not
couple::

    q_m'' + c_m q_m' + k_m q_m = f_m(t),   k_m = w_m^2,   c_m = a0 + a1 w_m^2,
    f_m(t) = - sum_a P_a psi_m(x_a(t)),   psi_m(x) = N(x) . Phi_m[element DOFs at x]

(P_a pressing down, x_a = x_a0 + s(t), s = V t or the motion law's, N the Hermite shape functions of
:mod:`vbcs_mb.bridge.fe`). Between two samples the force is taken linear (first-order
hold), and each step is the exact solution of the oscillator under that force:

    z_{n+1} = A z_n + B0 f_n + B1 f_{n+1},   z = (q, q'),
    [[A, G1, G2], ...] = exp([[0, 1, 0, 0], [-k, -c, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0]] dt),
    B0 = G1 - G2 / dt,   B1 = G2 / dt

(one 4x4 matrix exponential per mode; any damping, over- or critically damped too).
The samples are then the exact response to the piecewise-linear force, so the only
approximation left is that interpolation, O(dt^2) and far below the modal truncation.

>>> import numpy as np
>>> A, B0, B1 = foh(np.array([(2 * np.pi) ** 2]), np.array([0.0]), 1e-3)  # 1 Hz, undamped
>>> f = np.ones((1, 501))                                    # a unit step force from t = 0
>>> q, qd = advance(A, B0, B1, f)
>>> round(float(q[0, 500]), 9), round(2 / (2 * np.pi) ** 2, 9)  # (1 - cos w t) / k at t = T/2
(0.050660592, 0.050660592)

The same machinery gives the static midspan deflection: by reciprocity the deflection
at midspan under a unit force at x is ``N(x) . g`` with ``g = K^-1 I_mid^T`` (the
midspan deflection's interpolation row), so the quasi-static reference of
:func:`vbcs_mb.analysis.quasi_static_midspan` is one more column of the same sums.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sl
import scipy.sparse as sp
from numba import njit
from scipy.linalg import expm

from ..bridge.fe import assemble, hermite


def foh(k, c, dt):
    """Exact first-order-hold recurrence of q'' + c q' + k q = f per mode: (A (m,2,2), B0 (m,2), B1 (m,2))."""
    m = len(k)
    A, B0, B1 = np.empty((m, 2, 2)), np.empty((m, 2)), np.empty((m, 2))
    for i in range(m):
        G = np.zeros((4, 4))
        G[0, 1], G[1, 0], G[1, 1], G[1, 2], G[2, 3] = 1.0, -k[i], -c[i], 1.0, 1.0
        E = expm(G * dt)
        A[i] = E[:2, :2]
        B1[i] = E[:2, 3] / dt
        B0[i] = E[:2, 2] - B1[i]
    return A, B0, B1


@njit(cache=True)
def advance(A, B0, B1, f):
    """Modal displacements and velocities (m, n) from rest under the sampled forces f (m, n)."""
    m, n = f.shape
    q, qd = np.zeros((m, n)), np.zeros((m, n))
    for i in range(m):
        a00, a01, a10, a11 = A[i, 0, 0], A[i, 0, 1], A[i, 1, 0], A[i, 1, 1]
        b00, b01, b10, b11 = B0[i, 0], B0[i, 1], B1[i, 0], B1[i, 1]
        x0, x1 = 0.0, 0.0
        for s in range(n - 1):
            y0 = a00 * x0 + a01 * x1 + b00 * f[i, s] + b10 * f[i, s + 1]
            y1 = a10 * x0 + a11 * x1 + b01 * f[i, s] + b11 * f[i, s + 1]
            x0, x1 = y0, y1
            q[i, s + 1], qd[i, s + 1] = x0, x1
    return q, qd


class ModalBridge:
    """A bridge (BridgeSpec) in the hand-coded engine's modal basis, ready for moving forces at ``dt``.

    ``cutoff_hz``: the engine's modal cut-off, resolved (Hz; 0 or inf keeps every FE mode,
    which is then exactly the full FE model). Attributes: ``k``, ``c`` (per mode), ``mid``
    (spans, modes: midspan deflection per modal coordinate), the recurrence ``A``, ``B0``,
    ``B1``.
    """

    def __init__(self, bridge, dt: float, cutoff_hz: float):
        from ..engines.banded import band
        from ..engines.handcoded import BridgeBasis

        self.spec, self.dt = bridge, dt
        self.beam = beam = assemble(bridge)
        basis = BridgeBasis(beam, cutoff_hz if cutoff_hz > 0 else np.inf)
        self.k = np.ascontiguousarray(np.diag(basis.K))
        self.c = np.ascontiguousarray(np.diag(basis.C))
        I = beam.interpolation(bridge.midspans()).toarray()  # (spans, n)
        self.mid = I @ basis.Phi
        L = sl.cholesky_banded(band(beam.K).ab, lower=True)
        g = sl.cho_solve_banded((L, True), I.T)  # (n, spans): static midspan influence, by reciprocity
        self.modes = basis.n
        # one table for the sums: modal shapes, then the static influence columns; a zero row for removed DOFs
        self._W = np.vstack([np.hstack([basis.Phi, g]), np.zeros((1, basis.n + g.shape[1]))])
        self.A, self.B0, self.B1 = foh(self.k, self.c, dt)

    def loads(self, P, x0, speed: float, n: int, motion=None):
        """Modal forces (modes, n+1) and quasi-static midspan deflections (n+1, spans) at t_k = k dt.

        ``P`` (N, down) and ``x0`` (m, track position at t = 0) per force, moving at ``speed`` (m/s) or
        by ``motion`` (a :class:`~vbcs_mb.motion.Motion`).
        """
        beam, dt = self.beam, self.dt
        P, x0 = np.asarray(P, float), np.asarray(x0, float)
        # the steps each force spends on the bridge (one step of margin either side; locate decides)
        if motion is None:
            lo = np.clip(np.floor(-x0 / (speed * dt)).astype(np.int64) - 1, 0, n)
            hi = np.clip(np.ceil((self.spec.length - x0) / (speed * dt)).astype(np.int64) + 1, 0, n)
        else:
            s_k = motion.position(np.arange(n + 1) * dt)  # non-decreasing
            lo = np.clip(np.searchsorted(s_k, -x0, side="left") - 1, 0, n)
            hi = np.clip(np.searchsorted(s_k, self.spec.length - x0, side="right") + 1, 0, n)
        count = np.maximum(hi - lo + 1, 0)
        which = np.repeat(np.arange(len(P)), count)
        start = np.repeat(np.cumsum(count) - count, count)
        k = np.repeat(lo, count) + (np.arange(count.sum()) - start)
        # as the engine places its contacts: x0 + V t, or x0 + s(t)
        x = x0[which] + (speed * (k * dt) if motion is None else s_k[k])
        e, xi = beam.locate(x)
        on = e >= 0
        e, xi, k, which = e[on], xi[on], k[on], which[on]
        N, _ = hermite(xi, beam.h)
        # the nodal loads of every step, F[k, dof] = -sum P N (as quasi_static_midspan assembles them),
        # then one sparse product with the table: modal forces and static midspan deflections
        F = sp.coo_matrix(((-P[which][:, None] * N).ravel(), (np.repeat(k, 4), beam.elem_dofs[e].ravel())),
                          shape=(n + 1, self._W.shape[0]))
        sums = (F.tocsr() @ self._W).T
        return np.ascontiguousarray(sums[: self.modes]), sums[self.modes :].T

    def respond(self, f):
        """Midspan displacement, velocity and acceleration (spans, n+1) under modal forces f (modes, n+1)."""
        q, qd = advance(self.A, self.B0, self.B1, f)
        qdd = f - self.c[:, None] * qd - self.k[:, None] * q
        return self.mid @ q, self.mid @ qd, self.mid @ qdd
