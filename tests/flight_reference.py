"""The independent modal reference (:mod:`modal_reference`) with wheels that can lift off.

Each spring s whose bottom end is a contact has, with e its extension and S0 its static
compression (both from the reference's own vehicle assembly, not the package's)::

    g_s = S0_s - k_s e_s            (k_s times the penetration; 1 when k_s = 0)
    F_s = S0_s - k_s e_s - c_s e_s'  (its compression force)

It is on the rail while g_s > 0 and F_s > 0; off it, it carries nothing (the reference's
``opened``). Between two switches the right-hand side is the smooth one of the modal
reference; each switch is found by :func:`scipy.integrate.solve_ivp`'s terminal events on
h_s = min(g_s, F_s) (some spring on the rail reaching zero, or some spring off it reaching
zero from below) and the integration restarts there. Event times are found to the
integrator's tolerance: the separations and landings are the reference's, not rounded to a
step. A contact is airborne while all its springs are open (contacts with a dead load, or
without springs, never are). The start is the tied static equilibrium on the roughness (the
modal reference's); a spring it holds in tension starts off the rail, as in the engines.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from modal_reference import Model, _channels, pieces


def _h(mdl, t, y, seg):
    """min(g_s, F_s) of every spring on a contact (module docstring)."""
    _, w, _, wd = mdl.evaluate(t, y, seg, rates=True)
    s, c, nd = mdl.sc_spring, mdl.sc_contact, mdl.nd
    e = mdl.B[s] @ y[:nd] - w[c]
    ed = mdl.B[s] @ y[nd:2 * nd] - wd[c]
    g = np.where(mdl.k[s] > 0, mdl.S0[s] - mdl.k[s] * e, 1.0)
    return np.minimum(g, g - mdl.c[s] * ed)


def stays_on(vehicle, ref, margin=1e-6) -> bool:
    """Whether a solution of the tied (linear) reference keeps every spring on the rail at its samples,
    with g_s and F_s above ``margin`` times the static load (one spring per contact; otherwise False)."""
    from modal_reference import vehicle_matrices

    vm = vehicle_matrices(vehicle)
    sc = vm["spring_contact"]
    s = np.flatnonzero(sc >= 0)
    if s.size != len(set(sc[s])):
        return False
    z = np.stack([ref[f"{name}.{kind}"] for name, kind in vm["dofs"]], axis=1) if vm["dofs"] else None
    for i in s:
        c = vehicle.contacts[sc[i]]
        q0 = max(vm["R0"][sc[i]], 1.0)
        F = ref[f"{c.name}.force"] - c.load
        g = vm["S0"][i] - vm["k"][i] * (z @ vm["B"][i] - ref[f"{c.name}.disp"]) if vm["k"][i] > 0 else 1.0
        if not (np.min(F) > margin * q0 and np.min(g) > margin * q0):
            return False
    return True


def solve(vehicle, bridge, speed, profile, t, modes=40, rtol=1e-10, method="DOP853"):
    """Channels of :func:`modal_reference.solve` at the sample times ``t``, plus ``"flights"``:
    {contact name: [[t_off, t_on], ...]} (t_on None while airborne at the end). A crossing whose
    tied solution keeps every wheel on the rail (:func:`stays_on`) is that solution."""
    import modal_reference

    t = np.asarray(t, dtype=float)
    tied = modal_reference.solve(vehicle, bridge, speed, profile, t, modes, rtol, method)
    if stays_on(vehicle, tied):
        sprung = {s.bottom for s in vehicle.springs}
        tied["flights"] = {c.name: [] for c in vehicle.contacts if c.name in sprung and c.load == 0}
        return tied
    mdl = Model(vehicle, bridge, speed, profile, modes)
    atol = mdl.tolerances(float(t[-1]), rtol)
    ns_c = mdl.sc_spring.size
    opened = np.zeros(ns_c, dtype=bool)
    Y, O = np.empty((t.size, mdl.n_state)), np.zeros((t.size, mdl.B.shape[0]))
    seg_of, segs = np.empty(t.size, dtype=int), []
    loads = np.array([c.load for c in vehicle.contacts])
    can = (np.bincount(mdl.sc_contact, minlength=mdl.nc) > 0) & (loads == 0)
    air = np.zeros(mdl.nc, dtype=bool)
    flights = {c.name: [] for i, c in enumerate(vehicle.contacts) if can[i]}
    y = mdl.initial_state()
    first = True
    for ta, tb, seg, sel in pieces(mdl, t, segs, seg_of):
        if first:  # the tied start may hold a spring in tension (a rough track): that one starts off the rail
            opened[:] = _h(mdl, ta, y, seg) <= 0.0
            on = np.bincount(mdl.sc_contact, ~opened, minlength=mdl.nc) > 0
            air = can & ~on
            for k in np.flatnonzero(air):
                flights[vehicle.contacts[k].name].append([ta, None])
            first = False
        done = 0  # samples of sel filled
        a = ta
        while True:
            mdl.opened[mdl.sc_spring] = opened
            rest = sel[done:]
            opens = lambda tt, yy: float(np.min(_h(mdl, tt, yy, seg)[~opened], initial=1.0))  # noqa: E731
            closes = lambda tt, yy: float(np.max(_h(mdl, tt, yy, seg)[opened], initial=-1.0))  # noqa: E731
            opens.terminal = closes.terminal = True
            opens.direction, closes.direction = -1, 1
            te = np.unique(np.append(t[rest], tb))
            sol = (solve_ivp(lambda tt, yy: mdl.evaluate(tt, yy, seg)[0], (a, tb), y, method=method, t_eval=te,
                             rtol=rtol, atol=atol, events=[opens, closes]) if tb > a else None)
            if sol is not None and not sol.success:
                raise RuntimeError(f"solve_ivp failed on [{a}, {tb}]: {sol.message}")
            got = rest[np.isin(t[rest], sol.t)] if sol is not None else rest
            if got.size:
                Y[got] = np.asarray(sol.y).T[np.searchsorted(sol.t, t[got])] if sol is not None else y
            O[got] = mdl.opened
            done += got.size
            if sol is None or sol.status != 1:
                y = sol.y[:, -1] if sol is not None else y
                break
            which = 0 if sol.t_events[0].size else 1
            a, y = float(sol.t_events[which][0]), sol.y_events[which][0].copy()
            h = _h(mdl, a, y, seg)
            i = np.flatnonzero(~opened)[np.argmin(h[~opened])] if which == 0 else \
                np.flatnonzero(opened)[np.argmax(h[opened])]
            # the spring whose crossing stopped the step switches; any other on the wrong side (two crossings
            # within one step of the integrator) switches with it, or the min / max events would miss it
            wrong = np.where(opened, h > 0.0, h <= 0.0)
            wrong[i] = True
            opened ^= wrong
            on = np.bincount(mdl.sc_contact, ~opened, minlength=mdl.nc) > 0
            for k in np.flatnonzero(can & (air == on)):  # a contact whose state changed
                name = vehicle.contacts[k].name
                if on[k]:
                    flights[name][-1][1] = a
                else:
                    flights[name].append([a, None])
            air = can & ~on
    out = _channels(mdl, t, Y, seg_of, segs, O)
    out["flights"] = flights
    return out
