"""The numerical substructure as the loop sees it: frozen at a vehicle position, from forces to targets.

The loop closes through the numerical substructure: the lab's measured forces (N, pressing down)
load the bridge under the specimen's contacts, the bridge moves, and the targets (the mean
deflection under each actuator's contacts, m, up) follow. Frozen at time t (the vehicle's
contacts at x_c = x0_c + V t, the convective terms left out), the bridge's modes q_b (mass 1,
stiffness omega^2, Rayleigh damping) and the rest of the vehicle q_v (its springs to the contacts
they ride on) are one linear system

    [I 0; 0 M_v] q'' + C q' + K q = [-N_s^T S^T; 0] F,   T = S N_s q_b,
    K = [K_b + sum k N^T N, -sum k N^T B; -sum k B^T N, K_v]   (C likewise with c)

(N: the bridge's deflection at a contact per modal coordinate, S: each actuator's mean over its
contacts). :func:`receptance` is T / F at frequencies f, with central differences' frequency
(s^2 -> (z - 2 + 1/z) / dt^2, s -> (z - 1/z) / (2 dt), z = e^(i 2 pi f dt)): the engine's step
takes the target of step k + 1 from the force measured at step k, so that is the loop's
discrete response, delay included (docs/actuator-csi.md, the loop check).
"""

from __future__ import annotations

import numpy as np

__all__ = ["FrozenSubstructure", "crossing_times"]


class FrozenSubstructure:
    """The numerical substructure of a hybrid test (``setup``: the full Setup; ``xs``: its
    :class:`~.rig.ExperimentalSetup`), ready to be frozen at any time of the crossing."""

    def __init__(self, setup, xs, cutoff_hz="auto"):
        from ..bridge.fe import assemble
        from ..engines.handcoded import BridgeBasis
        from ..engines.modes import cutoff
        from ..vehicle.matrices import vehicle_system

        self.setup, self.xs = setup, xs
        rest, _ = setup.vehicle.without_car(xs.car)
        self.basis = BridgeBasis(assemble(setup.bridge), cutoff(cutoff_hz, setup))
        self.vs = vehicle_system(rest)
        self.vert = np.flatnonzero(xs.vertical)
        self.S = xs.mean()[self.vert]  # (n_v actuators, specimen contacts)

    def positions(self, t) -> np.ndarray:
        """Every numerical contact's track position (m) at time t."""
        return self.vs.contact_x + self.setup.speed * t

    def on_bridge(self, t) -> bool:
        """Whether any specimen contact is on the bridge at t."""
        x = self.positions(t)[self.xs.contacts]
        return bool(np.any((x > 0) & (x < self.setup.bridge.length)))

    def matrices(self, t):
        """(M, C, K, In, Out) of the frozen system at t (module doc)."""
        b, vs = self.basis, self.vs
        x = self.positions(t)
        Nall = b.operator(x)  # (contacts, n_b): zero off the spans
        nb, nv = b.n, vs.n
        Ns = Nall[vs.spring_contact]  # (springs, n_b)
        k, c = vs.spring_k, vs.spring_c
        K = np.zeros((nb + nv, nb + nv))
        C = np.zeros_like(K)
        for A, own, w in ((K, b.K, k), (C, b.C, c)):
            A[:nb, :nb] = own + Ns.T @ (w[:, None] * Ns)
            A[:nb, nb:] = -Ns.T @ (w[:, None] * vs.B)
            A[nb:, :nb] = A[:nb, nb:].T
        K[nb:, nb:], C[nb:, nb:] = vs.K, vs.C
        M = np.zeros_like(K)
        M[:nb, :nb], M[nb:, nb:] = b.M, vs.M
        Nsp = Nall[self.xs.contacts]  # (specimen contacts, n_b)
        In = np.zeros((nb + nv, len(self.vert)))
        In[:nb] = -Nsp.T @ self.S.T
        Out = np.zeros((len(self.vert), nb + nv))
        Out[:, :nb] = self.S @ Nsp
        return M, C, K, In, Out

    def discrete(self, t):
        """(Phi, Gam, Cs): the engine's step frozen at t, sigma_{k+1} = Phi sigma_k + Gam F_k, T_k = Cs sigma_k.

        sigma_k = (u, v, a) at t_k; the central differences of the hand-coded engine (explicit
        Newmark, damping at the new velocity): u+ = u + dt v + dt^2/2 a, (M + dt/2 C) a+ = In F -
        C (v + dt/2 a) - K u+, v+ = v + dt/2 (a + a+), F the force measured at step k (at t_{k+1});
        the target T_k = Out (u + dt v + dt^2/2 a) is the predicted u_{k+1}."""
        M, C, K, In, Out = self.matrices(t)
        dt, N = self.setup.dt, M.shape[0]
        I, Z = np.eye(N), np.zeros((N, N))
        U1 = np.hstack([I, dt * I, 0.5 * dt * dt * I])
        Ei = np.linalg.inv(M + 0.5 * dt * C)
        Arow = -Ei @ (K @ U1 + C @ np.hstack([Z, I, 0.5 * dt * I]))
        AF = Ei @ In
        Vrow = np.hstack([Z, I, 0.5 * dt * I]) + 0.5 * dt * Arow
        Phi = np.vstack([U1, Vrow, Arow])
        Gam = np.vstack([np.zeros_like(In), 0.5 * dt * AF, AF])
        return Phi, Gam, Out @ U1

    def receptance(self, t, f) -> np.ndarray:
        """T / F (lines, n_v, n_v), m/N, at f (Hz) with central differences' frequency (module doc)."""
        M, C, K, In, Out = self.matrices(t)
        dt = self.setup.dt
        z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f, dtype=float)) * dt)
        s2 = (z - 2.0 + 1.0 / z) / dt**2
        s1 = (z - 1.0 / z) / (2.0 * dt)
        Z = s2[:, None, None] * M[None] + s1[:, None, None] * C[None] + K[None]
        return Out[None] @ np.linalg.solve(Z, np.broadcast_to(In, (z.size,) + In.shape))


def crossing_times(sub: FrozenSubstructure, count=24) -> np.ndarray:
    """``count`` times evenly over the part of the crossing with a specimen contact on the bridge."""
    s = sub.setup
    t = np.linspace(0.0, s.t_end, max(400, 20 * count))
    on = np.array([sub.on_bridge(ti) for ti in t])
    if not on.any():
        return np.zeros(0)
    t0, t1 = t[on][0], t[on][-1]
    return np.linspace(t0, t1, count + 2)[1:-1]
