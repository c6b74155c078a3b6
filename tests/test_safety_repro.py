"""The 18 safety reproductions ("no bypass, no lost folder"), one test (or a few) per case, each
ending as docs/safety.md says it should. docs/safety.md lists them with these tests."""

import json
import os
import re
import resource
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, partial_of
from labkit import ACTS, DT, KEY, Lag, Recording, Spring

from vbcs_mb.errors import ScenarioError, VbcsError
from vbcs_mb.hybrid.link.auth import KeyFileError, make_key_file, read_key_file
from vbcs_mb.hybrid.link.labserver import LabServer
from vbcs_mb.hybrid.link.limits import Envelope
from vbcs_mb.hybrid.link.protocol import pack_hello, pack_trial
from vbcs_mb.scenario.loader import load

CASE1 = ROOT / "scenarios/case1.toml"
VBCS = [sys.executable, "-m", "vbcs_mb.cli"]
ADDR = ("127.0.0.1", 40000)  # the client's address, as the lab sees it (the lab is driven by handle())


def vbcs(*args, cwd=None, limit_bytes=None, timeout=600):
    """``vbcs ARGS`` in a subprocess (with a file-size limit: ``ulimit -f``); (exit code, stdout, stderr)."""
    pre = None
    if limit_bytes is not None:
        def pre():
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    r = subprocess.run(VBCS + [str(a) for a in args], capture_output=True, text=True, cwd=cwd, preexec_fn=pre,
                       timeout=timeout, env={**os.environ, "MPLBACKEND": "Agg"})
    return r.returncode, r.stdout, r.stderr


