"""The RTHS benchmark's plant, as published: its servo-controlled actuator, converters and sensors.

Silva, Gomez, Maghareh, Dyke & Spencer, "Benchmark control problem for real-time hybrid
simulation", Mechanical Systems and Signal Processing (2020), Sec. 4.2 (Fig. 11, Eqs. 21-22,
Table 2) and Sec. 3.4. Per actuator, deviations from the start (x up, F pushing up):

    servo-valve (2nd order)   Q'' + beta1 Q' + beta2 Q = a1_beta0 (gain u - x)    Q: N/s
    actuator and CSI          F' = Q - a2 x' - a3 F                              F: N
    load                      M X'' + C X' + K X = E F    (x = the first n entries of X)

a1_beta0 (N/(m s^3)) lumps the valve's and the inner displacement loop's gains, a2 (N/m) is
the oil column's stiffness (the control-structure interaction, CSI: the load's motion feeds
back into the force), a3 (1/s) the leakage pole; gain (1.0261) the benchmark's correction
of the closed loop's DC gain, on the command only (its Simulink model's ``Gain3``). With the
benchmark's frame as the load (m_e X'' + c_e X' + k_e X = F) x / u is its Eq. 21:

    G_P(s) = gain B0 / (A5 s^5 + A4 s^4 + A3 s^3 + A2 s^2 + A1 s + A0)   (:func:`transfer_function`)

The continuous plant is sampled at ``rate`` = 4096 Hz (Sec. 3.4): the command is held over each
sample (the D/A's zero-order hold), the state advances exactly (one matrix exponential,
:func:`~.actuator.zoh`), and a loop of step dt runs r = dt x rate samples per step, r an
integer (the multi-rate loop's ratio; anything else is refused). Per sample:

- the force saturates at the actuator's capacity, |F_start + F| <= ``capacity`` (8900 N):
  the chamber force stops growing there (supply pressure x area);
- the sensors (the LVDT's displacement, the load cell's force) add white noise, 0.002 V rms
  on each channel (Sec. 3.4 item 6; the benchmark's ``rms_noise_DT`` = 6.25e-14 m^2 s,
  sqrt(6.25e-14 / dt) = 16 um at 4096 Hz, is the same within 1.4 %), one normal per
  measurement: ``noise_source`` "independent" draws numpy's (one stream per channel, seeded
  ``seed``), "benchmark" the benchmark's own sequence (:mod:`.vrths_noise`: its Simulink
  generator from ``seed``, the same normals on both channels, as its two noise blocks share a seed);
- the converters (18 bit over +-3.8 V, Sec. 3.4 item 4) quantise and clip the command and the
  measured displacement, in volts of the LVDT's conversion factor (item 5: 7.89 mm/V), zeroed
  at the start: a step of 7.6 V / 2^18 = 2.9e-5 V (0.229 um) and a range of +-30.0 mm. (The
  benchmark's Simulink model quantises at 2^-18 in the signal's own unit, 3.8 um, with limits
  +-3.8 m; both give its Table 3 to 0.02, docs/actuator-csi.md.) The force is not converted,
  as in the benchmark: at 1096 N/V its range would be +-4165 N, below the 5.1-7.3 kN its
  actuator reaches in its own Table 3 runs.

A loop reads the last sample of each step. The plant is a :class:`~.local.Plant`:
``reset() -> (disp, force)``, ``step(command) -> (disp, force)``; the load is a small
object (:class:`FrameLoad`, the benchmark's specimen; :class:`~.vrths_vehicle.VehicleLoad`,
a carriage on pistons) with ``M, C, K, n``, the start ``x0, f0`` and
``measure(X, V, F) -> (disp, force)``.

>>> p = VrthsParams()
>>> [round(v, 3) for v in valve_mode(p)]                  # Hz, damping ratio of s^2 + beta1 s + beta2
[50.323, 0.672]
>>> num, den = transfer_function(p, 29.13, 114.6, 1.19e6)
>>> round(float(num[-1] / den[-1]), 4)                    # DC gain: gain a1_beta0 / (k_e a3 beta2 + a1_beta0)
1.0075
>>> round(p.adc_step * 1e9, 1), round(p.adc_limit * 1e3, 2), round(p.noise_disp * 1e6, 2)   # nm, mm, um
(228.7, 29.98, 15.78)
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ...errors import VbcsError
from .actuator import zoh
from .csi import fastest_mode
from .vrths_noise import MinimalStandardNormal

__all__ = ["VrthsParams", "KEYS", "valve_mode", "transfer_function", "state_space", "quantise", "FrameLoad",
           "VrthsPlant", "samples_per_step"]

# scenario key ([hybrid] section) -> VrthsParams field
KEYS = {
    "vrths_a1_beta0": "a1_beta0", "vrths_beta1": "beta1", "vrths_beta2": "beta2", "vrths_a2": "a2",
    "vrths_a3": "a3", "vrths_gain": "gain", "vrths_rate": "rate", "vrths_adc_bits": "adc_bits",
    "vrths_adc_span": "adc_span", "vrths_m_per_volt": "m_per_volt", "vrths_n_per_volt": "n_per_volt",
    "vrths_noise": "noise", "vrths_capacity": "capacity", "vrths_piston_mass": "piston_mass",
    "vrths_seed": "seed", "vrths_noise_source": "noise_source",
}
NOISE_SOURCES = ("independent", "benchmark")


@dataclass(frozen=True)
class VrthsParams:
    """The benchmark's plant (module doc), SI units; defaults its nominal values (Table 2, F1_input_file.m)."""

    a1_beta0: float = 2.1283e13  # N/(m s^3): servo-valve and inner loop
    beta1: float = 425.0  # 1/s
    beta2: float = 9.9976e4  # 1/s^2
    a2: float = 4.2297e6  # N/m: CSI (oil column)
    a3: float = 3.3  # 1/s: leakage pole (the benchmark's draws reach below 0)
    gain: float = 1.0261  # -: DC correction on the command
    rate: float = 4096.0  # Hz: sampling of sensors, converters and force limit
    adc_bits: int = 18  # bits over the span
    adc_span: float = 3.8  # V: +- span
    m_per_volt: float = 7.89e-3  # m/V: LVDT
    n_per_volt: float = 1096.0  # N/V: load cell
    noise: float = 0.002  # V rms on each sensor channel (0 = none)
    capacity: float = 8900.0  # N: the actuator's force
    piston_mass: float = 30.0  # kg: moving mass below the load cell (a carriage's pistons; the frame has none)
    seed: int = 0  # the sensor noise's
    noise_source: str = "independent"  # or "benchmark": its generator, one sequence on both sensors (.vrths_noise)

    def __post_init__(self):
        if self.noise_source not in NOISE_SOURCES:
            raise VbcsError(f"vrths actuator: hybrid.vrths_noise_source must be one of "
                            f"{', '.join(map(repr, NOISE_SOURCES))}, got {self.noise_source!r}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "noise_source":
                continue
            free = f.name in ("a3",)
            nonneg = f.name in ("noise", "piston_mass", "seed")
            ok = np.isfinite(v) and (True if free else v >= 0 if nonneg else v > 0)
            if not ok:
                key = next(k for k, n in KEYS.items() if n == f.name)
                raise VbcsError(f"vrths actuator: hybrid.{key} must be a {'' if free else 'positive '}number"
                                f"{' >= 0' if nonneg else ''}, got {v!r}")

    @classmethod
    def from_hybrid(cls, cfg) -> "VrthsParams":
        """From a test's :class:`~vbcs_mb.hybrid.config.HybridConfig` (the ``vrths_*`` keys)."""
        return cls(**{name: getattr(cfg, key) for key, name in KEYS.items()})

    @property
    def volt_step(self) -> float:
        """The converters' step: 2 span / 2^bits (V)."""
        return 2.0 * self.adc_span / 2.0 ** self.adc_bits

    @property
    def adc_step(self) -> float:
        """Displacement step (m)."""
        return self.volt_step * self.m_per_volt

    @property
    def adc_limit(self) -> float:
        """Displacement range +- (m)."""
        return self.adc_span * self.m_per_volt

    @property
    def noise_disp(self) -> float:
        """LVDT noise (m rms)."""
        return self.noise * self.m_per_volt

    @property
    def noise_force(self) -> float:
        """Load cell noise (N rms)."""
        return self.noise * self.n_per_volt


def valve_mode(p: VrthsParams) -> tuple[float, float]:
    """(natural frequency Hz, damping ratio) of the servo-valve s^2 + beta1 s + beta2."""
    w = np.sqrt(p.beta2)
    return float(w / (2.0 * np.pi)), float(p.beta1 / (2.0 * w))


def transfer_function(p: VrthsParams, m, c, k) -> tuple[np.ndarray, np.ndarray]:
    """(num, den), highest power first, of x / u with the frame's specimen (m, c, k): paper Eqs. 21-22
    times ``gain``: B0 = a1_beta0 and

        A0 = k a3 beta2 + a1_beta0,   A1 = k a3 beta1 + (k + c a3 + a2) beta2,
        A2 = k a3 + (k + c a3 + a2) beta1 + (c + m a3) beta2,
        A3 = (k + c a3 + a2) + (c + m a3) beta1 + m beta2,   A4 = c + m a3 + m beta1,   A5 = m.
    """
    b1, b2, a1b0, a2, a3 = p.beta1, p.beta2, p.a1_beta0, p.a2, p.a3
    A0 = k * a3 * b2 + a1b0
    A1 = k * a3 * b1 + (k + c * a3 + a2) * b2
    A2 = k * a3 + (k + c * a3 + a2) * b1 + (c + m * a3) * b2
    A3 = (k + c * a3 + a2) + (c + m * a3) * b1 + m * b2
    A4 = c + m * a3 + m * b1
    return np.array([p.gain * a1b0]), np.array([m, A4, A3, A2, A1, A0], dtype=float)


def state_space(p: VrthsParams, M, C, K, n: int):
    """(A, B) of n actuators on a load M X'' + C X' + K X = E F (E: the first n DOFs).

    State z = (X (N), X' (N), F (n), Q (n), Q' (n)); input u (n commands).
    """
    M, C, K = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (M, C, K))
    N = M.shape[0]
    Minv = np.linalg.inv(M)
    size = 2 * N + 3 * n
    A, B, I = np.zeros((size, size)), np.zeros((size, n)), np.eye(n)
    iX, iV = slice(0, N), slice(N, 2 * N)
    ix, iv = slice(0, n), slice(N, N + n)
    iF, iQ, iR = (slice(2 * N + j * n, 2 * N + (j + 1) * n) for j in range(3))
    A[iX, iV] = np.eye(N)
    A[iV, iX], A[iV, iV], A[iV, iF] = -Minv @ K, -Minv @ C, Minv[:, :n]
    A[iF, iQ], A[iF, iv], A[iF, iF] = I, -p.a2 * I, -p.a3 * I
    A[iQ, iR] = I
    A[iR, iQ], A[iR, iR], A[iR, ix] = -p.beta2 * I, -p.beta1 * I, -p.a1_beta0 * I
    B[iR] = p.gain * p.a1_beta0 * I
    return A, B


