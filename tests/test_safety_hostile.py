"""Hostile cases beyond the safety reproductions (tests/test_safety_repro.py): a tired technician and an attacker on
the lab link, a full disk at every write, hostile files and folders, odd numbers in every key class. Each is a
row of docs/safety.md ("Hostile cases") with what happens now."""

import errno
import json
import os
import re
import signal
import socket
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, partial_of
from labkit import ACTS, DT, KEY
from test_safety_repro import ENV, Lab, one_line, script_scenario

from vbcs_mb.cli import main
from vbcs_mb.errors import LabLinkError, ScenarioError, VbcsError
from vbcs_mb.hybrid.link.limits import Envelope
from vbcs_mb.hybrid.link.protocol import pack_hello
from vbcs_mb.resultfolder import ResultFolder, read_marker
from vbcs_mb.scenario.loader import load

CASE1 = ROOT / "scenarios/case1.toml"


def cli(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


# ------------------------------------------------------------------ the disk: full at each write

class DiskFull:
    """From the n-th write on (os.write, Path.write_text, os.ftruncate of a lock), every write fails: ENOSPC."""

    def __init__(self, monkeypatch, n):
        self.n, self.count = n, 0
        real_write, real_text = os.write, Path.write_text

        def write(fd, data):
            self.count += 1
            if self.count >= self.n:
                raise OSError(errno.ENOSPC, "No space left on device")
            return real_write(fd, data)

        def write_text(path, *a, **kw):
            self.count += 1
            if self.count >= self.n:
                raise OSError(errno.ENOSPC, "No space left on device")
            return real_text(path, *a, **kw)

        monkeypatch.setattr(os, "write", write)
        monkeypatch.setattr(Path, "write_text", write_text)


def assert_honest(out):
    """Whatever is at ``out`` is whole: a summary (complete, or saying why not) with the rows it counts, and
    its marker; else nothing there. No lock is left."""
    if (out / "summary.json").exists():
        s = json.loads((out / "summary.json").read_text())
        rows = (out / "timeseries.csv").read_text().count("\n") - 1 if (out / "timeseries.csv").exists() else 0
        assert (s["status"] == "complete" and rows == s["steps"] + 1) or s["status"] != "complete", s
        assert read_marker(out) is not None
    else:
        assert not out.exists()
    assert not list(out.parent.glob(".*.vbcs-lock"))


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])  # the run's six writes: marker, header, rows, summary, ...
def test_h01_vbcs_run_with_the_disk_full_from_any_write_on(tmp_path, capsys, monkeypatch, n):
    out = tmp_path / "r"
    assert cli(capsys, "run", CASE1, "--out", out, "--set", "run.t_end=0.2")[0] == 0  # an earlier result
    before = (out / "summary.json").read_text()
    full = DiskFull(monkeypatch, n)
    code, o, err = cli(capsys, "run", CASE1, "--out", out, "--set", "run.t_end=0.3")
    monkeypatch.undo()
    assert full.count >= n  # the fault was reached
    assert code == 2 and "No space left on device" in one_line(err)
    assert (out / "summary.json").read_text() == before  # the earlier result whole, not replaced by half a run
    assert_honest(out)


@pytest.mark.parametrize("n", [1, 3, 5, 50, 200, 299, 301, 305, 600])
def test_h02_vbcs_hybrid_with_the_disk_full_from_any_write_on(tmp_path, capsys, monkeypatch, n):
    # whatever write fails, the safe ramp runs (when anything was sent) and the end is one line
    out = tmp_path / "h"
    ramps = []
    from vbcs_mb.hybrid import experiment

    real = experiment.ramp_to_safe
    monkeypatch.setattr(experiment, "ramp_to_safe", lambda *a, **kw: ramps.append(real(*a, **kw)) or ramps[-1])
    DiskFull(monkeypatch, n)
    code, o, err = cli(capsys, "hybrid", CASE1, "--no-reference", "--out", out, "--set", "run.t_end=0.3")
    monkeypatch.undo()
    assert code == 2 and "No space left on device" in one_line(err)
    assert all(r["completed"] for r in ramps)
    assert_honest(out)


