"""The multibody engine: vehicle and bridge as one Exudyn system, stepped one step at a time.

Design ("ANCF + staggered contact exchange", docs/exudyn.md):

- Bridge: ``ObjectANCFCable2D`` chains (:mod:`.exudyn_bridge`); Rayleigh damping
  ``a0 M + a1 K`` as the cables' strain-rate damping (a1) plus a constant ``a0 M``
  damping matrix (the cable's consistent mass matrix) on an ``ObjectGenericODE2``.
- Vehicle: rigid bodies, vertical Cartesian spring-dampers between the geometric
  attachment points and massless wheel points on the track (:mod:`.exudyn_vehicle`),
  preloaded with the forces of an Exudyn static solve on rigid smooth ground, so the
  start is the static equilibrium and coordinates are measured from it.
- Contact: between two steps the engine prescribes every
  wheel point's position, ``w = bridge deflection + roughness`` at the contact's
  track position for the end of the step, and loads the cable elements under the
  contacts with the contact forces (Hermite-consistent generalised forces, one
  ``forceVector`` update). Both are predicted to the end of the step from the current
  state by a second-order Taylor step (q + dt q' + dt^2/2 q''); at dt = 1 ms the
  exchange error is below the integrator's (Case 1: midspan RMSD 4e-4 against modal
  superposition, the same as a moving force without any exchange). The explicit
  exchange is stable for suspension stiffnesses up to ~1e9 N/m per wheel at dt = 1 ms.
  Contacts off the spans (approach, gaps, exit) ride on rigid ground plus roughness. The
  contact law (``[contact] law``, unilateral by default) acts on the predicted spring forces,
  or inside Exudyn's Newton iteration (``exudyn.contact``, :mod:`.exudyn_contact`).
- Time integration: Exudyn's generalized-alpha (spectral radius 0.9, index 3), fixed
  step, modified Newton, driven step by step through ``MainSolverImplicitSecondOrder``
  (bit-identical to ``SolveDynamic``). Settings (scenario section ``[exudyn]``):
  ``newton_tolerance``, ``spectral_radius``, ``contact``.
- Start: at rest in static equilibrium on the roughness under the wheels at t = 0
  (zero on smooth ground), bridge undeformed; initial accelerations zero.

Positions: contact c is at ``vehicle.contacts[c].x + X_k(t)`` where ``X_k`` is the x
displacement of its carriage's main body (``v t`` exactly for carriage 1, plus the
coupler-driven deviation for the others). Outputs follow
:func:`~vbcs_mb.engines.base.channel_names`: displacements up, from static
equilibrium on rigid smooth ground; contact forces pressing down, weight included.
The exchange between steps is compiled (:mod:`.exudyn_exchange`). Newton: one iteration a step
nearly always (the Jacobian refreshed when a step needs a second), its convergence test on every
8th step only (:class:`.exudyn_solver.NewtonCheck`; every step when Exudyn's own contact acts).
Measured (Case 2, 80 wheels, 250 elements, dt = 1 ms, 2-core EPYC at load 1-2): ~540 us of CPU a
step, of which ~245 us one residual evaluation (1.13 a step), ~65 us the sparse solve, ~70 us Python
and exchange (docs/performance.md).
"""

from __future__ import annotations

import numpy as np

from ..bridge.geometry import hermite, locate
from ..errors import ModelError, VbcsError
from ..guard import displacement_bound, roughness_bound
from . import contact
from . import exudyn_exchange as xc
from .base import channel_names
from .exudyn_bridge import add_bridge
from .exudyn_contact import check_exchange, law_forces
from .exudyn_stations import ExudynStations
from .exudyn_solver import ExudynDiverged, ExudynSolverError, NewtonCheck, _Quiet, _settings  # noqa: F401 - re-exported
from .exudyn_vehicle import K_TIE, K_TIE_X, TAU_TIE, add_vehicle, static_state


