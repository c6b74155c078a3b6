"""The RTHS benchmark's problem: its frame, partitioned, its ground motion and its sample controller.

Silva, Gomez, Maghareh, Dyke & Spencer, "Benchmark control problem for real-time hybrid
simulation", MSSP 2020. The data (``studies/data/``, with their sources) are the four
building cases' M, C, K (3 floors, paper Eq. 1), the specimen (m_e, k_e, zeta_e), the
published Table 3 and the El Centro 1940 record; the code is ours.

Partition (paper Eqs. 4-7): the experimental substructure is the first floor's
Me = diag(m_e, 0, 0), Ke = diag(k_e, 0, 0), Ce = diag(c_e, 0, 0), c_e = 2 zeta_e sqrt(k_e m_e);
the numerical substructure is Mn = M - Me (and Cn, Kn), loaded by the ground and the measured
force:

    Mn x'' + Cn x' + Kn x = -M iota a_g - e1 f_e

Both it and the reference (M x'' + C x' + K x = -M iota a_g) are discretised exactly at dt:
the ground acceleration is linear between samples (first-order hold: the record is linear
between its 0.02 s points, as the benchmark's FromFile block interpolates it), the force held
over the step (zero-order hold) from one sample before (the benchmark's ``Unit Delay1``).

The sample controller (paper Sec. 5, Eqs. 23-24): a phase lead on the target,
G_T = 50.8 (s + 168.6) / (s + 8570) (the paper's rounding of the benchmark's (50.8316 s + 8570.40) /
(s + 8570.40), which we use: DC gain 1), then PI on the tracking error, G_C = 2 + 95 / s, both
discretised by Tustin's rule at dt, as the benchmark's F2_controller.m does.

>>> f = Frame.of(1)
>>> [round(float(h), 2) for h in f.frequencies()]        # Hz, the reference's three modes
[3.61, 16.0, 38.09]
>>> round(float(f.c_e), 1)        # N s/m, as F1_input_file.m computes it (the paper's Table 2 prints 114.6)
114.2
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.linalg import expm
from scipy.signal import bilinear, lfilter

from ..errors import VbcsError

__all__ = ["DATA", "Frame", "published", "ground_motion", "discretise_foh", "Substructure", "Lead", "SampleController"]

DATA = Path(__file__).with_name("data")
CASES = (1, 2, 3, 4)


def _tables() -> dict:
    return tomllib.loads((DATA / "vrths_frame.toml").read_text())


def published() -> dict:
    """The benchmark's Table 3: {"1": {"J1": ms, "J2": %, ..., "J9": %}, ..., "4": {...}}."""
    return {c: {f"J{j + 1}": float(v) for j, v in enumerate(row)} for c, row in _tables()["table3"].items()}


def ground_motion(t, intensity: float = 0.4) -> np.ndarray:
    """El Centro 1940 (m/s^2) at times t (s), x ``intensity`` (the benchmark's 0.4), linear between samples."""
    rec = np.loadtxt(DATA / "elcentro1940.csv", delimiter=",", comments="#", skiprows=6)
    return intensity * np.interp(t, rec[:, 0], rec[:, 1])


def record_end() -> float:
    """The record's last time (s): the benchmark's run length."""
    return float(np.loadtxt(DATA / "elcentro1940.csv", delimiter=",", comments="#", skiprows=6)[-1, 0])


@dataclass(frozen=True)
class Frame:
    """One building case: the reference's M, C, K and the specimen (m_e, k_e, zeta_e)."""

    case: int
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    m_e: float
    k_e: float
    zeta_e: float

    @classmethod
    def of(cls, case: int, k_e: float | None = None) -> "Frame":
        """Building case 1-4; ``k_e`` (N/m) replaces the specimen's stiffness (a perturbed plant)."""
        if case not in CASES:
            raise VbcsError(f"vrths: building case must be one of 1, 2, 3, 4, got {case!r}")
        t = _tables()
        c, e = t["case"][str(case)], t["experimental"]
        return cls(case, *(np.array(c[k], dtype=float) for k in ("M", "C", "K")), float(e["m_e"]),
                   float(e["k_e"] if k_e is None else k_e), float(e["zeta_e"]))

    @property
    def c_e(self) -> float:
        return 2.0 * self.zeta_e * np.sqrt(self.k_e * self.m_e)

    def frequencies(self) -> np.ndarray:
        """The reference's natural frequencies (Hz)."""
        return np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(self.M, self.K)).real)) / (2.0 * np.pi)

    def numerical(self):
        """(Mn, Cn, Kn): the reference less the specimen at the first floor."""
        E = np.zeros((3, 3))
        E[0, 0] = 1.0
        return self.M - self.m_e * E, self.C - self.c_e * E, self.K - self.k_e * E


