"""The lab's own envelope, independent of the client's gate: a command outside it is refused whatever the client
checked; the lab then ramps its actuators to rest within its limits and ends the session."""

import math
import os
import re

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given, settings, strategies as st
from labkit import ACTS, DT, KEY, LINK, Lag, Recording, Spring

from vbcs_mb.hybrid.link.labrun import envelope_from
from vbcs_mb.hybrid.link.labserver import LabServer
from vbcs_mb.hybrid.link.limits import Envelope
from vbcs_mb.errors import LabLinkError
from vbcs_mb.hybrid.link.remote import UdpSite
from vbcs_mb.hybrid.site import ActuatorSpec
from vbcs_mb.scenario.loader import load

EXAMPLES = int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", "200"))
LIMITS = Envelope(stroke=0.01, velocity=0.2, acceleration=50.0, force=1.5e5)


def commands(n):
    """Commands that start smoothly from rest: at most 4 mm, 63 mm/s, 2 m/s^2 (the first step's too), 1 kN."""
    t = np.arange(1, n + 1)[:, None] * DT
    return np.hstack([2e-3 * (1 - np.cos(2 * np.pi * 5 * t)), 1e-3 * (1 - np.cos(2 * np.pi * 3 * t)),
                      1e3 * np.sin(2 * np.pi * t)])


def lab_with(envelope, **spring):
    sites = []

    def factory():
        sites.append(Recording(ACTS, Lag(), Spring(**spring)))
        return sites[-1]

    return LabServer(factory, key=KEY, envelope=envelope), sites


def drive_until_refused(lab, bad):
    """20 good steps, then ``bad`` (a function of the 21st good command) at step 21; the refusal's LabLinkError."""
    site = UdpSite(lab.url, ACTS, DT, key=KEY, realtime=False, link_timeout=LINK)
    site.connect()
    good = commands(20)
    for k, c in enumerate(good, start=1):
        site.set_trial(k, k * DT, c)
        site.get_daq()
    site.set_trial(21, 21 * DT, bad(commands(21)[-1]))
    with pytest.raises(LabLinkError) as e:
        site.get_daq()
    site.set_trial(22, 22 * DT, good[-1])  # the session is over: told why
    with pytest.raises(LabLinkError, match=r"has ended: refused step k=21: .*; connect again \[NO_SESSION\]"):
        site.get_daq()
    site.close()
    return str(e.value)


def assert_ramped_within(applied, last, rest, env, dt=DT):
    """The commands after the last accepted one go to rest within the envelope's velocity and acceleration."""
    x = np.array([last] + [c for _, c in applied])
    v = np.diff(x[:, :2], axis=0) / dt  # the two displacement-controlled actuators
    assert np.all(np.abs(v) <= env.velocity * (1 + 1e-9))
    assert np.all(np.abs(np.diff(v, axis=0)) / dt <= env.acceleration * (1 + 1e-9))
    assert np.array_equal(x[-1], rest) and len(applied) >= round(0.5 / dt)  # at rest, after ramp_time at least


BAD = [  # (what the client sends at step 21 instead of the good command c, the refusal)
    ("stroke", lambda c: c + [0.5, 0, 0], r"act1 command 0.5\d* m is 0.5\d* m from rest, beyond this lab's stroke "
                                          r"limit 0.01 m"),
    ("velocity", lambda c: c + [0.0003, 0, 0], r"act1 command rate 0.3\d* m/s is beyond this lab's velocity limit "
                                               r"0.2 m/s"),
    ("acceleration", lambda c: c + [0, 0.0001, 0], r"act2 command acceleration \d+(\.\d+)? m/s\^2 is beyond this "
                                                   r"lab's acceleration limit 50 m/s\^2"),
    ("force command", lambda c: c + [0, 0, 2e5], r"act3 force command 2\d+ N is beyond this lab's force limit "
                                                 r"150000 N"),
]


@pytest.mark.parametrize("what, bad, reason", BAD, ids=[b[0] for b in BAD])
def test_a_command_outside_the_labs_envelope_is_refused_and_the_actuators_ramped_to_rest(what, bad, reason):
    lab, sites = lab_with(LIMITS)
    with lab:
        message = drive_until_refused(lab, bad)
        s = lab.stats()
    assert re.search(rf"the lab stopped the test at step k=21: step k=21: {reason}: not applied; actuators ramped to "
                     rf"rest within the lab's limits; session ended \[ENVELOPE\]$", message), message
    applied = sites[0].applied
    assert [k for k, _ in applied[:20]] == list(range(1, 21)) and np.array_equal([c for _, c in applied[:20]],
                                                                                 commands(20))
    assert applied[20][0] == 21 and not np.array_equal(applied[20][1], bad(commands(21)[-1]))  # never applied
    rest = np.array([0.0, 0.0, 0.0])  # Spring at rest: zero displacement, zero horizontal force
    assert_ramped_within(applied[20:], commands(20)[-1], rest, LIMITS)
    assert (s["refused"], s["ramps"], s["steps"]) == (1, 1, 20) and lab.session is None


def test_a_measured_force_outside_the_envelope_ends_the_session():
    env = Envelope(stroke=0.01, force=1.5e5)
    lab, sites = lab_with(env, k=1e8)  # the good steps reach 1.4 mm (1.4e5 N); 10 mm asked, 2.6 mm reached
    with lab:
        message = drive_until_refused(lab, lambda c: np.array([0.01, 0.0, 0.0]))
    assert re.search(r"step k=21: act1 measured force 1\d+ N is 2.\d+e\+05 N from its rest value, beyond this lab's "
                     r"force limit 150000 N: actuators ramped to rest within the lab's limits; session ended "
                     r"\[ENVELOPE\]$", message), message
    assert np.array_equal(sites[0].applied[-1][1], [0.0, 0.0, 0.0])  # ramped to rest


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(x0=st.floats(-0.1, 0.1), v0=st.floats(-1.0, 1.0), rest=st.floats(-0.1, 0.1), vmax=st.floats(0.05, 2.0),
       amax=st.floats(1.0, 100.0), f0=st.floats(-1e5, 1e5), dt=st.sampled_from([1e-3, 5e-4, 2e-3]))