def quantise(x, step, limit):
    """A converter: clip to +-limit, then round to the step (the benchmark's saturation, then quantiser).

    >>> quantise(np.array([0.26, -0.74, 9.0]), 0.5, 2.0).tolist()
    [0.5, -0.5, 2.0]
    """
    return step * np.rint(np.minimum(np.maximum(x, -limit), limit) / step)


def samples_per_step(dt: float, rate: float) -> int:
    """r = dt x rate, which must be a whole number (within 1e-9): the plant's samples per loop step."""
    r = dt * rate
    if not (np.isfinite(r) and r >= 1.0 - 1e-9 and abs(r - round(r)) < 1e-9 * max(1.0, r)):
        hint = max(1, int(round(r))) if np.isfinite(r) else 1
        raise VbcsError(f"hybrid.actuator = \"vrths\" samples at hybrid.vrths_rate = {rate:g} Hz: a loop step "
                        f"run.dt = {dt:g} s is {r:.6g} samples, expected a whole number (e.g. run.dt = "
                        f"{hint / rate:.10g} s for {hint})")
    return int(round(r))


class FrameLoad:
    """The benchmark's specimen: the frame's first floor, m X'' + c X' + k X = F on one actuator (no
    piston below the load cell: it measures F)."""

    def __init__(self, m, c, k):
        self.M, self.C, self.K, self.n = np.array([[m]]), np.array([[c]]), np.array([[k]]), 1
        self.x0, self.f0 = np.zeros(1), np.zeros(1)

    def start(self) -> None:
        pass

    def measure(self, X, V, F):
        return X[:1].copy(), F.copy()


