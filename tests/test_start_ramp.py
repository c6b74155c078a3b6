"""The start ramp (vbcs_mb.hybrid.startramp): from where the lab rests to the test's first target, before
step 1, through the gate and the audit log; a remote test over a measured profile then gives the local
result. Shortened Case 1 runs (0.3 s), the lab in a thread (tests/test_lab_cli.py has it in a process)."""

import doctest
import json
import os
import signal

import numpy as np
import pytest
from conftest import ROOT, hybrid
from labkit import KEY
from test_safety import assert_inside, commands, limits_of

from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid import startramp
from vbcs_mb.hybrid.experiment import lab_site
from vbcs_mb.hybrid.link.labserver import LabServer
from vbcs_mb.output import read_timeseries
from vbcs_mb.roughness import make_profile
from vbcs_mb.scenario.loader import load

CASE1 = ROOT / "scenarios/case1.toml"
SHORT = ["run.t_end=0.3"]


@pytest.fixture(scope="module")
def profile(tmp_path_factory):
    """A measured profile (header x,r): ISO class A, seed 7; r(0) = -2.7 mm where Case 1's lab rests at +1.3 mm."""
    path = tmp_path_factory.mktemp("profile") / "PROFILE.csv"
    x = np.arange(-50.0, 80.0, 0.05)
    np.savetxt(path, np.column_stack([x, make_profile("A", 7)(x)]), delimiter=",", header="x,r", comments="",
               fmt="%.9g")
    return path


def keyed(out):
    key = out.parent / f"{out.name}.key"
    fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.write(fd, KEY.secret.hex().encode())
    os.close(fd)
    return key


def remote(lab_sets, sets, out, **kw):
    """``vbcs lab case1.toml --set LAB_SETS`` (in a thread) and ``vbcs hybrid case1.toml --set SETS --site`` it."""
    lab_scenario = load(CASE1, SHORT + lab_sets)
    with LabServer(lambda: lab_site(lab_scenario), key=KEY) as lab:
        s = hybrid(CASE1, SHORT + sets, "handcoded", out, site_url=lab.url, reference=False, key_file=keyed(out),
                   **kw)
        return s, lab.stats()


def test_doctests_pass():
    result = doctest.testmod(startramp)
    assert result.failed == 0 and result.attempted > 0


def test_the_local_site_on_the_track_needs_no_start_ramp(tmp_path):
    s = hybrid(CASE1, SHORT, "handcoded", tmp_path, reference=False)
    ramp = s["hybrid"]["start_ramp"]
    assert (ramp["steps"], ramp["completed"]) == (0, True) and ramp["distance_m"] < startramp.TOLERANCE
    assert "start" not in commands(tmp_path / "commands.csv")[3].tolist()


def test_remote_over_a_measured_profile_gives_the_local_result(tmp_path, profile):
    sets = [f"roughness.file={profile}", "hybrid.lab_rest=level"]
    local = hybrid(CASE1, SHORT + sets, "handcoded", tmp_path / "local", reference=False)
    s, lab = remote(["hybrid.lab_rest=level"], [f"roughness.file={profile}"], tmp_path / "udp")
    a, b = read_timeseries(tmp_path / "local/timeseries.csv"), read_timeseries(tmp_path / "udp/timeseries.csv")
    assert set(a) - set(b) == {"car1.body.disp"} and len(b["t"]) == 301  # the local site adds its specimen's body
    for ch in b:  # both labs rest level and are ramped alike: bit for bit
        np.testing.assert_array_equal(a[ch], b[ch], err_msg=ch)
    assert s["hybrid"]["start_ramp"] == local["hybrid"]["start_ramp"]
    assert lab["refused"] == 0 and lab["steps"] == s["hybrid"]["commands_sent"]  # inside the lab's envelope too


def test_a_huge_start_ramp_time_is_refused_before_anything_is_planned(tmp_path):
    # 1e6 s at 1 ms would be 1.2e9 planned commands (9.6 GB): refused in one line, nothing written
    with pytest.raises(VbcsError, match=r"case1\.toml: hybrid\.start_ramp_time: expected at most 60 s, got 1000000.0$"):
        hybrid(CASE1, SHORT + ["hybrid.start_ramp_time=1e6"], "handcoded", tmp_path / "run", reference=False)
    assert not (tmp_path / "run" / "commands.csv").exists()


