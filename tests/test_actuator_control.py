"""Actuator model (paper Eq. 15) and the controller chain (Fig. 1): exactness, lag, compensation."""

import doctest

import numpy as np
import pytest
from scipy import signal

from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid import blocks
from vbcs_mb.hybrid import compensators as compensators_module
from vbcs_mb.hybrid import control as control_module
from vbcs_mb.hybrid.blocks import LowPass
from vbcs_mb.hybrid.compensators import Adaptive, Inverse, NoCompensation, Polynomial, lagrange_weights
from vbcs_mb.hybrid.control import PID, Controller, make_compensator
from vbcs_mb.hybrid.lab import actuator as actuator_module
from vbcs_mb.hybrid.lab.actuator import ActuatorModel, square_wave, step_response
from vbcs_mb.metrics import tracking

XI, W, TAU, DT = 1.5, 210.0, 0.5e-3, 1e-3  # the paper's actuator, 1 kHz loop
LAG_C = 2 * XI / W + TAU  # continuous low-frequency lag, 14.79 ms

# The samples of an exactly discretised linear system differ from the closed form only by
# round-off: measured ~1e-15 for these unit-amplitude responses; 1e-9 is the brief's bound
# and still catches a fractional delay rounded to the nearest sample (errors ~1e-1).
EXACT = 1e-9


# ------------------------------------------------------------------ target

N = 4000  # 4 s at 1 kHz
T = np.arange(N) * DT
F, A, PH = np.array([1.1, 2.0, 2.9]), np.array([0.6, 1.0, 0.4]) * 1e-3, np.array([0.3, 1.7, 4.1])
SETTLED = slice(1000, None)  # metrics after 1 s: past the 0.5 s fade-in and the adaptation


def target(t):
    """Smooth band-limited target: three sines 1.1-2.9 Hz, 1 mm scale, faded in over 0.5 s."""
    ramp = np.where(t < 0.5, 0.5 * (1 - np.cos(np.pi * np.clip(t, 0, 0.5) / 0.5)), 1.0)
    return ramp * np.sum(A[:, None] * np.sin(2 * np.pi * F[:, None] * t[None, :] + PH[:, None]), axis=0)


X = target(T + DT)  # X[k]: what step k should achieve, at t_{k+1}


def closed_loop(comp, act=None, x=X):
    """achieved[k] with command_k = comp.step(x[k], measured_{k-1})."""
    act = act or ActuatorModel(XI, W, TAU, DT)
    act.reset(np.zeros(1))
    comp.reset(np.zeros(1))
    out, m = np.empty(len(x)), np.zeros(1)
    for k in range(len(x)):
        m = act.step(comp.step(x[k : k + 1], m))
        out[k] = m[0]
    return out


def settled_tracking(achieved, x=X):
    return tracking(achieved[SETTLED], x[SETTLED], DT)


def phase_delay(f, tau=TAU):
    """Phase delay (s) of Eq. (15) at f (Hz)."""
    s = 2j * np.pi * f
    return -np.angle(W**2 / (s * s + 2 * XI * W * s + W**2)) / (2 * np.pi * f) + tau


# ------------------------------------------------------------ the actuator

def test_doctests_pass():
    for module in (actuator_module, blocks, compensators_module, control_module):
        result = doctest.testmod(module)
        assert result.failed == 0 and result.attempted > 0


def test_step_response_formula_matches_scipy():
    # independent check of the closed form: scipy's step of the rational part, shifted by tau;
    # both are round-off accurate (measured 2e-15 to 5e-15), including under- and critical damping
    t = np.linspace(0, 0.1, 1001)
    for xi in (1.5, 1.0, 0.3):
        _, ref = signal.step(([W**2], [1, 2 * xi * W, W**2]), T=t)
        assert np.max(np.abs(step_response(t + TAU, xi, W, TAU) - ref)) < EXACT
    assert np.all(step_response(np.array([0.0, 0.2e-3, TAU]), XI, W, TAU) == 0.0)


