"""Sweeps that stop cleanly: Ctrl-C, SIGTERM, a SIGKILLed sweep, a worker that dies.

Each test starts a real ``python -m vbcs_mb.sweep`` on 2 worker processes, lets a few
runs finish, and signals it. The runs are slow Case 1 crossings (10-13.5 km/h at
dt = 0.2 ms: 5 s of CPU-light stepping each, about 0.5 s of CPU), so a run is in
progress when the signal comes. Every wait is bounded.
Linux only: the process tree is read from /proc.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vbcs_mb.sweep.worker import run_status

ROOT = Path(__file__).resolve().parents[1]
CASE1 = ROOT / "scenarios" / "case1.toml"
RUNS = 8

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process tree from /proc")


def _stat(pid: int):
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"  # a zombie has exited


def children(pid: int) -> list:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            st = _stat(int(d.name))
            if st is not None and int(st[1]) == pid:
                out.append(int(d.name))
    return out


def wait_for(cond, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def start_sweep(out: Path, speeds="10:13.5:0.5"):
    cmd = [sys.executable, "-m", "vbcs_mb.sweep", str(CASE1), "--param", "run.speed_kmh", "--values", speeds,
           "--set", "run.dt=0.00003", "--set", "bridge.elements_per_span=10", "--workers", "2", "--out", str(out),
           "--quiet", "--no-plots", "--no-timeseries"]
    log = open(out.parent / f"{out.name}.log", "w")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen(cmd, start_new_session=True, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    log.close()
    return p


def finished_runs(out: Path) -> int:
    return len(list(out.glob("runs/*/point.json")))


def workers_of(p) -> list:
    """The sweep's worker processes once both run (the resource tracker is a child too)."""
    wait_for(lambda: len(children(p.pid)) >= 3, 300, "the worker processes")  # generous: a loaded machine
    return children(p.pid)


def check_table(out: Path):
    """Every run whose summary is complete is 'ok' in sweep.csv with its numbers; all others are not finished."""
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert len(rows) == RUNS  # every point of the grid has a line
    statuses = []
    for r in rows:
        f = out / "runs" / r["run_id"] / "summary.json"
        s = json.loads(f.read_text()) if f.is_file() else None
        complete = s is not None and run_status(s) == "complete"
        if complete:
            assert r["status"] == "ok" and float(r["daf"]) == s["daf"], r
        else:
            assert r["status"] in ("interrupted", "pending") and r["daf"] == "", r
        statuses.append(r["status"])
    return statuses


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT"])
def test_ctrl_c_or_sigterm_stops_within_2_s_and_keeps_every_finished_run(tmp_path, how):
    out = tmp_path / "s"
    p = start_sweep(out)
    try:
        kids = workers_of(p)
        wait_for(lambda: finished_runs(out) >= 2, 300, "two finished runs")
        t0 = time.monotonic()
        if how == "SIGINT":
            os.killpg(p.pid, signal.SIGINT)  # Ctrl-C at a terminal reaches the whole process group
        else:
            os.kill(p.pid, signal.SIGTERM)  # the sweep alone, as a job scheduler does
        rc = p.wait(timeout=30)
        took = time.monotonic() - t0
        wait_for(lambda: not any(alive(k) for k in kids), 5, "the workers to exit")
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
    assert rc == 130
    assert took < 2.0, f"stopped {took:.2f} s after {how}"  # a sweep stops within 2 s of Ctrl-C or SIGTERM
    statuses = check_table(out)
    # stopped part-way: some runs are not finished (interrupted in a worker, or not started: how many of
    # each depends on the machine's speed)
    assert statuses.count("ok") >= 2 and {"interrupted", "pending"} & set(statuses)
    log = (tmp_path / "s.log").read_text()
    assert "sweep interrupted: run the same command again" in log


def test_sigkill_of_the_sweep_leaves_no_worker_behind(tmp_path):
    out = tmp_path / "s"
    p = start_sweep(out)
    try:
        kids = workers_of(p)
        wait_for(lambda: finished_runs(out) >= 1, 300, "a finished run")
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
        # a worker sees its parent pid change within 0.1 s; a busy one stops its run at the next step
        wait_for(lambda: not any(alive(k) for k in kids), 5, "the orphaned workers to exit")
    finally:
        for k in children(p.pid):
            os.kill(k, signal.SIGKILL)
    # what the workers finished is on disk; the next run of the same command resumes from there
    done = [d for d in (out / "runs").iterdir() if (d / "summary.json").is_file()]
    assert done


@pytest.mark.heavy
def test_a_worker_that_dies_fails_its_run_and_the_sweep_goes_on(tmp_path):
    out = tmp_path / "s"
    p = start_sweep(out, speeds="10:12:0.5")
    try:
        kids = workers_of(p)
        wait_for(lambda: finished_runs(out) >= 1, 300, "a finished run")
        victim = next(k for k in kids if b"resource_tracker" not in Path(f"/proc/{k}/cmdline").read_bytes())
        os.kill(victim, signal.SIGKILL)  # as the kernel's OOM killer would
        rc = p.wait(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    statuses = [r["status"] for r in rows]
    assert len(rows) == 5 and set(statuses) <= {"ok", "failed"} and statuses.count("failed") <= 1
    log = (tmp_path / "s.log").read_text()
    if "failed" in statuses:  # the victim was in a run (it may also have been between runs)
        assert rc == 1 and "the worker process died during the run (exit code -9)" in log
    else:
        assert rc == 0
