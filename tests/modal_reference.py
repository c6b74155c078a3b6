"""An independent reference solution of a vehicle crossing a chain of simply supported spans,
or a continuous beam over them.

Written apart from the package's engines, to check them: it reads only the vehicle
description (:mod:`vbcs_mb.vehicle.builder` data classes) and the bridge data
(:class:`vbcs_mb.bridge.spec.BridgeSpec` fields), and assembles everything itself.

Model
-----
Track position x (m), y up, g = 9.81 m/s^2. Contact c is at ``x_c(t) = contact.x + v t``;
span j (0-based) occupies ``[j (L + gap), j (L + gap) + L]``; everywhere else (approach,
gaps, exit) is rigid ground. The roughness r(x) lies on top of both.

*Bridge*: per span, the analytic modes of a simply supported Euler beam,
``phi_n(s) = sin(n pi s / L)``, ``w_n = (n pi / L)^2 sqrt(EI / m)``, modal mass m L / 2,
modal damping ``zeta_n = a0 / (2 w_n) + a1 w_n / 2`` from the spec's Rayleigh pair::

    q_jn'' + 2 zeta_n w_n q_jn' + w_n^2 q_jn = -(2 / (m L)) sum_{c on span j} R_c phi_n(s_c)

A continuous beam (``continuous = true``, no gaps) has instead J N global modes of unit
modal mass from the analytic characteristic equation (:mod:`continuous_modes`), each
acting on every span: ``q_i'' + 2 zeta_i w_i q_i' + w_i^2 q_i = -sum_c R_c phi_i(x_c)``.

*Contacts*: the track point under contact c moves by
``w_c = sum_n phi_n(s_c) q_jn + r(x_c)`` (bridge term only while on span j) at the rate
``w_c' = sum_n [phi_n q_jn' + v phi_n'(s_c) q_jn] + v r'(x_c)`` (convective terms).

*Vehicle*: generalised coordinates z (bounce y of every body, plus pitch theta of every
body with inertia > 0), measured from static equilibrium on rigid smooth ground. Every
spring s has extension ``e_s = (B z)_s - w_{c(s)}`` (the second term only if its bottom
end is a contact), i.e. ``e = B z - E w``, and carries the dynamic tension
``T = k e + c e'`` on top of its static tension. Then::

    M z'' = -B^T T,         R_c = R0_c - sum_{s ending at c} T_s

with R0_c the static contact load (dead load plus the weight the suspensions carry on
rigid ground, from ``B^T K B z0 = -g m``).

*Start*: the vehicle at rest in static equilibrium on the roughness under its contacts
(``B^T K (B z - E r(x_c(0))) = 0``), the bridge undeformed at rest.

Integration: :func:`scipy.integrate.solve_ivp` with DOP853. The time axis is cut at
every instant a contact crosses a span end, and each piece is integrated with the
contact-span assignment of its interior, so the right-hand side is smooth on each
piece (the contact velocity jumps at a support of a deflected span, and the damper
forces with it).

Output channels follow the package's contract (vbcs_mb/engines/base.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from continuous_modes import ContinuousModes

G = 9.81  # m/s^2, docs/paper-readings.md


from conftest import Smooth as _Smooth  # noqa: E402 - the suite's one smooth profile (r = 0)


# --------------------------------------------------------------------------- vehicle
def vehicle_matrices(vehicle):
    """Assemble the vehicle from its description.

    Returns a dict: ``dofs`` (list of (body name, "disp"|"pitch")), ``M`` (diagonal,
    kg or kg m^2), ``B`` (springs x dofs), ``spring_contact`` (contact index of each
    spring's bottom end, -1 for a body), ``k``, ``c`` (per spring), ``R0`` (static
    contact loads, N, pressing down) and ``z0`` (static deflection under gravity on
    rigid ground, for information).
    """
    dofs, mass, index = [], [], {}
    for b in vehicle.bodies:
        index[(b.name, "disp")] = len(dofs)
        dofs.append((b.name, "disp"))
        mass.append(b.mass)
        if b.inertia > 0.0:
            index[(b.name, "pitch")] = len(dofs)
            dofs.append((b.name, "pitch"))
            mass.append(b.inertia)
    contact_index = {c.name: i for i, c in enumerate(vehicle.contacts)}
    ns, nd = len(vehicle.springs), len(dofs)
    B = np.zeros((ns, nd))
    spring_contact = np.full(ns, -1)
    for s, sp in enumerate(vehicle.springs):
        B[s, index[(sp.top, "disp")]] += 1.0
        if (sp.top, "pitch") in index:
            B[s, index[(sp.top, "pitch")]] += sp.top_offset
        if sp.bottom in contact_index:
            spring_contact[s] = contact_index[sp.bottom]
        else:
            B[s, index[(sp.bottom, "disp")]] -= 1.0
            if (sp.bottom, "pitch") in index:
                B[s, index[(sp.bottom, "pitch")]] -= sp.bottom_offset
    k = np.array([sp.k for sp in vehicle.springs], dtype=float)
    c = np.array([sp.c for sp in vehicle.springs], dtype=float)
    M = np.array(mass, dtype=float)
    nc = len(vehicle.contacts)
    R0 = np.array([ct.load for ct in vehicle.contacts], dtype=float)
    z0 = np.zeros(nd)
    T0 = np.zeros(ns)
    if nd:
        Kv = B.T @ (k[:, None] * B)
        f = np.array([-G * M[i] if kind == "disp" else 0.0 for i, (_, kind) in enumerate(dofs)])
        z0 = np.linalg.solve(Kv, f)
        T0 = k * (B @ z0)  # static tension (negative: springs compressed)
        on = spring_contact >= 0
        R0 = R0 - np.bincount(spring_contact[on], T0[on], minlength=nc)
    return dict(dofs=dofs, M=M, B=B, spring_contact=spring_contact, k=k, c=c, R0=R0, z0=z0, S0=-T0)


# --------------------------------------------------------------------------- model
class Model:
    """The coupled vehicle + modal bridge system; state ``[z, z', q, q']``, q by (span, mode)."""

    def __init__(self, vehicle, bridge, speed, profile=None, modes=40):
        self.vehicle, self.bridge, self.v = vehicle, bridge, float(speed)
        self.profile = _Smooth() if profile is None else profile
        vm = vehicle_matrices(vehicle)
        self.__dict__.update(vm)
        self.nd = len(vm["dofs"])
        self.nc = len(vehicle.contacts)
        self.x0 = np.array([ct.x for ct in vehicle.contacts], dtype=float)
        sc = vm["spring_contact"]
        self.sc_spring = np.flatnonzero(sc >= 0)  # springs ending at a contact
        self.sc_contact = sc[self.sc_spring]
        # bridge
        self.J, self.N = int(bridge.spans), int(modes)
        self.L, self.m, self.EI = float(bridge.span_length), float(bridge.mass_per_length), float(bridge.EI)
        self.continuous = bool(getattr(bridge, "continuous", False)) and self.J > 1
        self.pitch = self.L + (0.0 if self.continuous else float(bridge.gap))
        self.starts = np.arange(self.J) * self.pitch
        self.kn = np.arange(1, self.N + 1) * np.pi / self.L  # wavenumbers n pi / L
        self.nq = self.J * self.N
        if self.continuous:  # J N global modes of unit modal mass (continuous_modes)
            cm = ContinuousModes(self.J, self.L, self.EI, self.m, self.nq)
            self.wq, self.kq, self.coef = cm.omega, cm.k, cm.coef
            self.fac = np.ones(self.nq)
            self.nm, self.base = self.nq, np.zeros(self.J, dtype=np.int64)
            self.mid = np.array([[cm.shape(i, j, self.L / 2) for i in range(self.nq)] for j in range(self.J)])
        else:  # per span: sin(n pi s / L), modal mass m L / 2
            self.wq = np.tile(self.kn**2 * np.sqrt(self.EI / self.m), self.J)
            self.kq, self.coef = np.zeros(self.nq), np.zeros((self.nq, self.J, 4))
            self.fac = np.full(self.nq, 2.0 / (self.m * self.L))
            self.nm, self.base = self.N, np.arange(self.J, dtype=np.int64) * self.N
            self.mid = np.zeros((self.J, self.nq))
            for j in range(self.J):
                self.mid[j, j * self.N:(j + 1) * self.N] = np.sin(self.kn * self.L / 2)
        self.wn = self.wq  # circular frequency of every bridge mode
        a0, a1 = _rayleigh(bridge)
        self.zeta = a0 / (2 * self.wq) + a1 * self.wq / 2
        self.c2 = 2 * self.zeta * self.wq
        self.w2 = self.wq**2
        self.n_state = 2 * self.nd + 2 * self.nq
        self.opened = np.zeros(self.B.shape[0])  # 1: a contact spring off the rail, carrying nothing (flight_reference)
        self.smooth = profile is None or isinstance(profile, _Smooth)
        self._zero = np.zeros(self.nc)
        # sparse rows of B: each spring touches at most 4 coordinates
        ns = self.B.shape[0]
        self.Bi = np.zeros((ns, 4), dtype=np.int64)
        self.Bv = np.zeros((ns, 4))
        for s in range(ns):
            nz = np.flatnonzero(self.B[s])
            self.Bi[s, : nz.size], self.Bv[s, : nz.size] = nz, self.B[s, nz]

    # ---- contact-span assignment
    def span_index(self, x):
        """0-based span under each position, -1 off the bridge."""
        x = np.asarray(x, dtype=float)
        j = np.floor(x / self.pitch).astype(int)
        on = (j >= 0) & (j < self.J) & (x - j * self.pitch <= self.L)
        return np.where(on, j, -1)

    def events(self, t_end):
        """Instants in (0, t_end) when a contact crosses a span end."""
        ends = np.concatenate([self.starts, self.starts + self.L])
        te = ((ends[None, :] - self.x0[:, None]) / self.v).ravel()
        te = np.unique(te[(te > 0) & (te < t_end)])
        if te.size:  # merge near-coincident instants (round-off)
            keep = np.concatenate([[True], np.diff(te) > 1e-12 * max(1.0, t_end)])
            te = te[keep]
        return te

    def segment(self, t_mid):
        """Frozen assignment for a time piece: contacts on the bridge, their spans."""
        j = self.span_index(self.x0 + self.v * t_mid)
        on = np.flatnonzero(j >= 0)
        return dict(on=on, span=j[on], start=self.starts[j[on]], phi=np.empty((on.size, self.nm)))

    def evaluate(self, t, y, seg, rates=False):
        """Right-hand side, contact displacements w (m) and contact forces R (N, pressing
        down) at time t; with ``rates`` also the contact rates w' (m/s)."""
        if self.smooth:
            r, rx = self._zero, self._zero
        else:
            x = self.x0 + self.v * t
            if hasattr(self.profile, "evaluate"):  # r and r' in one pass (a harmonic profile shares the work)
                r, rx = (np.asarray(a, dtype=float) for a in self.profile.evaluate(x))
            else:
                r, rx = np.asarray(self.profile(x), dtype=float), np.asarray(self.profile.slope(x), dtype=float)
        dy = np.empty_like(y)
        w, wd, R = np.empty(self.nc), np.empty(self.nc), np.empty(self.nc)
        _rhs(t, y, self.nd, self.nq, self.x0, self.v, seg["on"], seg["start"], seg["span"], self.base, self.nm,
             not self.continuous, self.kn, self.kq, self.coef, self.L, self.fac, self.c2, self.w2, self.Bi, self.Bv, self.k,
             self.c, self.spring_contact,
             self.R0, self.M, r, rx, seg["phi"], dy, w, wd, R, self.opened, self.S0)
        return (dy, w, R, wd) if rates else (dy, w, R)

    def initial_state(self):
        """Vehicle at rest in static equilibrium on the roughness, bridge undeformed at rest."""
        y = np.zeros(self.n_state)
        if self.nd:
            r0 = np.asarray(self.profile(self.x0), dtype=float)
            ks = self.k[self.sc_spring]
            rhs = self.B[self.sc_spring].T @ (ks * r0[self.sc_contact])
            Kv = self.B.T @ (self.k[:, None] * self.B)
            y[: self.nd] = np.linalg.solve(Kv, rhs)
        return y

    def tolerances(self, t_end, rtol):
        """atol vector: displacement scale D (static deflection under the whole static
        load, or the roughness amplitude met, whichever is larger) times rtol, times
        the first bridge circular frequency for velocities."""
        D = abs(self.R0.sum()) * self.L**3 / (48 * self.EI)
        xs = np.linspace(self.x0.min(), self.x0.max() + self.v * t_end, 2001)
        D = max(D, float(np.max(np.abs(self.profile(xs)))), 1e-9)
        atol = np.full(self.n_state, rtol * D)
        atol[self.nd : 2 * self.nd] *= self.wq.min()
        atol[2 * self.nd + self.nq :] *= self.wq.min()
        # pitch coordinates: radians ~ displacement / (half the vehicle length)
        half = max(0.5 * (self.x0.max() - self.x0.min()), 1.0)
        for i, (_, kind) in enumerate(self.dofs):
            if kind == "pitch":
                atol[i] /= half
                atol[self.nd + i] /= half
        return atol