def test_h03_a_half_written_row_is_cut_back(tmp_path, monkeypatch):
    from vbcs_mb.errors import OutputError
    from vbcs_mb.output import TimeseriesWriter

    w = TimeseriesWriter(tmp_path / "t.csv", ["t", "x"])
    w.write(np.array([[0.0, 1.0]]))
    real = os.write
    monkeypatch.setattr(os, "write", lambda fd, data: real(fd, data[:5]) if len(data) > 5 else
                        (_ for _ in ()).throw(OSError(errno.EFBIG, "File too large")))
    with pytest.raises(OutputError, match=r"cannot write .*t.csv: File too large \(after 1 rows\)"):
        w.write(np.array([[0.001, 2.0], [0.002, 3.0]]))
    monkeypatch.undo()
    w.close()
    assert (tmp_path / "t.csv").read_text() == "t,x\n0,1\n"  # valid CSV: every row before the failed block


def test_h04_a_summary_that_cannot_be_written_leaves_no_complete_looking_folder(tmp_path, monkeypatch):
    # the run loop's summary lands, the test's (with its hybrid section) does not: nothing may pass for a result
    from vbcs_mb import api
    from vbcs_mb.hybrid import experiment
    from vbcs_mb.errors import OutputError

    def failing(path, summary):
        raise OutputError(f"cannot write {path}: No space left on device")

    monkeypatch.setattr(experiment, "write_summary", failing)
    with pytest.raises(VbcsError) as e:
        api.hybrid(load(CASE1, ["run.t_end=0.3"]), out=tmp_path / "h", reference=False)
    assert "but not all of it is saved in" in str(e.value) and "no summary, the folder stays" in str(e.value)
    assert not (tmp_path / "h").exists() and not (partial_of(tmp_path / "h") / "summary.json").exists()
    assert (partial_of(tmp_path / "h") / "commands.csv").exists()  # what was sent, kept


def test_h05_a_numba_cache_that_cannot_be_written_is_skipped():
    from vbcs_mb.engines.jit import _quiet_saves

    class Cache:
        def save_overload(self, sig, data):
            raise OSError(errno.EFBIG, "File too large")

    _quiet_saves(Cache)
    _quiet_saves(Cache)  # once only
    assert Cache().save_overload("sig", "data") is None and Cache.save_overload.vbcs_quiet


def test_h06_a_sweep_run_whose_files_cannot_be_written_is_a_row_not_a_traceback(tmp_path, monkeypatch):
    from vbcs_mb.sweep import worker

    def full(*a, **kw):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("vbcs_mb.resultfolder.write_into", full)
    task = {"id": "x", "scenario": str(CASE1), "overrides": ["run.sped_kmh=1"], "engine": "handcoded",
            "out": str(tmp_path / "runs" / "x")}
    row = worker.run_point(task)
    assert row["status"] == "failed" and "unknown key" in row["error"]


# ------------------------------------------------------------------ folders: symlinks, kinds, user files

def test_h07_an_out_that_is_a_symlink_is_refused_and_its_target_untouched(tmp_path, capsys):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "ch1.tex").write_text("x")
    (tmp_path / "link").symlink_to(thesis)
    code, o, err = cli(capsys, "run", CASE1, "--out", tmp_path / "link")
    assert code == 2 and one_line(err) == f"vbcs: error: --out {tmp_path / 'link'}: is a symbolic link (to {thesis}): " \
                                          f"give the folder itself"
    assert [p.name for p in thesis.iterdir()] == ["ch1.tex"]


def test_h08_a_run_never_replaces_a_sweep(tmp_path, capsys):
    out = tmp_path / "s"
    assert cli(capsys, "sweep", CASE1, "--param", "run.speed_kmh", "--values", "100", "--workers", "0", "--out", out,
               "--set", "run.t_end=0.2", "--quiet", "--no-plots")[0] == 0
    code, o, err = cli(capsys, "run", CASE1, "--out", out)
    assert code == 2 and re.fullmatch(rf"vbcs: error: --out {re.escape(str(out))}: holds a vbcs sweep \(vbcs[^)]*\), not a "
                                      r"run's result: choose another --out", one_line(err))
    assert (out / "sweep.csv").exists()


