"""Ctrl-C and SIGTERM during a hybrid test and its safe ramp: the first stops the test,
the second finishes the ramp, the third forces exit; the summary records it and keeps its hybrid
section. In process (signals sent at chosen steps) and through the command line (real signals)."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT, hybrid, partial_of

from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid.gate import MARGIN

CASE1 = ROOT / "scenarios/case1.toml"


def signal_at(monkeypatch, test_steps=(), ramp_steps=()):
    """SIGINT to this process while sending test step k (in ``test_steps``) or ramp step i (from 1),
    once per time it is listed."""
    from vbcs_mb.hybrid import experiment
    from vbcs_mb.hybrid.lab.local import LocalSite

    real_set, real_ramp, ramp = LocalSite.set_trial, experiment.ramp_to_safe, []

    def set_trial(self, k, t, command):
        if ramp:
            ramp[0] += 1
        for _ in range(ramp_steps.count(ramp[0]) if ramp else test_steps.count(k)):
            os.kill(os.getpid(), signal.SIGINT)  # the test's Signals handler counts it (main thread)
        real_set(self, k, t, command)

    def ramp_to_safe(*a, **kw):
        ramp.append(0)
        return real_ramp(*a, **kw)

    monkeypatch.setattr(LocalSite, "set_trial", set_trial)
    monkeypatch.setattr(experiment, "ramp_to_safe", ramp_to_safe)


@pytest.mark.parametrize("stop, test_steps, ramp_steps, completed", [
    ("signal", (100,), (50,), True),  # 1st stops the test, 2nd finishes the ramp
    ("signal", (100,), (50, 80), False),  # the 3rd forces exit
    ("signal", (100, 100), (), True),  # two within one step: the ramp still runs to its end
    ("interlock", (), (50,), True),  # after an interlock, the 1st during the ramp counts as the 2nd
    ("interlock", (), (50, 80), False),
])
def test_signals_during_the_ramp(tmp_path, monkeypatch, capsys, stop, test_steps, ramp_steps, completed):
    sets = ["hybrid.stroke_limit=1e-4"] if stop == "interlock" else []
    signal_at(monkeypatch, test_steps, ramp_steps)
    with pytest.raises(VbcsError) as e:
        hybrid(CASE1, sets, "handcoded", tmp_path, reference=False)
    s = json.loads((tmp_path / "summary.json").read_text())
    ramp = s["hybrid"]["safe_ramp"]
    assert s["status"] == "interrupted"
    assert s["reason"] == "SIGINT" if stop == "signal" else s["reason"].startswith("interlock")
    assert ramp["completed"] is completed and ramp["signals"] == ["SIGINT"] * len(ramp_steps)
    assert stop == "interlock" or s["steps"] == 100  # the step that saw the signal is kept
    err = capsys.readouterr().err
    if ramp_steps:
        assert "vbcs: finishing the safe ramp of the actuators to their start (" in err
    if completed:
        assert 0 < ramp["steps"] <= ramp["max_steps"] and str(e.value).startswith("hybrid test stopped safely: ")
    else:  # the 3rd during ramp step 80 (sent), checked before step 81
        assert ramp["steps"] == 80 and ramp["reason"] == "forced exit (a third Ctrl-C or SIGTERM)"
        assert str(e.value).endswith("; safe ramp not completed: forced exit (a third Ctrl-C or SIGTERM)")
        assert "safely" not in str(e.value)
        assert f"vbcs: forced exit: the safe ramp stopped after 80 of at most {ramp['max_steps']} steps" in err


def test_a_signal_in_the_final_ramp_keeps_the_complete_test(tmp_path, monkeypatch):
    # a complete test ramps back to its start too; a Ctrl-C there is the "2nd": the ramp finishes, the
    # reference run then stops at once and its metrics are undefined with the reason
    signal_at(monkeypatch, ramp_steps=(10,))
    s = hybrid(CASE1, ["run.t_end=0.3"], "handcoded", tmp_path)
    assert s["status"] == "complete" and s["hybrid"]["safe_ramp"]["completed"]
    assert s["hybrid"]["safe_ramp"]["signals"] == ["SIGINT"] and s["reference"]["status"] == "interrupted"
    assert s["undefined"]["metrics"].startswith("the reference run interrupted at t = ")
    assert "metrics" not in s and s["tracking"]["act1"]["J1_ms"] > 0  # tracking needs no reference


# ------------------------------------------------------------------ real signals through the command line

def cli_run(tmp_path, signals, ramp_time=3.0):
    """``vbcs hybrid --realtime`` (a 60 s run, a paced ramp of ~ramp_time s); the first signal once 300
    commands were sent, each next one once 200 more ramp commands were. Returns (process, stderr,
    summary, commands.csv rows, wall seconds from the last signal to the exit)."""
    out = tmp_path / "run"
    args = [sys.executable, "-m", "vbcs_mb.cli", "hybrid", str(CASE1), "--realtime", "--no-reference", "--out",
            str(out), "--set", "run.t_end=60", "--set", "run.tolerance=100", "--set", f"hybrid.ramp_time={ramp_time}"]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def count(phase):
        try:  # where the run writes until its summary is there
            return (partial_of(out) / "commands.csv").read_text().count(f",{phase},")
        except FileNotFoundError:
            return 0

    try:
        need, phase = 300, "test"
        for sig in signals:
            deadline = time.monotonic() + 120  # a loaded machine starts slowly; the run is 60 s long
            while count(phase) < need and time.monotonic() < deadline and p.poll() is None:
                time.sleep(0.02)
            assert p.poll() is None and count(phase) >= need, f"{phase}: {count(phase)} rows"
            p.send_signal(sig)
            sent = time.monotonic()
            need, phase = count("ramp") + 200, "ramp"
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate(timeout=30)
    rows = [line.split(",") for line in (out / "commands.csv").read_text().splitlines()[1:]]
    return p, err, json.loads((out / "summary.json").read_text()), rows, time.monotonic() - sent


@pytest.mark.heavy
def test_second_signal_finishes_the_ramp(tmp_path):
    p, err, s, rows, _ = cli_run(tmp_path, [signal.SIGINT, signal.SIGINT])
    ramp = s["hybrid"]["safe_ramp"]
    assert p.returncode == 130 and "Traceback" not in err
    assert "vbcs: finishing the safe ramp of the actuators to their start (" in err
    assert "vbcs: interrupted: hybrid test stopped safely: SIGINT; data up to t = " in err
    assert s["status"] == "interrupted" and s["reason"] == "SIGINT"
    assert ramp["completed"] and ramp["signals"] == ["SIGINT"] and 0 < ramp["steps"] <= ramp["max_steps"]
    cmd = np.array([float(r[3]) for r in rows])
    phase = [r[2] for r in rows]
    n = phase.index("ramp")
    assert phase == ["test"] * n + ["ramp"] * ramp["steps"] and n == s["steps"]  # the step that saw it is kept
    # back at the start; the ramp took no longer than docs/safety.md's bound (a_r = 0.4 x the acceleration
    # limit, without one max(|v0| / (10 dt), |e0| / (0.1 T^2)))
    dt, T, lim = s["dt"], 3.0, s["hybrid"]["limits"]
    v_max, start = lim["velocity"], cmd[-1]
    v0, e0 = abs(cmd[n - 1] - cmd[n - 2]) / dt, abs(cmd[n - 1] - start)
    a_r = MARGIN * lim["acceleration"] if lim.get("acceleration") else max(v0 / (10 * dt), e0 / (0.1 * T * T))
    bound = max(T, (e0 + v0**2 / (2 * a_r)) / (MARGIN * v_max)) + (v0 + 2 * MARGIN * v_max) / a_r + 5 * dt
    assert T <= ramp["duration_s"] <= bound
    assert ramp["duration_s"] == pytest.approx(ramp["steps"] * dt)


@pytest.mark.heavy
def test_third_signal_forces_exit(tmp_path):
    p, err, s, rows, after = cli_run(tmp_path, [signal.SIGTERM, signal.SIGINT, signal.SIGTERM], ramp_time=10.0)
    ramp = s["hybrid"]["safe_ramp"]
    assert p.returncode == 130 and "Traceback" not in err
    assert s["status"] == "interrupted" and s["reason"] == "SIGTERM"
    assert ramp["completed"] is False and ramp["reason"] == "forced exit (a third Ctrl-C or SIGTERM)"
    assert ramp["signals"] == ["SIGINT", "SIGTERM"] and 400 <= ramp["steps"] < ramp["max_steps"]
    assert sum(r[2] == "ramp" for r in rows) == ramp["steps"]
    assert "vbcs: forced exit: the safe ramp stopped after " in err
    assert "vbcs: interrupted: hybrid test stopped: SIGTERM; " in err and "safely" not in err.splitlines()[-1]
    # the forced exit does not wait for the rest of the ramp (> 9 s of it; writing the files and exiting
    # take well under half of that even on a loaded machine)
    left = (10.0 - ramp["duration_s"])  # ramp_time: the ramp would have taken 10 s at least
    assert left > 9.0 and after < 0.5 * left