@pytest.mark.parametrize("tau", [0.5e-3, 2.3e-3, 1e-3, 0.0])
def test_discrete_step_response_is_exact(tau):
    # 0.5 ms (d=0, f=0.5) and 2.3 ms (d=2, f=0.3) test the fractional delay; 1 ms and 0 the integer case
    act = ActuatorModel(XI, W, tau, DT, n=1)
    act.reset(np.zeros(1))
    y = np.array([act.step(np.ones(1))[0] for _ in range(300)])
    t_end = (np.arange(300) + 1) * DT  # step k returns the displacement at t_{k+1}
    assert np.max(np.abs(y - step_response(t_end, XI, W, tau))) < EXACT


def test_dc_gain_is_one():
    # DC gain of the discrete model C (I - Phi)^-1 (G1 + G2): 1 to round-off (measured 2e-16)
    act = ActuatorModel(XI, W, TAU, DT)
    dc = np.linalg.solve(np.eye(2) - act.Phi, act.G1 + act.G2)[0]
    assert dc == pytest.approx(1.0, abs=EXACT)
    # after 0.5 s the slow mode e^{-80.2 t} is down to 4e-18: the response has settled on 1
    act.reset(np.zeros(1))
    for _ in range(500):
        y = act.step(np.full(1, 2.5e-3))
    assert y[0] == pytest.approx(2.5e-3, abs=EXACT * 2.5e-3)


def test_square_wave_response_is_superposition_of_steps():
    # paper Fig. 7: +-5 mm square wave, period 0.2 s; the switches (every 0.1 s) fall on samples,
    # so the held command is the square wave itself and the response is exact
    period, amp, n = 0.2, 5e-3, 1000
    act = ActuatorModel(XI, W, TAU, DT)
    act.reset(np.zeros(1))
    u = square_wave(np.arange(n) * DT + DT / 2, period, amp)  # mid-step values, clear of the switches
    y = np.array([act.step(u[k : k + 1])[0] for k in range(n)])
    t_end = (np.arange(n) + 1) * DT
    switches = np.arange(0, n * DT, period / 2)
    jumps = np.where(np.arange(switches.size) % 2 == 0, 2 * amp, -2 * amp)
    jumps[0] = amp  # from rest at 0 to +amp
    ref = sum(j * step_response(t_end - ts, XI, W, TAU) for ts, j in zip(switches, jumps))
    assert np.max(np.abs(y - ref)) < EXACT * amp
    # 0.1 s holds are 8 slow time constants: each half period ends within 0.1 % of the level
    assert abs(y[99] - amp) < 1e-3 * amp and abs(y[199] + amp) < 1e-3 * amp


def test_vectorised_and_cloned_state():
    # n actuators are n independent copies (the (n, 2) @ (2, 2) product may round differently
    # from n = 1: a few ulp, so 1e-15 m on 1e-3 m signals), and a cloned state continues
    # bit for bit as the original
    cmds = np.array([1.0, -2.0, 0.5]) * 1e-3
    bank = ActuatorModel(XI, W, 2.3e-3, DT, n=3)
    bank.reset(np.array([0.0, 1e-3, -1e-3]))
    ones = [ActuatorModel(XI, W, 2.3e-3, DT, n=1) for _ in range(3)]
    for a, x0 in zip(ones, (0.0, 1e-3, -1e-3)):
        a.reset(np.array([x0]))
    for k in range(50):
        yb = bank.step(cmds * np.sin(k / 7))
        ys = [a.step(c * np.sin(k / 7) * np.ones(1))[0] for a, c in zip(ones, cmds)]
        assert np.allclose(yb, ys, rtol=0, atol=1e-15)
    saved = bank.state.clone()
    y1 = [bank.step(cmds).copy() for _ in range(10)]
    bank.state = saved
    y2 = [bank.step(cmds).copy() for _ in range(10)]
    assert np.array_equal(np.array(y1), np.array(y2))


