"""Euler-Bernoulli beam finite elements (Hermite cubics, 2 DOF per node; paper Eq. 7).

Node DOFs are the deflection ``w`` (m, up) and the rotation ``dw/dx`` (rad); the element
matrices and shape functions are those of :mod:`vbcs_mb.bridge.geometry`.

:func:`assemble` builds the bridge of a :class:`~vbcs_mb.bridge.spec.BridgeSpec`
(separate simply supported spans, or one continuous beam) with the supports'
deflections removed, so every remaining DOF is free. ``elem_dofs`` maps each
element's four local DOFs to global free DOFs, with ``n`` (one past the last) for a
removed DOF, so gathers from ``np.append(u, 0.0)`` need no masks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..memo import by_identity
from .geometry import hermite, k_e, locate, m_e
from .spec import BridgeSpec

__all__ = ["BeamModel", "assemble", "hermite", "k_e", "m_e"]


@dataclass(frozen=True)
class BeamModel:
    """Assembled bridge: sparse M, K (free DOFs), element table and geometry."""

    spec: BridgeSpec
    M: sp.csr_matrix
    K: sp.csr_matrix
    elem_dofs: np.ndarray  # (n_elem, 4) global free DOF, n for removed
    elem_x0: np.ndarray  # (n_elem,) element start along the track (m)
    h: float  # element length (m)

    @property
    def n(self) -> int:
        return self.M.shape[0]

    @property
    def C(self) -> sp.csr_matrix:
        a0, a1 = self.spec.rayleigh()
        return (a0 * self.M + a1 * self.K).tocsr()

    def locate(self, x):
        """Element index (-1 off the bridge) and local coordinate xi for track positions x."""
        on, e, xi = locate(self.spec, x)
        return np.where(on, e, -1), xi

    def interpolation(self, x):
        """Sparse matrix (len(x), n): row i gives the deflection at x[i] from the DOF vector."""
        e, xi = self.locate(x)
        N, _ = hermite(xi, self.h)
        rows = np.repeat(np.arange(len(e)), 4)
        cols = np.where(e[:, None] >= 0, self.elem_dofs[np.maximum(e, 0)], self.n).ravel()
        vals = np.where(e[:, None] >= 0, N, 0.0).ravel()
        keep = cols < self.n
        return sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(len(e), self.n))


@by_identity
def assemble(spec: BridgeSpec) -> BeamModel:
    """Assemble M and K of all spans and remove the support deflections. Remembered for the last few specs
    (a frozen :class:`BridgeSpec`, by identity: :mod:`vbcs_mb.memo`): a run's cut-off, engine and summary
    share one model (3 assemblies, ~4 ms each for Case 2, were one). So the model is shared: never changed."""
    ne, L = spec.elements_per_span, spec.span_length
    h = L / ne
    if spec.continuous:
        n_nodes = spec.spans * ne + 1
        span_nodes = [np.arange(j * ne, (j + 1) * ne + 1) for j in range(spec.spans)]
    else:
        n_nodes = spec.spans * (ne + 1)
        span_nodes = [np.arange(j * (ne + 1), (j + 1) * (ne + 1)) for j in range(spec.spans)]
    elem_nodes = np.concatenate([np.stack([n[:-1], n[1:]], 1) for n in span_nodes])
    full = np.concatenate([2 * elem_nodes[:, :1] + [0, 1], 2 * elem_nodes[:, 1:] + [0, 1]], 1)
    supports = sorted({int(n[0]) for n in span_nodes} | {int(n[-1]) for n in span_nodes})
    removed = np.array([2 * s for s in supports])
    free = np.setdiff1d(np.arange(2 * n_nodes), removed)
    new = np.full(2 * n_nodes, len(free))
    new[free] = np.arange(len(free))
    rows = np.repeat(full, 4, axis=1).ravel()
    cols = np.tile(full, (1, 4)).ravel()
    ke, me = k_e(spec.EI, h).ravel(), m_e(spec.mass_per_length, h).ravel()
    n_el = len(full)
    Kf = sp.coo_matrix((np.tile(ke, n_el), (rows, cols)), shape=(2 * n_nodes,) * 2).tocsr()
    Mf = sp.coo_matrix((np.tile(me, n_el), (rows, cols)), shape=(2 * n_nodes,) * 2).tocsr()
    x0 = np.concatenate([spec.span_starts()[j] + h * np.arange(ne) for j in range(spec.spans)])
    return BeamModel(spec, Mf[free][:, free].tocsr(), Kf[free][:, free].tocsr(), new[full], x0, h)