@njit(cache=True)
def _rhs(t, y, nd, nq, x0, v, on, start, span, base, nm, sine, kn, kq, coef, L, fac, c2, w2, Bi, Bv, k, c, sc, R0, M,
         r, rx, phi, dy, w, wd, R, opened, S0):
    """The right-hand side (see the module docstring), loops compiled by numba.

    ``on``/``start``/``span``: contacts on the bridge in this time piece, their span's
    start (m) and index; the modes acting on span j are ``base[j] : base[j] + nm``;
    ``sine``: separate spans, phi_n = sin(kn[n] s), from the rotation recurrence (round-off
    ~ n eps); otherwise global modes ``coef`` (nq, J, 4) at wavenumbers ``kq``
    (continuous_modes). ``fac``: 1 / modal mass. ``phi`` scratch (len(on) x nm); outputs
    dy, w, wd, R. ``opened[s]``: spring s is off the rail (its total tension is zero: its dynamic
    tension is minus its static one, ``S0`` its static compression).
    """
    for i in range(x0.size):
        w[i] = r[i]
        wd[i] = v * rx[i]
        R[i] = R0[i]
    for a in range(on.size):
        ci = on[a]
        xs = x0[ci] + v * t - start[a]  # local position on the span (m)
        b0 = 2 * nd + base[span[a]]
        sw = 0.0
        swd = 0.0
        swx = 0.0
        if sine:
            arg = kn[0] * xs
            s1, c1 = np.sin(arg), np.cos(arg)
            sn, cn = s1, c1
            for n in range(nm):
                qn = y[b0 + n]
                phi[a, n] = sn
                sw += sn * qn
                swd += sn * y[b0 + nq + n]
                swx += cn * kn[n] * qn
                sn, cn = sn * c1 + cn * s1, cn * c1 - sn * s1
        else:
            for n in range(nm):
                i = base[span[a]] + n
                kk = kq[i]
                cf = coef[i, span[a]]
                sk, ck = np.sin(kk * xs), np.cos(kk * xs)
                e1 = np.exp(-kk * xs)
                e2 = np.exp(-kk * (L - xs))
                ph = cf[0] * sk + cf[1] * ck + cf[2] * e1 + cf[3] * e2
                phx = kk * (cf[0] * ck - cf[1] * sk - cf[2] * e1 + cf[3] * e2)
                qn = y[b0 + n]
                phi[a, n] = ph
                sw += ph * qn
                swd += ph * y[b0 + nq + n]
                swx += phx * qn
        w[ci] += sw
        wd[ci] += swd + v * swx
    for i in range(nd):
        dy[i] = y[nd + i]
        dy[nd + i] = 0.0
    for s in range(Bi.shape[0]):
        e = 0.0
        ed = 0.0
        for j in range(4):
            e += Bv[s, j] * y[Bi[s, j]]
            ed += Bv[s, j] * y[nd + Bi[s, j]]
        if sc[s] >= 0:
            e -= w[sc[s]]
            ed -= wd[sc[s]]
        T = S0[s] if opened[s] else k[s] * e + c[s] * ed
        for j in range(4):
            dy[nd + Bi[s, j]] -= Bv[s, j] * T
        if sc[s] >= 0:
            R[sc[s]] -= T
    for i in range(nd):
        dy[nd + i] /= M[i]
    o = 2 * nd
    for i in range(nq):
        dy[o + i] = y[o + nq + i]
        dy[o + nq + i] = -c2[i] * y[o + nq + i] - w2[i] * y[o + i]
    for a in range(on.size):
        f = R[on[a]]
        i0 = base[span[a]]
        for n in range(nm):
            dy[o + nq + i0 + n] -= fac[i0 + n] * f * phi[a, n]


