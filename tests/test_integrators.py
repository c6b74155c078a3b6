"""Integrators: second-order convergence on a single DOF, stability limits, agreement."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from conftest import Smooth, defaults, run_engine
from scipy.integrate import solve_ivp

from vbcs_mb.engines import banded as bd
from vbcs_mb.engines.handcoded import HandcodedEngine
from vbcs_mb.engines.integrators import INTEGRATORS, BandedSystem
from vbcs_mb.errors import StabilityError
from vbcs_mb.setup import Setup

m, c, k, c2, F0, W = 2.0, 0.3, 50.0, 0.2, 1.0, 3.0  # part of the damping (c2) enters through f(t, u, v)


def forcing(c_in_f):
    def force(t, u, v, out):
        out[0] = F0 * np.sin(W * t) - c_in_f * v[0]

    return force


def exact(T):
    rhs = lambda t, y: [y[1], (F0 * np.sin(W * t) - (c + c2) * y[1] - k * y[0]) / m]  # noqa: E731
    return solve_ivp(rhs, (0, T), [0.0, 0.0], rtol=1e-12, atol=1e-14, method="DOP853").y[:, -1]


def error(name, dt, T=2.0):
    # CR is second order when the state-dependent forces are in its alpha matrices (its design condition);
    # the implicit and central-difference schemes also take the velocity-dependent force through f(t, u, v)
    c_in_f = 0.0 if name == "cr" else c2
    sys = BandedSystem(bd.band([[m]]), bd.band([[c + c2 - c_in_f]]), bd.band([[k]]), forcing(c_in_f))
    integ = INTEGRATORS[name](sys, dt)
    # from rest with a0 = 0, as every crossing starts: Chen-Ricles' one-step start x1 = x0 + dt v0 + dt^2 alpha a0
    # is then exact to second order (with a0 != 0 it adds a first-order displacement error)
    s = integ.start(0.0, np.array([0.0]), np.array([0.0]))
    n = int(round(T / dt))
    for i in range(1, n + 1):
        integ.step(s, i * dt)
    return np.abs(np.array([s.u[0], s.v[0]]) - exact(T))


@pytest.mark.parametrize("name", ["cr", "newmark", "central_difference"])
def test_second_order_convergence(name):
    # halving dt must divide the error by 4: observed order within 0.15 of 2 (asymptotic range, w dt <= 0.2).
    # CR's velocity update v1 = v + dt alpha a uses a_n only, so under a time-varying load its velocity is
    # first order (observed 1.1-1.3); its displacement is second order.
    e = [error(name, dt) for dt in (0.04, 0.02, 0.01)]
    for coarse, fine in zip(e, e[1:]):
        order = np.log2(coarse / fine)
        assert abs(order[0] - 2) < 0.15, order
        if name == "cr":
            assert 0.9 < order[1] < 1.5, order
        else:
            assert abs(order[1] - 2) < 0.15, order


def case1_setup(**bridge):
    from vbcs_mb.bridge.spec import BridgeSpec

    p, build = defaults("sdof")
    b = BridgeSpec(1, 25.0, 2303.0, 8.323e9, **bridge)
    return Setup(build(p), b, 100 / 3.6, 1e-3, 25 / (100 / 3.6), Smooth())


def full_fe(integrator, **bridge):
    """The hand-coded engine on every FE DOF (no modal truncation)."""
    return HandcodedEngine(case1_setup(**bridge), integrator, modal_cutoff_hz=0)


def test_central_difference_refuses_unstable_step():
    with pytest.raises(StabilityError) as e:
        full_fe("central_difference")
    # the scheme's limit w dt < 2 (any damping): 2 / (2 pi 60754 Hz) = 5.24 us, advised rounded down
    assert str(e.value) == (
        "central difference is unstable at dt = 0.001 s: the highest mode (60754 Hz, damping ratio 0) needs "
        'dt <= 5.23e-06 s; use handcoded.integrator = "cr" or "newmark", or handcoded.modal_cutoff_hz = "auto"'
    )


def test_central_difference_with_modal_truncation_matches_cr():
    # modes up to 200 Hz keep the midspan response (f1 = 4.8 Hz); CD and CR agree to 0.3 % RMS at dt = 1 ms
    ref = run_engine(full_fe("cr"))
    cd = run_engine(HandcodedEngine(case1_setup(), "central_difference", modal_cutoff_hz=200.0))
    for ch in ("span1.mid.disp", "car1.body.disp"):
        err = np.sqrt(np.sum((cd[ch] - ref[ch]) ** 2) / np.sum(ref[ch] ** 2))
        assert err < 3e-3, (ch, err)


def test_integrators_agree_on_case1():
    # all three are second order; at dt = 1 ms they agree on the midspan peak within 0.1 %
    peaks = {}
    for name in ("cr", "newmark"):
        peaks[name] = -run_engine(full_fe(name))["span1.mid.disp"].min()
    peaks["cd"] = -run_engine(HandcodedEngine(case1_setup(), "central_difference", modal_cutoff_hz=300.0))[
        "span1.mid.disp"].min()
    assert max(peaks.values()) / min(peaks.values()) - 1 < 1e-3, peaks


def _bisection(z, predicted_damping):
    """critical_omega as it was written: one 3x3 eigenvalue problem a level."""
    from vbcs_mb.engines.stability import spectral_radius

    lo, hi = 0.0, 4.0
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if spectral_radius(mid, z, predicted_damping) <= 1.0 + 1e-12 else (lo, mid)
    return lo


@given(st.lists(st.floats(0.0, 5.0) | st.floats(1e-9, 1e-2), min_size=1, max_size=6), st.booleans())
@settings(max_examples=15, deadline=None)
def test_batched_critical_omegas_are_the_bisection_to_the_bit(zs, predicted):
    """The batched bisection (every midpoint of three levels in one stacked eigvals) decides as the scalar one
    and ends on the same double; the scheme's limit 2 (damping at v_{n+1}) and the stricter predicted-damping one."""
    from vbcs_mb.engines.stability import critical_omegas

    got = critical_omegas(zs, predicted)
    assert [float(g) for g in got] == [_bisection(z, predicted) for z in zs]
    if not predicted:
        assert np.allclose(got, 2.0, rtol=0, atol=1e-11)
