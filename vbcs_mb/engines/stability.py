"""Stability of the step-by-step schemes, from their amplification matrices.

A scheme applied to one damped mode, u'' + 2 z w u' + w^2 u = 0, maps the state
(u, dt u', dt^2 u'') of one step to the next by a 3x3 matrix A(Omega, z), Omega = w dt;
the scheme is stable for that mode when the spectral radius of A is at most 1. For
``central_difference`` as implemented (explicit Newmark, beta = 0, gamma = 1/2, with the
damping force at v_{n+1} = v_n + dt/2 (a_n + a_{n+1}), i.e. (M + dt/2 C) a_{n+1} solved
each step):

    U1 = U + V + A / 2,   (1 + z Omega) A1 = -Omega^2 U1 - 2 z Omega (V + A / 2),   V1 = V + (A + A1) / 2

and the limit is Omega < 2 for every z >= 0. The earlier treatment, damping at the
predicted velocity v + dt a, has the stricter limit below, which the textbook
2 (sqrt(1 + z^2) - z) overestimates (seen: a 234 Hz mode with z = 0.196 grew by x1.31 a
step at dt = 1 ms):

>>> round(critical_omega(0.196), 6), round(critical_omega(0.196, predicted_damping=True), 4)
(2.0, 1.3642)
>>> round(spectral_radius(2 * np.pi * 234 * 1e-3, 0.196, predicted_damping=True), 3)
1.311
"""

from __future__ import annotations

import numpy as np

from ..vehicle.matrices import spring_mobility


def amplification(Omega: float, z: float, predicted_damping: bool = False) -> np.ndarray:
    """A (3x3) of central differences on one mode, state (u, dt v, dt^2 a)."""
    return _amplifications(np.array([Omega], dtype=float), np.array([z], dtype=float), predicted_damping)[0]


def _amplifications(Om, z, predicted_damping: bool) -> np.ndarray:
    """:func:`amplification` of each (Omega, z) pair, (k, 3, 3): column j the step of the j-th unit state."""
    A = np.zeros((len(Om), 3, 3))
    for j, (U, V, Acc) in enumerate(np.eye(3)):
        U1 = U + V + Acc / 2
        if predicted_damping:
            A1 = -Om * Om * U1 - 2 * z * Om * (V + Acc)
        else:
            A1 = (-Om * Om * U1 - 2 * z * Om * (V + Acc / 2)) / (1 + z * Om)
        A[:, 0, j], A[:, 1, j], A[:, 2, j] = U1, V + (Acc + A1) / 2, A1
    return A


def spectral_radius(Omega, z, predicted_damping=False) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(amplification(Omega, z, predicted_damping)))))


def critical_omega(z: float, predicted_damping: bool = False) -> float:
    """The largest Omega = w dt with spectral radius <= 1 (bisection to 1e-12)."""
    return float(critical_omegas([z], predicted_damping)[0])


LEVELS = 3  # bisection levels decided per batch of eigenvalue problems: 2^3 - 1 = 7 matrices a damping ratio
# (measured, 5 ratios: 1 level 14 ms, 2 9.6, 3 8.1, 4 9.3, 5 12; one matrix a call 26-30 ms)


def critical_omegas(zs, predicted_damping: bool = False) -> np.ndarray:
    """:func:`critical_omega` of each damping ratio in ``zs``, the same bisection to the bit, its eigenvalue
    problems batched: every midpoint the next :data:`LEVELS` levels can visit (a tree of 2^L - 1, each
    ``0.5 * (lo + hi)`` of its own interval, as the bisection forms it) for every ratio in one stacked
    ``eigvals``, then each ratio's path followed down its tree by the bisection's own test. The same
    matrices, so the same radii and decisions; 9 calls of 155 matrices, not 210 of one (~25 ms of a
    Case 2 build)."""
    zs = [float(z) for z in zs]
    lo, hi = np.zeros(len(zs)), np.full(len(zs), 4.0)
    live = [i for i in range(len(zs)) if hi[i] - lo[i] > 1e-12]
    while live:
        trees = [_midpoints(lo[i], hi[i]) for i in live]
        mids = np.array([m for t in trees for m in t])
        z = np.repeat([zs[i] for i in live], len(trees[0]))
        rho = _radii(mids, z, predicted_damping).reshape(len(live), -1)
        for i, r in zip(live, rho):
            node = 0
            for _ in range(LEVELS):
                if not hi[i] - lo[i] > 1e-12:
                    break
                mid = 0.5 * (lo[i] + hi[i])
                if r[node] <= 1.0 + 1e-12:
                    lo[i], node = mid, 2 * node + 2
                else:
                    hi[i], node = mid, 2 * node + 1
        live = [i for i in live if hi[i] - lo[i] > 1e-12]
    return lo


