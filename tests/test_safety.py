"""Safety of the hybrid test: one command gate for the test and the safe ramp, the
audit log, interlocks on what is measured, metrics that cannot fail a run, the first row."""

import csv
import json
import os
import re

import numpy as np
import pytest
from conftest import ROOT, hybrid, partial_of
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vbcs_mb.constants import G
from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid.gate import BRAKE, MARGIN, OVERFLOW, AuditLog, CommandGate, Limits, Trip, ramp_plan
from vbcs_mb.hybrid.site import ActuatorSpec
from vbcs_mb.output import read_timeseries
from vbcs_mb.scenario.schema import SECTIONS

CASE1, CASE2 = ROOT / "scenarios/case1.toml", ROOT / "scenarios/case2.toml"
EXAMPLES = int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", "60"))
# where the comp branch's acceleration limit exists, the stroke row must not trip on it first
NO_ACC_LIMIT = ["hybrid.acceleration_limit=1e12"] if "acceleration_limit" in SECTIONS["hybrid"] else []


def commands(path):
    """commands.csv as (header, k, t, phase, cmd (rows, actuators))."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    body = rows[1:]
    return (rows[0], np.array([int(r[1]) for r in body]), np.array([float(r[0]) for r in body]),
            np.array([r[2] for r in body]), np.array([[float(x) for x in r[3:]] for r in body]))


def limits_of(summary) -> Limits:
    lim = {k: (np.inf if v is None else v) for k, v in summary["hybrid"]["limits"].items()}
    return Limits(**lim)


def assert_inside(c, start, L: Limits, dt):
    """Every row of ``c`` (commands after ``start``, at rest there) inside the gate's limits, recomputed
    from the logged values. The log keeps 10 significant digits: ~1e-12 m on mm-sized commands, i.e.
    1e-9 m/s and 4e-6 m/s^2 at dt = 1 ms; the tolerances below are 10x that."""
    seq = np.vstack([start, start, c])  # c: (steps, actuators), start: (actuators,)
    v = np.diff(seq, axis=0)[1:] / dt
    a = np.diff(seq, 2, axis=0) / dt**2
    x = c - start
    assert np.all(np.abs(x) <= L.stroke + 1e-11)
    assert np.all(np.abs(v) <= L.velocity + 1e-8)
    assert np.all(np.abs(a) <= L.acceleration + 4e-5)
    assert np.all(np.abs(x + v * np.abs(v) / (2 * BRAKE * L.acceleration)) <= L.stroke + 1e-11)


# ------------------------------------------------------------------ the gate itself

def test_doctests_pass():
    import doctest

    from vbcs_mb.hybrid import gate

    result = doctest.testmod(gate)
    assert result.failed == 0 and result.attempted > 0


def test_gate_refuses_overflow_and_non_finite_and_logs_only_what_it_admits(tmp_path):
    acts = (ActuatorSpec("act1", "vertical"), ActuatorSpec("act2", "horizontal", "force"))
    log = AuditLog(tmp_path / "commands.csv", acts)
    g = CommandGate(acts, Limits(0.1, 1.0, 100.0, 1e4), 1e-3, log)
    g.arm(np.zeros(2), np.zeros(2))
    assert g.admit(0.001, 1, "test", np.array([5e-5, 10.0])).tolist() == [5e-5, 10.0]
    for bad, what in ((2.443e303, "command 2.443e+303 is not finite or beyond 1e+30"), (np.nan, "command nan"),
                      (-np.inf, "command -inf"), (10 * OVERFLOW, "is not finite")):
        with pytest.raises(Trip, match=re.escape(what)):
            g.admit(0.002, 2, "test", np.array([bad, 0.0]))
    with pytest.raises(Trip, match="act2 force command 2e\\+04 N exceeds the force limit 10000 N"):
        g.admit(0.002, 2, "test", np.array([1e-4, 2e4]))
    # near the stroke, moving out at 0.95 m/s: stopping at half of 100 m/s^2 takes 9 mm, 5 are left
    g2 = CommandGate(acts[:1], Limits(0.1, 1.0, 100.0, 1e4), 1e-3)
    g2.arm(np.zeros(1), np.zeros(1))
    g2.last, g2.prev = np.array([0.09405]), np.array([0.0931])
    with pytest.raises(Trip, match="act1 command 0.095 m at 0.95 m/s cannot stop within the stroke limit 0.1 m "
                                   "braking at 0.5 x the acceleration limit 100 m/s\\^2"):
        g2.admit(0.003, 3, "test", np.array([0.095]))
    log.close()
    header, k, t, phase, c = commands(tmp_path / "commands.csv")
    assert header == ["t", "k", "phase", "act1.cmd", "act2.cmd"]  # a refused command is never logged
    assert k.tolist() == [1] and phase.tolist() == ["test"] and c.tolist() == [[5e-5, 10.0]]
    assert g.last.tolist() == [5e-5, 10.0] and g.sent == 1 and (g.k, g.t) == (1, 0.001)


@st.composite
def accepted_states(draw, finite_acceleration):
    """Limits, a ramp time and a state of n actuators (some force-controlled) that the gate accepted:
    |last - start| <= stroke, |v0| <= velocity and the braking envelope."""
    n = draw(st.integers(1, 3))
    dt = draw(st.sampled_from([5e-4, 1e-3, 2e-3]))
    vel = draw(st.floats(0.01, 10))
    stroke = draw(st.floats(1e-3, 0.4 * vel))  # keeps a ramp below ~1 s: a few thousand steps
    acc = draw(st.floats(4.5 * vel, 1000 * vel)) if finite_acceleration else np.inf
    L = Limits(stroke, vel, acc, 1e5)
    disp = np.array([draw(st.booleans()) for _ in range(n)]) | (np.arange(n) == 0)
    start = np.array([draw(st.floats(-0.2, 0.2)) for _ in range(n)])
    x = np.array([draw(st.floats(-1, 1)) for _ in range(n)]) * stroke
    v = np.array([draw(st.floats(-1, 1)) for _ in range(n)]) * vel
    last = np.where(disp, start + x, np.array([draw(st.floats(-1e5, 1e5)) for _ in range(n)]))
    prev = np.where(disp, last - v * dt, last)
    ramp_time = draw(st.floats(0.05, 1.0))
    return L, dt, disp, start, last, prev, ramp_time


def check_ramp(L, dt, disp, start, last, prev, ramp_time):
    v0, e0 = np.where(disp, (last - prev) / dt, 0.0), np.abs(last - start)
    x = last - start
    accepted = (np.abs(x) <= L.stroke) & (np.abs(x + v0 * np.abs(v0) / (2 * BRAKE * L.acceleration)) <= L.stroke)
    if not np.all(accepted | ~disp):
        return
    acts = tuple(ActuatorSpec(f"act{i}", "vertical" if d else "horizontal", "disp" if d else "force")
                 for i, d in enumerate(disp))
    gate = CommandGate(acts, L, dt)  # a fresh gate with the same limits, in the accepted state
    gate.arm(start, np.zeros(len(start)))
    gate.last, gate.prev = last.copy(), prev.copy()
    plan = ramp_plan(last, prev, start, disp, L, dt, ramp_time)
    for i, c in enumerate(plan, start=1):
        gate.admit(i * dt, i, "ramp", c)  # raises Trip on any refusal
    assert np.array_equal(plan[-1], start)  # ends exactly at the safe position
    gate.admit(0.0, 0, "ramp", start)  # and at rest: holding it there passes too
    # the documented bound (docs/safety.md): max(ramp_time, D / (m v_max)) + (|v0| + 2 m v_max) / a_r + 5 dt,
    # D = |last - start| + v0^2 / (2 a_r), a_r = m a_max (m = 0.4), or without an acceleration limit
    # max(|v0| / (10 dt), |last - start| / (0.1 ramp_time^2))
    d = disp
    a_r = (MARGIN * L.acceleration if np.isfinite(L.acceleration) else
           max(np.abs(v0[d]).max() / (10 * dt), e0[d].max() / (0.1 * ramp_time**2), 1e-9))
    D = e0[d] + v0[d] ** 2 / (2 * a_r)
    bound = np.max(np.maximum(ramp_time, D / (MARGIN * L.velocity)) + (np.abs(v0[d]) + 2 * MARGIN * L.velocity) / a_r)
    assert len(plan) * dt <= bound + 5 * dt + 1e-12
    assert len(plan) >= round(ramp_time / dt)  # and the force-controlled ones took ramp_time


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.filter_too_much])
@given(accepted_states(finite_acceleration=True))
def test_ramp_from_any_accepted_state_passes_the_gate(state):
    check_ramp(*state)


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.filter_too_much])
@given(accepted_states(finite_acceleration=False))
def test_ramp_without_an_acceleration_limit_passes_the_gate(state):
    check_ramp(*state)


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(st.floats(0.05, 5), st.floats(1e-3, 0.2), st.floats(10, 1000), st.sampled_from([5e-4, 1e-3]),
       st.lists(st.floats(-0.3, 1.0), min_size=1, max_size=400), st.floats(0.05, 0.5))
def test_the_ramp_after_any_refusal_passes_the_gate(vel, stroke, acc, dt, pushes, ramp_time):
    # what the loop does: commands until the gate refuses one (here: accelerating mostly outward, up to
    # 0.95x the acceleration limit, at most 0.99x the velocity limit, so the stroke is reached at speed),
    # then the ramp from the gate's state through the same gate
    gate = CommandGate((ActuatorSpec("act1", "vertical"),), Limits(stroke, vel, acc, 1e5), dt)
    gate.arm(np.zeros(1), np.zeros(1))
    v, k = 0.0, 0
    for k, push in enumerate(pushes, start=1):
        v = float(np.clip(v + 0.95 * push * acc * dt, -0.99 * vel, 0.99 * vel))
        try:
            gate.admit(k * dt, k, "test", gate.last + v * dt)
        except Trip:
            break
    for i, c in enumerate(ramp_plan(gate.last, gate.prev, gate.start, gate.disp, gate.limits, dt, ramp_time), 1):
        gate.admit((k + i) * dt, k + i, "ramp", c)
    assert gate.last.tolist() == [0.0]


# ------------------------------------------------------------------ the safe-stop rows of the issue

def step_profile(tmp_path, height):
    """A roughness step of ``height`` m at x = 10 m over 1 mm (the specimen reaches it at t = 0.36 s)."""
    p = tmp_path / f"step{height:g}.csv"
    p.write_text(f"x,r\n-100,0\n10,0\n10.001,{height}\n200,{height}\n")
    return f'roughness.file="{p.as_posix()}"'


def ramp_profile(tmp_path, height, length):
    """A roughness rise of ``height`` m from x = 10 m over ``length`` m."""
    p = tmp_path / f"ramp{height:g}-{length:g}.csv"
    p.write_text(f"x,r\n-100,0\n10,0\n{10 + length},{height}\n200,{height}\n")
    return f'roughness.file="{p.as_posix()}"'


@pytest.mark.parametrize("row", ["velocity", "stroke", "overflow"])
def test_safe_stop_ramps_from_the_last_accepted_command_through_the_gate(tmp_path, row, monkeypatch):
    sets, reason = {
        "velocity": ([step_profile(tmp_path, 0.05)], r"act1 command rate (24.1) m/s exceeds the velocity limit"),
        # (the 25 cm step under velocity_limit = 1000 is refused when read now: limits are capped at
        # 10 m/s; a 25 cm rise over 10 m moves the target at 0.69 m/s and takes it through the stroke)
        "stroke": ([ramp_profile(tmp_path, 0.25, 10.0), "hybrid.acceleration_limit=10000"],
                   r"act1 command (0\.1\d*) m \(0\.1\d* m from its start\) exceeds the stroke limit 0.1 m"),
        "overflow": ([], r"act1 command (2.358e\+303) is not finite or beyond 1e\+30"),
    }[row]
    if row == "overflow":  # a controller that overflows: a PID gain of 1e308, injected (a scenario cannot hold
        from vbcs_mb.hybrid.control import PID  # it: numbers beyond 1e30 are refused when it is read)

        real = PID.__init__
        monkeypatch.setattr(PID, "__init__", lambda self, kp=0.0, *a, **kw: real(self, 1e308, *a, **kw))
    out = tmp_path / "run"
    sets = ['hybrid.compensation="none"', *sets]  # the rates above are the uncompensated loop's (the former default)
    with pytest.raises(VbcsError) as e:
        hybrid(CASE1, sets, "handcoded", out, reference=False)
    assert re.search(r"^hybrid test stopped safely: interlock at t = [0-9.]+ s: " + reason, str(e.value))
    refused = float(re.search(reason, str(e.value)).group(1))
    s = json.loads((out / "summary.json").read_text())
    ramp = s["hybrid"]["safe_ramp"]
    assert s["status"] == "interrupted" and re.search(reason, s["reason"])
    assert ramp["completed"] and 0 < ramp["steps"] <= ramp["max_steps"] and ramp["reason"] is None
    header, k, t, phase, c = commands(out / "commands.csv")
    d = read_timeseries(out / "timeseries.csv")
    dt, start, n = s["dt"], d["act1.cmd"][0], s["steps"]
    # every command sent, in order: the test's (exactly the time series' act1.cmd), then the ramp's
    assert header == ["t", "k", "phase", "act1.cmd"] and s["hybrid"]["commands_sent"] == len(k)
    assert phase.tolist() == ["test"] * n + ["ramp"] * ramp["steps"]
    assert k.tolist() == list(range(1, len(k) + 1))
    np.testing.assert_allclose(t, k * dt, rtol=1e-9)
    np.testing.assert_allclose(c[:n, 0], d["act1.cmd"][1:], rtol=1e-9, atol=1e-15)  # 10 digits in the log
    # the ramp starts where the last accepted command was: its first step is one the gate admits from there
    assert_inside(c, np.array([start]), limits_of(s), dt)
    assert c[-1, 0] == pytest.approx(start, abs=1e-12)  # back at the start, at rest
    # nothing sent comes near the refused command
    rate = np.abs(np.diff(np.concatenate([[start], c[:, 0]]))) / dt
    if row == "velocity":
        assert rate.max() < 0.1 * refused
    elif row == "overflow":
        assert np.abs(c[:, 0]).max() < 0.1 * refused
    # and every command sent is inside the stroke (the refused one was the first beyond it)
    assert np.abs(c[:, 0] - start).max() <= s["hybrid"]["limits"]["stroke"]


def test_a_ramp_that_fails_is_never_called_safe(tmp_path, monkeypatch):
    from vbcs_mb.hybrid.lab.local import LocalSite

    real = LocalSite.set_trial

    def lost(self, k, t, command):  # the link dies 10 steps into the ramp (steps 360-369) after the trip at 360
        if k >= 370:
            raise VbcsError("lab link lost")
        real(self, k, t, command)

    monkeypatch.setattr(LocalSite, "set_trial", lost)
    with pytest.raises(VbcsError) as e:
        hybrid(CASE1, [step_profile(tmp_path, 0.05)], "handcoded", tmp_path / "run", reference=False)
    msg = str(e.value)
    assert msg.startswith("hybrid test stopped: interlock") and "safely" not in msg
    assert msg.endswith("; safe ramp not completed: site error: VbcsError: lab link lost")
    s = json.loads((tmp_path / "run/summary.json").read_text())
    assert s["hybrid"]["safe_ramp"]["completed"] is False and s["hybrid"]["safe_ramp"]["steps"] == 10


def test_a_complete_test_ramps_back_and_warns_if_it_cannot(tmp_path, monkeypatch, capsys):
    from vbcs_mb.hybrid.lab.local import LocalSite

    real = LocalSite.set_trial

    def lost(self, k, t, command):  # the 200-step test completes; the link dies 4 steps into the final ramp
        if k >= 205:
            raise VbcsError("lab link lost")
        real(self, k, t, command)

    monkeypatch.setattr(LocalSite, "set_trial", lost)
    s = hybrid(CASE1, ["run.t_end=0.2"], "handcoded", tmp_path, reference=False)
    assert s["status"] == "complete" and s["steps"] == 200
    assert s["hybrid"]["safe_ramp"]["completed"] is False and s["hybrid"]["safe_ramp"]["steps"] == 4
    assert ("vbcs: warning: the safe ramp to the start did not complete: site error: VbcsError: lab link lost"
            in capsys.readouterr().err)


def test_an_unexpected_error_still_ramps_through_the_gate(tmp_path, monkeypatch):
    from vbcs_mb.hybrid.control import LoopController

    real = LoopController.command
    calls = []

    def broken(self, *args):
        calls.append(1)
        if len(calls) == 200:
            raise RuntimeError("a defect in the controller")
        return real(self, *args)

    monkeypatch.setattr(LoopController, "command", broken)
    with pytest.raises(RuntimeError, match="a defect in the controller"):
        hybrid(CASE1, ['roughness.class="none"'], "handcoded", tmp_path / "run", reference=False)
    _, k, _, phase, c = commands(partial_of(tmp_path / "run") / "commands.csv")  # no summary: it stays partial
    assert (phase == "test").sum() == 199 and (phase == "ramp").sum() > 0 and k.tolist() == list(range(1, len(k) + 1))
    assert c[198, 0] < -1e-4 and c[-1, 0] == 0.0  # from the loaded bridge back to the start (smooth road: 0)


# ------------------------------------------------------------------ interlocks on what is measured

def lying_lab(monkeypatch, offset, after=0, delay=0):
    """The virtual specimen reports its actuator displacement ``offset`` m off from the ``after``-th
    measurement on (0: from the start), or ``delay`` measurements late."""
    from vbcs_mb.hybrid.lab import specimen

    real, seen = specimen.VehicleSpecimen.measure, []

    def measure(self):
        disp, force = real(self)
        seen.append(disp.copy())
        if delay:
            disp = seen[max(len(seen) - 1 - delay, 0)]
        return (disp + offset if len(seen) > after else disp), force

    monkeypatch.setattr(specimen.VehicleSpecimen, "measure", measure)
    from vbcs_mb.hybrid.lab.local import LocalSite

    rehearse = LocalSite.arm

    def arm(self, *a, **kw):  # measurements count from the test's start: the rest after the rehearsal is the 1st
        rehearse(self, *a, **kw)
        seen[:] = seen[-1:]

    monkeypatch.setattr(LocalSite, "arm", arm)


@pytest.mark.parametrize("offset, after, reason", [
    (0.5, 0, r"act1 measured displacement 0.5013 m is 0.5 m from the numerical substructure's start, beyond the "
             r"tracking limit 0.02 m"),
    (0.5, 100, r"act1 measured displacement 0.50\d* m is beyond the stroke limit 0.1 m from its start"),
    (0.05, 100, r"act1 measured displacement 0.05\d* m is 0.05\d* m from its command, beyond the tracking limit "
                r"0.02 m"),
])
def test_a_lab_measuring_far_from_the_command_stops_safely(tmp_path, monkeypatch, offset, after, reason):
    # the issue: a lab 0.5 m (5x the stroke) from the command ran all 900 steps, then failed on a metric
    lying_lab(monkeypatch, offset, after)
    with pytest.raises(VbcsError) as e:
        hybrid(CASE1, [], "handcoded", tmp_path, reference=True, compensation="none")  # the uncompensated offsets
    assert re.match(r"hybrid test stopped safely: interlock at t = [0-9.]+ s: " + reason, str(e.value))
    s = json.loads((tmp_path / "summary.json").read_text())
    ramp = s["hybrid"]["safe_ramp"]
    assert s["status"] == "interrupted" and re.search(reason, s["reason"]) and ramp["completed"]
    # measurement `after` is the one after command `after`: the test stops there, its step not kept
    assert s["steps"] == max(after - 1, 0) and s["hybrid"]["commands_sent"] == after + ramp["steps"]
    why = f"the test stopped at t = {s['t_end']:.3f} s ({s['reason']})"
    assert s["undefined"]["metrics"] == s["undefined"]["tracking"] == s["undefined"]["criteria"] == why
    assert "metrics" not in s and "tracking" not in s and "reference" not in s
    if after == 0:  # a wrong start is caught before anything is sent
        assert (ramp["steps"], ramp["reason"]) == (0, "no command had been sent")
        assert len(commands(tmp_path / "commands.csv")[1]) == 0


def test_a_metric_that_cannot_be_computed_never_fails_the_run(tmp_path, monkeypatch):
    # a lab that answers 80 ms late on a smooth road: within the tracking limit (the target moves ~1 cm/s),
    # but its lag (14 + 80 ms) is beyond J1's +-50 ms search window
    lying_lab(monkeypatch, 0.0, delay=80)
    s = hybrid(CASE1, ['roughness.class="none"'], "handcoded", tmp_path)
    assert s["status"] == "complete" and s["hybrid"]["safe_ramp"]["completed"]
    assert s["tracking"]["act1"] == {"undefined": "cross-correlation peaks at the edge of the -50..50-sample lag window: "
                                                  "the lag may lie outside it; increase max_lag"}
    assert s["metrics"]["span1.mid.disp"]["rmsd"] < 0.05  # the reference comparison is still there
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["tracking"] == s["tracking"] and "hybrid" in on_disk


def test_shipped_cases_track_well_inside_the_tracking_limit(tmp_path):
    # the default tracking limit (0.02 m) is 3x lag x the fastest target rate of the shipped cases; a
    # compensated Case 1 run (the inverse command leads the target by the lag) stays below half of it
    s = hybrid(CASE1, [], "handcoded", tmp_path, compensation="inverse", reference=False)
    d = read_timeseries(tmp_path / "timeseries.csv")
    gap = np.abs(d["act1.meas"][1:] - d["act1.cmd"][1:]).max()
    lag = 2 * 1.5 / 210.0 + 0.0005  # Eq. 15's low-frequency lag, s
    rate = np.abs(np.diff(d["act1.target"])).max() / s["dt"]
    assert 0.5 * lag * rate < gap < 0.5 * s["hybrid"]["limits"]["tracking"] == 0.01


# ------------------------------------------------------------------ the first row

@pytest.mark.parametrize("engine", ["handcoded", "exudyn"])
@pytest.mark.parametrize("case", [CASE1, CASE2])
def test_first_row_has_the_static_contact_forces(tmp_path, case, engine):
    from vbcs_mb import api
    from vbcs_mb.scenario.loader import load

    sc = load(case, ["run.t_end=0.005", 'run.verify="off"'])  # the plain run at the test's own step
    plain, test = api.run(sc, engine), api.hybrid(sc, engine, reference=False)
    forces = [c for c in plain.names if c.startswith("contact") and c.endswith(".force")]
    # the same first row as a plain run (the static equilibrium, to 1e-7: the engines' own statics)
    np.testing.assert_allclose([test[c][0] for c in forces], [plain[c][0] for c in forces], rtol=1e-7)
    v = sc.to_setup().vehicle
    car = test.summary["hybrid"]["specimen_car"]
    own = [f"{c.name}.force" for c in v.without_car(car)[1].contacts]
    # the specimen's contacts carry its static weight at t = 0 (the issue: 0)
    assert sum(test[c][0] for c in own) == pytest.approx(v.car_mass(car) * G, rel=1e-9)
