"""Linear vehicle equations from a :class:`~vbcs_mb.vehicle.builder.Vehicle` (hand-coded engine).

Degrees of freedom, per carriage in order: each body's bounce ``y`` (m, up) and, if it
pitches, its pitch ``theta`` (rad, nose up); then the carriage's longitudinal
deviation ``x`` from the prescribed motion (m, forward), except for the leading
carriage, which follows the prescribed speed exactly. Coordinates are measured from
static equilibrium on rigid, smooth ground.

``M q'' + C q' + K q = B_c^T (k w + c w')`` where ``K`` and ``C`` hold every spring
with its contact ends fixed ("vehicle on rigid ground"), ``w`` is the vertical
position of each contact's track point and ``B_c`` the rows of the contact springs'
top points. Paper Eq. (2) for one sprung mass:

>>> from vbcs_mb.vehicle.presets import PRESETS
>>> P, build = PRESETS["sdof"]
>>> s = vehicle_system(build({k: p.default for k, p in P.items()}))
>>> s.M.tolist(), s.K.tolist(), s.dof_names
([[5750.0]], [[1595000.0]], ['car1.body.y'])
>>> round(float(s.static_loads[0]), 1)  # m g, paper Eq. (3)
56407.5
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..constants import G
from ..errors import ModelError
from ..memo import by_identity
from .builder import Vehicle


@dataclass(frozen=True)
class VehicleSystem:
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    dof_names: list
    # springs ending on a contact: top-point rows, contact index, k, c
    B: np.ndarray
    spring_contact: np.ndarray
    spring_k: np.ndarray
    spring_c: np.ndarray
    static_loads: np.ndarray  # N per contact, pressing down
    contact_x: np.ndarray  # m along the vehicle (front contact 0)
    contact_xdof: np.ndarray  # index of the contact's carriage longitudinal DOF, -1 for the leader
    spring_static: np.ndarray = None  # N per contact spring: its static compression on smooth ground

    @property
    def n(self) -> int:
        return self.M.shape[0]

    def sparse_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """B as (index, value) pairs per row, padded with zero values: for compiled loops."""
        width = max(1, int(np.max(np.count_nonzero(self.B, axis=1), initial=0)))
        idx = np.zeros((self.B.shape[0], width), dtype=np.int64)
        val = np.zeros((self.B.shape[0], width))
        for s, row in enumerate(self.B):
            nz = np.nonzero(row)[0]
            idx[s, : len(nz)], val[s, : len(nz)] = nz, row[nz]
        return idx, val


def dof_index(v: Vehicle) -> dict:
    """Map (part, 'y' | 'theta' | 'x') -> DOF index, ordered per carriage."""
    idx = {}
    cars = sorted({b.car for b in v.bodies} | {c.car for c in v.contacts})
    for car in cars:
        for b in (b for b in v.bodies if b.car == car):
            idx[(b.name, "y")] = len(idx)
            if b.pitches:
                idx[(b.name, "theta")] = len(idx)
        if car != cars[0] and any(b.car == car for b in v.bodies):
            idx[(f"car{car}", "x")] = len(idx)
    return idx


def point_row(idx: dict, n: int, part: str, offset: float) -> np.ndarray:
    """Row vector r with r @ q = vertical displacement of a point ``offset`` m ahead of ``part``'s centre."""
    r = np.zeros(n)
    if (part, "y") in idx:
        r[idx[(part, "y")]] = 1.0
        if offset:
            r[idx[(part, "theta")]] = offset
    return r


@by_identity  # one per vehicle, shared by every build of its runs: not to be changed (numba types read-only arrays apart)
def vehicle_system(v: Vehicle) -> VehicleSystem:
    idx = dof_index(v)
    n = len(idx)
    M, K, C = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
    for b in v.bodies:
        M[idx[(b.name, "y")], idx[(b.name, "y")]] = b.mass
        if b.pitches:
            M[idx[(b.name, "theta")], idx[(b.name, "theta")]] = b.inertia
    for (part, d), i in idx.items():
        if d == "x":
            M[i, i] = v.car_mass(int(part[3:]))
    contact_no = {c.name: i for i, c in enumerate(v.contacts)}
    rows, sc, sk, scc = [], [], [], []
    terms = []  # per spring, then per coupler: (its k, its c, its row r's nonzeros {index: value})
    for s in v.springs:
        terms.append((s.k, s.c, _difference(_point(idx, s.top, s.top_offset), _point(idx, s.bottom, s.bottom_offset))))
        if s.bottom in contact_no:
            rows.append(point_row(idx, n, s.top, s.top_offset))
            sc.append(contact_no[s.bottom])
            sk.append(s.k)
            scc.append(s.c)
    for k in v.couplers:
        r = {}
        for car, sign in ((k.front_car, 1.0), (k.rear_car, -1.0)):
            if (f"car{car}", "x") in idx:
                r[idx[(f"car{car}", "x")]] = sign
        terms.append((k.k, k.c, dict(sorted(r.items()))))
    _add_outer(K, C, terms)
    B = np.array(rows).reshape(len(rows), n)
    sc, sk, scc = np.array(sc, dtype=np.int64), np.array(sk), np.array(scc)
    static = np.array([c.load for c in v.contacts], dtype=float)
    s0 = _static_spring_forces(v, idx, M, K, B, sk) if n else np.zeros(len(sk))
    static += np.bincount(sc, weights=s0, minlength=len(v.contacts))
    xdof = np.array([idx.get((f"car{c.car}", "x"), -1) for c in v.contacts], dtype=np.int64)
    names = [f"{part}.{d}" for (part, d) in idx]
    return VehicleSystem(M, C, K, names, B, sc, sk, scc, static, np.array([c.x for c in v.contacts]), xdof, s0)