def test_h09_a_file_a_user_put_into_a_result_folder_is_never_deleted(tmp_path, capsys):
    out = tmp_path / "r"
    assert cli(capsys, "run", CASE1, "--out", out, "--set", "run.t_end=0.2")[0] == 0
    (out / "notes.txt").write_text("the run I showed my supervisor")
    code, o, err = cli(capsys, "run", CASE1, "--out", out, "--set", "run.t_end=0.2")
    assert code == 2 and one_line(err) == (f"vbcs: error: --out {out}: holds files vbcs did not write (notes.txt): "
                                           f"move them out first, or choose another --out (vbcs never deletes what "
                                           f"it did not write)")
    assert (out / "notes.txt").read_text() == "the run I showed my supervisor"


def test_h10_a_run_killed_before_its_summary_is_kept_and_pointed_out(tmp_path):
    out, notes = tmp_path / "r", []
    with pytest.raises(RuntimeError):
        with ResultFolder(out) as tmp:
            (tmp / "timeseries.csv").write_text("t\n0\n")
            raise RuntimeError("killed")
    crashed = partial_of(out)
    with ResultFolder(out, notice=notes.append) as tmp:
        (tmp / "summary.json").write_text("{}")
    assert (crashed / "timeseries.csv").read_text() == "t\n0\n"
    assert notes == [f"{crashed} holds an earlier run of {out} that stopped before its summary (kept; remove it once "
                     f"you are done with it)"]


def test_h11_a_lock_file_that_is_a_symlink_is_never_followed(tmp_path, capsys):
    victim = tmp_path / "victim"
    victim.write_text("important")
    (tmp_path / ".r.vbcs-lock").symlink_to(victim)
    code, o, err = cli(capsys, "run", CASE1, "--out", tmp_path / "r")
    assert code == 2 and one_line(err).startswith(f"vbcs: error: --out {tmp_path / 'r'}: cannot write in {tmp_path}: ")
    assert victim.read_text() == "important" and not (tmp_path / "r").exists()


def test_h12_ctrl_c_while_a_result_is_moved_into_place(tmp_path, monkeypatch):
    # SIGINT between the two renames of a replace: held back until both are done, then delivered
    out = tmp_path / "r"
    with ResultFolder(out) as tmp:
        (tmp / "summary.json").write_text('{"run": 1}')
    real, calls = os.rename, []

    def rename(a, b):
        calls.append(1)
        real(a, b)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # the earlier result is aside now

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(KeyboardInterrupt):
        with ResultFolder(out) as tmp:
            (tmp / "summary.json").write_text('{"run": 2}')
    assert len(calls) == 2 and json.loads((out / "summary.json").read_text()) == {"run": 2}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # the earlier one removed, nothing hidden left


def test_h13_sweeps_and_envelopes_refuse_dot_and_user_folders(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, o, err = cli(capsys, "sweep", CASE1, "--param", "run.speed_kmh", "--values", "100", "--out", ".")
    assert code == 2 and one_line(err).startswith("vbcs: error: --out .: expected a folder of its own")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "data.csv").write_text("1")
    code, o, err = cli(capsys, "envelope", ROOT / "scenarios/hslm_a1.toml", "--trains", "A1", "--speeds", "200",
                       "--out", mine, "--quiet")
    assert code == 2 and "the folder exists and is not a vbcs result" in one_line(err)
    assert [p.name for p in mine.iterdir()] == ["data.csv"]


def test_h14_a_second_sweep_into_the_same_out_at_once_is_refused(tmp_path, capsys):
    from vbcs_mb.lockfile import Lock

    held = Lock(tmp_path / "s").acquire()
    try:
        code, o, err = cli(capsys, "sweep", CASE1, "--param", "run.speed_kmh", "--values", "100", "--workers", "0",
                           "--out", tmp_path / "s", "--quiet")
    finally:
        held.release()
    assert code == 2 and "another vbcs is writing this result now" in one_line(err)


