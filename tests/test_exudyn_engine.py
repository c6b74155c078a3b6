"""The Exudyn engine against analytic anchors (docs/paper-readings.md, Case 1) and its own contract.

Coarse settings where a claim allows; each tolerance says why it is what it is.
"""

from __future__ import annotations

import numpy as np

from vbcs_mb.travel import averaged
import pytest
from conftest import Smooth

exu = pytest.importorskip("exudyn")

from vbcs_mb.bridge.spec import BridgeSpec  # noqa: E402
from vbcs_mb.constants import G  # noqa: E402
from vbcs_mb.engines.base import channel_names  # noqa: E402
from vbcs_mb.engines.exudyn_bridge import add_bridge  # noqa: E402
from vbcs_mb.bridge.geometry import locate  # noqa: E402
from vbcs_mb.engines.exudyn_engine import ExudynEngine, ExudynSolverError, _settings  # noqa: E402
from vbcs_mb.errors import VbcsError  # noqa: E402
from vbcs_mb.setup import Setup  # noqa: E402
from vbcs_mb.vehicle.matrices import vehicle_system  # noqa: E402
from vbcs_mb.vehicle.presets import PRESETS  # noqa: E402

L, M, EI = 25.0, 2303.0, 8.323e9  # Case 1 span (docs/paper-readings.md)
P = 5750.0 * G  # Case 1 axle load, N
V1 = 100 / 3.6  # Case 1 speed, m/s


class Sine:
    def __init__(self, a, wavelength, phase=0.3):
        self.a, self.k, self.phase = a, 2 * np.pi / wavelength, phase

    def __call__(self, x):
        return self.a * np.sin(self.k * np.asarray(x) + self.phase)

    def slope(self, x):
        return self.a * self.k * np.cos(self.k * np.asarray(x) + self.phase)


class NaNAfter(Smooth):
    def __init__(self, x_bad):
        self.x_bad = x_bad

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        return np.where(x > self.x_bad, np.nan, 0.0)


def vehicle(name, **kw):
    table, build = PRESETS[name]
    p = {k: q.default for k, q in table.items()}
    p.update(kw)
    return build(p)


def setup(veh, spans=1, ne=50, speed=V1, dt=1e-3, t_end=None, profile=None, **bridge):
    br = BridgeSpec(spans=spans, span_length=L, mass_per_length=M, EI=EI, elements_per_span=ne, **bridge)
    t_end = (br.length + veh.length) / speed if t_end is None else t_end
    return Setup(veh, br, speed, dt, t_end, profile if profile is not None else Smooth())


def run(s, **kw):
    e = ExudynEngine(s, **kw)
    rows = [e.sample()]
    for _ in range(s.n_steps):
        e.step()
        rows.append(e.sample())
    e.close()
    return e, np.array(rows)


def col(e, R, name):
    return R[:, e.channel_names.index(name)]


def fryba_midspan(t, P, L, m, EI, v, terms=99):
    """Fryba's closed form: midspan deflection (m, down positive) under a constant force P at speed v, 0 <= t <= L/v."""
    w1 = (np.pi / L) ** 2 * np.sqrt(EI / m)
    om = np.pi * v / L
    a = om / w1
    j = np.arange(1, terms + 1)[:, None]
    terms_ = np.sin(j * np.pi / 2) / (j**2 * (j**2 - a**2)) * (np.sin(j * om * t) - a / j * np.sin(j**2 * w1 * t))
    return 2 * P * L**3 / (np.pi**4 * EI) * terms_.sum(axis=0)


# ---------------------------------------------------------------------------- bridge alone
def bridge_frequencies(spec, n=6):
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    import exudyn.itemInterface as ei

    g = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=mbs.AddNode(ei.NodePointGround()), coordinate=0))
    add_bridge(mbs, spec, g)
    mbs.Assemble()
    vals, _ = mbs.ComputeODE2Eigenvalues(convert2Frequencies=True, ignoreAlgebraicEquations=False)
    return np.asarray(vals[:n])