@pytest.mark.heavy
def test_the_labs_ramp_stays_within_its_limits(x0, v0, rest, vmax, amax, f0, dt):
    v0 = max(-vmax, min(vmax, v0))  # the last command passed the velocity check
    env = Envelope(velocity=vmax, acceleration=amax)
    acts = (ActuatorSpec("a", "vertical"), ActuatorSpec("h", "horizontal", "force"))
    plan = env.ramp([x0, f0], [v0, 0.0], [rest, 0.0], dt, acts, 0.5)
    rows = np.array(list(plan))
    x = np.concatenate([[x0 - v0 * dt, x0], rows[:, 0]])  # the last two commands, then the ramp
    v = np.diff(x) / dt
    assert np.all(np.abs(v) <= vmax * (1 + 1e-9) + 1e-12)
    assert np.all(np.abs(np.diff(v)) / dt <= amax * (1 + 1e-6) + 1e-9)
    assert rows[-1].tolist() == [rest, 0.0] and len(rows) * dt >= 0.5 - 1e-9 and len(rows) <= plan.max_steps
    # the client's safe ramp: braking first at 0.4 x the limit overshoots by at most v0^2 / (0.8 a) (+ one step)
    assert np.all(np.abs(rows[:, 0] - rest) <= abs(x0 - rest) + v0**2 / (0.8 * amax) + abs(v0) * dt + 1e-12)


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(x=st.floats(-1, 1), v0=st.floats(-1.0, 1.0), stroke=st.floats(1e-3, 0.2), vmax=st.floats(0.05, 2.0),
       amax=st.floats(10.0, 1000.0), dt=st.sampled_from([1e-3, 5e-4, 2e-3]))
def test_the_labs_ramp_from_any_applied_command_stays_inside_its_stroke(x, v0, stroke, vmax, amax, dt):
    # whatever the lab applied passed its envelope (the braking check included): its ramp never leaves the stroke
    env, acts = Envelope(stroke=stroke, velocity=vmax, acceleration=amax), (ActuatorSpec("a", "vertical"),)
    last = np.array([x * stroke])
    v = np.array([v0 * vmax])
    if env.refuse(last, last - v * dt, v, dt, [0.0], acts):  # (reached at rate v, so no acceleration)
        return  # the lab would not have applied it
    rows = np.array(list(env.ramp(last, v, [0.0], dt, acts, 0.5)))
    assert np.all(np.abs(rows) <= stroke * (1 + 1e-9)) and rows[-1, 0] == 0.0


def test_a_lab_without_limits_ramps_over_ramp_time():
    rows = np.array(list(Envelope().ramp([0.02], [0.3], [0.0], DT, (ActuatorSpec("a", "vertical"),), 0.5)))
    # it stops its 0.3 m/s within 10 steps (no acceleration limit), then comes back to rest over 0.5 s
    assert 500 <= len(rows) <= 520 and rows[-1][0] == 0.0 and np.argmax(rows[:, 0]) <= 10


def test_a_huge_lab_ramp_time_is_planned_at_once_and_never_held_in_memory():
    # lab.ramp_time = 1e9 once allocated 7.28 TiB before the first ramp command; the plan is lazy now
    import itertools

    plan = Envelope(stroke=0.1, velocity=1.0, acceleration=250.0).ramp([0.01], [0.0], [0.0], DT,
                                                                       (ActuatorSpec("a", "vertical"),), 1e9)
    assert plan.max_steps >= 1e12
    first = np.array(list(itertools.islice(plan, 3)))
    assert first.shape == (3, 1) and np.all(np.diff(first[:, 0]) < 0)  # moving to rest at once


def test_envelope_from_the_scenario(tmp_path):
    case1 = ROOT / "scenarios/case1.toml"
    s = load(case1)
    h = s.section("hybrid")
    assert envelope_from(s) == Envelope(h["stroke_limit"], h["velocity_limit"], h.get("acceleration_limit", math.inf),
                                        h["force_limit"])  # "auto": the client's interlocks
    s = load(case1, ["lab.stroke_limit=0.05", "lab.velocity_limit=1.0", "lab.acceleration_limit=20",
                     "lab.force_limit=2e5"])
    assert envelope_from(s) == Envelope(0.05, 1.0, 20.0, 2e5)
    from vbcs_mb.errors import ScenarioError

    with pytest.raises(ScenarioError, match=r"lab.velocity_limit: expected a positive number in m/s, got 0.0"):
        load(case1, ["lab.velocity_limit=0"])
    with pytest.raises(ScenarioError, match=r"lab.stroke: unknown key, did you mean 'stroke_limit'\?"):
        load(case1, ["lab.stroke=0.1"])


def test_stopping_the_lab_ramps_an_open_session_to_rest():
    lab, sites = lab_with(LIMITS)
    lab.start()
    site = UdpSite(lab.url, ACTS, DT, key=KEY, realtime=False, link_timeout=LINK)
    site.connect()
    for k, c in enumerate(commands(30), start=1):
        site.set_trial(k, k * DT, c)
        site.get_daq()
    lab.stop()  # Ctrl-C of vbcs lab: run_lab stops its server the same way
    site._abort()  # the client never hears of it
    assert_ramped_within(sites[0].applied[30:], commands(30)[-1], np.zeros(3), LIMITS)
    assert lab.stats()["ramps"] == 1 and lab.session is None