def test_h15_result_write_and_perturb_keep_the_same_discipline(tmp_path, capsys):
    from vbcs_mb import api

    mine, theirs = tmp_path / "mine", tmp_path / "mine-perturb"  # --perturb writes to OUT-perturb
    for d in (mine, theirs):
        d.mkdir()
        (d / "x").write_text("1")
    r = api.run(load(CASE1, ["run.t_end=0.1"]))
    with pytest.raises(VbcsError, match="the folder exists and is not a vbcs result"):
        r.write(mine)
    code, o, err = cli(capsys, "hybrid", CASE1, "--perturb", "2", "--out", mine)
    assert code == 2 and "is not a vbcs result" in one_line(err)
    assert [p.name for p in mine.iterdir()] == ["x"] and [p.name for p in theirs.iterdir()] == ["x"]


def test_h15b_tables_keep_the_same_discipline(tmp_path, capsys, monkeypatch):
    # the tables' folder holds many runs and a tables.md: a folder of the user's is refused before anything runs
    # (its own tables.md was overwritten), and so is a second writer
    from vbcs_mb import api
    from vbcs_mb.lockfile import Lock
    from vbcs_mb.studies import tables

    monkeypatch.setattr(tables, "run_tables", lambda *a, **k: pytest.fail("ran into a folder it must refuse"))
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "tables.md").write_text("my notes")
    with pytest.raises(VbcsError, match="the folder exists and is not a vbcs result"):
        api.tables(ROOT / "scenarios", mine)
    code, o, err = cli(capsys, "tables", "--csi", "--out", mine)
    assert code == 2 and "the folder exists and is not a vbcs result" in one_line(err)
    assert (mine / "tables.md").read_text() == "my notes" and [p.name for p in mine.iterdir()] == ["tables.md"]
    held = Lock(tmp_path / "t").acquire()
    try:
        with pytest.raises(VbcsError, match="another vbcs is writing this result now"):
            api.tables(ROOT / "scenarios", tmp_path / "t")
    finally:
        held.release()
    monkeypatch.setattr(tables, "run_tables", lambda *a, **k: "| table |\n")
    assert api.tables(ROOT / "scenarios", tmp_path / "t") == "| table |\n"
    assert (tmp_path / "t" / "tables.md").read_text() == "| table |\n"
    assert api.tables(ROOT / "scenarios", tmp_path / "t") == "| table |\n"  # its own folder: rewritten in place


def test_h16_the_bench_never_removes_a_folder_it_did_not_make(tmp_path, monkeypatch):
    from vbcs_mb.sweep import core, speedup

    (tmp_path / "workers1").mkdir()
    (tmp_path / "workers1" / "mine.txt").write_text("mine")

    class Res:
        failed, executed = 0, 2

    monkeypatch.setattr(core, "run_sweep", lambda pl, **kw: Res())
    speedup.bench(runs=2, workers=(1,), keep=tmp_path, progress=False)
    assert (tmp_path / "workers1" / "mine.txt").read_text() == "mine"
    assert len(list(tmp_path.glob("vbcs-bench-*"))) == 1


# ------------------------------------------------------------------ the lab link

def test_h17_the_lab_refuses_a_command_it_could_not_stop_inside_its_stroke():
    # 0.099 m at 0.9 m/s (accepted by stroke and velocity alone): braking at 125 m/s^2 needs 3.2 mm more
    lab = Lab(Envelope(stroke=0.1, velocity=1.0, acceleration=250.0))
    lab.open()
    x = 0.0
    v = 0.0
    for k in range(1, 400):  # accelerate outward at 200 m/s^2 until refused
        v = min(v + 0.2, 0.9)
        x += v * DT
        lab.trial(k, [x, 0.0, 0.0], now=k * DT)
        if lab.server.session is None:
            break
    why = lab.server._ended[lab.session.id].ended
    assert "cannot stop within this lab's stroke limit 0.1 m braking at 0.5 x its acceleration limit" in why
    applied = np.array([c[0] for _, c in lab.applied()])
    assert np.all(np.abs(applied) <= 0.1)  # the ramp after it stayed inside the stroke too


def test_h18_a_trial_at_a_nan_or_infinite_time_is_not_applied():
    lab = Lab(Envelope())
    lab.open()
    s = lab.session
    from vbcs_mb.hybrid.link.protocol import pack_trial

    lab.server.handle(pack_trial(s.id, 2, 1, float("nan"), [1e-7, 0.0, 0.0], key=s.key, send_ns=0), ("127.0.0.1", 40000),
                      lab.t0)
    assert lab.applied() == [] and lab.server.counts["errors"] == 1


