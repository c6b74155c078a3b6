"""The model a virtual lab provides, in the identified plant's form (:class:`~.plant.IdentifiedPlant`).

The servo-hydraulic lab (:class:`~vbcs_mb.hybrid.lab.csi.ServoLab`) is linear and discretised
exactly: z_{k+1} = Phi z_k + G1 u_{k-d-1} + G2 u_{k-d}, measured y_k = M z_{k+1} (the DAQ of step
k: the end of the step). With the state x_k = (z_k, u_{k-1}, .., u_{k-d-1}) that is

    x_{k+1} = A x_k + B u_k,   y_k = C x_k + D u_k

(:func:`servo_model`), the reference against which identification is tested and what the loop
check uses for the lab's perturbed parameters. M: the pistons' displacements, and the load
cells' forces, found by probing the specimen's (affine) measurement with each state.
"""

from __future__ import annotations

import numpy as np

from .fit import modes
from .plant import IdentifiedPlant

__all__ = ["servo_model", "output_map"]


def output_map(lab) -> np.ndarray:
    """M (2 n_v, states): the vertical actuators' measured (disp, force) deviations per state."""
    ix, iq, iv, iqd, _ = lab._slices()
    spec = lab.specimen
    size = lab.Phi.shape[0]
    lab.reset()
    q0, x0 = spec.q.copy(), lab.x0.copy()

    def measure(z):
        spec.q, spec.qd = q0 + z[iq], z[iqd].copy()
        spec.w, spec.wd = lab.D.T @ (x0 + z[ix]), lab.D.T @ z[iv]
        d, f = spec.measure()
        return np.concatenate([d[lab.iv], f[lab.iv]])

    base = measure(np.zeros(size))
    M = np.column_stack([measure(e) - base for e in np.eye(size)])
    lab.reset()
    return M


def servo_model(lab) -> IdentifiedPlant:
    """The exact discrete model of a :class:`~vbcs_mb.hybrid.lab.csi.ServoLab` (module doc)."""
    M = output_map(lab)
    Phi, G1, G2, d, n = lab.Phi, lab.G1, lab.G2, lab.d, lab.n
    if lab.p.ki == 0:  # the inner loop's integral then feeds nothing: a pole at z = 1 no output sees
        keep = np.r_[0:Phi.shape[0] - n]
        Phi, G1, G2, M = Phi[np.ix_(keep, keep)], G1[keep], G2[keep], M[:, keep]
    nz = Phi.shape[0]
    nx = nz + (d + 1) * n
    A = np.zeros((nx, nx))
    B = np.zeros((nx, n))
    A[:nz, :nz] = Phi
    # z_{k+1} = Phi z + G1 u_{k-d-1} + G2 u_{k-d}; past slot j holds u_{k-1-j}
    slot = lambda j: slice(nz + j * n, nz + (j + 1) * n)  # noqa: E731
    A[:nz, slot(d)] += G1
    if d == 0:
        B[:nz] += G2
    else:
        A[:nz, slot(d - 1)] += G2
    B[slot(0)] = np.eye(n)
    for j in range(1, d + 1):
        A[slot(j), slot(j - 1)] = np.eye(n)
    C = M @ A[:nz]
    D = M @ B[:nz]
    names = tuple(lab.actuators[i].name for i in lab.iv)
    return IdentifiedPlant(lab.dt, names, A, B, C, D, modes(A, lab.dt), {"source": "model"}, {}, {}, "model")
