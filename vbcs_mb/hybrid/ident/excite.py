"""The identification experiment: an orthogonal multisine per actuator, sent through the command gate.

Each displacement-controlled actuator a gets the same periodic multisine x(t) (lines k / T_p,
k = k_lo..k_hi, flat amplitude, Schroeder phases phi_k = -pi k (k - 1) / K for a low crest
factor), times a sign T[a, b] in block b, T an orthogonal (Hadamard) matrix of size
n_b >= the number of actuators (a power of two). Block b is one period faded in (a cosine:
the transient, not used), ``periods`` measured periods, and a quarter period faded out. At a
line f_k the measured responses Y_b of every block and the known inputs U_b = x_k T[:, b]
then give the whole plant, every output to every input, from one experiment:

    G(f_k) = [Y_1 .. Y_nb] [U_1 .. U_nb]^-1 = Y T^T / (n_b x_k)

The multisine is scaled so the command stays inside ``fraction`` of the gate's velocity and
acceleration limits and within ``amplitude`` m of its start; force-controlled actuators hold
their start command. Every command goes through :class:`~vbcs_mb.hybrid.gate.CommandGate`
(``admit``, phase "identify", the audit log) and the safe ramp follows.

>>> ex = Excitation.design(dt=1e-3, n=2, period=0.5, f_max=40.0, amplitude=1e-3,
...                        velocity=1.0, acceleration=250.0)
>>> ex.blocks, ex.lines[:3].tolist(), len(ex.lines)            # a 2 x 2 Hadamard, lines every 2 Hz
(2, [2.0, 4.0, 6.0], 20)
>>> u = ex.commands(); u.shape                                   # 2 blocks x (1 + 2 + 1/4) periods of 500 steps
(3250, 2)
>>> bool(np.abs(np.diff(u, axis=0)).max() / 1e-3 <= 0.25 + 1e-12)  # a quarter of the 1 m/s limit
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import hadamard

from ...errors import VbcsError
from ...pacing import StopRun

__all__ = ["Excitation", "run_excitation", "Record"]


def schroeder(K: int) -> np.ndarray:
    """Schroeder's phases -pi k (k - 1) / K, k = 1..K: a flat multisine with a low crest factor."""
    k = np.arange(1, K + 1)
    return -np.pi * k * (k - 1) / K


