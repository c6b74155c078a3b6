"""The loop check: the compensated loop's growth along the crossing, before the first command moves anything.

The loop of a hybrid test closes through the lab and the numerical substructure: command u = H T
(the compensator H on the targets T), the lab's measured forces F = P_F u (the identified
plant's force block, :class:`~.ident.plant.IdentifiedPlant`), and the targets T = R F
(:class:`~.substructure.FrozenSubstructure`, frozen at a vehicle position). Every block is
discrete at the loop's dt, the hold, the lab's delay and the engine's one-step coupling
included, so its return ratio at z = e^(i 2 pi f dt) is

    L(f) = -H(f) R(f) P_F(f)        (n x n: every vertical actuator)

(:func:`return_ratio`, the eigenloci of the docs' Nyquist plot). The check itself does not read
a distance from -1: the bridge is undamped, so even the uncompensated loop passes arbitrarily
close to it. It closes the frozen loop as one discrete state matrix (:func:`closed_loop`), takes
its fastest-growing mode ln|mu| / dt (:func:`growth`) at ``times`` along the crossing
(:func:`growth_along`), and integrates the positive growth over the crossing
(:func:`amplification`): exp of that is how much the loop can amplify a disturbance while the
vehicle crosses. :mod:`.prepare` refuses a test above ``hybrid.loop_limit`` in one line naming
the frequency, the growth and what to change (:class:`LoopRefused`).

Worked example: a mode growing at 2 1/s for the 3 s the specimen is on the bridge amplifies
by e^6 = 403; at 11 1/s for 2.3 s by 1.0e11.
"""

from __future__ import annotations

import numpy as np

from ..errors import LoopRefused

__all__ = ["LoopRefused", "frequencies", "return_ratio", "compensator_tf", "closed_loop", "growth", "growth_along",
           "amplification"]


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