def _add_outer(K, C, terms) -> None:
    """K += k r r^T and C += c r r^T for each (k, c, r) in ``terms`` (r: {index: value}, its nonzeros), in
    their order: each entry gets the same products (``k (r_i r_j)``, Python's floats are the same doubles)
    in the same order as dense updates ``K += k np.outer(r, r)`` gave it, and nothing else: where r_i r_j
    was 0 those added +-0.0, which left the entry as it was (K never holds -0.0: it starts at +0.0 and a
    sum that cancels gives +0.0), for finite k and c (the builder checks every number). ``np.add.at`` adds
    repeated indices one by one, in their order. A train of 16 cars: 124 dense 54 x 54 products, twice
    (~5 ms of its build), become ~900 scalar terms and two scattered adds.

    >>> K, C = np.zeros((2, 2)), np.zeros((2, 2))
    >>> _add_outer(K, C, [(2.0, 1.0, {0: 1.0, 1: -1.0}), (3.0, 0.0, {1: 1.0})])
    >>> K.tolist(), C.tolist()
    ([[2.0, -2.0], [-2.0, 5.0]], [[1.0, -1.0], [-1.0, 1.0]])
    """
    I, J, kv, cv = [], [], [], []
    for k, c, r in terms:
        for i, ri in r.items():
            for j, rj in r.items():
                I.append(i)
                J.append(j)
                kv.append(k * (ri * rj))
                cv.append(c * (ri * rj))
    at = (np.array(I, dtype=np.intp), np.array(J, dtype=np.intp))
    np.add.at(K, at, np.array(kv, dtype=float))
    np.add.at(C, at, np.array(cv, dtype=float))


def _point(idx: dict, part: str, offset: float) -> dict:
    """:func:`point_row`'s nonzeros, {index: value}."""
    if (part, "y") not in idx:
        return {}
    return {idx[(part, "y")]: 1.0, idx[(part, "theta")]: offset} if offset else {idx[(part, "y")]: 1.0}


def _difference(a: dict, b: dict) -> dict:
    """The nonzeros of the dense a - b (each entry a_i - b_i, 0.0 where a row has none), in index order."""
    d = {i: a.get(i, 0.0) - b.get(i, 0.0) for i in sorted(a.keys() | b.keys())}
    return {i: x for i, x in d.items() if x != 0.0}


def spring_mobility(vs: VehicleSystem) -> np.ndarray:
    """b^2 = B_s M^-1 B_s^T (1/kg) per contact spring: its top point's acceleration per newton.

    For a spring under a bogie of mass m and pitch inertia J, ``offset`` m from its centre,
    1/m + offset^2/J (M is diagonal: masses, pitch inertias, carriage masses).
    """
    return np.sum(vs.B**2 / np.diag(vs.M)[None, :], axis=1) if vs.n else np.zeros(len(vs.spring_k))


def contact_frequencies(vehicle: Vehicle) -> dict:
    """Hz per contact: sqrt(sum over its springs of k b^2) / 2 pi, the vehicle bouncing on it with the
    track held (b^2 from :func:`spring_mobility`); 0 for a contact without springs (a moving force).

    >>> from vbcs_mb.vehicle.presets import PRESETS
    >>> P, build = PRESETS["sdof"]
    >>> f = contact_frequencies(build({k: p.default for k, p in P.items()}))
    >>> round(f["contact1"], 3)  # sqrt(1.595e6 / 5750) / 2 pi
    2.651
    """
    vs = vehicle_system(vehicle)
    w2 = np.bincount(vs.spring_contact, vs.spring_k * spring_mobility(vs), minlength=len(vehicle.contacts))
    return {c.name: float(np.sqrt(w) / (2 * np.pi)) for c, w in zip(vehicle.contacts, w2)}


def suggested_dt(vehicle: Vehicle, duration: float, phase: float = 0.05):
    """(dt in s, contact name, its frequency in Hz) that resolves the stiffest contact, or None.

    Central differences shorten a period by (w dt)^2 / 24, so over ``duration`` s a mode of
    w rad/s drifts by w^3 dt^2 duration / 24 rad; the step that keeps the stiffest contact's
    drift under ``phase`` (0.05 rad) is dt = sqrt(24 phase / (w^3 duration)). For a 50 Hz
    wheel over a 1 s run: 0.2 ms (a 1 ms step drifts 1.3 rad, and its contact forces no longer
    match another integrator's).
    """
    f = contact_frequencies(vehicle)
    name = max(f, key=f.get)
    if not f[name] > 0:
        return None
    w = 2 * np.pi * f[name]
    return float(np.sqrt(24 * phase / (w**3 * duration))), name, f[name]


def _static_spring_forces(v, idx, M, K, B, sk) -> np.ndarray:
    """Each contact spring's static compression (N) under the bodies' weight: solve K q = -m g on rigid
    ground, then -k B q (their sum per contact is the contact's static load)."""
    vert = [i for (part, d), i in idx.items() if d != "x"]
    f = np.zeros(len(idx))
    for b in v.bodies:
        f[idx[(b.name, "y")]] = -b.mass * G
    Kv = K[np.ix_(vert, vert)]
    if np.linalg.matrix_rank(Kv) < len(vert):
        raise ModelError(f"vehicle '{v.name}' has no static equilibrium: some body is not held up by springs")
    q = np.zeros(len(idx))
    q[vert] = np.linalg.solve(Kv, f[vert])
    return -sk * (B @ q)