def discretise_foh(A, B_ground, B_force, dt):
    """(Phi, G0, G1, Gf) with z_{k+1} = Phi z_k + G0 a_k + G1 a_{k+1} + Gf f_k, exactly, for a ground
    acceleration a linear over the step and a force f held over it, in z' = A z + B_ground a + B_force f."""
    n = A.shape[0]
    M = np.zeros((n + 3, n + 3))
    M[:n, :n], M[:n, n], M[:n, n + 1], M[n, n + 2] = A * dt, B_ground * dt, B_force * dt, 1.0
    E = expm(M)  # the input block: a(t) = a_k + (a_{k+1} - a_k) s / dt (state n + 2 is s / dt), f(t) = f_k
    Phi, Ga, Gf, Gb = E[:n, :n], E[:n, n], E[:n, n + 1], E[:n, n + 2]
    return Phi, Ga - Gb, Gb, Gf


class Substructure:
    """A 3-floor structure M x'' + C x' + K x = -Mr iota a_g - e1 f stepped exactly at dt: the numerical
    substructure (M, C, K = Mn, Cn, Kn; Mr the reference's mass) or, with f = 0, the reference."""

    def __init__(self, M, C, K, Mr, dt: float):
        Minv = np.linalg.inv(M)
        A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Minv @ K, -Minv @ C]])
        bg = np.concatenate([np.zeros(3), -Minv @ Mr @ np.ones(3)])
        bf = np.concatenate([np.zeros(3), -Minv[:, 0]])
        self.Phi, self.G0, self.G1, self.Gf = discretise_foh(A, bg, bf, dt)
        self.z = np.zeros(6)

    @property
    def x(self) -> np.ndarray:
        """The floors' displacements relative to the ground (m)."""
        return self.z[:3]

    def step(self, a0: float, a1: float, f: float = 0.0) -> None:
        self.z = self.Phi @ self.z + self.G0 * a0 + self.G1 * a1 + self.Gf * f

    def run(self, ag) -> np.ndarray:
        """x at every sample of the ground acceleration ag (f = 0) from rest: (len(ag), 3), as :meth:`step`
        would give them, at once: in Phi's eigenvectors (Phi = V diag(lambda) V^-1) each mode is
        w_{k+1} = lambda w_k + b0 a_k + b1 a_{k+1}, a first-order filter (scipy's lfilter), and x = Re(V w)[:3].
        The last step repeats the last sample (a_{n} = a_{n-1})."""
        ag = np.asarray(ag, dtype=float)
        lam, V = np.linalg.eig(self.Phi)
        b0, b1 = np.linalg.solve(V, self.G0.astype(complex)), np.linalg.solve(V, self.G1.astype(complex))
        nxt = np.append(ag[1:], ag[-1:])
        w = np.zeros((len(ag), len(lam)), dtype=complex)
        for j, lj in enumerate(lam):
            w[1:, j] = lfilter([1.0], [1.0, -lj], b0[j] * ag[:-1] + b1[j] * nxt[:-1])
        out = (w @ V.T).real[:, :3]
        self.z = (V @ (lam * w[-1] + b0 * ag[-1] + b1 * nxt[-1])).real
        return out


class Lead:
    """A first-order discrete filter y_k = b0 u_k + b1 u_{k-1} - a1 y_{k-1}: Tustin's rule of (c1 s + c0) / (s + d0)."""

    def __init__(self, c1, c0, d0, dt):
        b, a = bilinear([c1, c0], [1.0, d0], 1.0 / dt)
        self.b0, self.b1, self.a1 = b[0] / a[0], b[1] / a[0], a[1] / a[0]
        self.u = self.y = 0.0

    def reset(self, u0=0.0, y0=0.0):
        self.u, self.y = float(u0), float(y0)

    def step(self, u: float) -> float:
        y = self.b0 * u + self.b1 * self.u - self.a1 * self.y
        self.u, self.y = u, y
        return y


# the phase lead k (s + z) / (s + p) as the benchmark runs it (its Controllers/*.mat: (50.8316 s + 8570.40) /
# (s + 8570.40), DC gain 1); the paper prints it rounded, 50.8 (s + 168.6) / (s + 8570)
LEAD = (50.83163360273612, 8570.397339444286 / 50.83163360273612, 8570.397339444286)


class SampleController:
    """The benchmark's sample controller (module doc): a compensator (``reset``, ``step(target, measured)
    -> command``, ``dt``). Defaults: paper Eqs. 23-24, the lead at the benchmark's own precision (:data:`LEAD`).

    >>> c = SampleController(1.0 / 4096)
    >>> round(float((c.lead.b0 + c.lead.b1) / (1 + c.lead.a1)), 12)  # the lead's DC gain k z / p
    1.0
    >>> c.reset(0.0)
    >>> round(float(c.step(1e-3, 0.0)) * 1e3, 2)      # mm: the first command for a 1 mm target (lead x PI)
    51.0
    """

    def __init__(self, dt, kp=2.0, ki=95.0, lead=LEAD):
        self.dt = float(dt)
        k, z, p = lead
        self.lead = Lead(k, k * z, p, dt)
        self.pi = Lead(kp, ki, 0.0, dt)

    def reset(self, x0=0.0) -> None:
        self.lead.reset(x0, x0)
        self.pi.reset()

    def step(self, target: float, measured: float) -> float:
        return self.pi.step(self.lead.step(float(target)) - float(measured))
