"""A servo-hydraulic actuator with control-structure interaction (CSI): its physics and parameters.

The linearised model of the RTHS benchmark's plant (Silva, Gomez, Maghareh, Dyke &
Spencer, "Benchmark control problem for real-time hybrid simulation", MSSP 2020; its
plant is Carrion & Spencer's servo-hydraulic model), with a first-order servo-valve.
Per actuator, all quantities deviations from the static equilibrium at the start:

    command delay     u_d(t) = u(t - tau)                             (D/A, controller latency)
    inner loop (PID)  i = kp (u_d - x) + ki z - kd x',   z' = u_d - x  (valve command, -)
    servo-valve       tau_v s' = i - s                                (spool opening, 1 = rated)
    chamber           F' = a1 s - k_h x' - a3 F                       (piston force, N)
                      a1 = 4 beta A q_v / V,  k_h = 4 beta A^2 / V,  a3 = 4 beta C_l / V
    piston            m_p x'' = F - c_p x' - R(x, specimen)           (R: the specimen's reaction)

beta is the oil's bulk modulus (Pa), V the total chamber volume (m^3), A the piston area
(m^2), C_l the leakage coefficient (m^3/(s Pa)), q_v the valve's rated flow (m^3/s at full
opening), m_p the moving mass of piston, rod and fixture (kg), c_p the damping of the
oil column (N s/m: seal and bearing friction, and the valve's flow-pressure coefficient,
lumped on the piston). k_h is the oil column's
stiffness: the specimen's reaction R compresses it, and x' feeds back through -k_h x' into
the force (the benchmark's CSI term a2 s). The specimen closes the loop through R: that
is the interaction. With the flow balance A x' = q_v s - (V / 4 beta) p' - C_l p, p = F / A.

Unloaded (R = 0) and with m_p -> 0, a3 -> 0, ki = kd = 0 the model is paper Eq. 15:

    x / u = K e^{-tau s} / (tau_v s^2 + s + K),   K = kp q_v / A (velocity gain, 1/s),

i.e. w^2 = K / tau_v and 2 xi w = 1 / tau_v. The defaults are chosen so (xi = 1.5,
w = 210 rad/s, tau = 0.5 ms): tau_v = 1 / (2 xi w) = 1.587 ms (a 100 Hz valve) and
K = w / (2 xi) = 70 1/s. The piston mass adds the oil-column mode sqrt(k_h / m_p) (205 Hz
at the defaults), leakage a pole near -a3: within 1 % of Eq. 15 up to 20 Hz, 2.2 % at
30 Hz (tests/test_servo.py).

Parameters and where they come from (SI; docs/actuator-csi.md has the derivation):

    key                    default      unit           source
    servo_valve_time       1.5873e-3    s              Eq. 15: 1 / (2 xi w) (the benchmark's valve is
                                                       second order, 50.3 Hz, zeta 0.67)
    servo_kp               70           1/m            Eq. 15: K = kp q_v / A = w / (2 xi) = 70 1/s
    servo_ki, servo_kd     0, 0         1/(m s), s/m   the benchmark's inner loop is proportional
    servo_area             6.0e-3       m^2            sized for the cases: 126 kN at 21 MPa, twice the
                                                       60.6 kN static load per Case 2 actuator
    servo_valve_flow       6.0e-3       m^3/s          rated velocity q_v / A = 1 m/s (assumed)
    servo_bulk_modulus     6.9e8        Pa             a common effective value for mineral oil in a
                                                       servo system (about 1e5 psi); not in the benchmark
    servo_volume           2.0e-3       m^3            0.25 m stroke x A + 0.5 l of lines (assumed)
    servo_leakage          2.3913e-12   m^3/(s Pa)     the benchmark's a3 = 4 beta C_l / V = 3.3 1/s
    servo_piston_mass      30           kg             the benchmark's moving mass at its actuator is
                                                       29.13 kg (its specimen); ours piston + fixture
    servo_damping          3861         N s/m          assumed: 5 % of critical for the oil column on
                                                       the piston, 2 0.05 sqrt(k_h m_p); without it the
                                                       P loop of a valve-controlled actuator with a valve
                                                       lag is unstable (its gain must stay below about
                                                       2 zeta_h omega_h)
    servo_delay            5.0e-4       s              Eq. 15's tau

Derived at the defaults: k_h = 4.97e7 N/m (the benchmark's a2 = 4.23e6 N/m is for its
8.9 kN actuator: k_h grows with A), a1 = 4.97e7 N per unit opening.

>>> p = ServoParams()
>>> round(p.k_h / 1e6, 2), round(p.a3, 3), round(p.velocity_gain, 3)
(49.68, 3.3, 70.0)
>>> [round(v, 4) for v in p.eq15()]              # xi, w (rad/s), tau (s) of the unloaded actuator
[1.5, 210.0, 0.0005]
>>> round(p.oil_column_hz(), 1)                   # sqrt(k_h / m_p) / 2 pi
204.8
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ...errors import VbcsError

__all__ = ["ServoParams", "frequency_response", "KEYS"]

# scenario key ([hybrid] section) -> ServoParams field
KEYS = {
    "servo_valve_time": "tau_v", "servo_kp": "kp", "servo_ki": "ki", "servo_kd": "kd",
    "servo_area": "area", "servo_valve_flow": "q_v", "servo_bulk_modulus": "beta",
    "servo_volume": "volume", "servo_leakage": "leakage", "servo_piston_mass": "m_p", "servo_damping": "c_p",
    "servo_delay": "tau",
}


@dataclass(frozen=True)
class ServoParams:
    """One servo-hydraulic actuator (module doc): SI units throughout."""

    tau_v: float = 1.0 / 630.0  # s, servo-valve time constant
    kp: float = 70.0  # 1/m, valve opening per metre of displacement error
    ki: float = 0.0  # 1/(m s)
    kd: float = 0.0  # s/m, on the measured displacement
    area: float = 6.0e-3  # m^2
    q_v: float = 6.0e-3  # m^3/s at full opening
    beta: float = 6.9e8  # Pa
    volume: float = 2.0e-3  # m^3
    leakage: float = 3.3 * 2.0e-3 / (4.0 * 6.9e8)  # m^3/(s Pa): a3 = 3.3 1/s
    m_p: float = 30.0  # kg
    c_p: float = 0.1 * np.sqrt(4.0 * 6.9e8 * 6.0e-3**2 / 2.0e-3 * 30.0)  # N s/m: 5 % of critical
    tau: float = 5.0e-4  # s, command delay

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            positive = f.name not in ("ki", "kd", "leakage", "c_p", "tau")
            if not (np.isfinite(v) and (v > 0 if positive else v >= 0)):
                key = next(k for k, n in KEYS.items() if n == f.name)
                raise VbcsError(f"servo-hydraulic actuator: {key} must be a {'positive ' if positive else ''}"
                                f"number{'' if positive else ' >= 0'}, got {v!r}")

    @classmethod
    def from_hybrid(cls, cfg) -> "ServoParams":
        """From a test's :class:`~vbcs_mb.hybrid.config.HybridConfig` (the ``servo_*`` keys)."""
        return cls(**{name: float(getattr(cfg, key)) for key, name in KEYS.items()})

    @property
    def k_h(self) -> float:
        """Oil-column stiffness 4 beta A^2 / V (N/m)."""
        return 4.0 * self.beta * self.area**2 / self.volume

    @property
    def a1(self) -> float:
        """Force rate per unit valve opening 4 beta A q_v / V (N/s)."""
        return 4.0 * self.beta * self.area * self.q_v / self.volume

    @property
    def a3(self) -> float:
        """Leakage pole 4 beta C_l / V (1/s)."""
        return 4.0 * self.beta * self.leakage / self.volume

    @property
    def velocity_gain(self) -> float:
        """K = kp q_v / A (1/s): piston velocity per metre of error, unloaded."""
        return self.kp * self.q_v / self.area

    def eq15(self) -> tuple[float, float, float]:
        """(xi, w, tau) of the Eq. 15 this actuator is when unloaded, massless and leak-free."""
        w = np.sqrt(self.velocity_gain / self.tau_v)
        return float(1.0 / (2.0 * w * self.tau_v)), float(w), self.tau

    def oil_column_hz(self, mass=None) -> float:
        """sqrt(k_h / m) / 2 pi: the oil column against a mass m (default the piston's), Hz."""
        return float(np.sqrt(self.k_h / (self.m_p if mass is None else mass)) / (2.0 * np.pi))