def test_h19_a_hello_with_a_nan_dt_gets_no_offer():
    lab = Lab(Envelope())
    lab.server.handle(pack_hello(1, float("nan"), ACTS, os.urandom(16), key=KEY), ("127.0.0.1", 40000), lab.t0)
    assert lab.server.offer is None and lab.server.counts["errors"] == 1
    assert any("[BAD_LAYOUT]: dt nan ms in HELLO" in line for line in lab.lines)


def test_h20_a_client_clock_that_jumps_ends_the_session_safely():
    # an authentic client whose clock jumps ahead 100 s: its next datagrams look 100 s old: the lab stops (safe)
    lab = Lab(Envelope(), hold_timeout=10.0)
    lab.open(now=0.0, send_ns=0)
    lab.trial(1, [1e-7, 0.0, 0.0], now=0.001, send_ns=100_001_000_000)  # from the future
    lab.trial(2, [2e-7, 0.0, 0.0], now=0.002, send_ns=2_000_000)  # its clock back: 100 s old by the baseline
    assert lab.server.session is None and lab.server.counts["too_old"] == 1
    assert all(c[0] != 2e-7 for _, c in lab.applied())


def test_h21_hellos_flooding_a_busy_lab_print_one_line_a_second():
    lab = Lab(Envelope(), hello_rate=1e6)
    lab.open()
    lab.trial(1, [1e-7, 0.0, 0.0], now=0.001)
    before = len(lab.lines)
    for i in range(500):
        lab.server.handle(pack_hello(1, DT, ACTS, os.urandom(16), key=KEY), ("127.0.0.1", 40001 + i), lab.t0 + 0.002)
    assert lab.server.counts["errors"] == 500 and len(lab.lines) - before == 1  # BUSY, once


def test_h22_a_second_lab_on_the_same_port_is_one_line(tmp_path):
    from vbcs_mb.hybrid.link.labserver import LabServer

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        lab = LabServer(lambda: None, f"udp://127.0.0.1:{port}", key=KEY)
        with pytest.raises(LabLinkError, match=rf"^cannot listen on udp://127.0.0.1:{port}: Address already in use$"):
            lab.bind()


def test_h23_a_guessable_key_in_the_library_is_refused_off_loopback():
    from vbcs_mb.hybrid.link.labserver import LabServer

    lab = LabServer(lambda: None, "udp://0.0.0.0:0", key=bytes(32))
    with pytest.raises(LabLinkError, match=r"a lab on the network needs a key no one can guess, this one is weak \(all "
                                           r"its bytes are 0x00\)"):
        lab.bind()


@pytest.mark.parametrize("options, what", [({"hold_timeout": 1e30}, "hold_timeout"), ({"ramp_time": 1e9}, "ramp_time"),
                                           ({"hold_timeout": float("nan")}, "hold_timeout")])
def test_h24_the_lab_server_bounds_its_times_in_the_library(options, what):
    from vbcs_mb.hybrid.link.labserver import LabServer

    with pytest.raises(LabLinkError, match=r"expected 0 < hold_timeout <= 3600 s and 0 < ramp_time <= 60 s"):
        LabServer(lambda: None, key=KEY, **options)


def test_h25_a_huge_connect_timeout_is_refused_before_any_socket_wait():
    from vbcs_mb.hybrid.link.remote import UdpSite

    with pytest.raises(VbcsError, match=r"connect_timeout <= 3600 s"):
        UdpSite("udp://127.0.0.1:9", ACTS, DT, key=KEY, connect_timeout=1e30)


def test_h26_vbcs_lab_with_an_endless_hold_timeout_is_one_line(capsys):
    code, o, err = cli(capsys, "lab", CASE1, "--listen", "udp://127.0.0.1:0", "--hold-timeout", "1e30")
    assert code == 2 and one_line(err) == f"vbcs: error: {CASE1}: lab.hold_timeout: expected at most 3600 s, got 1e+30"


def test_h27_a_held_measurement_count_beyond_any_test_is_refused():
    with pytest.raises(ScenarioError, match=r"hybrid.max_hold: expected at most 100000, got 1000000000000000000"):
        load(CASE1, ["hybrid.max_hold=1000000000000000000"])


