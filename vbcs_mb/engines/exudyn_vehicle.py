"""The vehicle as Exudyn rigid bodies, spring-dampers and wheel points.

Every :class:`~vbcs_mb.vehicle.builder.Body` becomes an ``ObjectRigidBody2D`` (or an
``ObjectMassPoint2D`` if it has no pitch inertia) with its centre at
``(x, height)``; gravity acts on it in -y. Every spring-damper becomes an
``ObjectConnectorCartesianSpringDamper``, vertical (stiffness and damping in y only),
between its attachment points: ``x + top_offset`` on the top body, ``x +
bottom_offset`` on the bottom body, or the wheel point of a contact. A wheel point
is a massless ``NodePoint2D`` on the track, whose motion (track position along x,
track height = bridge deflection + roughness along y) is prescribed by the engine
through a stiff tie (``ObjectGenericODE2``: stiffness ``K_TIE``, damping
``K_TIE * TAU_TIE``, force ``K_TIE q* + D q*'`` plus the predicted wheel load, so the
tie only absorbs the prediction error; one force-vector update per step).

Longitudinally each carriage is one rigid unit: its bogies' x coordinates are tied
to its main body's by ``CoordinateConstraint``; couplers are Cartesian
spring-dampers in x between consecutive carriages' main bodies; carriage 1 (the
leading one) keeps the prescribed speed exactly (velocity-level constraint), the
others are free; under a speed that changes (``prescribed=True``) the constraint is on its
position instead, its offset set to the motion law's s(t) before every step, so carriage 1
follows s(t) exactly.

Static equilibrium: :func:`static_state` solves the vehicle alone on rigid, smooth
ground with Exudyn's static solver; the dynamic model preloads every spring with
that force (through its ``offset``), so the nominal geometry is the equilibrium and
the ODE2 coordinates are measured from it. A second static solve gives the start on
the roughness under the wheels at t = 0 (the hand-coded engine's convention).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..constants import G
from .exudyn_solver import matrices_only

K_TIE = 1.0e12  # N/m: wheel-point tie; 1 kN of load-prediction error moves the point 1e-9 m off the track
TAU_TIE = 1.0e-4  # s: tie damping / stiffness, makes the point follow the prescribed velocity too
K_TIE_X = 1.0e6  # N/m: along the track nothing pulls on a wheel point (vertical springs); a soft tie suffices


@dataclass
class VehicleModel:
    """Exudyn item numbers of a vehicle and the index arrays for reading its state."""

    vehicle: object
    body_nodes: list = field(default_factory=list)  # per vehicle.bodies
    wheel_nodes: dict = field(default_factory=dict)  # contact index -> node
    springs: list = field(default_factory=list)  # connector per vehicle.springs
    tie: object = None  # ObjectGenericODE2 of the wheel ties
    car_load: object = None  # ObjectGenericODE2 on the free carriages' main bodies (longitudinal forces)
    car_load_x: dict = field(default_factory=dict)  # car -> index of its x force in car_load's force vector
    main_body: dict = field(default_factory=dict)  # car -> index into vehicle.bodies
    lead: object = None  # the CoordinateConstraint that moves carriage 1 (None: no bodies)
    top_load: object = None  # ObjectGenericODE2 on the top bodies of the contact springs (the contact law's forces)
    top_index: object = None  # (springs on contacts, 2): indices of y and theta (-1: none) in top_load's vector

    def finish(self, mbs) -> None:
        """Index arrays into the global ODE2 vector; call after ``mbs.Assemble()``."""
        v = self.vehicle
        start = np.array([mbs.GetNodeODE2Index(n) for n in self.body_nodes], dtype=np.int64)
        self.body_x = start
        self.body_y = start + 1
        self.body_theta = np.array([s + 2 if b.pitches else -1 for s, b in zip(start, v.bodies)], dtype=np.int64)
        names = {b.name: i for i, b in enumerate(v.bodies)}
        contact_no = {c.name: i for i, c in enumerate(v.contacts)}
        self.wheel_list = sorted(self.wheel_nodes)  # contacts with a wheel point, in tie order
        self.wheel_y = np.array([mbs.GetNodeODE2Index(self.wheel_nodes[c]) + 1 for c in self.wheel_list], dtype=np.int64)
        # springs ending on a contact: top body, top offset, contact, k, c
        cs = [s for s in v.springs if s.bottom in contact_no]
        self.cs_body = np.array([names[s.top] for s in cs], dtype=np.int64)
        self.cs_offset = np.array([s.top_offset for s in cs])
        self.cs_contact = np.array([contact_no[s.bottom] for s in cs], dtype=np.int64)
        self.cs_k = np.array([s.k for s in cs])
        self.cs_c = np.array([s.c for s in cs])
        self.cs_wheel_y = np.array([self.wheel_y[self.wheel_list.index(c)] for c in self.cs_contact], dtype=np.int64)
        self.cs_y = self.body_y[self.cs_body]
        self.cs_theta = self.body_theta[self.cs_body]
        # longitudinal coordinate of each contact's carriage (-1: none, follows the prescribed motion)
        self.contact_carx = np.array([self.body_x[self.main_body[c.car]] if c.car in self.main_body else -1
                                      for c in v.contacts], dtype=np.int64)
        self.car_x = {car: self.body_x[i] for car, i in self.main_body.items()}


def main_bodies(v) -> dict:
    """car -> index of the body that carries the carriage's longitudinal motion (role 'body', else heaviest)."""
    out = {}
    for car in sorted({b.car for b in v.bodies}):
        parts = [(i, b) for i, b in enumerate(v.bodies) if b.car == car]
        bodies = [p for p in parts if p[1].role == "body"] or parts
        out[car] = max(bodies, key=lambda p: p[1].mass)[0]
    return out


