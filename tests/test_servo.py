"""The servo-hydraulic actuator with control-structure interaction (hybrid/lab/servo.py, hybrid/lab/csi.py)."""

import doctest

import numpy as np
import pytest
from conftest import ROOT, hybrid
from scipy.integrate import solve_ivp

from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid.experiment import lab_site
from vbcs_mb.hybrid.lab import csi as csi_module
from vbcs_mb.hybrid.lab import servo as servo_module
from vbcs_mb.hybrid.lab.actuator import ActuatorModel
from vbcs_mb.hybrid.lab.csi import ServoLab, coupled_matrices
from vbcs_mb.hybrid.lab.servo import ServoParams, frequency_response
from vbcs_mb.hybrid.lab.specimen import VehicleSpecimen, layout
from vbcs_mb.output import read_timeseries
from vbcs_mb.scenario.loader import load
from vbcs_mb.vehicle.presets import PRESETS

CASE1 = ROOT / "scenarios/case1.toml"
DT = 1e-3


def vehicle(name, **over):
    table, build = PRESETS[name]
    return build({**{k: p.default for k, p in table.items()}, **over})


def lab(name="sdof", p=None, dt=DT, per=1, **over):
    p = p or ServoParams()
    car = vehicle(name, **over)
    return ServoLab(p, VehicleSpecimen(car, layout(car, per)), dt)


def eq15(f, xi=1.5, w=210.0, tau=5e-4):
    s = 2j * np.pi * np.asarray(f)
    return w * w * np.exp(-s * tau) / (s * s + 2 * xi * w * s + w * w)


def matrix_response(A, B, f, tau, out=0, inp=0):
    s = 2j * np.pi * np.asarray(f)
    n = A.shape[0]
    return np.array([np.linalg.solve(si * np.eye(n) - A, B[:, inp])[out] for si in s]) * np.exp(-s * tau)


def test_doctests_pass():
    for mod in (servo_module, csi_module):
        assert doctest.testmod(mod).failed == 0


def test_unloaded_actuator_is_eq15_in_the_band_that_matters():
    f = np.linspace(0.1, 30.0, 300)
    h = frequency_response(ServoParams(), f)
    ratio = h / eq15(f)
    # what differs from Eq. 15: the oil column's mode (205 Hz at the defaults, a relative
    # (f / 205)^2 = 1 % at 20 Hz, 2.1 % at 30 Hz) and its 5 % damping (a phase lag growing
    # with f); the rest (valve time constant, velocity gain, delay) is Eq. 15 exactly
    gap = np.abs(np.abs(ratio) - 1.0)
    assert np.all(gap[f <= 20] < 0.015) and np.all(gap < 0.03)
    assert np.all(np.abs(np.degrees(np.angle(ratio))) < 1.0)
    # the low-frequency lag: Eq. 15's 2 xi / w + tau = 14.79 ms (group delay from the phase at 0.1 Hz)
    assert -np.angle(h[0]) / (2 * np.pi * f[0]) == pytest.approx(2 * 1.5 / 210 + 5e-4, rel=2e-3)


def test_without_piston_mass_damping_and_leakage_it_is_eq15_exactly():
    p = ServoParams(m_p=1e-9, c_p=0.0, leakage=0.0)
    f = np.linspace(0.1, 200.0, 50)
    # what remains is a mode at sqrt(k_h / m_p) = 3.6e7 Hz: a relative (f / f_h)^2 < 1e-10 here
    np.testing.assert_allclose(frequency_response(p, f), eq15(f), rtol=1e-8)


@pytest.mark.parametrize("c, p", [(0.0, ServoParams()), (5.0e3, ServoParams()),
                                  (5.0e3, ServoParams(ki=40.0, kd=0.01, tau=2.3e-3))])
def test_state_space_matches_the_transfer_function(c, p):
    """The coupled matrices against the closed form: unloaded, and a spring-damper to a mass (the sdof carriage)."""
    f = np.array([0.3, 2.0, 2.65, 10.0, 40.0, 150.0])
    A, B = coupled_matrices(p, 1)
    np.testing.assert_allclose(matrix_response(A, B, f, p.tau), frequency_response(p, f), rtol=1e-9)
    L = lab(c=c, p=p)
    sp = L.specimen
    vs = sp.vs
    k, m = vs.spring_k[0], sp.M[0, 0]
    A, B = coupled_matrices(p, 1, M=sp.M, C=sp.C, K=sp.K, Kc=np.array([[k]]), Cc=np.array([[c]]),
                            Kxx=np.array([[k]]), Cxx=np.array([[c]]))
    Z = lambda s: (k + c * s) * m * s**2 / (m * s**2 + c * s + k)  # noqa: E731  the sprung mass seen at its foot
    np.testing.assert_allclose(matrix_response(A, B, f, p.tau), frequency_response(p, f, Z), rtol=1e-9)