def test_low_frequency_lag_is_14_8_ms():
    # Phase delays of Eq. (15) on the three components: 14.75, 14.68, 14.58 ms (below the DC
    # lag 14.79 ms by ~ W^2 terms). The cross-correlation peak of the mix lies inside that range;
    # 0.03 ms covers the parabolic refinement (a small fraction of a 1 ms sample).
    lo, hi = phase_delay(F).min() * 1e3, phase_delay(F).max() * 1e3
    # (a) the model itself: commands sampled mid-step, so the hold adds no net lead
    act = ActuatorModel(XI, W, TAU, DT)
    act.reset(np.zeros(1))
    y = np.array([act.step(target(np.array([k * DT + DT / 2])))[0] for k in range(N)])
    j1 = settled_tracking(y)["J1_ms"]
    assert lo - 0.03 < j1 < hi + 0.03
    assert abs(j1 - 14.8) < 0.5  # the paper's 2 xi / w + tau
    # (b) the loop convention (command_k = target of t_{k+1}): dt/2 less, the model's `lag`
    j1_loop = settled_tracking(closed_loop(NoCompensation(DT)))["J1_ms"]
    assert lo - 0.5 - 0.03 < j1_loop < hi - 0.5 + 0.03
    assert act.lag == pytest.approx(LAG_C - DT / 2, abs=1e-15)


# ------------------------------------------------------------ compensators

def test_lagrange_weights_reproduce_polynomials():
    # degree-`order` polynomials are extrapolated exactly (round-off ~1e-12 with weights ~1e3)
    s, order = 14.3, 3
    nodes = -np.arange(order + 1.0)
    poly = lambda z: 2 - z + 0.5 * z**2 - 0.1 * z**3  # noqa: E731
    assert lagrange_weights(s, order) @ poly(nodes) == pytest.approx(poly(s), abs=1e-9)
    d1 = lambda z: -1 + z - 0.3 * z**2  # noqa: E731
    assert lagrange_weights(s, order, 1) @ poly(nodes) == pytest.approx(d1(s), abs=1e-9)


def test_no_compensation_lags_by_more_than_10_percent():
    r = settled_tracking(closed_loop(NoCompensation(DT)))
    # measured J2 17.1 %: the 14.3 ms lag is 2 pi f 14.3 ms = 10-26 % of each component
    assert r["J2"] > 10 and r["J3"] > 10


@pytest.mark.parametrize("order", [2, 3])
def test_polynomial_compensator(order):
    # delay = the loop lag (14.29 ms): J1 measured -0.25 / -0.14 ms, J2 1.31 / 1.33 %. What remains
    # is the actuator's amplitude loss, which a pure time shift cannot fix: 1 - |T| = 0.4, 1.2,
    # 2.5 % at 1.1, 2.0, 2.9 Hz, RMS 1.3 % over the mix. Bounds: 1.5 % and 0.4 ms.
    r = settled_tracking(closed_loop(Polynomial(order, ActuatorModel(XI, W, TAU, DT).lag, DT)))
    assert r["J2"] < 1.5 and abs(r["J1_ms"]) < 0.4
    # with the paper's 14.8 ms (0.5 ms too much: the dt/2 of the hold): measured 1.57 / 1.53 %
    r = settled_tracking(closed_loop(Polynomial(order, 14.8e-3, DT)))
    assert r["J2"] < 2.0


@pytest.mark.parametrize("tau", [TAU, 2.3e-3])
def test_inverse_compensator(tau):
    # measured J2 8e-4 % (tau 0.5 ms, lead 0) and 1.6e-3 % (tau 2.3 ms, lead 1.8 ms), |J1| < 5e-4 ms:
    # the rational part of 1/T is inverted exactly, leaving the O(dt^2) difference errors and the
    # hold's gain (W dt)^2 / 24 ~ 1e-5. Bound 0.01 % (6x).
    r = settled_tracking(closed_loop(Inverse(XI, W, tau, DT), ActuatorModel(XI, W, tau, DT)))
    assert r["J2"] < 0.01 and abs(r["J1_ms"]) < 0.01


def test_adaptive_compensator_learns_the_inverse():
    # measured after 1 s: J2 2.6e-3 %, J3 4.4e-3 %; from t = 0 (adaptation included) J2 0.14 %.
    comp = Adaptive(DT)
    achieved = closed_loop(comp)
    r = settled_tracking(achieved)
    assert r["J2"] < 0.05 and r["J3"] < 0.05
    assert tracking(achieved, X, DT)["J2"] < 0.5
    # the fitted inverse is 1 + (2 xi / w) s + ..., lead tau - dt/2 = 0: measured a0 = 1 - 2e-5,
    # a1 = 14.2856 ms (exact 14.2857); 1e-3 relative bounds
    a0, a1, _ = comp.state.a[0]
    assert a0 == pytest.approx(1.0, rel=1e-3) and a1 == pytest.approx(2 * XI / W, rel=1e-3)
    assert comp.delay_estimate[0] == pytest.approx(2 * XI / W, rel=2e-3)


