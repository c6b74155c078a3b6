"""``vbcs lab`` and ``vbcs hybrid --site udp://...`` from the command line: keys, listen checks, and a link
that holds up off real time (a late or lost datagram is held, never a jump).

The lab runs as its own process where the command line is the subject; elsewhere in a thread. Every
wait is bounded (a loaded 2-core machine starts a ``vbcs`` process in about 2 s).
"""

import json
import re
import os
import select
import signal
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, hybrid
from faultrelay import FaultRelay, Faults
from labkit import KEY

from vbcs_mb.cli import main
from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid.experiment import lab_site
from vbcs_mb.hybrid.link.auth import make_key_file
from vbcs_mb.hybrid.link.labserver import LabServer
from vbcs_mb.output import read_timeseries
from vbcs_mb.scenario.loader import load

CASE1 = ROOT / "scenarios/case1.toml"
# the link carries the loop bit for bit: the uncompensated loop, no identification (a plant identified over
# the link differs from the in-process one in its last digits, and so would the design on it)
SHORT = ["run.t_end=0.3", 'hybrid.compensation="none"', 'hybrid.plant_file=""']
SETS = [a for k in SHORT for a in ("--set", k)]  # SHORT on the command line
VBCS = [sys.executable, "-m", "vbcs_mb.cli"]


