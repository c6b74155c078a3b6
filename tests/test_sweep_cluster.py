"""A sweep on a real Dask cluster whose workers share no file system with the sweep.

A `dask scheduler` and two `dask worker` processes are started as separate commands, each in
its own temporary working directory. Where the machine allows it (root, Linux mount
namespaces), each worker runs in a mount namespace in which the client's folder is hidden
under an empty tmpfs: it could not read the scenario, its roughness file or its model script
even by their absolute paths, so the run can only work if they travel with the task. The
scenario uses all three: a roughness CSV one folder up (``../data``) and a model script under a
name that is no preset. The sweep must give the same sweep.csv (all but the wall times) and the
same run files, bit for bit, as the local process pool.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from reproduce import run_files
from vbcs_mb.sweep.core import read_csv

pytest.importorskip("dask.distributed")

SCENARIO = """\
[bridge]
elements_per_span = 10

[vehicle]
model = "my_sdof"         # models/my_sdof.py beside this file: a script, no preset
mass = 5750.0
k = 1.595e6
c = 0.0

[run]
dt = 0.001

[roughness]
file = "../data/profile.csv"
"""


def _client_folder(root: Path) -> Path:
    """client/scen/case.toml, client/scen/models/my_sdof.py, client/data/profile.csv."""
    scen = root / "client" / "scen"
    (scen / "models").mkdir(parents=True)
    (root / "client" / "data").mkdir()
    shutil.copy(ROOT / "models" / "sdof.py", scen / "models" / "my_sdof.py")
    x = np.arange(-30.0, 60.0, 0.05)
    r = 2e-3 * np.sin(2 * np.pi * x / 7.0) + 1e-3 * np.sin(2 * np.pi * x / 2.3)
    (root / "client" / "data" / "profile.csv").write_text("x,r\n" + "".join(f"{a:.6f},{b:.9e}\n" for a, b in zip(x, r)))
    (scen / "case.toml").write_text(SCENARIO)
    return scen / "case.toml"


def _hidden(cmd: list, hide: Path) -> list:
    """``cmd`` in a mount namespace where ``hide`` is an empty tmpfs, if this machine allows it."""
    if shutil.which("unshare") is None or os.geteuid() != 0:
        return cmd
    probe = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                            f"mount -t tmpfs none '{hide}' && test ! -e '{hide}/scen'"], capture_output=True)
    if probe.returncode != 0:
        return cmd
    script = f"mount -t tmpfs none '{hide}' && exec \"$@\""
    return ["unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh", *cmd]


def _wait_for(path: Path, procs, timeout=120.0) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if path.is_file() and path.stat().st_size:
            try:
                return json.loads(path.read_text())
            except ValueError:
                pass
        for p in procs:
            if p.poll() is not None:
                raise RuntimeError(f"{p.args} exited with {p.returncode}: {p.stderr.read().decode()[-2000:]}")
        time.sleep(0.2)
    raise TimeoutError(f"{path} did not appear")


def _sweep(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "sweep", *args, "--quiet", "--no-plots"],
                          capture_output=True, text=True, timeout=600)


@pytest.mark.heavy
def test_a_sweep_on_a_scheduler_and_two_workers_without_shared_files(tmp_path):
    scenario = _client_folder(tmp_path)
    grid = ["--param", "run.speed_kmh", "--values", "80,120,160", "--param", "vehicle.k", "--values", "1.2e6,1.6e6"]
    dask = [sys.executable, "-m", "dask"]
    dirs = {n: tmp_path / n for n in ("scheduler", "worker1", "worker2")}
    for d in dirs.values():
        d.mkdir()
    sched_file = dirs["scheduler"] / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                              "--scheduler-file", str(sched_file)], cwd=dirs["scheduler"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        address = _wait_for(sched_file, procs)["address"]
        for name in ("worker1", "worker2"):
            cmd = dask + ["worker", address, "--nthreads", "1", "--no-dashboard", "--name", name,
                          "--local-directory", str(dirs[name])]
            procs.append(subprocess.Popen(_hidden(cmd, tmp_path / "client"), cwd=dirs[name],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        from dask.distributed import Client

        with Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
        cluster = _sweep(str(scenario), *grid, "--scheduler", address, "--out", str(tmp_path / "dask"))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    assert cluster.returncode == 0, cluster.stderr
    pool = _sweep(str(scenario), *grid, "--workers", "2", "--out", str(tmp_path / "pool"))
    assert pool.returncode == 0, pool.stderr
    a, b = read_csv(tmp_path / "dask" / "sweep.csv"), read_csv(tmp_path / "pool" / "sweep.csv")
    assert len(a) == 6 and all(r["status"] == "ok" for r in a)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]  # noqa: E731
    assert strip(a) == strip(b)
    hosts = set()
    for r in a:
        d = tmp_path / "dask" / "runs" / r["run_id"]
        assert run_files(d) == run_files(tmp_path / "pool" / "runs" / r["run_id"]), r["run_id"]
        point = json.loads((d / "point.json").read_text())
        assert point["scenario"] == str(scenario.resolve())  # the client's path, not the worker's folder
        hosts.add(point["pid"])
    assert len(hosts) == 2  # both workers ran some
    # nothing of the runs was written into the workers' own folders
    for name in ("worker1", "worker2"):
        assert not list(dirs[name].rglob("summary.json"))