def test_h28_a_forced_exit_during_the_labs_ramp_is_reported_not_at_rest():
    lab = Lab(ENV)
    lab.open()
    for k in range(1, 30):
        lab.trial(k, [1e-6 * k * k, 0.0, 0.0], now=k * DT)
    lab.server.should_abort = lambda: True  # a third Ctrl-C
    lab.server._end(lab.server.session, "lab stopped")
    assert lab.server.unsafe and "RampStopped: stopped after 0 of at most" in lab.server.unsafe[0]
    assert "NOT at rest" in lab.lines[-1]


# ------------------------------------------------------------------ hostile input files

def test_h29_a_profile_cell_beyond_the_csv_field_limit_is_one_line(tmp_path):
    from vbcs_mb.roughness import TabulatedProfile

    p = tmp_path / "p.csv"
    p.write_text("x,r\n0,0\n1," + "1" * 200_000 + "\n2,0\n")
    with pytest.raises(ScenarioError, match=r"roughness.file: line 3: not a CSV row of numbers \(field larger than "
                                            r"field limit \(131072\)\)"):
        TabulatedProfile.from_csv(p)


def test_h30_a_profile_of_hundreds_of_megabytes_is_refused_before_it_is_read(tmp_path):
    from vbcs_mb.roughness import TabulatedProfile

    p = tmp_path / "huge.csv"
    with open(p, "wb") as f:  # sparse: 300 MB that take no room
        f.truncate(300_000_000)
    with pytest.raises(ScenarioError, match=r"roughness.file: 300 MB: expected a profile of at most 256 MB"):
        TabulatedProfile.from_csv(p)


@pytest.mark.parametrize("kind", ["device", "fifo", "folder"])
def test_h31_a_profile_that_is_not_a_regular_file_is_refused(tmp_path, kind):
    p = {"device": Path("/dev/zero"), "fifo": tmp_path / "fifo", "folder": tmp_path}[kind]
    if kind == "fifo":
        os.mkfifo(p)
    with pytest.raises(ScenarioError, match=rf"roughness.file: not a regular file: {re.escape(str(p))}$"):
        load(CASE1, [f'roughness.file="{p}"'])


def test_h32_a_scenario_nested_a_hundred_thousand_deep_is_one_line(tmp_path, capsys):
    sc = tmp_path / "deep.toml"
    sc.write_text('[vehicle]\nmodel = "sdof"\nmass = ' + "[" * 100_000 + "]" * 100_000 + "\n")
    code, o, err = cli(capsys, "run", sc)
    assert code == 2 and one_line(err) == (f"vbcs: error: {sc}: TOML nested too deeply (no scenario value is more "
                                           f"than a list of numbers)")
    code, o, err = cli(capsys, "run", CASE1, "--set", "vehicle.mass=" + "[" * 5000 + "]" * 5000)
    assert code == 2 and "vehicle.mass: expected a number in kg, got '[[[[" in one_line(err)


@pytest.mark.parametrize("body, why", [
    ("return Vehicle(None, (), ())", r"a part is not what the builder makes \(TypeError: 'NoneType' object is not "
                                     r"iterable\)"),
    ("return Vehicle(({'name': 'b'},), (), ())", r"a part is not what the builder makes \(AttributeError: 'dict' object "
                                                 r"has no attribute 'name'\)"),
    ("return Vehicle((Body('b', 1, 5750.0),), (Contact('c', 1, float('nan')),), (SpringDamper('s', 'b', 'c', 1e6),))",
     r"contact 'c': x must be a finite number, got nan"),
    ("return Vehicle((Body('b', 1, 5750.0),), (Contact('c', 1, 0.0),), (SpringDamper('s', 'b', 'c', -1e6),))",
     r"spring-damper 's': k and c must be >= 0"),
])
def test_h33_a_vehicle_a_script_assembled_by_hand_is_checked_whatever_it_holds(tmp_path, capsys, body, why):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "odd.py").write_text(
        "from vbcs_mb.params import Param\nfrom vbcs_mb.vehicle.builder import Body, Contact, SpringDamper, Vehicle\n"
        "PARAMETERS = {}\n\n\ndef build(p):\n    " + body + "\n")
    sc = script_scenario(tmp_path, "placeholder")
    sc.write_text(sc.read_text().replace('model = "placeholder"', 'model = "odd"'))
    code, o, err = cli(capsys, "run", sc)
    assert code == 2 and re.search(r"vehicle.model: model script .*odd.py: build\(\) returned a vehicle the builder "
                                   r"would refuse: .*" + why, one_line(err)), err