def add_vehicle(mbs, v, speed: float, ground_coordinate: int, preload=None, static=False,
                law_forces=False, implicit_law=False, prescribed=False) -> VehicleModel:
    """Add vehicle ``v`` to ``mbs``. ``preload``: static tension (N) of each spring (None: unloaded).

    ``static=True`` builds the variant for the static solve: every carriage held in x.
    ``law_forces``: a force vector on the top bodies of the springs that end on a contact, through
    which the engine applies what a unilateral contact law takes from the linear connectors.
    ``implicit_law``: instead, the springs that end on a contact are unilateral connectors themselves
    (:func:`.exudyn_contact.unilateral_force`), solved in Exudyn's Newton iteration.
    ``prescribed=True``: carriage 1's x is held at the constraint's offset (the engine sets it to s(t)
    each step) instead of its speed at ``speed``.
    """
    import exudyn.itemInterface as ei

    vm = VehicleModel(v)
    vm.main_body = main_bodies(v)
    bodies, pos = [], []
    for b in v.bodies:
        if b.pitches:
            n = mbs.AddNode(ei.NodeRigidBody2D(referenceCoordinates=[b.x, b.height, 0.0],
                                               initialVelocities=[speed, 0.0, 0.0]))
            o = mbs.AddObject(ei.ObjectRigidBody2D(nodeNumber=n, mass=b.mass, inertia=b.inertia))
        else:
            n = mbs.AddNode(ei.NodePoint2D(referenceCoordinates=[b.x, b.height], initialVelocities=[speed, 0.0]))
            o = mbs.AddObject(ei.ObjectMassPoint2D(nodeNumber=n, mass=b.mass))
        vm.body_nodes.append(n)
        bodies.append(o)
        pos.append((b.x, b.height))
        mbs.AddLoad(ei.LoadMassProportional(markerNumber=mbs.AddMarker(ei.MarkerBodyMass(bodyNumber=o)),
                                            loadVector=[0.0, -G, 0.0]))
    names = {b.name: i for i, b in enumerate(v.bodies)}
    contact_no = {c.name: i for i, c in enumerate(v.contacts)}
    for s in v.springs:
        if s.bottom in contact_no and contact_no[s.bottom] not in vm.wheel_nodes:
            c = contact_no[s.bottom]
            vm.wheel_nodes[c] = mbs.AddNode(ei.NodePoint2D(referenceCoordinates=[v.contacts[c].x, 0.0],
                                                           initialVelocities=[speed, 0.0]))

    def marker(part, offset):
        if part in names:
            i = names[part]
            return mbs.AddMarker(ei.MarkerBodyPosition(bodyNumber=bodies[i], localPosition=[offset, 0.0, 0.0])), pos[i][1]
        return mbs.AddMarker(ei.MarkerNodePosition(nodeNumber=vm.wheel_nodes[contact_no[part]])), 0.0

    for i, s in enumerate(v.springs):
        m_bot, y_bot = marker(s.bottom, s.bottom_offset)
        m_top, y_top = marker(s.top, s.top_offset)
        tension = 0.0 if preload is None else preload[i]
        # force = k (p_top - p_bottom - offset): zero-force length minus the static stretch
        offset = (y_top - y_bot) - (tension / s.k if s.k > 0 else 0.0)
        law = {}
        if implicit_law and s.bottom in contact_no:
            from .exudyn_contact import unilateral_force

            law = {"springForceUserFunction": unilateral_force()}
        vm.springs.append(mbs.AddObject(ei.ObjectConnectorCartesianSpringDamper(
            markerNumbers=[m_bot, m_top], stiffness=[0.0, s.k, 0.0], damping=[0.0, s.c, 0.0],
            offset=[0.0, offset, 0.0], **law)))

    def xcoord(i):
        return mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=vm.body_nodes[i], coordinate=0))

    for car, i in vm.main_body.items():
        mx = xcoord(i)
        for j, b in enumerate(v.bodies):
            if b.car == car and j != i:
                mbs.AddObject(ei.CoordinateConstraint(markerNumbers=[mx, xcoord(j)]))
        if static:
            mbs.AddObject(ei.CoordinateConstraint(markerNumbers=[ground_coordinate, mx]))
        elif car == 1:
            vm.lead = mbs.AddObject(ei.CoordinateConstraint(markerNumbers=[ground_coordinate, mx],
                                                            velocityLevel=not prescribed,
                                                            offset=0.0 if prescribed else speed))
    for k in v.couplers:
        if k.front_car in vm.main_body and k.rear_car in vm.main_body:
            i, j = vm.main_body[k.front_car], vm.main_body[k.rear_car]
            mi = mbs.AddMarker(ei.MarkerBodyPosition(bodyNumber=bodies[i], localPosition=[0.0, 0.0, 0.0]))
            mj = mbs.AddMarker(ei.MarkerBodyPosition(bodyNumber=bodies[j], localPosition=[0.0, 0.0, 0.0]))
            mbs.AddObject(ei.ObjectConnectorCartesianSpringDamper(
                markerNumbers=[mi, mj], stiffness=[k.k, 0.0, 0.0], damping=[k.c, 0.0, 0.0],
                offset=[pos[j][0] - pos[i][0], 0.0, 0.0]))

    free = [car for car in vm.main_body if car != 1] if not static else []
    if free:  # external longitudinal forces on the free carriages (hybrid coupler actuators)
        nodes = [vm.body_nodes[vm.main_body[car]] for car in free]
        sizes = [3 if v.bodies[vm.main_body[car]].pitches else 2 for car in free]
        vm.car_load_x = {car: int(sum(sizes[:i])) for i, car in enumerate(free)}
        vm.car_load = mbs.AddObject(ei.ObjectGenericODE2(nodeNumbers=nodes, forceVector=np.zeros(sum(sizes)),
                                                         jacobianUserFunction=matrices_only()))
    if law_forces:
        _add_top_load(mbs, v, vm, names, contact_no)
    if vm.wheel_nodes:
        n = len(vm.wheel_nodes)
        k = np.tile([K_TIE_X, K_TIE], n)
        vm.tie = mbs.AddObject(ei.ObjectGenericODE2(
            nodeNumbers=[vm.wheel_nodes[c] for c in sorted(vm.wheel_nodes)],
            stiffnessMatrix=_diagonal(k), dampingMatrix=_diagonal(k * TAU_TIE), forceVector=np.zeros(2 * n),
            jacobianUserFunction=matrices_only()))
    return vm


