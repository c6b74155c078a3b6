"""The virtual lab with control-structure interaction: servo-hydraulic actuators pushing the specimen.

One linear system for the vertical actuators (:mod:`vbcs_mb.hybrid.lab.servo`) and the
specimen they drive (the removed carriage, :class:`~vbcs_mb.hybrid.lab.specimen.VehicleSpecimen`):
each piston is rigidly attached to the contacts it drives, so the contact springs join the
pistons to the carriage. Mechanical DOFs (x: pistons, q: the carriage's vertical DOFs),
deviations from the static equilibrium at the start:

    [m_p I  0] [x'']   [ Kxx  -Kc^T] [x]   [ Cxx + c_p I  -Cc^T] [x']   [F]
    [0      M] [q''] + [-Kc    K   ] [q] + [-Cc           C   ] [q'] = [0]

with P the contact-spring <- actuator incidence (spring s feels the piston driving its
contact), Kc = B^T diag(k) P, Kxx = P^T diag(k) P (likewise C with the springs' c):
the carriage's own equations (``M q'' + C q' + K q = B^T (k w + c w')``, w = P x) and
the pistons loaded by the contact springs' reaction. Then per actuator the chamber, the
valve and the inner loop of :mod:`~vbcs_mb.hybrid.lab.servo`. State
z = (x, q, x', q', F, s, integral) and input u (the commands): z' = A z + B u(t - tau).

Discretisation: exact. The system is linear and the command is held over each step
(zero-order hold, as the controller's D/A does), so z_{k+1} follows from one matrix
exponential with the fractional command delay split exactly as for Eq. 15
(:func:`vbcs_mb.hybrid.lab.actuator.discretise`): no sub-steps, no stability limit, whatever
the oil column's stiffness (its mode at 205 Hz has omega dt = 1.3 at 1 ms, beyond an
explicit scheme) - the samples are the continuous solution to round-off (tests compare
with an adaptive Radau integration and check that halving dt reproduces them).

Horizontal actuators (force control at the couplers) keep paper Eq. 15 on their force;
the carriage's longitudinal DOF is the specimen's rigid mass.

Measured per actuator: the piston displacement (m) and the load cell's force, between
piston and specimen (N, pressing down, static weight included): what the specimen
reports with its contacts at the pistons.
"""

from __future__ import annotations

import numpy as np

from ...errors import VbcsError
from .actuator import ActuatorModel, split_delay, zoh
from .servo import ServoParams

__all__ = ["coupled_matrices", "mechanics", "specimen_matrices", "ServoLab"]


def mechanics(m_p, c_p, n: int, M=None, C=None, K=None, Kc=None, Cc=None, Kxx=None, Cxx=None):
    """(M, C, K) of n pistons (mass m_p, damping c_p each) joined to a linear specimen by its contact
    springs (module doc): DOFs x (n pistons), then q (the specimen's); no specimen if M is None."""
    Z = np.zeros
    if M is None:
        M, C, K = Z((0, 0)), Z((0, 0)), Z((0, 0))
        Kc, Cc = Z((0, n)), Z((0, n))
    m = M.shape[0]
    Kxx = Z((n, n)) if Kxx is None else Kxx
    Cxx = Z((n, n)) if Cxx is None else Cxx
    Mall = np.block([[m_p * np.eye(n), Z((n, m))], [Z((m, n)), M]])
    Kall = np.block([[Kxx, -Kc.T], [-Kc, K]])
    Call = np.block([[Cxx + c_p * np.eye(n), -Cc.T], [-Cc, C]])
    return Mall, Call, Kall


def specimen_matrices(specimen):
    """(D, mats) of a :class:`~vbcs_mb.hybrid.lab.specimen.VehicleSpecimen` driven by its vertical
    actuators: D (n_v, contacts) which contacts each drives; mats the keywords of :func:`mechanics`
    (the carriage's M, C, K and its coupling through the contact springs to the pistons)."""
    D = specimen.A[np.flatnonzero(specimen.vertical)]
    vs = specimen.vs
    S = np.zeros((vs.spring_contact.size, specimen.nc))
    S[np.arange(vs.spring_contact.size), vs.spring_contact] = 1.0
    P = S @ D.T  # spring <- actuator
    k, c = vs.spring_k, vs.spring_c
    return D, dict(M=specimen.M, C=specimen.C, K=specimen.K, Kc=specimen.B.T @ (k[:, None] * P),
                   Cc=specimen.B.T @ (c[:, None] * P), Kxx=P.T @ (k[:, None] * P), Cxx=P.T @ (c[:, None] * P))