def _midpoints(lo: float, hi: float) -> list:
    """The midpoints of the bisection's next :data:`LEVELS` levels from [lo, hi], in heap order (node k's
    halves are 2k + 1, the lower, and 2k + 2)."""
    out, spans = [], [(lo, hi)]
    for _ in range(LEVELS):
        nxt = []
        for a, b in spans:
            m = 0.5 * (a + b)
            out.append(m)
            nxt += [(a, m), (m, b)]
        spans = nxt
    return out


def _radii(Omega, z, predicted_damping: bool) -> np.ndarray:
    """:func:`spectral_radius` of each (Omega, z) pair: their matrices' eigenvalues in one stacked call (each
    matrix solved as alone)."""
    A = _amplifications(np.asarray(Omega, dtype=float), np.asarray(z, dtype=float), predicted_damping)
    return np.abs(np.linalg.eigvals(A)).max(axis=1)


def modal_damping(w, a0: float, a1: float):
    """Damping ratio of Rayleigh damping C = a0 M + a1 K at circular frequency w."""
    w = np.asarray(w, dtype=float)
    return 0.5 * (a0 / np.maximum(w, 1e-300) + a1 * w)


def window_sum(x, w, width) -> float:
    """Largest sum of the weights w at positions x within any window of the given width.

    >>> window_sum(np.array([0.0, -1.0, -5.0, -5.5]), np.array([1.0, 2.0, 4.0, 8.0]), 1.0)
    12.0
    """
    order = np.argsort(x)
    xs, ws = np.asarray(x, dtype=float)[order], np.asarray(w, dtype=float)[order]
    c = np.concatenate([[0.0], np.cumsum(ws)])
    ends = np.searchsorted(xs, xs + width, side="right")
    return float(np.max(c[ends] - c[:-1], initial=0.0))


def contact_stiffening(vs, basis, beam, b) -> float:
    """A bound (1/s^2) on what the contact springs add to the highest w^2 of a hand-coded engine's system
    (``vs`` its vehicle system, ``basis`` its bridge basis, ``beam`` the FE beam, ``b`` the bridge spec).

    The engine's modes hold the vehicle on rigid ground; on the bridge each contact spring s (stiffness k) also couples
    the bridge's shape psi at its contact to its top point B_s. With a^2 = max over the track of psi^T M_b^-1 psi
    and b^2 = B_s M_v^-1 B_s^T, it raises the largest eigenvalue by at most k (a^2 + a b) (Weyl), summed over the
    contacts one span (one block of the bridge) can hold at once. So a step that a light bridge under stiff wheels
    would make unstable is refused instead of diverging before the guard stops it. Case 2: 242 Hz against 234 Hz
    without the contacts (the coupled modes sampled over the crossing reach 234.3 Hz)."""
    x, width = vs.contact_x[vs.spring_contact], b.length if b.continuous else b.span_length
    return window_sum(x, vs.spring_k * _contact_reach(vs, basis, beam, b), width)


def _contact_reach(vs, basis, beam, b) -> np.ndarray:
    """a^2 + a b per contact spring: its stiffness times this bounds what it adds to the highest w^2."""
    if not len(vs.spring_k):
        return np.zeros(0)
    ne, spans = b.elements_per_span, (b.spans if b.continuous else 1)  # separate spans are alike
    x = (beam.h * np.arange(spans * ne)[:, None] + np.linspace(0.0, beam.h, 9)[None, :]).ravel()
    I = beam.interpolation(np.minimum(x, b.span_length * spans))
    if basis.modal:
        a2 = float(np.max(np.sum((I @ basis.Phi) ** 2, axis=1)))
    else:
        a2 = float(np.max(np.asarray(I.multiply(I @ np.linalg.inv(basis.M)).sum(axis=1))))
    return a2 + np.sqrt(a2 * spring_mobility(vs))