def _rayleigh(bridge):
    if hasattr(bridge, "rayleigh"):
        return bridge.rayleigh()
    return 0.0, 0.0


# --------------------------------------------------------------------------- solve
def solve(vehicle, bridge, speed, profile, t, modes=40, rtol=1e-9, method="DOP853"):
    """Integrate a crossing and sample it at the times ``t`` (s, sorted, t[0] >= 0).

    Returns channels: ``t``; ``span{j}.mid.disp|vel|acc`` (j from 1); ``{body}.disp``
    (m) and ``{body}.pitch`` (rad, pitching bodies); ``car{k}.x`` (track position of
    carriage k's mass centre, cars with bodies); ``contact{c}.disp`` (m, bridge +
    roughness under it) and ``contact{c}.force`` (N, pressing down, static included).
    Accelerations are the right-hand side at the sample times. ``profile`` is any
    object with ``profile(x)`` and ``profile.slope(x)`` (None for a smooth track).

    ``rtol`` (default 1e-9) with ``atol`` scaled per state (:meth:`Model.tolerances`).
    Cost: DOP853's step is stability-limited by the top mode, h ~ 4.7 / w_N (about
    1e-4 s for 40 modes of a 25 m span), so the run time grows with modes^2 and the
    duration. A Rayleigh-damped bridge makes the top modes strongly overdamped
    (real eigenvalue ~ -a1 w_N^2, ~ -6e5 /s for 2 % on the Case 1 span with 40 modes):
    use fewer modes there, or ``method="Radau"``.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size == 0 or t[0] < 0 or np.any(np.diff(t) < 0):
        raise ValueError("t must be a non-empty sorted 1-D array of times >= 0")
    mdl = Model(vehicle, bridge, speed, profile, modes)
    atol = mdl.tolerances(float(t[-1]), rtol)
    Y = np.empty((t.size, mdl.n_state))
    seg_of = np.empty(t.size, dtype=int)
    segs = []
    y = mdl.initial_state()
    for ta, tb, seg, sel in pieces(mdl, t, segs, seg_of):
        if tb <= ta:
            Y[sel] = y
            continue
        te = np.unique(np.append(t[sel], tb))
        sol = solve_ivp(lambda tt, yy: mdl.evaluate(tt, yy, seg)[0], (ta, tb), y, method=method,
                        t_eval=te, rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed on [{ta}, {tb}]: {sol.message}")
        Y[sel] = sol.y.T[np.searchsorted(te, t[sel])]
        y = sol.y[:, -1]
    return _channels(mdl, t, Y, seg_of, segs)


def pieces(mdl, t, segs, seg_of):
    """The time axis cut at every instant a contact crosses a span end: per piece (ta, tb, its frozen
    contact-span assignment, the indices of the samples t in it); ``segs`` and ``seg_of`` (each sample's
    piece) are filled as it goes."""
    t_end = float(t[-1])
    cuts = np.concatenate([[0.0], mdl.events(t_end), [t_end]]) if t_end > 0 else np.array([0.0, 0.0])
    for i in range(len(cuts) - 1):
        ta, tb = cuts[i], cuts[i + 1]
        seg = mdl.segment(0.5 * (ta + tb))
        segs.append(seg)
        last = i == len(cuts) - 2
        sel = np.flatnonzero((t >= ta) & ((t <= tb) if last else (t < tb)))
        seg_of[sel] = i
        yield ta, tb, seg, sel


def _channels(mdl, t, Y, seg_of, segs, opened=None):
    """The output channels at the samples; ``opened``: each sample's open springs (flight_reference)."""
    nt = t.size
    acc = np.empty((nt, mdl.nq))
    W = np.empty((nt, mdl.nc))
    R = np.empty((nt, mdl.nc))
    for i in range(nt):
        if opened is not None:
            mdl.opened[:] = opened[i]
        dy, W[i], R[i] = mdl.evaluate(t[i], Y[i], segs[seg_of[i]])
        acc[i] = dy[2 * mdl.nd + mdl.nq :]
    nd, nq = mdl.nd, mdl.nq
    q, qd = Y[:, 2 * nd : 2 * nd + nq], Y[:, 2 * nd + nq :]
    out = {"t": t.copy()}
    for j in range(mdl.J):
        out[f"span{j + 1}.mid.disp"] = q @ mdl.mid[j]
        out[f"span{j + 1}.mid.vel"] = qd @ mdl.mid[j]
        out[f"span{j + 1}.mid.acc"] = acc @ mdl.mid[j]
    for i, (name, kind) in enumerate(mdl.dofs):
        out[f"{name}.{kind}"] = Y[:, i].copy()
    veh = mdl.vehicle
    for k in sorted({b.car for b in veh.bodies}):
        parts = [b for b in veh.bodies if b.car == k]
        xc = sum(b.mass * b.x for b in parts) / sum(b.mass for b in parts)
        out[f"car{k}.x"] = xc + mdl.v * t
    for c, ct in enumerate(veh.contacts):
        out[f"{ct.name}.disp"] = W[:, c].copy()
        out[f"{ct.name}.force"] = R[:, c].copy()
    return out