def coupled_matrices(p: ServoParams, n: int, M=None, C=None, K=None, Kc=None, Cc=None, Kxx=None, Cxx=None):
    """(A, B) of n actuators coupled to a linear specimen (module doc); no specimen if M is None.

    State order: x (n), q (m), x' (n), q' (m), F (n), s (n), integral (n); inputs: n commands.
    """
    Mall, Call, Kall = mechanics(p.m_p, p.c_p, n, M, C, K, Kc, Cc, Kxx, Cxx)
    Z = np.zeros
    N = Mall.shape[0]
    Minv = np.linalg.inv(Mall)
    size = 2 * N + 3 * n
    A = Z((size, size))
    iX, iV = slice(0, N), slice(N, 2 * N)
    ix, iv = slice(0, n), slice(N, N + n)
    iF, iS, iI = (slice(2 * N + j * n, 2 * N + (j + 1) * n) for j in range(3))
    I = np.eye(n)
    A[iX, iV] = np.eye(N)
    A[iV, iX] = -Minv @ Kall
    A[iV, iV] = -Minv @ Call
    A[iV, iF] = Minv[:, :n]
    A[iF, iS] = p.a1 * I
    A[iF, iv] = -p.k_h * I
    A[iF, iF] = -p.a3 * I
    A[iS, ix] = -p.kp / p.tau_v * I
    A[iS, iv] = -p.kd / p.tau_v * I
    A[iS, iI] = p.ki / p.tau_v * I
    A[iS, iS] = -1.0 / p.tau_v * I
    A[iI, ix] = -I
    B = Z((size, n))
    B[iS] = p.kp / p.tau_v * I
    B[iI] = I
    return A, B


def fastest_mode(A) -> tuple[float, float]:
    """(largest real part (1/s), its frequency (Hz)) of A's eigenvalues, ignoring exact zeros (an unused integral)."""
    ev = np.linalg.eigvals(A)
    ev = ev[np.abs(ev) > 1e-9 * max(1.0, float(np.max(np.abs(ev), initial=0.0)))]
    if ev.size == 0:
        return 0.0, 0.0
    e = ev[np.argmax(ev.real)]
    return float(e.real), float(abs(e.imag) / (2.0 * np.pi))