class Lab:
    """``vbcs lab ... --listen udp://127.0.0.1:0`` in its own process; ``url`` once it listens."""

    def __init__(self, *args):
        self.p = subprocess.Popen(VBCS + ["lab", str(CASE1), "--listen", "udp://127.0.0.1:0"] + [str(a) for a in args],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.out, self.err = self._line(self.p.stdout), ""
        assert self.out.startswith("lab: listening on "), self.out + self.p.stderr.read()
        self.url = self.out.split()[3]

    def _line(self, pipe, timeout=60.0):
        ready, _, _ = select.select([pipe], [], [], timeout)
        return pipe.readline().strip() if ready else ""

    def stop(self, sig=signal.SIGINT):
        """Signal it; its stderr (the rest of its stdout in ``self.rest``, its exit code in ``self.code``)."""
        self.p.send_signal(sig)
        try:
            self.rest, self.err = self.p.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.communicate(timeout=10)
        self.code = self.p.returncode
        return self.err


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    hybrid(CASE1, SHORT, "handcoded", out, reference=False)
    return read_timeseries(out / "timeseries.csv")


def same_as_local(local, out):
    """Every channel of the remote run equals the local run's, bit for bit (the local site adds the virtual
    specimen's own car1.body.disp)."""
    b = read_timeseries(out / "timeseries.csv")
    assert set(local) - set(b) == {"car1.body.disp"} and len(b["t"]) == 301
    for ch in b:
        np.testing.assert_array_equal(local[ch], b[ch], err_msg=ch)


def vbcs_main(capsys, *args):
    """``vbcs ARGS`` in this process: (exit code, stdout, stderr)."""
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_make_key_and_bad_keys_are_one_line(tmp_path, capsys):
    key = tmp_path / "lab.key"
    code, out, _ = vbcs_main(capsys, "lab", "--make-key", key)
    assert code == 0 and out.startswith(f"wrote a new key to {key} (key id 0x")
    assert (key.stat().st_mode & 0o777) == 0o600
    assert vbcs_main(capsys, "lab", "--make-key", key) == (2, "", f"vbcs: error: --make-key {key}: the file exists; a "
                                                                  f"key is never overwritten (remove it first)\n")
    key.chmod(0o644)
    assert vbcs_main(capsys, "lab", CASE1, "--listen", "udp://127.0.0.1:0", "--key", key) == \
        (2, "", f"vbcs: error: --key {key}: readable by others (mode 0644): expected a file only its owner can read "
                f"(chmod 600 {key})\n")


def test_listening_off_loopback_needs_a_key(capsys):
    assert vbcs_main(capsys, "lab", CASE1, "--listen", "udp://0.0.0.0:9100") == \
        (2, "", "vbcs: error: udp://0.0.0.0:9100: not a loopback address: a lab on the network needs a key (--key FILE; "
                "make one with vbcs lab --make-key FILE)\n")
    assert vbcs_main(capsys, "lab", CASE1) == (2, "", "vbcs: error: vbcs lab needs a scenario and --listen "
                                                      "udp://HOST:PORT (or --make-key FILE)\n")


def test_loopback_without_a_key_warns():
    lab = Lab()
    err = lab.stop()
    assert "NO KEY: not authenticated" in lab.out
    assert err.splitlines()[0] == ("vbcs: warning: udp://127.0.0.1:0: the lab link is not authenticated (no --key, no "
                                   "hybrid.key_file): anyone on this host can drive the lab")


def test_sigterm_ramps_the_open_session_to_rest_then_exits(tmp_path):
    from labkit import DT
    from vbcs_mb.hybrid.link.remote import UdpSite

    key = tmp_path / "k.key"
    k = make_key_file(key)
    lab = Lab("--key", key)
    try:
        s = load(CASE1)
        site = UdpSite(lab.url, lab_site(s).actuators, DT, key=k, realtime=False)
        site.connect()
        for i in range(1, 11):
            site.set_trial(i, i * DT, site.get_daq().disp)
            site.get_daq()
    finally:
        err = lab.stop(signal.SIGTERM)
    assert lab.code == 130 and err == "vbcs: interrupted (SIGTERM); the lab's actuators are at rest\n"
    # lab.ramp_time = 0.5 s at dt = 1 ms, a step or two more where the 250 m/s^2 acceleration limit shapes its ends
    m = re.search(rf"lab: session {site.session:#010x} ended: lab stopped \(ramped to rest in (\d+) steps\)", lab.rest)
    assert m and 500 <= int(m.group(1)) <= 510, lab.rest
    site._abort()


def test_a_keyed_lab_and_vbcs_hybrid_with_the_key_give_the_local_result(tmp_path, local):
    key = tmp_path / "lab.key"
    k = make_key_file(key)
    lab = Lab("--key", key, "--stroke-limit", "0.05", "--hold-timeout", "5")
    try:
        assert f"key id {k.id:#010x}" in lab.out and "envelope: stroke 0.05 m, velocity 1 m/s, acceleration 250 m/s^2" in lab.out
        assert "hold 5 s" in lab.out
        out = tmp_path / "udp"
        assert main(["hybrid", str(CASE1), "--site", lab.url, "--key", str(key), "--no-reference", "--out", str(out),
                     *SETS]) == 0
        same_as_local(local, out)
        s = json.loads((out / "summary.json").read_text())["hybrid"]["link"]
        assert (s["held"], s["unauthenticated"]) == (0, 0)
        # the same without the key: the lab drops the HELLO unanswered
        assert main(["hybrid", str(CASE1), "--site", lab.url, "--no-reference", "--out", str(tmp_path / "no"),
                     *SETS]) == 2
    finally:
        lab.stop()


def test_the_key_file_named_by_the_scenario(tmp_path, local):
    scenario = tmp_path / "case1.toml"
    scenario.write_text(CASE1.read_text() + '\n[hybrid]\nkey_file = "keys/lab.key"\n')
    (tmp_path / "keys").mkdir()
    make_key_file(tmp_path / "keys/lab.key")
    s = load(scenario, SHORT)
    from vbcs_mb.hybrid.link.remote import link_key

    with LabServer(lambda: lab_site(s), key=link_key(None, s)) as lab:
        hybrid(scenario, SHORT, "handcoded", tmp_path / "udp", site_url=lab.url, reference=False)
    same_as_local(local, tmp_path / "udp")
    (tmp_path / "keys/lab.key").chmod(0o640)
    with pytest.raises(VbcsError) as e:
        hybrid(scenario, SHORT, "handcoded", tmp_path / "x", site_url="udp://127.0.0.1:9", reference=False)
    assert str(e.value) == (f"{scenario}: hybrid.key_file: {tmp_path}/keys/lab.key: readable by others (mode 0640): "
                            f"expected a file only its owner can read (chmod 600 {tmp_path}/keys/lab.key)")


def test_off_real_time_a_lossy_slow_link_gives_the_local_result(tmp_path, local):
    # 15 % of the datagrams lost each way, 15 % of the DAQs 20 ms late: 40 times hybrid.step_timeout (0.5 ms)
    scenario = load(CASE1, SHORT)
    with LabServer(lambda: lab_site(scenario), key=KEY) as lab, \
            FaultRelay(lab.url, to_lab=Faults(loss=0.15, after=1, until=340), seed=11,
                       to_client=Faults(loss=0.15, delay=0.15, delay_s=0.02, after=1, until=340)) as relay:
        s = _keyed_hybrid(SHORT, tmp_path / "udp", relay.url)
        r = relay.stats()
    same_as_local(local, tmp_path / "udp")
    link = s["hybrid"]["link"]
    assert r["to_lab"]["lost"] >= 20 and r["to_client"]["lost"] >= 20 and r["to_client"]["delayed"] >= 20  # seed 11
    # 300 test steps, then the safe ramp back to the start that ends every test
    assert (link["held"], link["received"]) == (0, 300 + s["hybrid"]["safe_ramp"]["steps"])
    assert link["resent"] >= r["to_lab"]["lost"]


def test_a_realtime_test_against_a_freshly_started_lab_completes(tmp_path):
    # a fresh lab's first step loads its compiled kernels (0.25-1.6 s measured): unarmed, six steps of 30 ms
    # ran out before it answered ("link lost" at step 6); armed, the first 20 are each well inside 30 ms
    lab = Lab()
    try:
        out = tmp_path / "rt"
        code = main(["hybrid", str(CASE1), "--site", lab.url, "--realtime", "--no-reference", "--out", str(out),
                     "--set", "run.t_end=0.1", "--set", "hybrid.step_timeout=0.03"])
    finally:
        lab.stop()
    assert code == 0 and "paced: serving it under" in lab.rest
    s = json.loads((out / "summary.json").read_text())
    link = s["hybrid"]["link"]
    assert s["status"] == "complete" and link["arm"]["pings_answered"] == 20
    first = link["rtt_first_us"]
    assert len(first) == 20 and None not in first and max(first) < 30e3, first
    paced = s["timing"]["realtime"]  # the paced summary says it too, with no compute-time real-time factor
    assert "real_time_factor" not in s["timing"] and paced["lab_round_trip"]["first_20_max_us"] == max(first)
    assert paced["lab_round_trip"]["held"] == link["held"] and paced["steps"] == 100


def test_in_real_time_the_link_lost_message_names_the_keys_to_relax(tmp_path):
    scenario = load(CASE1, [])
    with LabServer(lambda: lab_site(scenario), key=KEY) as lab, \
            FaultRelay(lab.url, to_client=Faults(loss=1.0, after=101)) as relay:  # no DAQ after step 100
        with pytest.raises(VbcsError) as e:
            _keyed_hybrid([], tmp_path, relay.url, realtime=True)
    assert "lab link lost at t = " in str(e.value) and "no measurement from the lab for 6 consecutive steps" in \
           str(e.value) and "link lost (max_hold=5); real time is strict: relax hybrid.step_timeout or " \
                            "hybrid.max_hold, or run without --realtime" in str(e.value)


def _keyed_hybrid(sets, out, url, realtime=False):
    """``vbcs hybrid --key``: a key file with this test's key."""
    key = out.parent / f"{out.name}.key"
    fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.write(fd, KEY.secret.hex().encode())
    os.close(fd)
    return hybrid(CASE1, sets, "handcoded", out, site_url=url, reference=False, realtime=realtime, key_file=key)