def test_adaptive_compensator_follows_another_actuator():
    # an unknown 2.3 ms delay: the lag learnt is 2 xi / w + tau - dt/2 = 16.09 ms (measured
    # 16.07 ms: a1 absorbs the forecast to first order) and J2 stays tiny (measured 0.010 %)
    comp = Adaptive(DT)
    r = settled_tracking(closed_loop(comp, ActuatorModel(XI, W, 2.3e-3, DT)))
    assert r["J2"] < 0.05
    assert comp.delay_estimate[0] == pytest.approx(2 * XI / W + 2.3e-3 - DT / 2, abs=0.1e-3)


def test_adaptive_bounds_and_settling():
    # nothing learnt before `settle`, and a wild fit is clipped to the bounds
    comp = Adaptive(DT, settle=0.05, bounds=((0.9, 1.1), (0.0, 5e-3), (0.0, 0.0)))
    closed_loop(comp, x=X[:40])
    assert comp.state.a[0].tolist() == [1.0, 0.0, 0.0]
    closed_loop(comp, x=X[:1000])
    assert comp.state.a[0, 1] == 5e-3 and comp.state.a[0, 2] == 0.0  # the lag (14 ms) is over 5 ms


# -------------------------------------------------------------- PID, filter

def _pid_loop(pid, gain=0.8, n=3000, x=1e-3):
    """Constant target x on the actuator followed by a gain error (a compliant specimen)."""
    ctl = Controller(NoCompensation(DT), pid)
    act = ActuatorModel(XI, W, TAU, DT)
    act.reset(np.zeros(1))
    ctl.reset(np.zeros(1))
    m = np.zeros(1)
    for _ in range(n):
        m = gain * act.step(ctl.step(np.array([x]), m))
    return x - m[0]


def test_pid_removes_the_steady_state_error():
    # P only: a = g (x + kp e), e = x - a  ->  e = x (1 - g) / (1 + g kp) = 0.111 x for g = 0.8, kp = 1
    # (the loop has settled after 3 s: slowest closed-loop pole well inside; 1e-9 relative)
    assert _pid_loop(PID(kp=1.0, dt=DT)) == pytest.approx(1e-3 * 0.2 / 1.8, rel=1e-9)
    # with integral action the error goes to zero (measured exactly 0 m)
    assert abs(_pid_loop(PID(kp=1.0, ki=50.0, dt=DT))) < 1e-12
    assert abs(_pid_loop(PID(kp=2.0, ki=100.0, dt=DT))) < 1e-12
    # default PID is pure feed-forward: the gain error stays
    assert _pid_loop(PID(dt=DT)) == pytest.approx(0.2e-3, rel=1e-9)


@pytest.mark.parametrize("order", [2, 4])
def test_lowpass_delay_matches_group_delay(order):
    # 0.5 Hz through a 20 Hz Butterworth (x = f / fc = 1/40): the phase delay exceeds the DC group
    # delay by ~ g x^2 / 3 = 0.002 ms (measured 0.002 / 0.001 ms); bound 0.01 ms
    lp = LowPass(20.0, DT, order)
    t = np.arange(6000) * DT
    s = np.sin(2 * np.pi * 0.5 * t)
    y = np.array([lp(np.array([v]))[0] for v in s])
    j1 = tracking(y[1000:], s[1000:], DT, max_lag=0.1)["J1_ms"]
    assert j1 == pytest.approx(lp.group_delay() * 1e3, abs=0.01)
    if order == 2:  # continuous value sqrt(2) / (2 pi fc) = 11.25 ms; bilinear at 1 kHz: 11.24 ms
        assert lp.group_delay() == pytest.approx(np.sqrt(2) / (2 * np.pi * 20.0), rel=2e-3)


