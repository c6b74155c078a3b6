"""The hand-coded engine: beam FE bridge + linear vehicle, coupled at the moving contacts.

Unknowns ``x = [bridge, vehicle]``: the bridge's free FE DOFs (or, with a modal cut-off, the modal coordinates of its
modes below it), then the vehicle DOFs of :mod:`vbcs_mb.vehicle.matrices`. M, C, K are constant and banded; the moving
contacts enter as forces (:mod:`vbcs_mb.engines.coupling`), the contact springs by the contact law
(:mod:`vbcs_mb.engines.contact`: a wheel may lift off; its flights are logged). Settings (scenario section
``[handcoded]``): ``integrator`` and ``modal_cutoff_hz`` ("auto": :mod:`.modes`); ``output.stations``: :mod:`.stationrows`.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.linalg as sl
import scipy.sparse as sp

from ..accuracy import check_step, floor3
from ..bridge.fe import assemble
from ..errors import DivergedError, StabilityError, VbcsError
from ..guard import Guard, roughness_bound, static_scale
from ..setup import Setup
from ..vehicle.matrices import vehicle_system
from ..vehicle.statics import static_start
from . import banded as bd
from . import contact, jit, stationrows
from .warm import first_run_in_python
from .base import channel_names
from .coupling import ContactEvents, RoughnessTable, contact_forces, make_coupling, trailing
from .integrators import INTEGRATORS, BandedSystem
from .modes import _span_modes, blocks, cutoff
from .stability import contact_stiffening, critical_omegas, modal_damping
from .stepping import ADVANCE, CENTRAL_DIFFERENCE, CHEN_RICLES, fill_row

COMPILED = {"central_difference": CENTRAL_DIFFERENCE, "cr": CHEN_RICLES}  # integrators with a compiled loop

GUARD_EVERY = 32  # steps between the engine's own divergence checks
# the bisections of a build's highest modes, batched (8 ms), once per set of damping ratios (a verified run's builds)
_critical_omegas = functools.lru_cache(maxsize=256)(lambda zs: tuple(critical_omegas(zs)))


class BridgeBasis:
    """The bridge's unknowns: every free FE DOF, or the FE modes up to a cut-off frequency.

    Modes are computed per independent block (each separate span, or the whole continuous beam), so ``Phi`` is
    block-diagonal and physical DOF d depends only on the modes ``mlo[d]:mhi[d]`` of its own span."""

    def __init__(self, beam, cutoff_hz: float):
        self.beam = beam
        M, K = beam.M.toarray(), beam.K.toarray()
        a0, a1 = beam.spec.rayleigh()
        self.modal = cutoff_hz > 0
        if self.modal:
            cols, lams = [], []
            self.mlo, self.mhi = np.zeros(beam.n, np.int64), np.zeros(beam.n, np.int64)
            for d in self._blocks():
                Kd, Md = np.ascontiguousarray(K[np.ix_(d, d)]), np.ascontiguousarray(M[np.ix_(d, d)])
                lam, phi = _span_modes(Kd.tobytes(), Md.tobytes(), len(d))
                keep = np.sqrt(np.maximum(lam, 0.0)) <= 2 * np.pi * cutoff_hz
                keep[0] = True
                full = np.zeros((beam.n, keep.sum()))
                full[d] = phi[:, keep]
                m0 = sum(c.shape[1] for c in cols)
                self.mlo[d], self.mhi[d] = m0, m0 + keep.sum()
                cols.append(full)
                lams.append(lam[keep])
            self.Phi, lam = np.hstack(cols), np.concatenate(lams)
            self.M, self.K = np.eye(len(lam)), np.diag(lam)
            self.omega = np.sqrt(np.maximum(lam, 0.0))
        else:
            self.Phi = np.zeros((0, 0))
            self.mlo = self.mhi = np.zeros(0, np.int64)
            self.M, self.K = M, K
            self.omega = None  # computed on demand (the full FE model: hundreds of modes)
        self.C = a0 * self.M + a1 * self.K
        self.n = self.M.shape[0]

    def _blocks(self):
        return blocks(self.beam)

    def physical(self, q):
        return self.Phi @ q if self.modal else q

    def operator(self, x) -> np.ndarray:
        """Dense (len(x), n) map from the bridge unknowns to the deflection at track positions x."""
        interp = self.beam.interpolation(np.asarray(x, dtype=float))
        return np.ascontiguousarray(interp @ self.Phi) if self.modal else interp.toarray()


class HandcodedEngine:
    name = "handcoded"

    def __init__(self, setup: Setup, integrator: str = "central_difference", modal_cutoff_hz="auto"):
        self.setup = setup
        self.python = first_run_in_python(setup, integrator, COMPILED.get(integrator))
        self._contact_forces, self._fill_row = jit.impl(contact_forces), jit.impl(fill_row)
        self.integrator_name = integrator
        self.cutoff_hz, self._auto_cutoff = cutoff(modal_cutoff_hz, setup), modal_cutoff_hz == "auto"
        self.beam = assemble(setup.bridge)
        self.basis = BridgeBasis(self.beam, self.cutoff_hz)
        self.vs = vehicle_system(setup.vehicle)
        nb, nv = self.basis.n, self.vs.n
        self.nb, self.n = nb, nb + nv
        blk = lambda A, B: sp.block_diag([A, B]).toarray()  # noqa: E731
        M, C, K = blk(self.basis.M, self.vs.M), blk(self.basis.C, self.vs.C), blk(self.basis.K, self.vs.K)
        kd = max(bd.bandwidth(M), bd.bandwidth(C), bd.bandwidth(K))
        self.system = BandedSystem(bd.band(M, kd), bd.band(C, kd), bd.band(K, kd), self._force, ContactEvents(self))
        self.channel_names = channel_names(setup)
        if integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator '{integrator}', expected one of {sorted(INTEGRATORS)}")
        self.critical_dt = None
        if integrator == "central_difference":
            self.critical_dt = self._check_central_difference()
        self.accuracy_dt = check_step(setup, self.name, integrator)  # a step too coarse for 0.5 %: refused
        self._prepare_coupling()
        self._prepare_sampling()
        self.integrator = INTEGRATORS[integrator](self.system, setup.dt)
        self.t, self.k, self._sampled = 0.0, 0, -1  # _sampled: the step whose row ``_row`` holds (-1: none)
        u0 = np.zeros(self.n)
        r0 = self.rough.evaluate(self.vs.contact_x)[0]  # the profile as the steps see it (averaged)
        u0[nb:] = static_start(self.vs, r0)
        with jit.plain_python(integrator in COMPILED):  # the start's calls, once: a compiled loop steps on
            self._contact_forces = jit.impl(contact_forces)
            self.state = self.integrator.start(0.0, u0, np.zeros(self.n))
            c = self.coupling
            jit.impl(contact.init)(c.law, c.sc, c.cbuf, 0.0)
        self._contact_forces = jit.impl(contact_forces)
        self._guard = Guard(self.channel_names, setup.bridge, roughness_bound(setup), static_scale(setup))
        self._decks = {}
        self._prepare_compiled()

    # --- construction -------------------------------------------------------------
    def _modes(self):
        """(w, z) of every mode of the system: the bridge's (Rayleigh damping) and the vehicle's
        (undamped shapes, their modal damping)."""
        b, vs = self.basis, self.vs
        a0, a1 = self.setup.bridge.rayleigh()
        wb = b.omega if b.omega is not None else np.sqrt(np.maximum(sl.eigh(b.K, b.M, eigvals_only=True), 0.0))
        w, z = [wb], [modal_damping(wb, a0, a1)]
        vert = [i for i, d in enumerate(vs.dof_names) if not d.endswith(".x")]
        if vert:
            Mv, Kv, Cv = (A[np.ix_(vert, vert)] for A in (vs.M, vs.K, vs.C))
            lam, phi = sl.eigh(Kv, Mv)
            wv = np.sqrt(np.maximum(lam, 0.0))
            w.append(wv)
            z.append(np.einsum("ij,ik,kj->j", phi, Cv, phi) / (2 * np.maximum(wv, 1e-300)))
        return np.concatenate(w), np.concatenate(z)

    def _check_central_difference(self) -> float:
        """The critical step of the scheme as implemented, over every mode (what the wheel contacts add to
        w^2 included: :func:`~.stability.contact_stiffening`); refuse a larger dt."""
        dt = self.setup.dt
        w, z = self._modes()
        extra = contact_stiffening(self.vs, self.basis, self.beam, self.setup.bridge)
        wc = np.sqrt(w * w + extra)  # Weyl: each ordered eigenvalue rises by at most what the contacts add
        z = np.where(wc > 0, z * w / np.maximum(wc, 1e-300), z)  # the same damping coefficient 2 z w
        w = wc
        top = np.argsort(w)[-5:]  # the scheme's limit w dt < 2 does not depend on z: the highest modes bind
        omegas = dict(zip(top, _critical_omegas(tuple(float(z[i]) for i in top))))
        crits = np.array([omegas[i] / w[i] if w[i] > 0 else np.inf for i in top])
        i = int(top[np.argmin(crits)])
        crit = float(crits.min())
        if not dt < crit:  # a NaN limit (a NaN mode) is no licence either
            err = StabilityError(
                f"central difference is unstable at dt = {dt:g} s: the highest mode ({w[i] / (2 * np.pi):.0f} Hz, "
                f"damping ratio {z[i]:.3g}) needs dt <= {floor3(crit * (1 - 1e-9)):.3g} s; use handcoded.integrator = \"cr\" or "
                + (f"\"newmark\", or run.dt <= {floor3(crit * (1 - 1e-9)):.3g} s (the wheel contacts stiffen the kept modes)" if self._auto_cutoff
                   else "\"newmark\", or handcoded.modal_cutoff_hz = \"auto\""))
            err.advised = floor3(crit * (1 - 1e-9))
            raise err
        return crit

    def _prepare_coupling(self):
        s, vs, b = self.setup, self.vs, self.beam
        sp_ = s.bridge
        margin = 1.0 + s.v_max * s.dt * 4
        self.rough = RoughnessTable(s.profile, -s.vehicle.length - margin, s.travelled(s.t_end) + margin,
                                    travel=s.v_max * s.dt)  # averaged over a step's (longest) travel
        nc = len(vs.static_loads)
        self.fext, self.w, self.wd, self.R = self._FX = np.zeros((4, nc))  # one array for the compiled loop
        self._cxdof = np.where(vs.contact_xdof >= 0, vs.contact_xdof + self.nb, -1)
        Bi, Bv = vs.sparse_rows()
        bb = self.basis
        self.coupling = make_coupling(
            self.nb, vs.contact_x, self._cxdof, s.law.table(),
            np.array([sp_.pitch, sp_.span_length, sp_.elements_per_span, sp_.spans, b.h], dtype=float),
            np.where(b.elem_dofs < b.n, b.elem_dofs, -1), bb.Phi, bb.mlo, bb.mhi, bool(bb.modal),
            np.array([self.rough.x0, self.rough.dx]), self.rough.r, self.rough.rx, Bi, Bv,
            vs.spring_contact, vs.spring_k, vs.spring_c, vs.static_loads, vs.spring_static, s.contact_law,
            np.array([c.load for c in s.vehicle.contacts], dtype=float), *trailing(vs, self.nb))

    # --- the force function f(t, x, v) --------------------------------------------
    def contact_positions(self, t=None):
        """Track positions (m) of the contacts at time t (default: now)."""
        t = self.t if t is None else t
        q = self.state.u
        has = self._cxdof >= 0
        return self.vs.contact_x + self.setup.law.position(t) + np.where(has, q[np.maximum(self._cxdof, 0)], 0.0)

    def _force(self, t, x, v, out, w=None, wd=None, R=None):
        self._contact_forces(self.coupling, t, x, v, self.fext, self.w if w is None else w, self.wd if wd is None else wd,
                       self.R if R is None else R, out)
        if self._car_forces_on:
            out[self._car_xdof_ok] += self.car_f[self._car_has_x]

    # --- stepping and the Engine interface ---------------------------------------
    def step(self) -> None:
        k = self.k = self.k + 1
        self.t = k * self.setup.dt
        if self._method is None:
            self.integrator.step(self.state, self.t)
            if k % GUARD_EVERY == 0:
                self._check()
            return
        if self._step1 is None:
            from . import stepcall  # the step-by-step calls: not imported by a run in blocks (~5 ms)

            stepcall.attach(self)
        bad = self._step1(self._pack, k - 1, GUARD_EVERY)  # one compiled call (.stepcall), checked as advance checks
        self._sampled = k  # the call sampled the step's row too: sample() returns it
        if bad >= 0:
            self._check()

    def advance(self, n: int, out) -> None:
        """Take ``n`` steps, writing [t, sampled channels] after step i into ``out[i]`` ((n, 1 + channels), the run's
        rows); the same results as ``n`` times ``step()`` and ``sample()`` (bit for bit), in one compiled call for
        central differences and Chen-Ricles. A step that fails raises as ``step()`` does (the state is the failing
        step's), the error's ``steps`` saying how many rows are good."""
        if self._method is None or not out.flags.c_contiguous:
            for i in range(n):
                try:
                    self.step()
                except VbcsError as e:
                    e.steps = i
                    raise
                out[i, 0], out[i, 1:] = self.t, self.sample()
            return
        rows = out if self._stations is None else np.empty((n, self._step_row.shape[1]))  # stations: wide rows
        done, bad = self._advance(self.k, n, self.setup.dt, self._S, self.coupling, self._fx(),
                                  self._bands, self._smp, rows, True, self._limits, GUARD_EVERY)
        if self._stations is not None:  # the output rows from the wide ones
            out[:done] = self._stations.rows(rows[:done])
        self.k += done
        self.t = self.k * self.setup.dt
        if bad >= 0:
            try:
                self._check()
            except DivergedError as e:
                e.steps = done - 1
                raise

    def _fx(self):
        return self._fx_on if self._car_forces_on else self._fx_off

    def _prepare_compiled(self):
        """The compiled loop's arguments (:mod:`.stepping`), views of the engine's own arrays."""
        self._method = COMPILED.get(self.integrator_name)
        if self._method is None:
            return
        st, it, sy = self.state, self.integrator, self.system
        self._S = S = np.zeros((7, self.n))  # the loop's state: the engine's u, v, a (Chen-Ricles' alpha a) its rows
        S[:3] = st.u, st.v, st.a
        st.u, st.v, st.a = S[:3]
        if self._method == CHEN_RICLES:
            S[3], st.extra["alpha_a"] = st.extra["alpha_a"], S[3]
        cd = self._method == CENTRAL_DIFFERENCE  # its products in compressed rows (f1: the factor's other rows)
        SPI, SPX, f1 = bd.sparse_step(sy.M, sy.C, sy.K, it.Ef, self.setup.dt) if cd else (*bd.NO_ROWS, it.Mf)
        bands = (sy.C, sy.K, sy.M, f1, f1 if cd else it.Df)  # all of one bandwidth (the engine's kd)
        self._bands = tuple(np.ascontiguousarray(np.stack([getattr(b, f) for b in bands])) for f in ("ab", "lo", "hi"))
        self._bands += (SPI, SPX)
        self._smp = (self._midc, self._body_dofs, self._car_x0, self._car_dof)
        self._step_row = np.empty((1, 1 + self._row.size))  # step(): [t, channels] of its step (stations: wide)
        self._limits = self._guard.limits if self._stations is None else self._stations.limits(self._guard.limits)
        self._row = self._step_row[0, 1:]
        self._fx_off = (self._FX, np.zeros(0, np.int64), np.zeros(0))  # no carriage forces
        self._fx_on = (self._FX, self._car_xdof_ok, self._car_on)
        self._pack = self._step1 = self._predict1 = None  # the step-by-step calls (.stepcall), at the first use
        # zero steps: loads the compiled loop (from numba's cache) now, as part of the build, not the stepping
        self._advance = jit.impl(ADVANCE[self._method])
        self._advance(0, 0, self.setup.dt, self._S, self.coupling, self._fx(), self._bands, self._smp,
                      self._step_row, False, self._limits, 0)
        if jit._compiled_only and not self.python:  # a paced loop: its step-by-step calls now too, not at step 1
            from . import stepcall

            stepcall.attach(self)

    def _check(self) -> None:
        v = self._guard.first_violation(self.sample()[None, :])
        if v is not None:
            raise DivergedError(self._guard.message(self.t, v[1], v[2]) + f"; likely cause: {self.diagnose()}")

    def diagnose(self) -> str:
        if not np.isfinite(self.rough.r).all() or not np.isfinite(self.rough.rx).all():
            return "the roughness profile is not finite (check roughness.file)"
        if not np.isfinite(self.fext).all():
            return "an injected contact force is not finite"
        return (f"a step of dt = {self.setup.dt:g} s too large for the model ({self.integrator_name}); "
                f"reduce run.dt or check the vehicle's stiffnesses")

    def describe(self) -> dict:
        return {"engine": self.name, "integrator": self.integrator_name, "modal_cutoff_hz": self.cutoff_hz,
                "bridge_unknowns": self.nb, "vehicle_dofs": self.vs.n, "critical_dt": self.critical_dt,
                "accuracy_dt": None if np.isinf(self.accuracy_dt) else self.accuracy_dt}

    def contact_state(self):
        return self.w.copy(), self.wd.copy(), self.contact_positions()

    def contact_forces(self) -> np.ndarray:
        """Current contact forces (N, pressing down, weight and injected forces included)."""
        return self.R.copy()

    def flights(self) -> dict:
        """The contacts' loss of contact so far (:func:`~.contact.flight_log`)."""
        return contact.flight_log(self.coupling.cs, [c.name for c in self.setup.vehicle.contacts], self.t)

    def predict_contacts(self):
        """(w, w_dot) of every contact at the end of the next step, before its forces are known."""
        if self._method is not None:  # a compiled loop (Newmark has none)
            if self._step1 is None:
                from . import stepcall

                stepcall.attach(self)
            if self._predict1 is not None:  # not the plain-Python first run: one call, into the pack's W
                self._predict1(self._pack, self.t + self.setup.dt)
                return self._pack_W[0].copy(), self._pack_W[1].copy()
        u1, v1 = self.integrator.predict(self.state)
        w, wd, R = np.empty_like(self.w), np.empty_like(self.w), np.empty_like(self.w)
        self._force(self.t + self.setup.dt, u1, v1, np.empty(self.n), w, wd, R)
        return w, wd

    def set_contact_forces(self, f) -> None:
        """Extra forces (N, pressing down) at the contacts from the next step on; the current
        contact forces (``contact_forces``, the sampled ``contact{c}.force``) include them at once."""
        f = np.asarray(f, dtype=float)
        self.R += f - self.fext
        self.fext[:] = f
        self._sampled = -1  # the sampled contact forces changed

    def deck_deflection(self, x) -> np.ndarray:
        """Bridge deflection (m, up) at track positions x now; 0 off the spans."""
        x = np.asarray(x, dtype=float)
        key = (x.shape, x.tobytes())
        op = self._decks.get(key)
        if op is None:
            op = self._decks[key] = self.basis.operator(x.ravel())
        return (op @ self.state.u[: self.nb]).reshape(x.shape)

    def car_state(self):
        """Longitudinal deviation (m) and its rate (m/s) of each carriage (1..n) from the prescribed motion."""
        st, d = self.state, self._car_dof_all
        has = d >= 0
        return np.where(has, st.u[np.maximum(d, 0)], 0.0), np.where(has, st.v[np.maximum(d, 0)], 0.0)

    def set_car_forces(self, f) -> None:
        """Longitudinal forces (N, forward) on the carriages from the next step on; the leader ignores its own."""
        self.car_f[:] = f
        self._car_on[:] = self.car_f[self._car_has_x]  # the compiled step's buffer, and its switch (ctl)
        self._ctl[0] = self._car_forces_on = bool(np.any(self._car_on))

    def close(self) -> None:
        pass

    # --- sampling -------------------------------------------------------------------
    def _prepare_sampling(self):
        s, v = self.setup, self.setup.vehicle
        self._mid = self.basis.operator(s.bridge.midspans())
        self._law = s.law  # the carriages' prescribed travel s(t) in the car{k}.x channels
        idx = {name: i for i, name in enumerate(self.vs.dof_names)}
        rows = []
        for b in v.bodies:
            rows.append(self.nb + idx[f"{b.name}.y"])
            if b.pitches:
                rows.append(self.nb + idx[f"{b.name}.theta"])
        self._body_dofs = np.array(rows, dtype=np.int64)
        cars = [k for k in range(1, v.n_cars + 1) if any(b.car == k for b in v.bodies)]
        self._car_x0 = np.array([v.car_centre(k) for k in cars])
        self._car_dof = np.array([self.nb + idx[f"car{k}.x"] if f"car{k}.x" in idx else -1 for k in cars],
                                 dtype=np.int64)
        self._row = np.empty(len(self.channel_names))
        all_dofs = np.array([self.nb + idx[f"car{k}.x"] if f"car{k}.x" in idx else -1
                             for k in range(1, v.n_cars + 1)], dtype=np.int64)
        self._car_dof_all = all_dofs
        self.car_f = np.zeros(v.n_cars)
        self._car_has_x = all_dofs >= 0
        self._car_xdof_ok = all_dofs[self._car_has_x]
        self._car_forces_on = False
        self._car_on, self._ctl = np.zeros(self._car_xdof_ok.size), np.zeros(1, np.int64)
        self._stations = stationrows.StationRows.attach(self) if s.stations else None
        self._midc = bd.compressed_rows(self._mid)  # fill_row's midspans: the operator's nonzeros

    def sample(self) -> np.ndarray:
        """The channels now (a buffer the next call overwrites); after a compiled ``step()``, the row it sampled."""
        if self._sampled != self.k:
            u, v, a = self.state.u, self.state.v, self.state.a
            fill = self._fill_row if self.k or self._method is None else jit.once(self._fill_row)  # the start's row
            fill(self._row, self._midc, u, v, a, self._body_dofs, self._car_x0, self._car_dof, self._law.at(self.t),
                 self.w, self.R)
            self._sampled = self.k
        return self._row if self._stations is None else self._stations.narrow(np.array([self.t]), self._row[None])[0]