def test_a_stiff_specimen_slows_the_actuator_as_predicted():
    """CSI: against a spring k_s to ground, the oil column compresses to carry the force, so the DC lag is
    (k_s + k_h + a3 c_p + tau_v a3 k_s) / (a1 kp + a3 k_s) + tau, i.e. (1 + k_s / k_h) / K + tau without leakage."""
    p = ServoParams()
    lags = []
    for ks in (0.0, 2.25e7, 1e8):  # nothing, Case 2's two primary springs, twice the oil column
        h = frequency_response(p, [0.01], lambda s, ks=ks: ks + 0 * s)
        lag = -np.angle(h[0]) / (2 * np.pi * 0.01)
        expect = (ks + p.k_h + p.a3 * p.c_p + p.tau_v * p.a3 * ks) / (p.a1 * p.kp + p.a3 * ks) + p.tau
        # the phase delay at 0.01 Hz is the DC group delay up to O((omega lag)^2) = 6e-6 relative
        assert lag == pytest.approx(expect, rel=2e-5)
        lags.append(lag)
    assert lags[1] - lags[0] == pytest.approx(6.07e-3, abs=0.01e-3)  # Case 2's springs: 6.1 ms more
    # without leakage the increase is k_s / (k_h K): 6.5 ms (leakage also lowers the DC gain, by a3 k_s / a1 kp)
    q = ServoParams(leakage=0.0)
    d = [-np.angle(frequency_response(q, [0.01], lambda s, ks=ks: ks + 0 * s)[0]) / (2 * np.pi * 0.01)
         for ks in (0.0, 2.25e7)]
    assert d[1] - d[0] == pytest.approx(2.25e7 / q.k_h / q.velocity_gain, rel=1e-4)
    # in the discrete lab: the sdof carriage with a huge mass is a spring to ground above its 0.6 Hz resonance
    L = lab(mass=1e8, k=2.25e7, c=0.0)
    t = np.arange(3000) * DT
    u = 1e-4 * np.sin(2 * np.pi * 5.0 * t)
    L.reset()
    x = np.array([L.step(np.array([v]))[0][0] for v in u])
    from vbcs_mb.metrics import tracking

    j1 = tracking(x[1000:], u[1000:], DT)["J1_ms"] * 1e-3
    h5 = frequency_response(p, [5.0], lambda s: 2.25e7 * 1e8 * s**2 / (1e8 * s**2 + 2.25e7))
    # the samples lag the held command by the continuous phase delay minus dt/2 (the hold), within 0.1 ms
    assert j1 == pytest.approx(-np.angle(h5[0]) / (2 * np.pi * 5.0) - DT / 2, abs=1e-4)


def test_integral_action_removes_the_static_error_against_a_spring():
    """P only, leakage against a spring to ground costs a DC gain of a1 kp / (a1 kp + a3 k_s); ki > 0 restores 1."""
    ks = 2.25e7
    spring = lambda s: ks + 0 * s  # noqa: E731
    p = ServoParams()
    assert abs(frequency_response(p, [0.0], spring)[0]) == pytest.approx(p.a1 * p.kp / (p.a1 * p.kp + p.a3 * ks),
                                                                           rel=1e-9)
    assert abs(frequency_response(ServoParams(ki=20.0), [0.0], spring)[0]) == pytest.approx(1.0, abs=1e-9)
    # in the discrete lab (the huge sprung mass is ground for the spring): a held 1 mm step settles 2 % short
    # with P only and on 1 mm with the integral (which acts at about ki / kp = 10 1/s); 1e-4 relative: the
    # 1e11 kg "ground" is pushed by the 22.5 kN and drifts 1e-6 m over the 3 s
    for ki, expect in ((0.0, p.a1 * p.kp / (p.a1 * p.kp + p.a3 * ks)), (700.0, 1.0)):
        L = lab(p=ServoParams(ki=ki), mass=1e11, k=ks, c=2e5)
        assert L.growth < 0
        L.reset()
        for _ in range(3000):
            x = L.step(np.array([1e-3]))[0][0]
        assert x == pytest.approx(1e-3 * expect, rel=1e-4)


def test_discrete_lab_reproduces_eq15_at_small_amplitude():
    """A dead-weight specimen (constant reaction, no dynamics) through the whole discrete lab vs Eq. 15's bank."""
    L = lab("moving_force")
    bank = ActuatorModel(1.5, 210.0, 5e-4, DT, 1)
    for f in (1.0, 5.0, 10.0, 20.0):
        t = np.arange(4000) * DT
        u = 1e-6 * np.sin(2 * np.pi * f * t)  # a micrometre
        L.reset()
        bank.reset(np.zeros(1))
        x = np.array([L.step(np.array([v]))[0][0] for v in u])
        y = np.array([bank.step(np.array([v]))[0] for v in u])
        basis = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)])[2000:]
        cx = np.linalg.lstsq(basis, x[2000:], rcond=None)[0]
        cy = np.linalg.lstsq(basis, y[2000:], rcond=None)[0]
        hx, hy = complex(cx[0], cx[1]), complex(cy[0], cy[1])
        # the continuous comparison's tolerance (1.5 % in gain, 1 degree) at these frequencies
        assert abs(abs(hx / hy) - 1) < 0.015 and abs(np.degrees(np.angle(hx / hy))) < 1.0, f
    # and the dead weight stays where it is: the static load is held by the valve's leak bias
    disp, force = L.reset()
    for _ in range(500):
        d, fo = L.step(np.zeros(1))
    assert abs(d[0]) < 1e-15 and fo[0] == pytest.approx(force[0], rel=1e-12)