def test_ancf_span_natural_frequencies():
    spec = BridgeSpec(1, L, M, EI, elements_per_span=50)
    f = bridge_frequencies(spec)
    bending = f[f < 60.0][:3]  # the fourth mode is axial (~66 Hz with EA = 1e11), not a bending mode
    exact = np.array([spec.frequency(n) for n in (1, 2, 3)])
    # 50 cubic elements converge as h^4: measured errors 1e-8, 2e-7, 9e-7; 1e-5 leaves room for round-off
    np.testing.assert_allclose(bending, exact, rtol=1e-5)


def test_continuous_two_span_beam_frequencies():
    spec = BridgeSpec(2, L, M, EI, elements_per_span=10, continuous=True)
    f = bridge_frequencies(spec, 2)
    # two equal continuous spans: f1 as one simple span (antisymmetric), f2 = (3.92660 / pi)^2 f1 (symmetric);
    # 10 elements per span: discretisation error ~1e-5, tolerance 1e-4
    np.testing.assert_allclose(f, spec.frequency(1) * np.array([1.0, (3.9266023 / np.pi) ** 2]), rtol=1e-4)


def test_rayleigh_damping_ratio_at_the_first_two_modes():
    from scipy.signal import find_peaks

    spec = BridgeSpec(1, L, M, EI, damping_ratio=0.02, elements_per_span=10)
    for mode in (1, 2):
        sc = exu.SystemContainer()
        mbs = sc.AddSystem()
        import exudyn.itemInterface as ei

        g = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=mbs.AddNode(ei.NodePointGround()), coordinate=0))
        br = add_bridge(mbs, spec, g)
        probe = br.nodes[spec.elements_per_span // (2 * mode)]  # an antinode
        sensor = mbs.AddSensor(ei.SensorNode(nodeNumber=probe, storeInternal=True,
                                             outputVariableType=exu.OutputVariableType.Displacement))
        mbs.Assemble()
        q = mbs.systemData.GetODE2Coordinates(configuration=exu.ConfigurationType.Initial)
        x, k = np.linspace(0, L, spec.elements_per_span + 1), mode * np.pi / L
        for i, n in enumerate(br.nodes):  # release from the mode shape
            j = mbs.GetNodeODE2Index(n)
            q[j + 1], q[j + 3] = 1e-3 * np.sin(k * x[i]), 1e-3 * k * np.cos(k * x[i])
        mbs.systemData.SetODE2Coordinates(q, configuration=exu.ConfigurationType.Initial)
        ss = _settings(exu, 1e-3, 1.0)
        ss.timeIntegration.generalizedAlpha.spectralRadius = 1.0  # no numerical damping in this measurement
        ss.solution.sensors.active, ss.solution.sensors.writePeriod = True, 1e-3
        mbs.SolveDynamic(ss)
        d = mbs.GetSensorStoredData(sensor)
        peaks, _ = find_peaks(d[:, 2])
        zeta = -np.polyfit(d[peaks, 0], np.log(d[peaks, 2]), 1)[0] / (2 * np.pi * spec.frequency(mode))
        # Rayleigh matched at modes 1 and 2; peak picking at 1 ms on a 19 Hz signal biases the fit < 0.5 %
        assert zeta == pytest.approx(0.02, rel=0.01), mode


# ---------------------------------------------------------------------------- Case 1 anchors
def test_moving_force_matches_frybas_closed_form():
    s = setup(vehicle("moving_force"))
    e, R = run(s)
    t = np.arange(len(R)) * s.dt
    on = t <= L / V1
    exact = fryba_midspan(t[on], P, L, M, EI, V1)
    mid = -col(e, R, "span1.mid.disp")
    # target: within 0.5 % of Fryba's peak (2.397 mm); measured 1.4e-4 (generalized-alpha at dt = 1 ms)
    assert mid.max() == pytest.approx(exact.max(), rel=5e-3)
    assert exact.max() == pytest.approx(2.397e-3, rel=1e-3)
    # and the whole history while the force is on the span: RMSD measured 4e-4, 2e-3 allowed
    assert np.sqrt(((mid[on] - exact) ** 2).sum() / (exact**2).sum()) < 2e-3
    # a moving force's contact force is its dead load
    np.testing.assert_allclose(col(e, R, "contact1.force"), P)


def test_static_deflection_under_a_slow_load():
    # 1 m/s: the load takes 25 s to cross, 120 periods of the first mode; heavy damping removes the small
    # free vibration so the midspan follows the static influence line w(a) = P a (3L^2 - 4a^2) / (48 EI)
    s = setup(vehicle("moving_force"), ne=10, speed=1.0, dt=0.02, t_end=L, damping_ratio=0.3)
    e, R = run(s)
    a = np.arange(len(R)) * s.dt * s.speed
    a = np.minimum(a, L - a)
    static = P * a * (3 * L**2 - 4 * a**2) / (48 * EI)
    mid = -col(e, R, "span1.mid.disp")
    assert P * L**3 / (48 * EI) == pytest.approx(2.206e-3, rel=1e-3)  # the docs/paper-readings.md anchor
    # peak within 0.3 %: quasi-static (dynamic increment ~ v / (2 f1 L) ~ 0.4 % before damping), and the
    # damping lag shifts the peak by ~5 cm along a flat influence line
    assert mid.max() == pytest.approx(P * L**3 / (48 * EI), rel=3e-3)
    assert np.abs(mid - static).max() < 0.01 * static.max()


def test_continuous_beam_deflection_under_a_slow_load():
    # two continuous spans, load at midspan of span 1: w = 23 P L^3 / (1536 EI) (vs P L^3 / (48 EI) simple)
    s = setup(vehicle("moving_force"), spans=2, ne=10, speed=1.0, dt=0.02, t_end=2 * L, continuous=True,
              damping_ratio=0.3)
    e, R = run(s)
    k = int(round(0.5 * L / s.speed / s.dt))
    # measured 1.3e-4 (the damping lag); 1e-3 leaves room and is far below the 0.72 ratio to a simple span
    assert -col(e, R, "span1.mid.disp")[k] == pytest.approx(23 * P * L**3 / (1536 * EI), rel=1e-3)
    assert col(e, R, "span1.mid.disp")[2 * k + k] > 0  # span 1 lifts while span 2 is loaded


def sdof_modal_reference(s, modes=8):
    """Sprung mass on a simply supported span by modal superposition (independent of Exudyn), solve_ivp."""
    from scipy.integrate import solve_ivp

    veh = s.vehicle
    ms, k, c = veh.bodies[0].mass, veh.springs[0].k, veh.springs[0].c
    n = np.arange(1, modes + 1)
    w = (n * np.pi / L) ** 2 * np.sqrt(EI / M)

    def rhs(t, y):
        eta, etad, q, qd = y[:modes], y[modes:2 * modes], y[-2], y[-1]
        x = s.speed * t
        on = 0.0 <= x <= L
        phi = np.sin(n * np.pi * x / L) * on
        dphi = n * np.pi / L * np.cos(n * np.pi * x / L) * on
        wc, wcd = phi @ eta, phi @ etad + s.speed * (dphi @ eta)
        F = ms * G + k * (wc - q) + c * (wcd - qd)  # pressing down
        qdd = (k * (wc - q) + c * (wcd - qd)) / ms
        return np.r_[etad, -w**2 * eta - 2 / (M * L) * phi * F, qd, qdd]

    t = np.arange(s.n_steps + 1) * s.dt
    sol = solve_ivp(rhs, (0, t[-1]), np.zeros(2 * modes + 2), method="DOP853", rtol=1e-9, atol=1e-13,
                    t_eval=t, max_step=1e-3)
    phim = np.sin(n * np.pi / 2)
    return sol.y[:modes].T @ phim, sol.y[-2]


def test_case1_sprung_mass():
    s = setup(vehicle("sdof"))
    e, R = run(s)
    mid, body = col(e, R, "span1.mid.disp"), col(e, R, "car1.body.disp")
    # the published figure is ~2.41 mm, read to 3 digits (+-0.2 %); our modal reference gives 2.4073 mm
    assert -mid.min() == pytest.approx(2.41e-3, rel=5e-3)
    ref_mid, ref_body = sdof_modal_reference(s)
    rmsd = lambda a, b: np.sqrt(((a - b) ** 2).sum() / (b**2).sum())  # noqa: E731
    # accuracy target 1 % RMSD; measured 4e-4 (midspan) and 7e-5 (body) at dt = 1 ms, 8 modes suffice
    # for the reference to ~1e-4
    assert rmsd(mid, ref_mid) < 2e-3
    assert rmsd(body, ref_body) < 2e-3
    # starts in static equilibrium: contact force = weight
    assert col(e, R, "contact1.force")[0] == pytest.approx(P, rel=1e-9)
    assert col(e, R, "car1.x")[-1] == pytest.approx(s.speed * s.n_steps * s.dt, rel=1e-9)


def test_wheel_passes_from_span_to_span_without_a_jump():
    s = setup(vehicle("sdof"), spans=2, ne=20, t_end=1.2)
    e, R = run(s)
    x = np.arange(len(R)) * s.dt * s.speed
    w, F = col(e, R, "contact1.disp"), col(e, R, "contact1.force")
    k = int(np.searchsorted(x, s.bridge.span_length))  # the step at the first span's end support
    near = slice(k - 3, k + 4)
    on = (x[1:] > 1.0) & (x[1:] < s.bridge.length - 1.0)
    dw, dF = np.diff(w), np.diff(F)
    # the track height is continuous: over the support and gap it changes no more per step than anywhere
    # on the spans (a jump would be a step change of the size of the deflection, ~1e-4 m)
    assert np.abs(dw[near]).max() <= np.abs(dw[on]).max()
    assert abs(w[k]) < 1e-6  # on the support
    # the force has no jump: its second difference stays below 1e-4 of the static load (a jump J shows as
    # |d2F| ~ J; measured max 0.8 N at the slope kink over the support, 0.2 N elsewhere)
    assert np.abs(np.diff(F, 2)[near]).max() < 1e-4 * P
    assert np.abs(dF[near]).max() <= np.abs(dF[on]).max()


# ---------------------------------------------------------------------------- contract, Case 2, failures
@pytest.mark.parametrize("name", ["moving_force", "sdof", "train"])
def test_channel_names_follow_the_contract(name):
    veh = vehicle(name, cars=2) if name == "train" else vehicle(name)
    s = setup(veh, spans=2, ne=4, t_end=0.01)
    e = ExudynEngine(s)
    assert e.channel_names == channel_names(s)
    assert e.name == "exudyn"
    e.step()
    assert e.sample().shape == (len(e.channel_names),)
    assert e.t == pytest.approx(s.dt)
    w, wd, x = e.contact_state()
    assert w.shape == wd.shape == x.shape == (len(veh.contacts),)
    np.testing.assert_allclose(x, [c.x + s.speed * s.dt for c in veh.contacts], atol=1e-12)
    e.close()
    e.close()  # idempotent


def test_case2_builds_and_runs():
    veh = vehicle("train")
    s = setup(veh, spans=5, speed=160 / 3.6, t_end=0.3)
    assert len(veh.contacts) == 80
    e, R = run(s)
    assert np.isfinite(R).all()
    # static contact loads from Exudyn's static solve = (m_s / 16 + m_p / 4) g (docs/paper-readings.md), and
    # equal to the hand-coded engine's static loads
    np.testing.assert_allclose(e.static_loads, (44600 / 16 + 1200 / 4) * G, rtol=1e-9)
    np.testing.assert_allclose(e.static_loads, vehicle_system(veh).static_loads, rtol=1e-9)
    np.testing.assert_allclose(R[0, [e.channel_names.index(f"contact{c}.force") for c in range(1, 81)]],
                               e.static_loads, rtol=1e-12)
    # in 0.3 s the leading bogie (4 wheels, 13.3 m travelled) loads span 1; the rear cars are still at rest
    assert col(e, R, "span1.mid.disp").min() < -1e-3
    assert np.abs(col(e, R, "car5.body.disp")).max() < 1e-9
    assert np.abs(col(e, R, "car5.body.pitch")).max() < 1e-10
    # every carriage keeps the prescribed speed (no longitudinal excitation in this model)
    for k in range(1, 6):
        assert col(e, R, f"car{k}.x")[-1] == pytest.approx(veh.car_centre(k) + s.speed * 0.3, abs=1e-9)


def test_vehicle_starts_and_stays_in_static_equilibrium():
    # speed 0: the front wheel stands on the entry support, the bridge is not loaded; nothing must move
    s = setup(vehicle("train", cars=1), spans=1, ne=4, speed=0.0, t_end=0.05)
    e, R = run(s)
    bodies = [n for n in e.channel_names if n.endswith((".disp", ".pitch")) and n.startswith("car")]
    assert np.abs(R[:, [e.channel_names.index(n) for n in bodies]]).max() < 1e-9  # 1e-9 m: round-off level


def test_start_is_static_equilibrium_on_the_roughness_under_the_wheels():
    # same convention as the hand-coded engine: K q0 = B^T k r(x0), coordinates from smooth-ground equilibrium
    veh = vehicle("train", cars=2)
    s = setup(veh, spans=1, ne=4, t_end=0.01, profile=Sine(3e-3, 7.0))
    e = ExudynEngine(s)
    vs = vehicle_system(veh)
    r0 = averaged(s.profile, s.speed * s.dt)(vs.contact_x)  # the profile as a step sees it (vbcs_mb/travel.py)
    q0 = np.linalg.lstsq(vs.K, vs.B.T @ (vs.spring_k * r0[vs.spring_contact]), rcond=None)[0]
    body = [n for n in e.channel_names if n.startswith("car") and n.endswith((".disp", ".pitch"))]
    got = e.sample()[[e.channel_names.index(n) for n in body]]
    want = [q0[vs.dof_names.index(n.replace(".disp", ".y").replace(".pitch", ".theta"))] for n in body]
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-12)  # 1e-6: the wheel ties' 1e-12 m/N compliance
    np.testing.assert_allclose(e.contact_state()[0], r0)
    assert e.contact_forces().sum() == pytest.approx(vs.static_loads.sum(), rel=1e-9)  # weight, redistributed
    e.close()


