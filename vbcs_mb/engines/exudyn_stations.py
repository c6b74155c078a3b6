"""The Exudyn engine's station channels (:mod:`vbcs_mb.bridge.stations`), from its own state.

Deflection, velocity and acceleration at a span station are the cable element's Hermite interpolation
of ``y`` (as the midspans'); the moment is ``EI y''`` of the element's cubic (the same recovery as the
hand-coded engine's, on Exudyn's coordinates); a support's reaction is the force of the
``CoordinateConstraint`` holding each of its bearings (Exudyn's Lagrange multiplier, sign turned to
"up on the beam"), summed: an independent measure of what the hand-coded engine recovers from its
FE equations.
"""

from __future__ import annotations

import numpy as np

from ..bridge import stations as stn
from ..bridge.geometry import hermite, locate


class ExudynStations:
    """What ``sample()`` adds after the midspans for ``setup.stations``."""

    def __init__(self, setup, bridge_model, mbs):
        self.mbs, self.bridge, b, dofs = mbs, setup.bridge, setup.bridge, bridge_model.dofs
        self.plan = []
        for st in setup.stations:
            moment = None
            if stn.has_moment(st, b):
                parts = stn.curvature_weights(b, st.x)
                moment = (np.concatenate([dofs[e] for e, _ in parts]), np.concatenate([w for _, w in parts]))
            if st.support < 0:
                on, e, xi = locate(b, [st.x])
                self.plan.append(("span", (dofs[int(e[0])], hermite(xi, bridge_model.le)[0][0]), moment))
            else:
                objs = [o for line, o in bridge_model.bearings if line == st.support]
                self.plan.append(("support", (st, objs), moment))
        self.size = len(stn.channels(setup.stations, b))
        self.warnings = stn.mesh_warnings(setup)

    def values(self, q, qd, qdd, x=None, F=None) -> np.ndarray:
        """The station channels now; with the contacts' positions ``x`` and forces ``F`` (at the start, before
        Exudyn has solved for its constraint forces) each reaction is the contacts' direct share: the bridge is
        at rest and undeformed, so that is all the support carries."""
        import exudyn as exu

        out = []
        for kind, what, moment in self.plan:
            if kind == "span":
                d, w = what
                out += [w @ q[d], w @ qd[d], w @ qdd[d]]
            elif x is not None:
                out.append(float(stn.load_share(self.bridge, what[0], x, F)))
            else:
                out.append(-sum(float(np.ravel(self.mbs.GetObjectOutput(o, exu.OutputVariableType.Force))[0])
                                for o in what[1]))
            if moment is not None:
                out.append(moment[1] @ q[moment[0]])
        return np.array(out)
