"""The loop check: the compensated loop's stability margin, before the first command moves anything.

The loop of a hybrid test closes through the lab and the numerical substructure: command u = H T
(the compensator H on the targets T), the lab's measured forces F = P_F u (the identified
plant's force block, :class:`~.ident.plant.IdentifiedPlant`), and the targets T = R F
(:class:`~.substructure.FrozenSubstructure`, frozen at a vehicle position). Every block is
discrete at the loop's dt, the hold, the lab's delay and the engine's one-step coupling
included, so its return ratio at z = e^(i 2 pi f dt) is

    L(f) = -H(f) R(f) P_F(f)        (n x n: every vertical actuator)

and the margin is the smallest singular value of the return difference I + L over f (the
generalised Nyquist criterion's distance to the critical point; for one actuator |1 + L|, the
distance of the Nyquist curve from -1): a margin m guarantees a gain margin of 1 / (1 - m) and
a phase margin of 2 arcsin(m / 2) at least (0.5: 6 dB and 29 deg). It is checked at ``times``
along the crossing (the specimen's contacts on the bridge) and for every corner of the
``[perturb]`` box, over the identified band; a test whose margin is below ``limit`` is refused
in one line naming the frequency, the margin and what to change.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import VbcsError

__all__ = ["LIMIT", "Margin", "margin", "check_loop", "LoopRefused"]

LIMIT = 0.5  # the least margin accepted: gain margin 6 dB, phase margin 29 deg


class LoopRefused(VbcsError):
    """The compensated loop's margin is below the limit: nothing was sent."""


@dataclass
class Margin:
    value: float  # min over f of sigma_min(I + L)
    hz: float  # where
    t: float  # s, the frozen time of the crossing
    case: str = "nominal"  # or the [perturb] corner
    curve: dict = field(default_factory=dict)  # f, L's eigenvalues at the worst time (for the Nyquist plot)


def frequencies(f_max, dt, count=1500) -> np.ndarray:
    """The Nyquist plot's grid: 0.2 Hz up to f_max (at most 0.45 / dt), denser at low frequency."""
    f_max = min(f_max, 0.45 / dt)
    return np.unique(np.concatenate([np.linspace(0.2, min(10.0, f_max), 200), np.linspace(0.2, f_max, count)]))


def return_ratio(H, R, PF) -> np.ndarray:
    """L = -H R P_F (lines, n, n); H (lines,) the same compensator on every actuator."""
    return -H[:, None, None] * (R @ PF)


def compensator_tf(comp):
    """(b, a) of a compensator's H(z) in powers of z^-1 (every actuator the same): a band-limited one
    1 + Q F, a stencil sum c_j z^-j, no compensation 1."""
    from scipy import signal

    if hasattr(comp, "lowpass") and hasattr(comp, "weights") and hasattr(comp, "band"):
        bF, aF = signal.sos2tf(comp.lowpass.sos)
        bQF = np.convolve(np.asarray(comp.weights, dtype=float), bF)
        size = max(len(aF), len(bQF))
        b = np.pad(aF, (0, size - len(aF))) + np.pad(bQF, (0, size - len(bQF)))
        return b, np.pad(aF, (0, size - len(aF)))
    w = np.asarray(getattr(comp, "weights", np.ones(1)), dtype=float)
    return w, np.concatenate([[1.0], np.zeros(w.size - 1)])


def closed_loop(sub, t, plant, b, a, k=1.0):
    """The frozen loop's state matrix (module doc) with the compensation's correction scaled by k:
    H_k = 1 + k (H - 1). States: the substructure (the engine's step), the compensators, the plant."""
    from scipy import signal

    Phi, Gam, Cs = sub.discrete(t)
    n = Gam.shape[1]
    bk = k * np.asarray(b, dtype=float) + (1.0 - k) * np.asarray(a, dtype=float)  # 1 + k (H - 1)
    Ah, Bh, Ch, Dh = signal.tf2ss(bk, a)
    I = np.eye(n)
    Ah, Bh, Ch, Dh = (np.kron(I, X) for X in (Ah, Bh, Ch, Dh))
    Ap, Bp = plant.A, plant.B
    Cp, Dp = plant.C[plant.n:], plant.D[plant.n:]  # the force outputs
    ns, nh, npl = Phi.shape[0], Ah.shape[0], Ap.shape[0]
    # T = Cs s; c = Ch h + Dh T; F = Cp x + Dp c; s+ = Phi s + Gam F; h+ = Ah h + Bh T; x+ = Ap x + Bp c
    A = np.zeros((ns + nh + npl,) * 2)
    iS, iH, iP = slice(0, ns), slice(ns, ns + nh), slice(ns + nh, ns + nh + npl)
    cS, cH = Dh @ Cs, Ch  # c = cS s + cH h
    A[iS, iS] = Phi + Gam @ Dp @ cS
    A[iS, iH] = Gam @ Dp @ cH
    A[iS, iP] = Gam @ Cp
    A[iH, iS] = Bh @ Cs
    A[iH, iH] = Ah
    A[iP, iS] = Bp @ cS
    A[iP, iH] = Bp @ cH
    A[iP, iP] = Ap
    return A


def growth(A, dt) -> tuple[float, float]:
    """(the fastest growth rate ln|mu| / dt (1/s), its frequency (Hz)) of a discrete state matrix."""
    mu = np.linalg.eigvals(A)
    mu = mu[np.abs(mu) > 1e-12]
    i = int(np.argmax(np.abs(mu)))
    return float(np.log(abs(mu[i])) / dt), float(abs(np.angle(mu[i])) / (2 * np.pi * dt))




def growth_along(sub, times, plant, comp, k=1.0) -> np.ndarray:
    """(len(times), 2): the frozen loop's fastest growth (1/s) and its frequency (Hz) at each time;
    ``comp`` None: no compensation."""
    b, a = (np.ones(1), np.ones(1)) if comp is None else compensator_tf(comp)
    return np.array([growth(closed_loop(sub, t, plant, b, a, k), sub.setup.dt) for t in times])


def amplification(times, g) -> float:
    """The exponent of what the loop amplifies a disturbance by over the crossing: the integral of
    the positive growth rates along it (trapezoids over ``times``; the frozen loop's modes change
    slowly against their own periods)."""
    return float(np.trapezoid(np.maximum(g[:, 0], 0.0), times)) if len(times) > 1 else 0.0