def test_contact_forces_match_exudyns_connector_forces():
    # the numpy contact force (outputs, bridge loading) must equal Exudyn's own spring-damper force
    s = setup(vehicle("sdof", c=2e4), ne=10, t_end=0.5, profile=Sine(2e-3, 4.0))
    e = ExudynEngine(s)
    for _ in range(s.n_steps):
        e.step()
    f_spring = -e.mbs.GetObjectOutput(e.vm.springs[0], exu.OutputVariableType.Force)[1]
    assert e.contact_forces()[0] == pytest.approx(f_spring, rel=1e-9)
    # the track height under the wheel = roughness + Exudyn's own cable displacement at that point
    w, wd, x = e.contact_state()
    on, elem, xi = locate(s.bridge, x)
    u = e.mbs.GetObjectOutputBody(e.bridge.elements[elem[0]], exu.OutputVariableType.Displacement,
                                  localPosition=[xi[0] * e.bridge.le, 0.0, 0.0])
    assert on[0] and x[0] == pytest.approx(s.speed * e.t)
    r = averaged(s.profile, s.speed * s.dt)(x)[0]  # the profile averaged over a step's travel
    assert w[0] == pytest.approx(r + u[1], rel=1e-9, abs=1e-15)


def test_injected_contact_forces_act_from_the_next_step():
    # a bare contact pushed with set_contact_forces(P) behaves exactly as a moving force of P
    s_force = setup(vehicle("moving_force"), ne=10, t_end=0.3)
    s_bare = setup(vehicle("moving_force", loads=[1e-9]), ne=10, t_end=0.3)
    _, R1 = run(s_force)
    e = ExudynEngine(s_bare)
    rows = [e.sample()]
    for _ in range(s_bare.n_steps):
        e.set_contact_forces(np.array([P - 1e-9]))
        e.step()
        rows.append(e.sample())
    R2 = np.array(rows)
    np.testing.assert_allclose(R2[1:, :3], R1[1:, :3], rtol=1e-6, atol=1e-12)
    with pytest.raises(VbcsError):
        e.set_contact_forces(np.zeros(2))