# --------------------------------------------------------------------------- Fryba
def fryba_midspan(P, v, bridge, t, modes=200):
    """Midspan deflection (m, positive up: negative) of one undamped simply supported
    span under a constant force P (N, pressing down) entering at t = 0 at speed v.

    Fryba (1972, "Vibration of solids and structures under moving loads", Sec. 1.2)::

        w(L/2, t) = -w0 sum_n sin(n pi/2) / (n^2 (n^2 - a^2)) [sin(n W t) - (a/n) sin(w_n t)]

    for 0 <= t <= L/v, with W = pi v / L, w_n = n^2 w_1, w_1 = (pi/L)^2 sqrt(EI/m),
    a = W / w_1 and w0 = 2 P L^3 / (pi^4 EI) (~ P L^3 / (48.7 EI)). Derivation: the
    modal equation ``q_n'' + w_n^2 q_n = -(2P/(mL)) sin(n W t)`` from rest has
    ``q_n = -(2P/(mL)) [sin(n W t) - (n W / w_n) sin(w_n t)] / (w_n^2 - n^2 W^2)``, and
    2P/(mL) / (w_n^2 - n^2 W^2) = w0 / (n^2 (n^2 - a^2)). After the force leaves
    (t > T = L/v) each mode vibrates freely from q_n(T), q_n'(T):
    ``q_n = q_n(T) cos w_n (t-T) + q_n'(T)/w_n sin w_n (t-T)``. At resonance
    (n W = w_n) the limit ``q_n = -(2P/(mL)) (sin w_n t - w_n t cos w_n t) / (2 w_n^2)`` is used.
    """
    t = np.asarray(t, dtype=float)
    L, m, EI = float(bridge.span_length), float(bridge.mass_per_length), float(bridge.EI)
    n = np.arange(1, modes + 1, dtype=float)
    wn = (n * np.pi / L) ** 2 * np.sqrt(EI / m)
    Om = n * np.pi * v / L
    f = 2.0 * P / (m * L)
    T = L / v

    def forced(tt):
        tt = np.asarray(tt, dtype=float)[..., None]
        den = wn**2 - Om**2
        res = np.abs(den) < 1e-10 * wn**2
        den = np.where(res, 1.0, den)
        q = np.where(res, (np.sin(wn * tt) - wn * tt * np.cos(wn * tt)) / (2 * wn**2),
                     (np.sin(Om * tt) - Om / wn * np.sin(wn * tt)) / den)
        qd = np.where(res, tt * np.sin(wn * tt) / 2, Om * (np.cos(Om * tt) - np.cos(wn * tt)) / den)
        return -f * q, -f * qd

    qT, qdT = forced(T)
    q_on, _ = forced(np.minimum(t, T))
    tau = np.maximum(t - T, 0.0)[..., None]
    q_off = qT * np.cos(wn * tau) + qdT / wn * np.sin(wn * tau)
    q = np.where((t <= T)[..., None], q_on, q_off)
    return q @ np.sin(n * np.pi / 2)