def _add_top_load(mbs, v, vm, names, contact_no) -> None:
    """The generic force object on the contact springs' top bodies (``VehicleModel.top_load``)."""
    import exudyn.itemInterface as ei

    cs = [s for s in v.springs if s.bottom in contact_no]
    tops = sorted({names[s.top] for s in cs})
    if not tops:
        return
    start, at = {}, 0
    for i in tops:
        start[i] = at
        at += 3 if v.bodies[i].pitches else 2
    vm.top_index = np.array([[start[names[s.top]] + 1, start[names[s.top]] + 2 if v.bodies[names[s.top]].pitches
                              else -1] for s in cs], dtype=np.int64)
    vm.top_load = mbs.AddObject(ei.ObjectGenericODE2(nodeNumbers=[vm.body_nodes[i] for i in tops],
                                                     forceVector=np.zeros(at), jacobianUserFunction=matrices_only()))


def _diagonal(values):
    import exudyn as exu

    n = len(values)
    mc = exu.MatrixContainer()
    i = np.arange(n, dtype=float)
    mc.SetWithSparseMatrixCSR(n, n, np.stack([i, i, values], axis=1), useDenseMatrix=False)
    return mc


def static_state(v, r0, settings_factory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static equilibrium of ``v`` on rigid ground, solved by Exudyn's static solver (vehicle alone,
    carriages held in x); ``settings_factory()`` gives quiet simulation settings.

    Returns the spring tensions (N, negative in compression) on smooth ground, and the bodies'
    vertical displacement and pitch (m, rad; zero on smooth ground) when the wheel points stand on
    the track heights ``r0`` (one per contact, roughness under the wheels at t = 0).
    """
    import exudyn as exu
    import exudyn.itemInterface as ei

    from ..errors import ModelError

    n_b = len(v.bodies)
    if not v.springs:
        return np.zeros(0), np.zeros(n_b), np.zeros(n_b)
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    g = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=mbs.AddNode(ei.NodePointGround()), coordinate=0))
    vm = add_vehicle(mbs, v, 0.0, g, static=True)
    mbs.Assemble()
    vm.finish(mbs)
    ss = settings_factory()
    ss.staticSolver.newton.relativeTolerance = 1e-10  # linear springs: one Newton step; round-off only
    ss.staticSolver.newton.absoluteTolerance = 1e-6

    def solve():
        try:
            mbs.SolveStatic(ss)
        except Exception as e:  # noqa: BLE001 - Exudyn raises its own SolverError / RuntimeError
            raise ModelError(f"vehicle '{v.name}' has no static equilibrium on rigid ground "
                             f"(some body is not held up by springs): {type(e).__name__}") from None
        return mbs.systemData.GetODE2Coordinates()

    q_smooth = solve()
    tension = np.array([mbs.GetObjectOutput(s, exu.OutputVariableType.Force)[1] for s in vm.springs])
    y, th = np.zeros(n_b), np.zeros(n_b)
    r = np.asarray(r0, dtype=float)[vm.wheel_list] if vm.wheel_list else np.zeros(0)
    if np.any(r != 0.0):
        f = np.zeros(2 * len(r))
        with np.errstate(over="ignore", invalid="ignore"):
            f[1::2] = K_TIE * r
        if not np.all(np.isfinite(f)):
            from ..errors import VbcsError

            raise VbcsError(f"the roughness under the wheels at t = 0 is not a track irregularity "
                            f"(max |r| = {np.max(np.abs(r)):.3g} m): check the roughness profile")
        mbs.SetObjectParameter(vm.tie, "forceVector", f)
        dq = solve() - q_smooth  # linear: the response to the wheel heights alone
        y = dq[vm.body_y]
        th = np.where(vm.body_theta >= 0, dq[np.maximum(vm.body_theta, 0)], 0.0)
    return tension, y, th