def test_divergence_raises_a_one_line_error_and_exudyn_stays_silent(capfd):
    # a 1e10 N/m suspension makes the explicit wheel-bridge exchange unstable at dt = 1 ms (stable up to 1e9)
    s = setup(vehicle("sdof", k=1e10), ne=10)
    e = ExudynEngine(s)
    with pytest.raises(ExudynSolverError) as err:
        for _ in range(s.n_steps):
            e.step()
    msg = str(err.value)
    assert isinstance(err.value, VbcsError)
    assert "\n" not in msg and "t = 0.0" in msg and "diverged" in msg and "reduce dt" in msg
    out = capfd.readouterr()
    assert out.out == "" and out.err == ""


def test_non_finite_roughness_is_named():
    s = setup(vehicle("sdof"), ne=10, profile=NaNAfter(0.5))
    e = ExudynEngine(s)
    with pytest.raises(ExudynSolverError, match=r"non-finite input at t = 0\.0\d+ s at contact1"):
        for _ in range(s.n_steps):
            e.step()


def test_train_without_a_carriage_takes_proxy_forces():
    # the hybrid split: carriage 2 leaves, its 16 contacts stay as proxy points loaded by set_contact_forces
    full = vehicle("train", cars=3)
    rest, car = full.without_car(2)
    s = setup(rest, spans=2, ne=10, speed=160 / 3.6, t_end=0.5)
    e = ExudynEngine(s)
    assert e.channel_names == channel_names(s) and len(rest.contacts) == 48
    proxy = np.array([c.car == 2 for c in rest.contacts])
    static = vehicle_system(full).static_loads
    for _ in range(s.n_steps):
        e.set_contact_forces(np.where(proxy, static, 0.0))
        e.step()
    np.testing.assert_allclose(e.contact_forces()[proxy], static[proxy])  # dead weight on the proxy points
    w, wd, x = e.contact_state()
    assert np.isfinite(w).all() and (w[proxy & (x > 0) & (x < s.bridge.length)] < 0).all()
    e.close()