@dataclass(frozen=True)
class Excitation:
    """The experiment's plan: ``base`` (N_p,) one period of the unit multisine, ``scale`` m,
    ``signs`` (n, n_b) the Hadamard signs, ``lines`` Hz, ``k`` their DFT indices."""

    dt: float
    period_steps: int
    k: np.ndarray
    base: np.ndarray
    scale: float
    signs: np.ndarray
    periods: int

    @property
    def lines(self) -> np.ndarray:
        return self.k / (self.period_steps * self.dt)

    @property
    def blocks(self) -> int:
        return self.signs.shape[1]

    @property
    def block_steps(self) -> int:
        return self.period_steps * (1 + self.periods) + self.period_steps // 4

    @classmethod
    def design(cls, dt, n, period=2.0, f_max=100.0, f_min=None, amplitude=1e-3, velocity=np.inf,
               acceleration=np.inf, fraction=0.25, periods=2) -> "Excitation":
        """Lines from f_min (default 1 / period) to f_max Hz, scaled to the limits (module doc)."""
        if n < 1:
            raise VbcsError("identification needs at least one displacement-controlled actuator")
        N = int(round(period / dt))
        if N < 8:
            raise VbcsError(f"identification period {period:g} s is shorter than 8 steps of {dt:g} s")
        k_lo = max(1, int(np.ceil((f_min or 1.0 / period) * N * dt - 1e-9)))
        k_hi = min(int(np.floor(f_max * N * dt + 1e-9)), N // 2 - 1)
        if k_hi < k_lo:
            raise VbcsError(f"identification band {k_lo / (N * dt):g}..{f_max:g} Hz has no line at a period of "
                            f"{period:g} s")
        k = np.arange(k_lo, k_hi + 1)
        ph = schroeder(k.size)
        j = np.arange(N)
        base = np.cos(2 * np.pi * np.outer(j, k) / N + ph).sum(axis=1)
        nb = 1 << int(np.ceil(np.log2(n))) if n > 1 else 1
        signs = hadamard(nb)[:n].astype(float)
        ex = cls(float(dt), N, k, base, 1.0, signs, int(periods))
        u = ex.commands()  # unit scale: its peaks set the scale
        v = np.abs(np.diff(u, axis=0)).max() / dt
        a = np.abs(np.diff(u, 2, axis=0)).max() / dt**2
        scale = min(amplitude / np.abs(u).max(), fraction * velocity / v, fraction * acceleration / a)
        return cls(float(dt), N, k, base, float(scale), signs, int(periods))

    def window(self) -> np.ndarray:
        """One block's weight: a cosine fade-in over a period, 1 over the measured periods, a fade-out."""
        N, q = self.period_steps, self.period_steps // 4
        up = 0.5 - 0.5 * np.cos(np.pi * np.arange(N) / N)
        down = 0.5 + 0.5 * np.cos(np.pi * np.arange(1, q + 1) / q)
        return np.concatenate([up, np.ones(N * self.periods), down])

    def commands(self) -> np.ndarray:
        """(steps, n) deviations from the start (m), every block in turn."""
        w = self.window()
        one = np.tile(self.base, self.periods + 2)[: w.size] * w * self.scale
        return np.concatenate([one[:, None] * self.signs[:, b][None, :] for b in range(self.blocks)])

    def measured(self, b: int) -> slice:
        """The steps of block b's measured periods."""
        s = b * self.block_steps + self.period_steps
        return slice(s, s + self.period_steps * self.periods)

    def summary(self) -> dict:
        u = self.commands()
        return {"period_s": self.period_steps * self.dt, "lines": int(self.k.size), "f_min_hz": float(self.lines[0]),
                "f_max_hz": float(self.lines[-1]), "blocks": self.blocks, "measured_periods": self.periods,
                "steps": int(u.shape[0]), "duration_s": u.shape[0] * self.dt,
                "peak_m": float(np.abs(u).max()), "peak_rate_m_s": float(np.abs(np.diff(u, axis=0)).max() / self.dt),
                "peak_acceleration_m_s2": float(np.abs(np.diff(u, 2, axis=0)).max() / self.dt**2)}


@dataclass
class Record:
    """What the experiment sent and measured: ``command`` (steps, n_act) as sent, ``disp`` and
    ``force`` (steps, n_act) the DAQ of each step, ``start`` the commands before it (the gate's)."""

    command: np.ndarray
    disp: np.ndarray
    force: np.ndarray
    start_disp: np.ndarray
    start_force: np.ndarray
    completed: bool
    reason: str | None = None


def run_excitation(site, gate, ex: Excitation, excited, realtime=False) -> Record:
    """Send the experiment to ``site`` through ``gate`` (armed here at the site's rest measurement):
    step k's command is the start plus ``ex.commands()[k]`` on the ``excited`` actuators (a bool mask
    of the displacement-controlled ones), the start on the others. A gate trip or a lost link ends it
    (``completed`` False, ``reason``); the caller ramps to safe either way."""
    from contextlib import nullcontext

    from ...pacing import Pacer

    daq = site.get_daq()
    d0, f0 = np.array(daq.disp, dtype=float), np.array(daq.force, dtype=float)
    ctl = np.array([a.control == "force" for a in site.actuators])
    start = np.where(ctl, f0, d0)
    gate.arm(start, f0)
    u = ex.commands()
    n = len(site.actuators)
    cmds, disp, force = np.zeros((len(u), n)), np.zeros((len(u), n)), np.zeros((len(u), n))
    dt, reason = ex.dt, None
    k = 0
    with Pacer(dt, len(u)) if realtime else nullcontext() as pacer:
        for k in range(1, len(u) + 1):
            started = pacer.wait(k) if pacer else 0.0
            cmd = start.copy()
            cmd[excited] += u[k - 1]
            t = k * dt
            try:
                sent = gate.admit(t, k, "identify", cmd)
                site.set_trial(k, t, sent)
                d = site.get_daq()
                gate.check_measurement(t, d.disp, d.force)
            except StopRun as e:
                reason = str(e)
                break
            except VbcsError as e:
                reason = f"lab link lost at t = {t:.4f} s: {e}"
                break
            cmds[k - 1], disp[k - 1], force[k - 1] = sent, d.disp, d.force
            if pacer:
                pacer.done(k, started)
        else:
            k = len(u) + 1
    m = k - 1
    return Record(cmds[:m], disp[:m], force[:m], d0, f0, reason is None, reason)