def one_line(err):
    """The single ``vbcs: error:`` line of ``err`` (and no traceback)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vbcs: error: ") and "Traceback" not in err, err
    return lines[0]


# ------------------------------------------------------------------ 1: the lab's acceleration after gaps

class Lab:
    """A keyed lab with its own envelope, driven datagram by datagram (``handle(data, addr, now)``)."""

    def __init__(self, envelope, **options):
        self.sites, self.lines = [], []

        def factory():
            self.sites.append(Recording(ACTS, Lag(), Spring()))
            return self.sites[-1]

        self.server = LabServer(factory, key=KEY, envelope=envelope, log=self.lines.append, **options)
        self.seq, self.t0 = 1, time.monotonic()  # the lab's clock: now (s) is counted from t0

    def open(self, now=0.0, send_ns=0):
        self.server.handle(pack_hello(1, DT, ACTS, os.urandom(16), key=KEY, send_ns=send_ns), ADDR, self.t0 + now)
        self.session = self.server.offer
        assert self.session is not None
        return self.session

    def trial(self, k, cmd, now, send_ns=None):
        self.seq += 1
        s = self.session
        sent = int(now * 1e9) if send_ns is None else send_ns
        self.server.handle(pack_trial(s.id, self.seq, k, k * DT, cmd, key=s.key, send_ns=sent), ADDR, self.t0 + now)

    def applied(self):
        return [(k, c.tolist()) for k, c in self.sites[0].applied]


ENV = Envelope(stroke=0.1, velocity=1.0, acceleration=250.0, force=1e6)


def test_1_the_labs_acceleration_limit_holds_at_the_first_step():
    lab = Lab(ENV)
    lab.open()
    lab.trial(1, [0.0009, 0.0, 0.0], now=0.001)  # 0.9 m/s from rest in one step: 900 m/s^2
    assert lab.server.session is None and lab.server.counts["refused"] == 1
    assert (0.0009 not in [c[0] for _, c in lab.applied()])
    assert re.search(r"refused step k=1: act1 command acceleration 900 m/s\^2 is beyond this lab's acceleration "
                     r"limit 250 m/s\^2", lab.server._ended[lab.session.id].ended)


def test_1_the_labs_acceleration_limit_holds_after_a_gap():
    # a keyed client that sends TRIALs only for odd k: the lab holds through each missing step (the actuator
    # is at rest there), so the next jump is an acceleration from rest; it was not checked at all
    lab = Lab(ENV)
    lab.open()
    lab.trial(1, [1e-7, 0.0, 0.0], now=0.001)  # 0.1 m/s^2 from rest: applied
    lab.trial(3, [1e-7 + 0.0009, 0.0, 0.0], now=0.003)  # after the held k=2: 900 m/s^2
    assert [k for k, _ in lab.applied()[:1]] == [1] and lab.server.counts["refused"] == 1
    assert all(c[0] < 0.0009 for _, c in lab.applied())  # the jump never moved the actuator
    assert "refused step k=3: act1 command acceleration 900 m/s^2" in lab.server._ended[lab.session.id].ended
    # a small step after a gap is fine: 2e-7 m from rest at 1 ms is 0.2 m/s^2
    lab = Lab(ENV)
    lab.open()
    lab.trial(1, [1e-7, 0.0, 0.0], now=0.001)
    lab.trial(3, [3e-7, 0.0, 0.0], now=0.003)
    assert [k for k, _ in lab.applied()] == [1, 2, 3] and lab.server.session is not None


# ------------------------------------------------------------------ 2: the ramp under a full disk

def test_2_a_full_disk_does_not_block_the_safe_ramp(tmp_path):
    # ulimit -f 12: the audit write fails at k = 404; no ramp command was sent before, the actuators held a
    # mid-motion command and the run ended in a traceback with commands.csv on half a line
    code, out, err = vbcs("hybrid", CASE1, "--no-reference", "--compensation", "none", "--set", 'hybrid.plant_file=""',
                          "--out", tmp_path / "h", limit_bytes=12 * 1024)  # the loop as measured: no identification
    line = one_line(err)
    assert code == 2 and line.startswith("vbcs: error: hybrid test stopped safely: the audit log failed: cannot "
                                         f"write {tmp_path}/h/commands.csv: File too large at k = 404")
    assert "commands.csv holds the 403 commands before that, not the ramp's" in line
    s = json.loads((tmp_path / "h" / "summary.json").read_text())
    ramp, audit = s["hybrid"]["safe_ramp"], s["hybrid"]["audit"]
    assert ramp["completed"] and ramp["steps"] > 0 and audit["unwritten"] == ramp["steps"] and audit["lines"] == 403
    text = (tmp_path / "h" / "commands.csv").read_text()
    assert text.endswith("\n") and [int(r.split(",")[1]) for r in text.splitlines()[1:]] == list(range(1, 404))


def test_2_vbcs_run_under_a_full_disk_ends_in_one_line(tmp_path):
    code, out, err = vbcs("run", CASE1, "--out", tmp_path / "r", limit_bytes=12 * 1024)
    partial = partial_of(tmp_path / "r")
    # the first block's write fails; with two cores it is written in a thread while the next block steps
    # (vbcs_mb.csvqueue), so the run stops at the next block, its rows in memory
    stop = "1.0000" if (os.cpu_count() or 1) > 1 else "0.5000"
    assert code == 2 and one_line(err) == (f"vbcs: error: cannot write {tmp_path}/r/timeseries.csv: File too large "
                                           f"(after 0 rows): the run stopped at t = {stop} s; what was written is in "
                                           f"{partial} (no summary)")
    assert not (tmp_path / "r").exists()  # nothing that passes for a result
    assert (partial / "timeseries.csv").read_text().count("\n") == 1  # its header, whole


def test_2_the_audit_log_never_stops_the_ramp(tmp_path, monkeypatch):
    from vbcs_mb.hybrid.gate import AuditFailed, AuditLog
    from vbcs_mb.hybrid.site import ActuatorSpec

    log = AuditLog(tmp_path / "commands.csv", (ActuatorSpec("act1", "vertical"),))
    real, calls = os.write, []

    def full(fd, data):  # the disk fills during the 3rd line: half of it lands, then ENOSPC
        calls.append(1)
        if len(calls) == 3:
            return real(fd, data[:7])
        if len(calls) >= 4:
            raise OSError(28, "No space left on device")
        return real(fd, data)

    monkeypatch.setattr(os, "write", full)
    log.write(0.001, 1, "test", [1e-5])
    log.write(0.002, 2, "test", [2e-5])
    with pytest.raises(AuditFailed, match=r"the audit log failed: cannot write .*commands.csv: No space left on "
                                          r"device at k = 3: command k = 3 not sent"):
        log.write(0.003, 3, "test", [3e-5])
    log.write(0.003, 3, "ramp", [2e-5])  # the ramp goes on: its lines are kept
    monkeypatch.setattr(os, "write", real)
    assert log.state() == {"lines": 2, "failed": log.failed, "unwritten": 1}
    log.close()  # room again: the kept lines are written then
    lines = (tmp_path / "commands.csv").read_text().splitlines()
    assert lines == ["t,k,phase,act1.cmd", "0.001,1,test,1e-05", "0.002,2,test,2e-05", "0.003,3,ramp,2e-05"]


# ------------------------------------------------------------------ 3: ramp_time, signals, "at rest"

@pytest.mark.parametrize("key, cap", [("hybrid.ramp_time", "60"), ("lab.ramp_time", "60"),
                                      ("hybrid.step_timeout", "10"), ("hybrid.link_timeout", "3600"),
                                      ("lab.hold_timeout", "3600")])
def test_3_and_5_every_time_key_is_bounded_when_read(key, cap):
    with pytest.raises(ScenarioError, match=rf"{re.escape(key)}: expected at most {cap} s, got (1000000000\.0|1e\+29)"):
        load(CASE1, [f"{key}={'1e29' if 'timeout' in key else '1e9'}"])


def test_3_every_time_like_key_of_the_hybrid_and_lab_sections_has_a_cap():
    from vbcs_mb.scenario.schema import SECTIONS

    for section in ("hybrid", "lab"):
        for name, p in SECTIONS[section].items():
            if p.unit == "s" or name == "max_hold":
                assert "<=" in p.rule, f"{section}.{name} has no upper bound"


def test_3_a_huge_ramp_is_planned_at_once():
    from vbcs_mb.hybrid.gate import Limits, RampPlan

    t0 = time.perf_counter()
    plan = RampPlan([0.01], [0.01], [0.0], [True], Limits(0.1, 1.0, 250.0), 1e-3, 1e9)
    first = next(iter(plan))
    assert time.perf_counter() - t0 < 0.5 and plan.max_steps > 1e12 and 0 < first[0] < 0.01


def test_3_the_lab_never_says_at_rest_unless_it_is(tmp_path):
    # the lab's site fails during its ramp to rest: its console and its exit say so, in one line each
    from vbcs_mb.hybrid.link.labserver import run_lab
    from vbcs_mb.hybrid.link.remote import UdpSite

    class Failing(Recording):
        def set_trial(self, k, t, command):
            if k > 5:
                raise RuntimeError("valve stuck")
            super().set_trial(k, t, command)

    lines, stop = [], threading.Event()
    port = []

    def serve():
        import socket

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port.append(s.getsockname()[1])
        out.append(run_lab(f"udp://127.0.0.1:{port[0]}", lambda: Failing(ACTS, Lag(), Spring()), stop,
                           log=lines.append, key=KEY))

    out = []
    th = threading.Thread(target=serve, daemon=True)
    th.start()
    while not port:
        time.sleep(0.01)
    time.sleep(0.2)
    site = UdpSite(f"udp://127.0.0.1:{port[0]}", ACTS, DT, key=KEY, realtime=False, link_timeout=10)
    site.connect()
    for k in range(1, 6):
        site.set_trial(k, k * DT, [1e-6 * k * k, 0.0, 0.0])
        site.get_daq()
    site._abort()
    stop.set()
    th.join(10)
    assert out[0]["unsafe"] and "the ramp to rest failed: RuntimeError: valve stuck" in out[0]["unsafe"][0]
    assert any("NOT at rest" in line for line in lines) and not any("ramped to rest in" in line for line in lines)


# ------------------------------------------------------------------ 4: guessable keys

@pytest.mark.parametrize("secret, why", [
    (bytes(32), "all its bytes are 0x00"),
    (bytes(range(32)), "it is the test-vector key printed in docs/protocol.md"),
    (b"\x5a\xa5" * 16, "it repeats a 2-byte pattern"),
    (bytes((7 * i + 3) % 256 for i in range(32)), "it is a regular sequence (only 1 distinct steps between its bytes)"),
    (b"correct horse battery staple 123", "it is the hex of text (a passphrase), not random bytes"),
    (bytes([1, 2, 3, 4, 5, 6, 7, 8] * 2 + [9, 8, 7, 6, 5, 4, 3, 2] * 2), "it is a regular sequence"),
])
def test_4_guessable_keys_are_refused(tmp_path, secret, why):
    p = tmp_path / "k.key"
    fd = os.open(p, os.O_WRONLY | os.O_CREAT, 0o600)
    os.write(fd, secret.hex().encode() + b"\n")
    os.close(fd)
    with pytest.raises(KeyFileError) as e:
        read_key_file(p)
    assert str(e.value).startswith(f"--key {p}: a key anyone could guess ({why}") and str(e.value).endswith(
        "expected random bytes; make one with vbcs lab --make-key FILE")


def test_4_a_lab_with_a_guessable_key_does_not_start(tmp_path):
    p = tmp_path / "zero.key"
    fd = os.open(p, os.O_WRONLY | os.O_CREAT, 0o600)
    os.write(fd, b"0" * 64 + b"\n")
    os.close(fd)
    code, out, err = vbcs("lab", CASE1, "--listen", "udp://0.0.0.0:0", "--key", p, timeout=120)
    assert code == 2 and one_line(err) == (f"vbcs: error: --key {p}: a key anyone could guess (all its bytes are "
                                           f"0x00): expected random bytes; make one with vbcs lab --make-key FILE")
    made = make_key_file(tmp_path / "good.key")
    assert read_key_file(tmp_path / "good.key").secret == made.secret  # what --make-key writes passes


# ------------------------------------------------------------------ 5: step_timeout = 1e29

def test_5_a_huge_step_timeout_is_refused_in_the_library_too():
    from vbcs_mb.hybrid.link.remote import UdpSite

    with pytest.raises(VbcsError, match=r"expected 0 < step_timeout <= 10 s"):
        UdpSite("udp://127.0.0.1:9", ACTS, DT, key=KEY, step_timeout=1e29)


# ------------------------------------------------------------------ 6: stale TRIALs after a stall

def test_6_a_trial_sent_longer_ago_than_the_watchdog_allows_never_moves_an_actuator():
    lab = Lab(Envelope(), hold_timeout=10.0)
    lab.open(now=100.0, send_ns=0)  # the client's clock starts at 0, the lab's reads 100 s
    lab.trial(1, [1e-7, 0.0, 0.0], now=100.001, send_ns=1_000_000)
    # a datagram that waited 25 s in a queue (the lab was stopped): heard now, sent long ago
    lab.trial(2, [2e-7, 0.0, 0.0], now=125.002, send_ns=2_000_000)
    assert [k for k, _ in lab.applied()][:1] == [1] and all(c[0] != 2e-7 for _, c in lab.applied())
    assert lab.server.counts["too_old"] == 1 and lab.server.session is None
    assert "a TRIAL sent 25 s ago, more than 10 s (the lab's watchdog): not applied" in \
           lab.server._ended[lab.session.id].ended


def test_6_the_watchdog_fires_before_a_queued_datagram_is_acted_on():
    lab = Lab(Envelope(), hold_timeout=10.0)
    lab.open(now=0.0)
    lab.trial(1, [1e-7, 0.0, 0.0], now=0.001)
    lab.server.watchdog(lab.t0 + 25.0)  # what serve_forever does first, when it reads the queue 25 s later
    lab.trial(2, [2e-7, 0.0, 0.0], now=25.0, send_ns=2_000_000)
    assert all(c[0] != 2e-7 for _, c in lab.applied()) and lab.server.counts["expired"] == 1
    assert "no datagram for 10 s (the lab's watchdog)" in lab.server._ended[lab.session.id].ended


def test_6_a_stopped_lab_applies_no_queued_trial_when_it_resumes(tmp_path):
    # the real thing: `vbcs lab` SIGSTOPped for 2 s (its watchdog: 0.5 s) while the client re-sends its TRIAL
    from vbcs_mb.hybrid.experiment import lab_site
    from vbcs_mb.errors import LabLinkError
    from vbcs_mb.hybrid.link.remote import UdpSite

    key = tmp_path / "k.key"
    k = make_key_file(key)
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p = subprocess.Popen(VBCS + ["lab", str(CASE1), "--listen", f"udp://127.0.0.1:{port}", "--key", str(key),
                                 "--hold-timeout", "3"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        acts = lab_site(load(CASE1)).actuators
        site = UdpSite(f"udp://127.0.0.1:{port}", acts, DT, key=k, realtime=False, link_timeout=30,
                       connect_timeout=5)
        while True:
            try:
                site.connect()
                break
            except LabLinkError:
                assert time.monotonic() < deadline
        rest = site.get_daq().disp
        for i in range(1, 21):  # (the lab's first steps compile its virtual lab: seconds on a loaded machine)
            site.set_trial(i, i * DT, rest)
            site.get_daq()
        os.kill(p.pid, signal.SIGSTOP)
        site.set_trial(21, 21 * DT, rest)  # queued (and re-sent) while the lab is stopped
        threading.Timer(6.0, lambda: os.kill(p.pid, signal.SIGCONT)).start()
        with pytest.raises(LabLinkError, match=r"has ended: no datagram for 3 s \(the lab's watchdog\); connect "
                                               r"again \[NO_SESSION\]"):
            site.get_daq()
        site._abort()
    finally:
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=60)
    ended = [line for line in out.splitlines() if line.startswith("lab: session") and " ended: " in line]
    assert len(ended) == 1 and "no datagram for " in ended[0] and "ramped to rest in" in ended[0]
    assert out.count("[NO_SESSION]") <= 2  # one console line for the re-sent TRIALs, not one each


def test_6_replays_of_an_ended_session_print_one_line_a_second():
    lab = Lab(Envelope())
    lab.open()
    lab.trial(1, [1e-7, 0.0, 0.0], now=0.001)
    s = lab.session
    lab.server._end(s, "BYE")
    before = len(lab.lines)
    for i in range(1000):
        lab.trial(2, [1e-7, 0.0, 0.0], now=0.002)
    assert lab.server.counts["errors"] == 1000 and len(lab.lines) - before == 1


# ------------------------------------------------------------------ 7: a padded profile

def profile_rows(x0=-20.0, x1=80.0, dx=0.05, seed=3):
    from vbcs_mb.roughness import ISO_CLASSES, GeneratedProfile

    x = np.arange(x0, x1 + dx / 2, dx)
    return x.tolist(), np.asarray(GeneratedProfile(ISO_CLASSES["C"], seed)(x), dtype=float).ravel().tolist()


def test_7_a_profile_is_rated_over_the_track_it_runs_on_per_metre(tmp_path):
    # 400 000 zero rows added at x = -1e6 m once diluted the RMS over rows 160-fold: the a-priori step rule let
    # run.dt = 1.75 ms through for a quarter car with CR (5.1 % off), where the unpadded file is refused
    from vbcs_mb.accuracy import check_step, limits, roughness_scale, track_of
    from vbcs_mb.errors import StabilityError

    x, r = profile_rows()
    plain, padded = tmp_path / "plain.csv", tmp_path / "padded.csv"
    plain.write_text("x,r\n" + "".join(f"{a!r},{b!r}\n" for a, b in zip(x, r)))
    pad = (-1e6 + np.arange(400_000) * 1.0).tolist()  # 400 000 zero rows far away: the track is unchanged
    padded.write_text("x,r\n" + "".join(f"{a!r},0\n" for a in pad) + "".join(f"{a!r},{b!r}\n" for a, b in zip(x, r)))
    sets = ['handcoded.integrator="cr"', "run.dt=0.00175", 'run.verify="off"']  # the rule alone decides
    qc = with_vehicle(tmp_path, "qc", "quarter_car")
    a, b = (load(qc, sets + [f'roughness.file="{f}"']).to_setup() for f in (plain, padded))
    assert roughness_scale(a.profile, track_of(a)) == pytest.approx(roughness_scale(b.profile, track_of(b)), rel=1e-12)
    assert limits(a, "handcoded", "cr")["roughness"][0] == pytest.approx(limits(b, "handcoded", "cr")["roughness"][0])
    for setup in (a, b):
        with pytest.raises(StabilityError, match=r"too coarse for a 2 % accurate run: the roughness \(RMS "):
            check_step(setup, "handcoded", "cr")


# ------------------------------------------------------------------ 8 and 14: what a script's build() returns

SCRIPT = '''from vbcs_mb.params import Param
from vbcs_mb.vehicle.builder import Body, Contact, SpringDamper, Vehicle, VehicleBuilder

PARAMETERS = {{"mass": Param(5750.0, "kg", "sprung mass", "float", "positive")}}


def build(p):
    return Vehicle((Body("car1.body", 1, {mass}, x={x}),), (Contact("contact1", 1, {x}),),
                   (SpringDamper("car1.susp", "car1.body", "contact1", 1.595e6),), name="{name}")
'''


def with_vehicle(tmp_path, name, model):
    """Case 1 with ``[vehicle] model = MODEL`` (its default keys) instead of its sprung mass."""
    text = re.sub(r"\[vehicle\][^\[]*", f'[vehicle]\nmodel = "{model}"\n\n', CASE1.read_text())
    text = text[:text.index("[perturb]")]  # its ranges name the sprung mass's keys
    sc = tmp_path / f"{name}.toml"
    sc.write_text(text)
    return sc


def script_scenario(tmp_path, name, mass="p['mass']", x=0.0):
    (tmp_path / "models").mkdir(exist_ok=True)
    (tmp_path / "models" / f"{name}.py").write_text(SCRIPT.format(mass=mass, x=x, name=name))
    return with_vehicle(tmp_path, name, name)


def test_8_a_vehicle_a_script_made_by_hand_is_normalised_like_the_builders(tmp_path):
    from vbcs_mb import api

    at0 = api.run(load(script_scenario(tmp_path, "at0"))).summary
    at12 = api.run(load(script_scenario(tmp_path, "at12", x=12.0))).summary  # once: DAF 1.87, the load at midspan
    assert at12["daf"] == pytest.approx(at0["daf"], rel=1e-12) and abs(at0["daf"] - 1.09) < 0.2


@pytest.mark.parametrize("mass, why", [("0.0", r"body 'car1.body': mass must be > 0 and inertia >= 0 \(got 0.0, 0.0\)"),
                                       ("-5750.0", r"body 'car1.body': mass must be > 0 and inertia >= 0 \(got -5750.0, 0.0\)"),
                                       ("float('nan')", r"body 'car1.body': mass must be a finite number, got nan")])
def test_14_a_script_vehicle_with_a_zero_or_negative_mass_is_one_line(tmp_path, mass, why):
    sc = script_scenario(tmp_path, "bad", mass=mass)
    code, out, err = vbcs("run", sc, "--out", tmp_path / "o", timeout=300)
    assert code == 2 and re.fullmatch(rf"vbcs: error: {re.escape(str(sc))}: vehicle.model: model script .*bad.py: "
                                      rf"build\(\) returned a vehicle the builder would refuse: {why}", one_line(err))


# ------------------------------------------------------------------ 9: sweep resume hashes contents

def test_9_sweep_resume_sees_an_edited_roughness_file_and_model_script(tmp_path):
    from vbcs_mb.sweep.core import plan, run_sweep

    x, r = profile_rows(-10, 40, 0.1)
    prof = tmp_path / "p.csv"
    prof.write_text("x,r\n" + "".join(f"{a!r},{b!r}\n" for a, b in zip(x, r)))
    sc = script_scenario(tmp_path, "car")
    sets = [f'roughness.file="{prof}"', "run.t_end=0.3", "run.tolerance=100"]
    pl = plan(sc, [("run.speed_kmh", [100.0, 120.0])], overrides=sets, out=tmp_path / "s")
    first = run_sweep(pl, workers=0, progress=False)
    assert first.executed == 2 and first.failed == 0
    again = run_sweep(plan(sc, [("run.speed_kmh", [100.0, 120.0])], overrides=sets, out=tmp_path / "s"), workers=0,
                      progress=False)
    assert again.executed == 0 and again.skipped == 2  # nothing changed: resumed
    prof.write_text("x,r\n" + "".join(f"{a!r},{10 * b!r}\n" for a, b in zip(x, r)))  # 10x rougher, same name
    rougher = run_sweep(plan(sc, [("run.speed_kmh", [100.0, 120.0])], overrides=sets, out=tmp_path / "s"),
                        workers=0, progress=False)
    assert rougher.executed == 2 and rougher.skipped == 0
    assert rougher.rows[0]["peak_midspan_acc"] != first.rows[0]["peak_midspan_acc"]
    (tmp_path / "models" / "car.py").write_text(SCRIPT.format(mass="2 * p['mass']", x=0.0, name="car"))
    heavier = run_sweep(plan(sc, [("run.speed_kmh", [100.0, 120.0])], overrides=sets, out=tmp_path / "s"),
                        workers=0, progress=False)
    assert heavier.executed == 2 and heavier.skipped == 0  # the script changed: run again, a new answer
    assert heavier.rows[0]["peak_midspan_disp"] != rougher.rows[0]["peak_midspan_disp"]


def test_9_a_file_hashed_twice_in_one_clock_tick_is_read_again(tmp_path, monkeypatch):
    """The digest's cache is keyed on size, times and inode; on a coarse file-system clock two same-size
    writes inside one tick look alike, so a file changed in the last seconds is read again, and one left
    alone longer is read once."""
    from types import SimpleNamespace

    from vbcs_mb.scenario import loader

    prof = tmp_path / "p.csv"
    real_stat, reads = os.stat, []
    real_open = open

    def counting_open(path, *a, **k):
        reads.append(str(path))
        return real_open(path, *a, **k)

    def coarse(when):  # one stat for every version of the file, as a coarse clock would give
        stat = lambda path: SimpleNamespace(st_size=real_stat(path).st_size, st_mtime_ns=when,  # noqa: E731
                                            st_ctime_ns=when, st_ino=7)
        return SimpleNamespace(stat=stat)  # the loader's os (only its stat is used)

    monkeypatch.setattr(loader, "open", counting_open, raising=False)
    monkeypatch.setattr(loader, "os", coarse(time.time_ns()))
    prof.write_text("x,r\n0,1\n")
    first = loader.file_sha256(prof)
    prof.write_text("x,r\n0,2\n")  # same size, same (coarse) times and inode
    assert loader.file_sha256(prof) != first
    monkeypatch.setattr(loader, "os", coarse(time.time_ns() - 10 ** 10))  # left alone for 10 s
    reads.clear()
    assert loader.file_sha256(prof) == loader.file_sha256(prof) != first
    assert reads == [str(prof)]  # read once, then from the cache


# ------------------------------------------------------------------ 10-13, 16, 17: the result folder

def test_10_an_out_that_is_not_a_vbcs_result_is_refused_and_untouched(tmp_path):
    results = tmp_path / "results"
    (results / "case1").mkdir(parents=True)
    (results / "case1" / "thesis.tex").write_text("three years")
    (results / "notes.txt").write_text("keep")
    for cmd in ("run", "hybrid", "crosscheck"):
        code, out, err = vbcs(cmd, CASE1, "--out", results, timeout=300)
        assert code == 2 and one_line(err) == (f"vbcs: error: --out {results}: the folder exists and is not a vbcs "
                                               f"result (no .vbcs-result in it): vbcs only replaces what it wrote; "
                                               f"choose a new folder, or empty this one")
    assert sorted(p.name for p in results.rglob("*")) == ["case1", "notes.txt", "thesis.tex"]
    assert (results / "case1" / "thesis.tex").read_text() == "three years"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # no scratch folder, no lock left


def test_11_scratch_names_never_touch_an_existing_path(tmp_path):
    out = tmp_path / "case1"
    (tmp_path / "case1.old").mkdir()
    (tmp_path / "case1.old" / "mine.txt").write_text("mine")
    (tmp_path / "case1.partial").write_text("a file of the user's")
    (tmp_path / "c2.old").write_text("a file named like the old scratch folder")
    for _ in range(2):  # a first run, then one that replaces it
        code, o, err = vbcs("run", CASE1, "--out", out, "--set", "run.t_end=0.2", timeout=300)
        assert code == 0 and "Traceback" not in err, err
    code, o, err = vbcs("run", CASE1, "--out", tmp_path / "c2", "--set", "run.t_end=0.2", timeout=300)
    assert code == 0, err
    assert (tmp_path / "case1.old" / "mine.txt").read_text() == "mine"
    assert (tmp_path / "case1.partial").read_text() == "a file of the user's"
    assert (tmp_path / "c2.old").read_text() == "a file named like the old scratch folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c2", "c2.old", "case1", "case1.old", "case1.partial"]


def test_12_a_second_writer_of_the_same_out_is_refused_in_one_line(tmp_path):
    from vbcs_mb.lockfile import Lock

    out = tmp_path / "r"
    held = Lock(out).acquire()  # another vbcs writing results into r right now
    try:
        code, o, err = vbcs("run", CASE1, "--out", out, timeout=300)
    finally:
        held.release()
    assert code == 2 and re.fullmatch(rf"vbcs: error: --out {re.escape(str(out))}: another vbcs is writing this "
                                      rf"result now \(pid {os.getpid()} on .*\); wait for it to end, or choose "
                                      rf"another --out", one_line(err))
    assert not out.exists()


def test_12_two_runs_at_once_into_one_out_never_mix(tmp_path):
    # 120 and 200 km/h into the same folder at once: one is refused, the other's folder is whole
    out = tmp_path / "r"
    args = [[*VBCS, "run", str(ROOT / "scenarios/case2.toml"), "--out", str(out), "--set", f"run.speed_kmh={v}"]
            for v in (120, 200)]
    procs = [subprocess.Popen(a, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for a in args]
    results = [p.communicate(timeout=600) + (p.returncode,) for p in procs]
    codes = sorted(r[2] for r in results)
    s = json.loads((out / "summary.json").read_text())
    rows = (out / "timeseries.csv").read_text().count("\n") - 1
    assert s["steps"] + 1 == rows and s["status"] == "complete"  # its own timeseries, not the other's
    if codes == [0, 2]:  # (or both ran, one after the other: 0, 0)
        err = next(r[1] for r in results if r[2] == 2)
        assert "another vbcs is writing this result now" in one_line(err)
    assert codes in ([0, 2], [0, 0]) and all("Traceback" not in r[1] for r in results)


def test_13_a_refused_run_says_nothing_about_replacing(tmp_path):
    out = tmp_path / "r"
    assert vbcs("run", CASE1, "--out", out, "--set", "run.t_end=0.2")[0] == 0
    code, o, err = vbcs("run", CASE1, "--out", out, "--set", "run.sped_kmh=100")
    assert code == 2 and "replac" not in err + o and one_line(err).endswith("run.sped_kmh: unknown key, did you mean "
                                                                            "'speed_kmh'?")
    code, o, err = vbcs("run", CASE1, "--out", out, "--set", "run.t_end=0.3")
    assert code == 0 and f"replaced the earlier result in {out}/" in o


def test_13_a_sweep_into_a_folder_of_another_sweep_says_so(tmp_path):
    out = tmp_path / "env"
    hslm = ROOT / "scenarios/hslm_a1.toml"
    assert vbcs("envelope", hslm, "--trains", "A1,A2", "--speeds", "200:300:10", "--out", out, "--no-plots",
                "--quiet")[0] == 0
    code, o, err = vbcs("envelope", hslm, "--trains", "A1", "--speeds", "200,300,400", "--out", out, "--no-plots",
                        "--quiet")
    assert code == 0 and f"vbcs: --out {out} held another sweep (22 runs of " in err and "its table is replaced" in err


@pytest.mark.parametrize("where, cause", [("/sys/x", "(Permission denied|Operation not permitted)"),
                                          ("/proc/x", "No such file or directory")])
def test_16_and_18_an_unwritable_out_names_the_real_cause(where, cause):
    # /sys/x once said "0 B free in /sys/x; expected a shorter run.t_end"
    for cmd in ("run", "hybrid"):
        code, o, err = vbcs(cmd, CASE1, "--out", where, timeout=300)
        assert code == 2 and re.fullmatch(f"vbcs: error: --out {where}: cannot write in {os.path.dirname(where)}: "
                                          f"{cause}", one_line(err))


def as_a_user():
    """A preexec_fn under which root writes only where its mode bits let it (CAP_DAC_OVERRIDE and
    CAP_DAC_READ_SEARCH dropped from the bounding set: gone after exec), as any user; None if not root.
    Skips the test where the capabilities cannot be dropped."""
    if os.geteuid() != 0:
        return None
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    pr_capbset_drop, cap_dac_override, cap_dac_read_search = 24, 1, 2
    if subprocess.run([sys.executable, "-c", "import ctypes, sys; sys.exit(ctypes.CDLL(None).prctl(24, 1, 0, 0, 0))"]
                      ).returncode:
        pytest.skip("root cannot drop CAP_DAC_OVERRIDE here (no CAP_SETPCAP): it writes anywhere")

    def drop():
        for cap in (cap_dac_override, cap_dac_read_search):
            libc.prctl(pr_capbset_drop, cap, 0, 0, 0)
    return drop


@pytest.mark.parametrize("cmd", ["run", "hybrid"])
def test_16_an_out_in_a_folder_the_user_cannot_write(tmp_path, cmd):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    r = subprocess.run(VBCS + [cmd, str(CASE1), "--out", str(ro / "r")], capture_output=True, text=True, timeout=300,
                       preexec_fn=as_a_user(), env={**os.environ, "MPLBACKEND": "Agg"})
    assert r.returncode == 2 and one_line(r.stderr) == (f"vbcs: error: --out {ro / 'r'}: cannot write in {ro}: "
                                                        f"Permission denied")
    assert list(ro.iterdir()) == []


@pytest.mark.parametrize("out", [".", "./", "/", "..", "../..", "sub/.."])
def test_17_out_dot_slash_and_up_are_one_line(tmp_path, out):
    (tmp_path / "sub").mkdir()
    code, o, err = vbcs("run", CASE1, "--out", out, cwd=tmp_path, timeout=300)
    assert code == 2 and one_line(err) == (f"vbcs: error: --out {Path(out)}: expected a folder of its own for the result "
                                           f"(a new name, or an earlier vbcs result), not the current folder, one "
                                           f"above it or /")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sub"]


# ------------------------------------------------------------------ 15, 18: one line for odd numbers

@pytest.mark.parametrize("value", ["1e-20", "1e-8", "0.1", "600"])
def test_15_tiny_filter_frequencies_are_one_line(tmp_path, value):
    code, o, err = vbcs("hybrid", CASE1, "--set", f"hybrid.filter_hz={value}", "--out", tmp_path / "h", timeout=300)
    assert code == 2 and one_line(err) == (f"vbcs: error: {CASE1}: hybrid.filter_hz: expected 0 (no filter) or a "
                                           f"cutoff from 0.225 Hz (a delay of at most 1 s) to below the Nyquist "
                                           f"frequency 500 Hz at dt = 0.001 s, got {float(value):g}")


@pytest.mark.parametrize("cell, shown", [("1_0", "1_0"), ("\u0661\u0660", "\\u0661\\u0660"), ("１", "\\uff11"),
                                         ("0x10", "0x10"), ("infinity", "infinity"), ("1e5_0", "1e5_0")])
def test_18_profile_cells_python_would_read_are_line_numbered_errors(tmp_path, cell, shown):
    from vbcs_mb.roughness import TabulatedProfile

    p = tmp_path / "p.csv"
    p.write_text(f"x,r\n0,0\n{cell},0.001\n20,0\n", encoding="utf-8")
    with pytest.raises(ScenarioError) as e:
        TabulatedProfile.from_csv(p)
    assert str(e.value) == f"{p}: roughness.file: line 3: cell '{shown}' is not a finite number"


def test_gitignore_keeps_venvs_and_keys_out():
    lines = (ROOT / ".gitignore").read_text().splitlines()
    assert ".venv/" in lines and "*.key" in lines