def test_h34_every_new_module_s_examples_hold():
    import doctest

    from vbcs_mb import lockfile, resultfolder
    from vbcs_mb.hybrid.link import auth, limits, ratelimit

    for m in (resultfolder, lockfile, ratelimit, limits, auth):
        r = doctest.testmod(m)
        assert r.failed == 0 and r.attempted > 0, m.__name__


def test_h35_a_result_of_a_vbcs_before_markers_is_replaced_only_if_it_holds_nothing_else(tmp_path, capsys):
    old = tmp_path / "r"
    (old / "reference").mkdir(parents=True)
    for d in (old, old / "reference"):
        (d / "summary.json").write_text(json.dumps({"status": "complete", "scenario_sha256": "ab", "versions": {}}))
        (d / "timeseries.csv").write_text("t\n0\n")
    assert cli(capsys, "run", CASE1, "--out", old, "--set", "run.t_end=0.1")[0] == 0
    assert read_marker(old)["vbcs"] != "before markers" and not (old / "reference").exists()
    mine = tmp_path / "m"
    mine.mkdir()
    (mine / "summary.json").write_text(json.dumps({"status": "complete", "scenario_sha256": "ab", "versions": {}}))
    (mine / "thesis.tex").write_text("x")
    code, o, err = cli(capsys, "run", CASE1, "--out", mine)
    assert code == 2 and "the folder exists and is not a vbcs result" in one_line(err)
    assert sorted(p.name for p in mine.iterdir()) == ["summary.json", "thesis.tex"]


def test_h36_a_sweep_of_a_scenario_built_in_code_writes_its_copy_only_where_a_sweep_may(tmp_path):
    # the points of a sweep of a scenario with no file load a resolved copy, OUT/scenario.toml; it was written
    # (mkdir + write) before the folder was checked: into a user's folder, and over the copy a running sweep reads
    from vbcs_mb import api
    from vbcs_mb.lockfile import Lock

    sections = {"bridge": {"span_length": 20.0, "elements_per_span": 10}, "run": {"verify": "off", "t_end": 0.3},
                "vehicle": {"model": "sdof"}, "roughness": {"class": "none"}}
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "scenario.toml").write_text("# my own\n")
    with pytest.raises(VbcsError, match=r"the folder exists and is not a vbcs result"):
        api.sweep(sections, [("run.speed_kmh", [100.0])], workers=0, out=mine)
    assert [p.name for p in mine.iterdir()] == ["scenario.toml"] and (mine / "scenario.toml").read_text() == "# my own\n"
    out = tmp_path / "s"
    api.sweep(sections, [("run.speed_kmh", [100.0])], workers=0, out=out)
    (copy,) = out.glob("scenario-*.toml")
    text = copy.read_text()
    assert copy.name in read_marker(out)["files"]  # a file vbcs wrote, listed as such
    held = Lock(out).acquire()  # another vbcs is running this sweep now
    try:
        with pytest.raises(VbcsError, match=r"another vbcs is writing this result now"):
            api.sweep({**sections, "bridge": {"span_length": 30.0}}, [("run.speed_kmh", [100.0])], workers=0, out=out)
    finally:
        held.release()
    assert copy.read_text() == text and len(list(out.glob("scenario-*.toml"))) == 1  # the running sweep's copy
    # two sweeps of different scenarios into one out at once: each wrote its copy, then the other, then each ran;
    # named by their content, each loads its own (one copy, overwritten by the second, ran the second's values)
    other = {**sections, "bridge": {"span_length": 30.0, "elements_per_span": 10}}
    first, _ = api._source(api.scenario(sections), [], None, out)
    second, _ = api._source(api.scenario(other), [], None, out)
    assert first != second and load(first).bridge().span_length == 20.0 and load(second).bridge().span_length == 30.0