class ServoLab:
    """A plant for :class:`~vbcs_mb.hybrid.lab.local.LocalSite`: ``reset() -> (disp, force)``,
    ``step(command) -> (disp, force)``, at ``dt``; vertical actuators servo-hydraulic
    (``params``), horizontal ones Eq. 15 with ``horizontal_eq15`` = (xi, w, tau).

    The coupled loop's fastest-growing mode is :attr:`growth` (1/s, < 0 when stable) at
    :attr:`growth_hz`; a loop that would grow by more than e within ``t_end`` s is refused
    (CSI can destabilise an undamped specimen: Case 1's sprung mass, c = 0, gets -0.35 %
    damping from the default actuator, a growth of 0.058 1/s, 5 % over its 0.9 s test)."""

    def __init__(self, params: ServoParams, specimen, dt: float, horizontal_eq15=(1.5, 210.0, 5e-4), t_end=None):
        if not (np.isfinite(dt) and dt > 0):
            raise VbcsError(f"servo lab dt must be a positive number of seconds, got {dt!r}")
        self.p, self.specimen, self.dt = params, specimen, float(dt)
        self.actuators = specimen.actuators
        self.iv = np.flatnonzero(specimen.vertical)
        self.ih = np.flatnonzero(~specimen.vertical)
        self.D, mats = specimen_matrices(specimen)  # D (n_v, contacts)
        self.n_driven = np.maximum(self.D.sum(axis=1), 1.0)
        n = self.iv.size
        A, B = coupled_matrices(params, n, **mats)
        self.A_continuous, self.B_continuous = A, B
        self.n, self.m = n, specimen.M.shape[0]
        self.d, f = split_delay(params.tau, self.dt)
        Phi, _ = zoh(A, B, self.dt)
        Phi2, self.G2 = zoh(A, B, (1.0 - f) * self.dt)
        _, Gf = zoh(A, B, f * self.dt)
        self.Phi, self.G1 = Phi, Phi2 @ Gf
        self.growth, self.growth_hz = fastest_mode(A)
        if t_end is not None and self.growth * t_end > 1.0:
            raise VbcsError(f"servo-hydraulic actuator: the inner loop with this specimen is unstable: a "
                            f"{self.growth_hz:.3g} Hz mode grows at {self.growth:.3g} 1/s, by more than e in the "
                            f"test's {t_end:g} s (lower hybrid.servo_kp or add hybrid.servo_damping)")
        self.horizontal = ActuatorModel(*horizontal_eq15, self.dt, max(self.ih.size, 1)) if self.ih.size else None
        self.valve_max = 0.0
        # the coupled model is linear: its wheels are tied to the actuators; where the run's contact law would
        # let a wheel lift off its rail segment, the test stops safely instead (step)
        self.stop_on_tension, specimen.unilateral = specimen.unilateral, False
        self.k = 0

    def _slices(self):
        n, N = self.n, self.n + self.m
        return slice(0, n), slice(n, N), slice(N, N + n), slice(N + n, 2 * N), slice(2 * N + n, 2 * N + 2 * n)

    def reset(self):
        spec = self.specimen
        spec.reset()
        self.x0 = self.D @ spec.w / self.n_driven  # each actuator starts at the mean of its contacts
        w = spec.w.copy()
        driven = self.D.sum(axis=0) > 0
        w[driven] = (self.D.T @ self.x0)[driven]
        spec.reset(w)
        self.q0 = spec.q.copy()
        self.z = np.zeros(self.Phi.shape[0])
        self.past = np.zeros((self.d + 1, self.n))
        self.k = 0
        disp, force = spec.measure()
        # the static load is held by a constant valve opening that feeds the leakage: C_l p0 = q_v s0
        self.s0 = self.p.leakage * force[self.iv] / self.p.area / self.p.q_v
        self.valve_max = float(np.max(np.abs(self.s0), initial=0.0))
        if self.horizontal is not None:
            self.horizontal.reset(force[self.ih])
        return disp, force

    def step(self, command):
        command = np.asarray(command, dtype=float)
        if command.shape != (len(self.actuators),):
            raise VbcsError(f"command must have shape ({len(self.actuators)},), got {command.shape}")
        seq = np.concatenate([(command[self.iv] - self.x0)[None, :], self.past])  # seq[j] = u_{k-j}
        self.z = self.Phi @ self.z + self.G1 @ seq[self.d + 1] + self.G2 @ seq[self.d]
        self.past = seq[: self.d + 1].copy()
        ix, iq, iv, iqd, i_s = self._slices()
        spec = self.specimen
        spec.q, spec.qd = self.q0 + self.z[iq], self.z[iqd].copy()
        x = self.x0 + self.z[ix]
        spec.w = self.D.T @ x
        spec.wd = self.D.T @ self.z[iv]
        self.valve_max = max(self.valve_max, float(np.max(np.abs(self.s0 + self.z[i_s]), initial=0.0)))
        if self.horizontal is not None:
            spec.h_force = np.zeros(len(self.actuators))
            spec.h_force[self.ih] = self.horizontal.step(command[self.ih])
            spec.advance_longitudinal(self.dt)
        self.k += 1
        if self.stop_on_tension:
            self._check_tension(spec)
        return spec.measure()

    def _check_tension(self, spec) -> None:
        """Stop (a :class:`~vbcs_mb.hybrid.gate.Trip`: the test ramps down through the gate) when a wheel
        would pull its rail segment: under the unilateral contact it lifts off there, which this linear
        model of actuators and specimen cannot follow."""
        from ...wheels import TENSION
        from ..gate import Trip

        R = spec._contact_forces()
        c = int(np.argmin(R))
        if R[c] < -TENSION:
            self.stop_on_tension = False  # once: the safe ramp that follows goes on to its end
            raise Trip(f"interlock at t = {self.k * self.dt:.4f} s: the specimen's {spec.vehicle.contacts[c].name} "
                       f"would pull its rail segment ({R[c]:.4g} N): its wheel lifts off there, which the "
                       "servo-hydraulic lab model cannot follow (its wheels are tied to the actuators); use "
                       "hybrid.actuator = \"eq15\" (wheels that can lift off their segments) or contact.law = "
                       "\"linear\"; if the forces oscillated at the loop check's frequency before it, the loop "
                       "unloaded the wheel, not the track: lower hybrid.loop_limit or hybrid.compensation_band_hz")

    def describe(self) -> dict:
        xi, w, tau = self.p.eq15()
        return {"model": "servo_hydraulic", "k_h": self.p.k_h, "a3": self.p.a3, "oil_column_hz": self.p.oil_column_hz(),
                "unloaded_eq15": {"xi": xi, "w": w, "tau": tau}, "valve_opening_max": self.valve_max,
                "fastest_mode": {"growth_per_s": self.growth, "hz": self.growth_hz}}