def test_the_start_ramp_is_logged_inside_the_limits_and_ends_at_the_first_target(tmp_path, profile):
    out = tmp_path / "run"
    s = hybrid(CASE1, SHORT + [f"roughness.file={profile}", "hybrid.lab_rest=level"], "handcoded", out,
               reference=False)
    ramp, dt = s["hybrid"]["start_ramp"], s["dt"]
    header, k, t, phase, c = commands(out / "commands.csv")
    d = read_timeseries(out / "timeseries.csv")
    n, r = s["steps"], ramp["steps"]
    target0 = d["act1.target"][0]  # the numerical substructure's start: the time series begins there, at t = 0
    assert -3e-3 < target0 < -2.5e-3  # the measured profile under the specimen, -2.7 mm
    assert ramp["completed"] and ramp["distance_m"] == pytest.approx(abs(target0), abs=1e-9)
    # about 1.2 x hybrid.start_ramp_time (2 s), at a few mm/s
    assert 2000 <= r <= 2600 and ramp["duration_s"] == pytest.approx(r * dt) and 0 < ramp["peak_rate_m_s"] < 0.01
    assert phase.tolist() == ["start"] * r + ["test"] * n + ["ramp"] * s["hybrid"]["safe_ramp"]["steps"]
    assert k.tolist() == list(range(1, len(k) + 1)) and s["hybrid"]["commands_sent"] == len(k)
    np.testing.assert_allclose(t[:r], (k[:r] - r) * dt, atol=1e-12)  # before the test: it ends at t = 0
    np.testing.assert_allclose(t[r:r + n], d["t"][1:], rtol=1e-9)
    assert c[r - 1, 0] == pytest.approx(target0, abs=1e-12)  # at the first target, at rest
    np.testing.assert_allclose(c[r:r + n, 0], d["act1.cmd"][1:], rtol=1e-9, atol=1e-15)
    assert_inside(c, np.array([0.0]), limits_of(s), dt)  # from the rest (level: 0), every command, both ramps
    assert c[-1, 0] == pytest.approx(0.0, abs=1e-12)  # the safe ramp ends at the rest, where the gate started
    assert abs(d["act1.meas"][0] - target0) < 1e-5  # the actuator followed (lag x 2 mm/s, then it settles)


def test_a_remote_lab_on_its_own_track_completes_and_nearly_agrees(tmp_path, profile):
    # the lab rests on the scenario's own (class "paper") track, 4 mm from the measured profile's start; before
    # the start ramp this stopped at step 1: "act1 command rate -4.061 m/s exceeds the velocity limit 1 m/s"
    s, lab = remote([], [f"roughness.file={profile}"], tmp_path / "udp")
    hybrid(CASE1, SHORT + [f"roughness.file={profile}"], "handcoded", tmp_path / "local", reference=False)
    ramp = s["hybrid"]["start_ramp"]
    assert s["status"] == "complete" and ramp["completed"] and ramp["distance_m"] == pytest.approx(4.05e-3, abs=1e-4)
    a, b = read_timeseries(tmp_path / "local/timeseries.csv"), read_timeseries(tmp_path / "udp/timeseries.csv")
    # what differs: the specimen left at rest on the track (local) or moved there by the ramp (remote), whose
    # residual bounce in the undamped sprung mass moves the midspan by a few um
    mid = np.abs(a["span1.mid.disp"] - b["span1.mid.disp"]).max() / np.abs(a["span1.mid.disp"]).max()
    assert 0 < mid < 5e-3, mid
    assert lab["refused"] == 0


def test_a_signal_in_the_start_ramp_stops_before_the_test_and_ramps_back(tmp_path, profile, monkeypatch):
    from vbcs_mb.hybrid.lab.local import LocalSite

    real = LocalSite.set_trial

    def set_trial(self, k, t, command):  # Ctrl-C at the 300th command of the start ramp
        if k == 300:
            os.kill(os.getpid(), signal.SIGINT)
        real(self, k, t, command)

    monkeypatch.setattr(LocalSite, "set_trial", set_trial)
    out = tmp_path / "run"
    with pytest.raises(VbcsError) as e:
        hybrid(CASE1, SHORT + [f"roughness.file={profile}", "hybrid.lab_rest=level"], "handcoded", out,
               reference=False)
    assert str(e.value).startswith("hybrid test stopped safely: SIGINT; data up to t = 0.000 s")
    s = json.loads((out / "summary.json").read_text())
    assert (s["status"], s["reason"], s["steps"]) == ("interrupted", "SIGINT", 0)
    assert s["hybrid"]["start_ramp"]["steps"] == 300 and s["hybrid"]["start_ramp"]["reason"] == "SIGINT"
    _, k, _, phase, c = commands(out / "commands.csv")
    assert phase.tolist() == ["start"] * 300 + ["ramp"] * s["hybrid"]["safe_ramp"]["steps"]
    assert s["hybrid"]["safe_ramp"]["completed"] and c[-1, 0] == pytest.approx(0.0, abs=1e-12)  # back at rest
    assert_inside(c, np.array([0.0]), limits_of(s), s["dt"])


def test_a_lab_that_does_not_follow_the_start_ramp_trips_it(tmp_path, profile, monkeypatch):
    from vbcs_mb.hybrid.lab.local import LocalSite

    real = LocalSite.get_daq

    def flipped(self):  # a displacement sensor wired the wrong way round (the rest, 0, reads right)
        d = real(self)
        return type(d)(d.k, d.t, -d.disp, d.force)

    monkeypatch.setattr(LocalSite, "get_daq", flipped)
    out = tmp_path / "run"
    with pytest.raises(VbcsError, match=r"^hybrid test stopped safely: start ramp: interlock at t = -[0-9.]+ s: act1 "
                                        r"measured displacement 0.00199\d* m is 0.004\d* m from its command, beyond "
                                        r"the tracking limit 0.004 m"):
        hybrid(CASE1, SHORT + [f"roughness.file={profile}", "hybrid.lab_rest=level", "hybrid.tracking_limit=0.004"],
               "handcoded", out, reference=False)
    s = json.loads((out / "summary.json").read_text())
    assert s["steps"] == 0 and not s["hybrid"]["start_ramp"]["completed"] and s["hybrid"]["safe_ramp"]["completed"]