def frequency_response(p: ServoParams, f, load=None) -> np.ndarray:
    """x / u at frequencies f (Hz) for a specimen of dynamic stiffness load(s) (N/m; R = load(s) x).

    From the module's equations, eliminating s, F and z (Z' = m_p s^2 + c_p s + Z):

        x/u = e^{-s tau} a1 (kp + ki/s) / ((tau_v s + 1)((s + a3) Z' + k_h s) + a1 (kp + ki/s + kd s))

    ``load`` None is the unloaded actuator (Z = 0); a spring k to a mass M is
    ``lambda s: k * M * s**2 / (M * s**2 + k)``.

    >>> h = frequency_response(ServoParams(), [0.0])   # DC gain 1
    >>> round(float(abs(h[0])), 6)
    1.0
    """
    s = 2j * np.pi * np.asarray(f, dtype=float)
    s = np.where(s == 0, 1e-12j, s)  # DC as a limit
    Z = np.zeros_like(s) if load is None else np.asarray(load(s), dtype=complex)
    num = p.a1 * (p.kp + p.ki / s)
    Zp = p.m_p * s**2 + p.c_p * s + Z
    den = (p.tau_v * s + 1.0) * ((s + p.a3) * Zp + p.k_h * s) + p.a1 * (p.kp + p.ki / s + p.kd * s)
    return np.exp(-s * p.tau) * num / den
