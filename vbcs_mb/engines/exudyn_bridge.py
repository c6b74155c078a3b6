"""The bridge as chains of Exudyn ``ObjectANCFCable2D`` elements, and the track geometry on them.

Each span is ``elements_per_span`` cable elements on ``NodePoint2DSlope1`` nodes
(coordinates x, y, dx/ds, dy/ds, as displacements from the straight reference
``[x, 0, 1, 0]``), simply supported: x and y held at the span's left end, y at its
right end. With ``continuous`` the spans share their end nodes and the intermediate
supports hold y only. The track is continuous from approach to exit; whatever lies
off the spans (approach, gaps, exit) is rigid ground.

Damping is Rayleigh, ``C = a0 M + a1 K`` with (a0, a1) from
:meth:`~vbcs_mb.bridge.spec.BridgeSpec.rayleigh`: the stiffness part is the cable's
own strain-rate damping (``bendingDamping = a1 EI``, ``axialDamping = a1 EA``); the
mass part is an ``ObjectGenericODE2`` damping matrix ``a0 M`` with ``M`` the
cable's consistent mass matrix, which for this element is constant (Hermite
shape functions on both x and y). The same object carries the contact forces as a
generalised force vector, set once per step.

The track lookup and the cubic Hermite shape functions on ``[y_i, y'_i, y_j, y'_j]``
are :mod:`vbcs_mb.bridge.geometry`'s, shared with the hand-coded engine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bridge.geometry import m_e
from .exudyn_solver import matrices_only

AXIAL_STIFFNESS = 1.0e11  # N; first axial mode ~66 Hz for a 25 m span (docs/exudyn.md), far above the bending modes


@dataclass
class BridgeModel:
    """What the engine needs to know about the bridge after it is built and assembled."""

    spec: object  # BridgeSpec
    nodes: list  # Exudyn node numbers, in track order
    generic: int  # ObjectGenericODE2 carrying the contact forces (and a0 M)
    le: float  # element length (m)
    elements: list = None  # Exudyn object numbers of the cable elements, in track order
    dofs: np.ndarray = None  # (n_elements, 4) global ODE2 indices of [y_i, y'_i, y_j, y'_j]
    n_coords: int = 0  # size of the generic object's force vector
    bearings: list = None  # [(support line from 0, CoordinateConstraint holding y there)], in track order

    def finish(self, mbs) -> None:
        """Look up global coordinate indices; call after ``mbs.Assemble()``."""
        start = np.array([mbs.GetNodeODE2Index(n) for n in self.nodes], dtype=np.int64)
        a = element_nodes(self.spec)  # (n_elements, 2) positions in self.nodes
        pick = np.array([1, 3])  # y and dy/ds of each node
        self.local_dofs = np.concatenate([4 * a[:, :1] + pick, 4 * a[:, 1:] + pick], axis=1)
        self.dofs = np.concatenate([start[a[:, :1]] + pick, start[a[:, 1:]] + pick], axis=1)
        self.n_coords = 4 * len(self.nodes)


def element_nodes(spec) -> np.ndarray:
    """(n_elements, 2): positions of each element's nodes in the bridge's node list."""
    ne = spec.elements_per_span
    j, k = np.divmod(np.arange(spec.spans * ne), ne)
    a = j * ne + k if spec.continuous else j * (ne + 1) + k
    return np.stack([a, a + 1], axis=1)


def add_bridge(mbs, spec, ground_coordinate: int) -> BridgeModel:
    """Add the spans of ``spec`` to ``mbs``; ``ground_coordinate`` is a ground MarkerNodeCoordinate."""
    import exudyn.itemInterface as ei

    ne, L = spec.elements_per_span, spec.span_length
    le = L / ne
    a0, a1 = spec.rayleigh() if spec.damping_ratio > 0 else (0.0, 0.0)
    nodes, elements, supports, lines = [], [], [], []  # supports: (node, coordinate); lines: its support line
    for j, x0 in enumerate(spec.span_starts()):
        first = 0 if (j == 0 or not spec.continuous) else 1
        span_nodes = [nodes[-1]] if first else []
        for i in range(first, ne + 1):
            span_nodes.append(mbs.AddNode(ei.NodePoint2DSlope1(referenceCoordinates=[x0 + i * le, 0.0, 1.0, 0.0])))
        nodes += span_nodes[first:]
        for i in range(ne):
            elements.append(mbs.AddObject(ei.ObjectANCFCable2D(
                nodeNumbers=[span_nodes[i], span_nodes[i + 1]], length=le, massPerLength=spec.mass_per_length,
                bendingStiffness=spec.EI, axialStiffness=AXIAL_STIFFNESS,
                bendingDamping=a1 * spec.EI, axialDamping=a1 * AXIAL_STIFFNESS,
                # 2-point Gauss for bending: exact for the cubic element's (linear) curvature
                useReducedOrderIntegration=1)))
        if j == 0 or not spec.continuous:
            supports += [(span_nodes[0], 0), (span_nodes[0], 1)]
            lines += [j, j]
        supports.append((span_nodes[-1], 1))
        lines.append(j + 1)
    bearings = []
    for (node, c), line in zip(supports, lines):
        m = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=node, coordinate=c))
        obj = mbs.AddObject(ei.CoordinateConstraint(markerNumbers=[ground_coordinate, m]))
        if c == 1:
            bearings.append((line, obj))

    kwargs = {}
    if a0 > 0:
        kwargs["dampingMatrix"] = _mass_damping(spec, le, a0, len(nodes))
    generic = mbs.AddObject(ei.ObjectGenericODE2(nodeNumbers=nodes, forceVector=np.zeros(4 * len(nodes)),
                                                 jacobianUserFunction=matrices_only(), **kwargs))
    return BridgeModel(spec, nodes, generic, le, elements, bearings=bearings)


def _mass_damping(spec, le, a0, n_nodes):
    """a0 M as a sparse MatrixContainer over the bridge nodes' coordinates (x and y parts)."""
    import exudyn as exu

    from scipy.sparse import coo_matrix

    M4 = a0 * m_e(spec.mass_per_length, le)
    a = element_nodes(spec)
    r, c, v = [], [], []
    for comp in (0, 1):  # x and y parts: [pos_i, slope_i, pos_j, slope_j] of that component
        idx = np.concatenate([4 * a[:, :1] + [0, 2], 4 * a[:, 1:] + [0, 2]], axis=1) + comp
        r.append(np.repeat(idx, 4, axis=1).ravel())
        c.append(np.tile(idx, (1, 4)).ravel())
        v.append(np.tile(M4.ravel(), len(a)))
    C = coo_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))), shape=(4 * n_nodes,) * 2).tocoo()
    C.sum_duplicates()
    trip = np.stack([C.row, C.col, C.data], axis=1).astype(float)
    mc = exu.MatrixContainer()
    mc.SetWithSparseMatrixCSR(4 * n_nodes, 4 * n_nodes, trip, useDenseMatrix=False)
    return mc