class ExudynEngine:
    """Vehicle-bridge crossing in Exudyn; see the module docstring and :class:`~vbcs_mb.engines.base.Engine`."""

    name = "exudyn"

    def __init__(self, setup, newton_tolerance: float = 1e-6, spectral_radius: float = 0.9, predictor: int = 2,
                 contact: str = "staggered"):
        import exudyn as exu

        from ..accuracy import check_step

        self.mode = contact  # how the contact law acts (staggered, monolithic: vbcs_mb/engines/exudyn_contact.py)
        check_step(setup, "exudyn", "exudyn")  # refuse a step too coarse for 1 % on this roughness
        self.exu = exu
        self.setup = setup
        self.channel_names = channel_names(setup)
        self.dt = float(setup.dt)
        self.v = float(setup.speed)  # at t = 0
        self.motion = setup.law  # the motion law s(t), v(t)
        self._mot = self.motion.table()
        self.predictor = int(predictor)  # order of the Taylor step predicting the exchange (0, 1, 2)
        self.newton_tol = float(newton_tolerance)
        self.spectral_radius = float(spectral_radius)
        self.k = 0
        self.t = 0.0
        prof = setup.profile
        veh = setup.vehicle
        self.law = setup.contact_law
        self._rough = prof is not None
        if self._rough:  # the profile as a step sees it: averaged over the contacts' travel in one step
            from .coupling import RoughnessTable

            margin = 1.0 + setup.v_max * self.dt * 4
            self._table = RoughnessTable(prof, -veh.length - margin, setup.travelled(setup.t_end) + margin,
                                         travel=setup.v_max * self.dt)
            self._r = lambda x: self._table.evaluate(x)[0]
        with _Quiet(exu):
            self._build(veh)
        self._extra = np.zeros(len(veh.contacts))
        self._sizes = []  # largest track / body displacement of the last steps (for failure messages)
        self._plan_exchange()
        self._read()

    # ---------------------------------------------------------------- building
    def _build(self, veh):
        exu, setup = self.exu, self.setup
        import exudyn.itemInterface as ei

        self.sc = exu.SystemContainer()
        mbs = self.mbs = self.sc.AddSystem()
        ground = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=mbs.AddNode(ei.NodePointGround()), coordinate=0))
        self.bridge = add_bridge(mbs, setup.bridge, ground)
        self.x0 = np.array([c.x for c in veh.contacts])
        r0 = np.asarray(self._r(self.x0), dtype=float) if self._rough else np.zeros(len(veh.contacts))
        preload, y0, th0 = static_state(veh, r0, lambda: _settings(exu, self.dt, setup.t_end))
        self.preload = preload
        mono = self.mode == "monolithic"
        self.vm = vm = add_vehicle(mbs, veh, self.v, ground, preload=preload if len(preload) else None,
                                   law_forces=self.law != "linear" and not mono,
                                   implicit_law=mono and self.law != "linear",
                                   prescribed=not self.motion.constant_speed)
        mbs.Assemble()
        self.bridge.finish(mbs)
        vm.finish(mbs)
        contacts = veh.contacts
        self.load = np.array([c.load for c in contacts])
        self.n_contacts = len(contacts)
        names = {s.name: i for i, s in enumerate(veh.springs)}
        cs = [names[s.name] for s in veh.springs if s.bottom in {c.name for c in contacts}]
        self.cs_C0 = -np.asarray(preload)[cs] if cs else np.zeros(0)  # static compression of contact springs
        self.static_loads = self.load + np.bincount(vm.cs_contact, self.cs_C0, minlength=self.n_contacts)
        self.carx = vm.contact_carx
        self._wheels = np.array(vm.wheel_list, dtype=np.int64)
        self._tie_f = np.zeros(2 * len(self._wheels))
        # midspans: element, shape functions
        self._mid_dofs, self._mid_S = self._deck_operator(setup.bridge.midspans())
        self._decks = {}
        self._stations = ExudynStations(setup, self.bridge, mbs) if setup.stations else None
        self.station_warnings = self._stations.warnings if self._stations is not None else []
        self._bound = displacement_bound(setup.bridge, roughness_bound(setup))
        # output channel plan
        self._body_y = vm.body_y
        plan = [[vm.body_y[i]] + ([vm.body_theta[i]] if b.pitches else []) for i, b in enumerate(veh.bodies)]
        self._body_out = np.array([j for p in plan for j in p], dtype=np.int64)  # disp (, pitch) per body
        cars = sorted(vm.car_x)
        self._car_centre = np.array([veh.car_centre(c) for c in cars])
        self._car_xidx = np.array([vm.car_x[c] for c in cars], dtype=np.int64)
        # start at rest in static equilibrium on the roughness under the wheels at t = 0
        if vm.wheel_nodes and np.any(r0 != 0.0):
            q = mbs.systemData.GetODE2Coordinates(configuration=exu.ConfigurationType.Initial)
            q[vm.wheel_y] = r0[self._wheels]
            q[vm.body_y] = y0
            q[vm.body_theta[vm.body_theta >= 0]] = th0[vm.body_theta >= 0]
            mbs.systemData.SetODE2Coordinates(q, configuration=exu.ConfigurationType.Initial)
        self.ss = _settings(exu, self.dt, setup.t_end, self.newton_tol, self.spectral_radius)
        self.solver = exu.MainSolverImplicitSecondOrder()
        try:
            self.solver.InitializeSolver(mbs, self.ss)
        except Exception as e:  # noqa: BLE001
            raise ModelError(f"Exudyn engine: the model could not be initialised ({type(e).__name__}: "
                             f"{str(e).splitlines()[0] if str(e) else ''})") from None
        self.solver.it.currentStepSize = self.dt
        self.solver.FinishStep(mbs, self.ss)
        # the convergence test on every 8th step (NewtonCheck); every step where Exudyn's own contact acts
        self._check = NewtonCheck(self.solver, mbs) if not mono else None

    # ---------------------------------------------------------------- exchange
    def _read(self):
        """Read the state at ``self.t``; evaluate the contacts now (outputs) and at t + dt (next inputs)."""
        sd = self._sd
        q, qd, qdd = self.q, self.qd, self.qdd = (sd.GetODE2Coordinates(), sd.GetODE2Coordinates_t(),
                                                   sd.GetODE2Coordinates_tt())
        b = self._buf
        xc.positions(q, qd, qdd, self.t, *self._pos_args)
        if self._rough:
            tab = self._table
            xc.roughness(b["x"], tab.x0, tab.dx, tab.r, tab.rx, b["r"], b["rx"])
        big = xc.contacts(q, qd, qdd, *self._con_args, self._extra, *self._con_out)
        # views of the buffers, made once (_plan_exchange): the buffers change only here
        np.subtract(b["F"][self.n_contacts:], self.load, out=self._Fs)
        self._now, self._next = self._views
        check_exchange(self, self._sF_now)
        self._sF_next[:] = self._sF_pred
        cs = self.contacts
        contact.observe(cs.law, cs.sc, cs.buf, self._sg_now, self._sF_now, self._views[0][0])
        (contact.commit if self.k else contact.init)(cs.law, cs.sc, cs.buf, self.t)
        self._sizes = (self._sizes + [big])[-3:]
        if not big < self._bound:
            raise ExudynDiverged(
                f"Exudyn engine: the solution diverged at t = {self.t:.4f} s (a displacement reached "
                f"{big:.3g} m); likely cause: {self._diagnose()}")

    def _plan_exchange(self):
        """Constants and buffers of the compiled exchange (:mod:`.exudyn_exchange`)."""
        vm, n, h, o = self.vm, self.n_contacts, self.dt, self.predictor
        self._h = np.array([h if o >= 1 else 0.0, 0.5 * h * h if o >= 2 else 0.0, h if o >= 2 else 0.0])
        self._carx = np.ascontiguousarray(self.carx, dtype=np.int64)
        sp = self.setup.bridge
        self._geo = np.array([sp.pitch, sp.span_length, sp.elements_per_span, sp.spans, self.bridge.le])
        i64 = lambda a: np.ascontiguousarray(a, dtype=np.int64)  # noqa: E731
        f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        self._cs = (i64(vm.cs_y), i64(vm.cs_theta), f64((vm.cs_theta >= 0) * vm.cs_offset), i64(vm.cs_wheel_y),
                    i64(vm.cs_contact), f64(self.cs_C0), f64(vm.cs_k), f64(vm.cs_c))
        self._body_y = i64(self._body_y)
        self.load = f64(self.load)
        self.x0 = f64(self.x0)
        self.bridge.dofs = i64(self.bridge.dofs)
        self.bridge.local_dofs = i64(self.bridge.local_dofs)
        self._mid_dofs, self._mid_S = i64(self._mid_dofs), f64(self._mid_S)
        self._buf = {k: np.zeros(2 * n) for k in ("x", "Xd", "r", "rx", "w", "wd", "F")}
        self._buf.update(on=np.zeros(2 * n, np.bool_), e=np.zeros(2 * n, np.int64), S=np.zeros((2 * n, 4)))
        ns = len(vm.cs_k)
        self._buf.update(Ft=np.zeros(n), sg=np.zeros(2 * ns), sF=np.zeros(2 * ns), dlt=np.zeros(ns))
        self.contacts = contact.make_state(self.law, vm.cs_contact, self.load)
        self._law = contact.law_code(self.law)
        self._top = np.zeros(len(self.mbs.GetObjectParameter(vm.top_load, "forceVector"))) if vm.top_load is not None \
            else None
        self._top_on = False
        self._misses = 0
        C0 = np.abs(np.asarray(self.cs_C0, dtype=float))
        self._sF_scale = np.maximum(C0, 1e-3 * (C0.max() if len(C0) else 0.0) + 1e-30)
        self._fb = np.zeros(self.bridge.n_coords)
        self._sd = self.mbs.systemData
        self._F, self._Fs = np.zeros(n), np.zeros(n)
        b = self._buf
        self._pos_args = (self._mot, self.dt, self._h, self._carx, self.x0, b["x"], b["Xd"])
        self._con_args = (self._h, b["x"], b["Xd"], b["r"], b["rx"], self._geo, self.bridge.dofs, self._cs,
                          self._body_y, self.load)
        self._con_out = (self._law, b["w"], b["wd"], b["on"], b["e"], b["S"], b["F"], b["Ft"], b["sg"], b["sF"],
                         b["dlt"])
        x, Xd, w, wd, on, e, S, F = (b[k] for k in ("x", "Xd", "w", "wd", "on", "e", "S", "F"))
        self._views = ((x[:n], w[:n], wd[:n], F[:n]), (x[n:], Xd[n:], w[n:], wd[n:], on[n:], e[n:], S[n:], self._Fs))
        self._sg_now, self._sF_now, self._sF_pred = b["sg"][:ns], b["sF"][:ns], b["sF"][ns:]
        self._tie_k = np.array([K_TIE_X, K_TIE, TAU_TIE])
        # Fs: the springs' predicted compression per contact (the law's); Fw: the connectors' predicted push
        # (the linear ones' when staggered, the law's when monolithic), which the wheel ties carry
        Fs, Fw = self._Fs, (self._Fs if self.mode == "monolithic" else b["Ft"])
        self._in_args = (Fs, Fw, x[n:], Xd[n:], w[n:], wd[n:], on[n:], e[n:], S[n:], self.bridge.local_dofs,
                         self._wheels, self.x0, self._tie_k, self._F, self._fb, self._tie_f)
        self._sF_next = np.zeros(ns)
        if self._rough and not (np.any(self._table.r != 0.0) or np.any(self._table.rx != 0.0)):
            self._rough = False  # smooth track: r = r' = 0 exactly, as the table would give
        self._mid = np.zeros(3 * len(self._mid_dofs))
        self._row_size = (self._mid.size + (self._stations.size if self._stations is not None else 0)
                          + self._body_out.size + self._car_xidx.size + 2 * n)

    # ---------------------------------------------------------------- stepping
    def step(self) -> None:
        mbs = self.mbs
        bad = xc.inputs(self.load, self._extra, *self._in_args)  # into self._F, self._fb, self._tie_f
        if bad >= 0:
            raise ExudynDiverged(
                f"Exudyn engine: non-finite input at t = {self.t + self.dt:.4f} s at contact{bad + 1} "
                f"(likely cause: the roughness profile or an injected contact force returned NaN/inf)")
        # the bridge: -F (down) at each contact on a span, distributed with the Hermite shape functions
        mbs.SetObjectParameter(self.bridge.generic, "forceVector", self._fb)
        if self.vm.tie is not None:
            mbs.SetObjectParameter(self.vm.tie, "forceVector", self._tie_f)
        if self._top is not None:
            self._law_forces()
        self._advance()

    def _law_forces(self):
        """The contact law's force minus the linear connector's at the springs' top points, predicted to the
        end of the step; set when it is not zero, or was not (:func:`.exudyn_contact.law_forces`)."""
        on = law_forces(self, self._top)
        if on or self._top_on:
            self.mbs.SetObjectParameter(self.vm.top_load, "forceVector", self._top)
        self._top_on = on

    def _advance(self):
        mbs, ss, solver = self.mbs, self.ss, self.solver
        t1 = self.t + self.dt
        try:
            solver.it.currentStepIndex = self.k + 1
            if self.vm.lead is not None and not self.motion.constant_speed:  # carriage 1 held at s(t1)
                mbs.SetObjectParameter(self.vm.lead, "offset", float(self.motion.position(t1)))
            if self._check is not None:
                self._check.begin(self.k + 1)
            solver.InitializeStep(mbs, ss)
            ok = solver.DiscontinuousIteration(mbs, ss)
            if ok:
                solver.FinishStep(mbs, ss)
        except Exception as e:  # noqa: BLE001 - Exudyn raises SolverError / RuntimeError
            what = (solver.GetErrorString() or str(e) or type(e).__name__).strip().splitlines()[0]
            raise ExudynSolverError(f"Exudyn engine: the solver stopped at t = {t1:.4f} s ({what}); "
                                    f"likely cause: {self._diagnose()}") from None
        if not ok:
            raise ExudynSolverError(f"Exudyn engine: Newton iteration did not converge at t = {t1:.4f} s; "
                                    f"likely cause: {self._diagnose()}")
        self.k += 1
        self.t = self.k * self.dt
        self._read()

    def _diagnose(self) -> str:
        """One line on why a step failed, from the last accepted steps' displacement magnitudes."""
        m = self._sizes
        if len(m) >= 3 and m[-1] > 2.0 * m[-2] > 4.0 * m[-3] > 0.0:
            return (f"the solution diverged (displacements grew {m[-1] / m[-2]:.1f}x per step, "
                    f"{m[-1]:.2g} m at the last good step): dt = {self.dt:g} s is too large for the staggered "
                    f"wheel-bridge exchange with these suspension stiffnesses - reduce dt")
        if not np.isfinite(self.q).all():
            return "the state became non-finite (NaN/inf input or dt too large)"
        return (f"dt = {self.dt:g} s too large for the model's stiffness, or an input jumps "
                f"(Newton limit {self.ss.timeIntegration.newton.maxIterations} iterations)")

    # ---------------------------------------------------------------- outputs
    def sample(self) -> np.ndarray:
        q, row = self.q, np.empty(self._row_size)
        x, w, wd, F = self._now
        a = self._mid.size
        xc.midspans(q, self.qd, self.qdd, self._mid_dofs, self._mid_S, row[:a])
        if self._stations is not None:
            v = self._stations.values(q, self.qd, self.qdd, *((x, F) if self.k == 0 else ()))
            row[a:a + v.size], a = v, a + v.size
        nb, nc = self._body_out.size, self._car_xidx.size
        row[a:a + nb] = q[self._body_out]
        np.add(self._car_centre, q[self._car_xidx], out=row[a + nb:a + nb + nc])
        a += nb + nc
        row[a::2], row[a + 1::2] = w, F  # per contact: displacement, force
        return row

    def contact_state(self) -> tuple:
        x, w, wd, F = self._now
        return w.copy(), wd.copy(), x.copy()

    def contact_forces(self) -> np.ndarray:
        """Current contact forces (N, pressing down, weight and injected forces included)."""
        return self._now[3].copy()

    def flights(self) -> dict:
        """The contacts' loss of contact so far (:func:`~.contact.flight_log`)."""
        return contact.flight_log(self.contacts, [c.name for c in self.setup.vehicle.contacts], self.t)

    def _deck_operator(self, x):
        on, e, xi = locate(self.setup.bridge, np.asarray(x, dtype=float).ravel())
        return self.bridge.dofs[e], hermite(xi, self.bridge.le)[0] * on[:, None]

    def deck_deflection(self, x) -> np.ndarray:
        """Bridge deflection (m, up) at track positions x now; 0 off the spans."""
        x = np.asarray(x, dtype=float)
        key = (x.shape, x.tobytes())
        if key not in self._decks:
            self._decks[key] = self._deck_operator(x)
        d, S = self._decks[key]
        return np.einsum("ij,ij->i", S, self.q[d]).reshape(x.shape)

    def describe(self) -> dict:
        return {"engine": self.name, "integrator": "generalized-alpha", "spectral_radius": self.spectral_radius,
                "newton_tolerance": self.newton_tol, "coordinates": int(self.mbs.systemData.ODE2Size())}

    def diagnose(self) -> str:
        return self._diagnose()

    def predict_contacts(self) -> tuple:
        """(w, w_dot) of every contact at the end of the next step, before its forces are known."""
        x, Xd, w, wd = self._next[:4]
        return w.copy(), wd.copy()

    def car_state(self) -> tuple:
        """Longitudinal deviation (m) and its rate (m/s) of each carriage (1..n) from the prescribed motion."""
        n = self.setup.vehicle.n_cars
        x, xd = np.zeros(n), np.zeros(n)
        for car, i in self.vm.car_load_x.items():
            j = self.vm.car_x[car]
            x[car - 1], xd[car - 1] = self.q[j] - self.motion.position(self.t), self.qd[j] - self.motion.speed(self.t)
        return x, xd

    def set_car_forces(self, f) -> None:
        """Longitudinal forces (N, forward) on the carriages (1..n) from the next step on; the leader and
        carriages without bodies ignore theirs."""
        f = np.asarray(f, dtype=float)
        vm = self.vm
        if f.shape != (self.setup.vehicle.n_cars,):
            raise VbcsError(f"set_car_forces: expected {self.setup.vehicle.n_cars} forces, got shape {f.shape}")
        if vm.car_load is None:
            return
        vec = np.zeros(len(self.mbs.GetObjectParameter(vm.car_load, "forceVector")))
        for car, i in vm.car_load_x.items():
            vec[i] = f[car - 1]
        self.mbs.SetObjectParameter(vm.car_load, "forceVector", vec)

    def set_contact_forces(self, f) -> None:
        f = np.asarray(f, dtype=float)
        if f.shape != (self.n_contacts,):
            raise VbcsError(f"set_contact_forces: expected {self.n_contacts} forces, got shape {f.shape}")
        self._now = self._now[:3] + (self._now[3] + f - self._extra,)
        self._extra = f.copy()

    def close(self) -> None:
        solver = getattr(self, "solver", None)
        if solver is not None:
            with _Quiet(self.exu):
                try:
                    solver.FinalizeSolver(self.mbs, self.ss)
                except Exception:  # noqa: BLE001 - closing must not raise
                    pass
            self.solver = None