def test_car_forces_drive_the_longitudinal_coupler_mode():
    # carriage 2 pushed forward by F from t = 0+: its deviation is the step response of the coupler
    # oscillator m x'' + c x' + k x = F (m = carriage mass, carriage 1 keeps the prescribed speed)
    veh = vehicle("train", cars=2)
    s = setup(veh, spans=1, ne=4, speed=0.0, t_end=0.5)
    e = ExudynEngine(s)
    F, k, c, m = 1e4, veh.couplers[0].k, veh.couplers[0].c, veh.car_mass(2)
    xs = []
    for _ in range(s.n_steps):
        e.set_car_forces(np.array([5e5, F]))  # the leader's force is ignored
        e.step()
        xs.append(e.car_state()[0])
    xs = np.array(xs)
    # a force step at t = 0+ starts generalized-alpha (zero initial acceleration) half a step late
    t = np.arange(1, s.n_steps + 1) * s.dt - 0.5 * s.dt
    w, z = np.sqrt(k / m), c / (2 * np.sqrt(k * m))
    wd = w * np.sqrt(1 - z**2)
    exact = F / k * (1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z**2) * np.sin(wd * t)))
    assert np.abs(xs[:, 0]).max() < 1e-12
    # generalized-alpha at 1 ms on a 2.3 Hz mode: measured error 6e-5 of F / k; 2e-3 allowed
    assert np.abs(xs[:, 1] - exact).max() < 1e-3 * F / k * 2
    assert col(e, np.array([e.sample()]), "car2.x")[0] == pytest.approx(veh.car_centre(2) + xs[-1, 1], abs=1e-12)
    w_next, wd_next = e.predict_contacts()
    assert w_next.shape == (len(veh.contacts),)
    e.close()


