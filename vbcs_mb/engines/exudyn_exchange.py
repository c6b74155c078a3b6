"""The Exudyn engine's wheel-bridge exchange between two steps, compiled.

Per step the engine reads Exudyn's state (q, q', q''), evaluates every contact now (the
outputs) and predicted to the end of the next step (the inputs: wheel-point heights and
contact forces), and writes the bridge's generalised force vector and the wheel ties'.
Through numpy that was ~150 us of a 600 us Case 2 step (profile in docs/performance.md);
here it is a few microseconds. The arithmetic is :class:`~vbcs_mb.engines.exudyn_engine.
ExudynEngine`'s (its docstring has the design): a Taylor predictor of order 0-2,
Hermite shape functions and the element lookup of :mod:`vbcs_mb.bridge.geometry`
(:mod:`.coupling`'s compiled versions), springs on contacts with their pitch lever.

Index arrays are the engine's (``_plan_exchange``); "2" marks the doubled [now | next]
layout of 2n contacts, next ones reading the predicted state.
"""

from __future__ import annotations

import numpy as np

from .contact import LINEAR
from .coupling import element_at, hermite_terms, table_at, travel
from .jit import kernel


@kernel(inline="always")
def _pred(q, qd, qdd, i, nxt, h1, h2, h3):
    """(value, rate) of coordinate i now, or predicted to the end of the step."""
    if not nxt:
        return q[i], qd[i]
    return q[i] + h1 * qd[i] + h2 * qdd[i], qd[i] + h3 * qdd[i]


@kernel
def positions(q, qd, qdd, t, mot, dt, h, carx, x0, x, Xd):
    """Track positions x (2n) and their rates Xd of the contacts now and at t + dt; h = (h1, h2, h3);
    a contact without a carriage coordinate follows the motion table ``mot`` (:func:`.coupling.travel`)."""
    n = x0.size
    s0, v0 = travel(mot, t)
    s1, v1 = travel(mot, t + dt)
    for k in range(2 * n):
        c, nxt = k % n, k >= n
        if carx[c] >= 0:
            X, Xd[k] = _pred(q, qd, qdd, carx[c], nxt, h[0], h[1], h[2])
        else:
            X, Xd[k] = (s1, v1) if nxt else (s0, v0)
        x[k] = x0[c] + X


@kernel
def contacts(q, qd, qdd, h, x, Xd, r, rx, geo, dofs, cs, body_y, load, extra, law, w, wd, on, el, S, F, Ft, sg, sF,
             dlt):
    """Track heights w (bridge + roughness r) and rates wd at the 2n positions x, the contact
    forces F (load + the springs' compressions by the contact law, plus ``extra`` now), and each
    position's element el, its on-span flag and shape functions S (4 per position).

    ``cs`` = (y, theta, pitch, wheel_y, contact, C0, k, c): per spring on a contact, its top body's
    y and theta coordinates (theta -1: none), lever, the wheel point's y coordinate, the contact,
    the static compression and k, c. ``law``: :mod:`.contact`'s code. Per spring (now, then next)
    ``sg``, ``sF``: g and the linear compression force of :mod:`.contact`; ``dlt`` (next): the law's
    force minus the linear one, which the engine adds at the spring's top point (the connector
    itself is linear); ``Ft`` (next, per contact): the linear springs' sum, which the wheel-point
    tie carries. Returns max(|w now|, |q[body_y]|) for the divergence check."""
    pitch, L, ne, spans, le = geo[0], geo[1], int(geo[2]), int(geo[3]), geo[4]
    n = load.size
    h1, h2, h3 = h[0], h[1], h[2]
    for k in range(2 * n):
        nxt = k >= n
        o, ef, xi = element_at(x[k], pitch, L, ne, spans, le)
        on[k] = o
        e = int(ef) if o else 0
        el[k] = e
        N0, N1, N2, N3, X0, X1, X2, X3 = hermite_terms(xi, le)
        S[k, 0], S[k, 1], S[k, 2], S[k, 3] = N0, N1, N2, N3
        wb, wbd, slope = 0.0, 0.0, 0.0
        if o:
            for i in range(4):
                a, ad = _pred(q, qd, qdd, dofs[e, i], nxt, h1, h2, h3)
                wb += S[k, i] * a
                wbd += S[k, i] * ad
                slope += (X0, X1, X2, X3)[i] * a
        w[k] = wb + r[k]
        wd[k] = wbd + Xd[k] * slope + rx[k] * Xd[k]
        F[k] = 0.0
        if k < n:
            Ft[k] = 0.0
    y, th, lever, wy, cc, C0, kk, c = cs
    ns = y.size
    for s in range(ns):
        for half in range(2):
            nxt = half == 1
            a, ad = _pred(q, qd, qdd, y[s], nxt, h1, h2, h3)
            if th[s] >= 0:
                b, bd = _pred(q, qd, qdd, th[s], nxt, h1, h2, h3)
                a += lever[s] * np.sin(b)
                ad += lever[s] * np.cos(b) * bd
            j = cc[s] + (n if nxt else 0)
            wheel, wheeld = (w[j], wd[j]) if nxt else (q[wy[s]], qd[wy[s]])
            gk = C0[s] - kk[s] * (a - wheel)
            Fl = gk - c[s] * (ad - wheeld)
            i = s + (ns if nxt else 0)
            sg[i], sF[i] = (gk if kk[s] > 0.0 else 1.0), Fl
            Fw = Fl if (law == LINEAR or (sg[i] > 0.0 and Fl > 0.0)) else 0.0
            F[j] += Fw
            if nxt:
                Ft[cc[s]] += Fl
                dlt[s] = Fw - Fl
    big = 0.0
    for k in range(2 * n):
        F[k] = load[k % n] + F[k]  # load + the springs' sum, then the injected forces (now)
        if k < n:
            F[k] += extra[k]
            big = max(big, abs(w[k]))
    for i in range(body_y.size):
        big = max(big, abs(q[body_y[i]]))
    return big