def test_controller_delays_the_reference_by_the_filter_lag():
    # a perfectly tracked ramp, measured through a filter: the filtered ramp lags by exactly the
    # DC group delay, which the controller's reference also has, so the PID output dies out
    # (to the round-off of the filter recursion on a 1e-3 m signal, ~1e-15)
    lp = LowPass(50.0, DT)
    ctl = Controller(NoCompensation(DT), PID(kp=1.0, dt=DT), lp)
    ctl.reset(np.zeros(1))
    v = 0.01  # m/s
    for k in range(400):
        measured = np.array([v * k * DT])  # achieved at t_k = target of step k-1
        u = ctl.step(np.array([v * (k + 1) * DT]), measured)
    assert abs(u[0] - v * 400 * DT) < 1e-12


# ------------------------------------------------------------------ errors

def test_error_messages():
    with pytest.raises(VbcsError) as e:
        make_compensator("smith")
    assert str(e.value) == "unknown compensator 'smith'; allowed: 'none', 'polynomial', 'inverse', 'adaptive'"
    with pytest.raises(VbcsError) as e:
        ActuatorModel(tau=-1e-3)
    assert str(e.value) == "actuator tau must be a number of seconds >= 0, got -0.001"
    with pytest.raises(VbcsError) as e:
        ActuatorModel(n=2).step(np.zeros(3))
    assert str(e.value) == "command must have shape (2,) for 2 actuators, got (3,)"
    with pytest.raises(VbcsError) as e:
        LowPass(600.0, DT)
    assert str(e.value) == "filter fc = 600.0 Hz must be below the Nyquist frequency 500 Hz"
    with pytest.raises(VbcsError) as e:
        Controller(NoCompensation(1e-3), PID(dt=2e-3))
    assert str(e.value) == "controller blocks must share one dt, got {'NoCompensation': 0.001, 'PID': 0.002}"
    with pytest.raises(VbcsError) as e:
        Adaptive(DT).step(np.zeros(1), None)
    assert str(e.value) == "the adaptive compensator needs the measured displacement: step(target, measured)"
    with pytest.raises(VbcsError) as e:
        Inverse(order=1)
    assert str(e.value) == "inverse compensation needs order >= 2 (a second derivative), got 1"


def test_factory_builds_each_compensator():
    assert isinstance(make_compensator("none", dt=DT), NoCompensation)
    assert make_compensator("polynomial", order=2, delay=14.8e-3, dt=DT).delay == 14.8e-3
    assert isinstance(make_compensator("inverse", xi=XI, w=W, tau=TAU, dt=DT), Inverse)
    assert make_compensator("adaptive", dt=DT).dt == DT
    # one call with the shared parameters serves every name (as the hybrid command builds them)
    shared = dict(n=2, dt=DT, delay=14.3e-3, order=2, xi=XI, w=W, tau=TAU)
    for name in ("none", "polynomial", "inverse", "adaptive"):
        comp = make_compensator(name, **shared)
        assert comp.step(np.full(2, 1e-3), np.full(2, 1e-3)).shape == (2,)
    with pytest.raises(VbcsError) as e:
        make_compensator("polynomial", dt=DT, ordre=2)
    assert str(e.value) == "compensator 'polynomial' takes no parameter 'ordre'; it takes: order, delay, dt, n"
    with pytest.raises(VbcsError) as e:
        make_compensator("none", n=2).step(np.zeros(3))
    assert str(e.value) == "target must have shape (2,) for 2 actuators, got (3,)"


def test_blocks_start_at_rest_on_their_first_input():
    # a loaded start (30 mm static position, 30 kN static force) must not look like a step from 0:
    # without a reset, each block's history is filled by its first input, so a constant input
    # passes unchanged (to the round-off of weights ~1e3: 1e-12 relative)
    x0 = np.array([30e-3, -12e-3])
    for comp in (Polynomial(3, 14.3e-3, DT), Inverse(XI, W, TAU, DT), Adaptive(DT), NoCompensation(DT)):
        for _ in range(3):
            assert np.allclose(comp.step(x0, x0), x0, rtol=1e-12, atol=0)
    lp = LowPass(20.0, DT, n=2)
    for _ in range(3):
        d, f = lp.step_pair(x0, np.array([30e3, 31e3]))
    assert np.allclose(d, x0, rtol=1e-12) and np.allclose(f, [30e3, 31e3], rtol=1e-12)