def test_newton_refreshes_a_stale_jacobian_and_gives_full_newtons_answer(monkeypatch):
    # The spans' Jacobian goes stale as they deflect (the cable's bending-axial coupling): kept from t = 0
    # this crossing takes 1.12 iterations a step and its midspan acceleration is 2.8e-4 of the peak off the
    # fully converged answer; refreshed when a step needs a second iteration, 1.004 and 3.4e-5 (with the
    # convergence test on every 8th step only, NewtonCheck: 1.004 and 3.4e-5).
    s = setup(vehicle("train", cars=1), ne=20, speed=160 / 3.6, t_end=0.8)

    def crossing():
        e = ExudynEngine(s)
        rows = np.array([(e.step(), e.sample())[1] for _ in range(s.n_steps)])
        return e, rows

    e, rows = crossing()
    its = e.solver.it.newtonStepsCount / s.n_steps
    assert its < 1.05 and e.solver.it.newtonJacobiCount > 1
    # Newton's convergence test runs on every 8th step only: the others are accepted after their one iteration
    assert e._check.untested == s.n_steps - s.n_steps // 8
    # every generic object has an analytic Jacobian (else Exudyn differentiates it per coordinate: ~30x a Jacobian)
    generic = [e.mbs.GetObject(i) for i in range(e.mbs.systemData.NumberOfObjects())]
    assert all(o["jacobianUserFunction"] != 0 for o in generic if o["objectType"] == "GenericODE2")
    import vbcs_mb.engines.exudyn_engine as ee

    def full_newton(*a, **k):  # one Jacobian per iteration, converged far below the engine's tolerance
        ss = _settings(*a, **k)
        ss.timeIntegration.newton.useModifiedNewton = False
        ss.timeIntegration.newton.relativeTolerance, ss.timeIntegration.newton.absoluteTolerance = 1e-10, 0.3
        return ss

    monkeypatch.setattr(ee, "_settings", full_newton)
    _, ref = crossing()
    j = e.channel_names.index("span1.mid.acc")
    assert np.max(np.abs(rows[:, j] - ref[:, j])) < 1e-4 * np.max(np.abs(ref[:, j]))


def test_a_ctrl_c_inside_the_newton_check_stops_the_run_as_a_ctrl_c(monkeypatch):
    # Exudyn calls the check's residual function back from inside its Newton iteration, where a Ctrl-C is
    # most likely to land (a residual is most of a step): it must reach the caller as KeyboardInterrupt,
    # not as a solver failure the loop would report and carry on from
    import vbcs_mb.engines.exudyn_solver as es

    calls, real = [0], es.NewtonCheck._residual

    def interrupted(self, *a):
        calls[0] += 1
        if calls[0] == 3:
            raise KeyboardInterrupt
        return real(self, *a)

    monkeypatch.setattr(es.NewtonCheck, "_residual", interrupted)
    e = ExudynEngine(setup(vehicle("sdof"), ne=4, t_end=0.05))
    with pytest.raises(KeyboardInterrupt):
        for _ in range(e.setup.n_steps):
            e.step()
    assert calls[0] == 3