class VrthsPlant:
    """The benchmark's plant on ``load`` at loop step ``dt`` (module doc); ``t_end`` (s): refuse a loop
    that would grow by more than e within it. :attr:`r` samples per step; :attr:`saturated` counts
    the samples at the force limit, :attr:`force_max` the largest |F_start + F| (N)."""

    def __init__(self, params: VrthsParams, load, dt: float, t_end=None):
        if not (np.isfinite(dt) and dt > 0):
            raise VbcsError(f"vrths plant dt must be a positive number of seconds, got {dt!r}")
        self.p, self.load, self.dt = params, load, float(dt)
        self.r = samples_per_step(self.dt, params.rate)
        self.n, N = load.n, load.M.shape[0]
        self.A_continuous, self.B_continuous = state_space(params, load.M, load.C, load.K, self.n)
        self.Phi, self.G = zoh(self.A_continuous, self.B_continuous, 1.0 / params.rate)
        self.growth, self.growth_hz = fastest_mode(self.A_continuous)
        if t_end is not None and self.growth * t_end > 1.0:
            raise VbcsError(f"vrths actuator: the loop with this specimen is unstable: a {self.growth_hz:.3g} Hz mode "
                            f"grows at {self.growth:.3g} 1/s, by more than e in the test's {t_end:g} s")
        self.iX, self.iV = slice(0, N), slice(N, 2 * N)
        self.iF = slice(2 * N, 2 * N + self.n)
        self.actuators = getattr(load, "actuators", ())
        self.specimen = getattr(load, "specimen", None)  # its own channels, for the site
        self.z = np.zeros(self.Phi.shape[0])
        self.saturated, self._fmax = 0, np.zeros(self.n)
        self._adc = (params.adc_step, params.adc_limit)  # the converters' (step, range), once

    def _noise(self):
        """(LVDT m, load cell N) noise of the next sample: drawn 4096 samples at a time."""
        if self._i >= len(self._block):
            scale = np.array([self.p.noise_disp, self.p.noise_force])[None, :, None]
            if self.p.noise_source == "benchmark":  # one normal per sample and actuator, on both channels
                z = self.rng.standard_normal(4096 * self.n).reshape(4096, 1, self.n)
            else:
                z = self.rng.standard_normal((4096, 2, self.n))
            self._block, self._i = z * scale, 0
        e = self._block[self._i]
        self._i += 1
        return e

    def _measure(self):
        disp, force = self.load.measure(self.z[self.iX], self.z[self.iV], self.z[self.iF])
        nd, nf = self._noise()
        x0 = self.load.x0
        return x0 + quantise(disp - x0 + nd, *self._adc), force + nf

    def reset(self):
        """At rest at the load's start; the actuator's static force must be within its capacity."""
        self.load.start()
        f0 = np.asarray(self.load.f0, dtype=float)
        if np.any(np.abs(f0) > self.p.capacity):
            a = int(np.argmax(np.abs(f0)))
            raise VbcsError(f"vrths actuator: act{a + 1} holds {f0[a]:.4g} N at rest, beyond its capacity "
                            f"hybrid.vrths_capacity = {self.p.capacity:g} N (the benchmark's actuator is sized for "
                            f"its 29 kg frame)")
        self.z = np.zeros(self.Phi.shape[0])
        seed = int(self.p.seed)
        self.rng = MinimalStandardNormal(seed) if self.p.noise_source == "benchmark" else np.random.default_rng(seed)
        self._block, self._i = np.zeros((0, 2, self.n)), 0
        self.saturated, self._fmax = 0, np.abs(f0)
        self._low, self._high = -self.p.capacity - f0, self.p.capacity - f0
        return self._measure()

    def step(self, command):
        """Hold ``command`` (m, the actuators' absolute positions) over r samples; return the last measurement."""
        command = np.asarray(command, dtype=float)
        if command.shape != (self.n,):
            raise VbcsError(f"command must have shape ({self.n},), got {command.shape}")
        Gu = self.G @ quantise(command - self.load.x0, *self._adc)  # the D/A, held
        z, iF = self.z, self.iF
        for _ in range(self.r):
            z = self.Phi @ z + Gu
            F = z[iF]
            if ((F < self._low) | (F > self._high)).any():  # at the capacity: the force stops there
                self.saturated += 1
                z[iF] = np.minimum(np.maximum(F, self._low), self._high)
            self._fmax = np.maximum(self._fmax, np.abs(self.load.f0 + z[iF]))
        self.z = z
        return self._measure()

    @property
    def force_max(self) -> float:
        """The largest |F_start + F| so far (N)."""
        return float(np.max(self._fmax, initial=0.0))

    def describe(self) -> dict:
        hz, zeta = valve_mode(self.p)
        return {"model": "vrths", "valve_hz": hz, "valve_zeta": zeta, "rate_hz": self.p.rate,
                "samples_per_step": self.r, "capacity": self.p.capacity, "force_max": self.force_max,
                "saturated_samples": self.saturated, "adc_step_m": self.p.adc_step,
                "noise_m": self.p.noise_disp, "noise_n": self.p.noise_force, "noise_source": self.p.noise_source,
                "fastest_mode": {"growth_per_s": self.growth, "hz": self.growth_hz}}