@kernel
def roughness(x, x0, dx, r, rx, out_r, out_rx):
    """(r, r') of the roughness table (start x0, spacing dx, values r, r') at the positions x
    (:class:`.coupling.RoughnessTable`, compiled: its numpy ``evaluate`` cost ~50 us a Case 2 step)."""
    for k in range(x.size):
        out_r[k], out_rx[k] = table_at(x[k], x0, dx, r, rx)


@kernel
def worst_miss(sF, prev, scale):
    """(max over the springs of |sF - prev| / scale, its index); a non-finite miss counts as inf."""
    worst, at = 0.0, 0
    for s in range(sF.size):
        m = abs(sF[s] - prev[s]) / scale[s]
        if not np.isfinite(m):
            m = np.inf
        if m > worst:
            worst, at = m, s
    return worst, at


@kernel
def inputs(load, extra, Fs, Fw, x, Xd, w, wd, on, el, S, local_dofs, wheels, x0, tie, F, fb, tie_f):
    """A step's inputs from the predicted contacts: the contact forces F = load + extra + Fs (Fs: the
    springs' predicted compression per contact), the bridge's generalised forces fb
    (:func:`bridge_forces`) and the wheel ties' force vector ``tie_f`` (x, y per wheel point in
    ``wheels``; ``tie`` = (k_x, k_y, tau)): k_x (x - x0 + tau X') and k_y (w + tau w') + Fw, so the
    tie carries the predicted push Fw itself and its stiffness absorbs only the prediction error.
    Returns the first contact whose height or force is not finite (nothing is written then), else -1."""
    for c in range(load.size):
        F[c] = load[c] + extra[c] + Fs[c]
        if not (np.isfinite(w[c]) and np.isfinite(F[c])):
            return c
    bridge_forces(F, on, el, S, local_dofs, fb)
    kx, ky, tau = tie[0], tie[1], tie[2]
    for j in range(wheels.size):
        c = wheels[j]
        tie_f[2 * j] = kx * (x[c] - x0[c] + tau * Xd[c])
        tie_f[2 * j + 1] = ky * (w[c] + tau * wd[c]) + Fw[c]
    return -1


@kernel
def bridge_forces(F, on, el, S, local_dofs, fb):
    """fb = the generalised forces of -F (pressing down) at each contact on a span (Hermite-consistent)."""
    fb[:] = 0.0
    for k in range(F.size):
        if on[k]:
            for i in range(4):
                fb[local_dofs[el[k], i]] += -F[k] * S[k, i]


@kernel
def midspans(q, qd, qdd, dofs, S, out):
    """[w, w', w''] at each midspan, interleaved (the first 3 m output channels)."""
    for j in range(dofs.shape[0]):
        a, b, c = 0.0, 0.0, 0.0
        for i in range(4):
            d = dofs[j, i]
            a += S[j, i] * q[d]
            b += S[j, i] * qd[d]
            c += S[j, i] * qdd[d]
        out[3 * j], out[3 * j + 1], out[3 * j + 2] = a, b, c