def _continuous(L, commands, dt):
    """The same lab integrated by an adaptive implicit solver (Radau) under the held, delayed command."""
    A = L.A_continuous
    B = L.B_continuous
    tau = L.p.tau

    def u(t):
        k = int(np.floor((t - tau) / dt + 1e-12))
        return commands[k] if k >= 0 else commands[0] * 0.0

    z, out = np.zeros(A.shape[0]), []
    for k in range(len(commands)):
        # integrate step k in two pieces so the command's switch (at t_k + tau) is a boundary
        t0, t1 = k * dt, (k + 1) * dt
        edges = sorted({t0, t1, *[j * dt + tau for j in range(k - 1, k + 1) if t0 < j * dt + tau < t1]})
        for a, b in zip(edges[:-1], edges[1:]):
            uu = u(0.5 * (a + b))
            sol = solve_ivp(lambda t, y: A @ y + B @ uu, (a, b), z, method="Radau", rtol=1e-11, atol=1e-16)
            z = sol.y[:, -1]
        out.append(z.copy())
    return np.array(out)


def test_exact_discretisation_is_the_continuous_solution():
    L = lab("sdof", c=2e3)
    rng = np.random.default_rng(3)
    commands = np.cumsum(rng.normal(0, 1e-4, (60, 1)), axis=0)
    L.reset()
    for c in commands:
        L.step(c + L.x0)
    z_exact = _continuous(L, commands, DT)
    # Radau at rtol 1e-11 against one matrix exponential per step: agreement to 1e-7 of the signal
    scale = np.max(np.abs(z_exact), axis=0) + 1e-30
    np.testing.assert_allclose(L.z / scale, z_exact[-1] / scale, atol=1e-7)


def test_halving_dt_reproduces_the_samples():
    """The same held command at dt and at dt/2 (each command given twice): the same state at every dt."""
    rng = np.random.default_rng(5)
    commands = rng.normal(0, 1e-3, (200, 1))
    a, b = lab(c=1e3), lab(c=1e3, dt=DT / 2)
    a.reset(), b.reset()
    for c in commands:
        a.step(c)
        b.step(c)
        b.step(c)
        np.testing.assert_allclose(a.z, b.z, rtol=1e-8, atol=1e-12 * np.max(np.abs(a.z)))


def test_servo_lab_runs_locally_and_over_udp_alike(tmp_path):
    sets = ['hybrid.actuator="servo_hydraulic"', "run.t_end=0.3", "hybrid.step_timeout=0.5"]
    local = hybrid(CASE1, sets, "handcoded", tmp_path / "local", reference=False)
    assert local["hybrid"]["actuator"]["model"] == "servo_hydraulic"
    from vbcs_mb.hybrid.link.labserver import LabServer

    scenario = load(CASE1, sets)
    with LabServer(lambda: lab_site(scenario)) as srv:
        remote = hybrid(CASE1, sets, "handcoded", tmp_path / "udp", site_url=srv.url, reference=False)
    a, b = read_timeseries(tmp_path / "local/timeseries.csv"), read_timeseries(tmp_path / "udp/timeseries.csv")
    assert remote["steps"] == local["steps"] == 300
    for ch in b:
        np.testing.assert_array_equal(a[ch], b[ch], err_msg=ch)  # vbcs lab serves the same virtual lab


def test_an_unstable_inner_loop_is_refused_with_one_line():
    car = vehicle("sdof")
    spec = VehicleSpecimen(car, layout(car, 1))
    # without the oil column's damping the P loop is unstable (its gain is above 2 zeta_h omega_h)
    with pytest.raises(VbcsError, match=r"unstable: a 206 Hz mode grows at .* 1/s, by more than e in the test's 0.9 s"):
        ServoLab(ServoParams(c_p=0.0), spec, DT, t_end=0.9)
    # Case 1's undamped sprung mass: CSI gives it a slow growth (0.058 1/s), accepted and reported
    L = ServoLab(ServoParams(), spec, DT, t_end=0.9)
    assert L.growth == pytest.approx(0.058, abs=0.005) and L.growth_hz == pytest.approx(2.65, abs=0.01)
    with pytest.raises(VbcsError, match="servo_bulk_modulus must be a positive number"):
        ServoParams(beta=-1.0)
