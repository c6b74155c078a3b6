"""Reliability: signals stop a run with its data kept (bad input: test_bad_input.py, test_fuzz.py)."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT, partial_of

from vbcs_mb.output import read_timeseries


@pytest.mark.parametrize("sig, name", [(signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM")])
def test_signal_keeps_the_data(tmp_path, sig, name):
    # a long run (Case 2 on the full FE model with Newmark at 0.2 ms), stopped after ~2 s of work
    args = [sys.executable, "-m", "vbcs_mb.cli", "run", str(ROOT / "scenarios/case2.toml"), "--out", str(tmp_path),
            "--set", "handcoded.modal_cutoff_hz=0", "--set", 'handcoded.integrator="newmark"', "--set", "run.dt=0.0002"]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (partial_of(tmp_path) / "timeseries.csv").exists() and time.time() < deadline:
        time.sleep(0.1)  # where a run writes until its summary is there
    partial = partial_of(tmp_path)
    time.sleep(2.0)
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert not partial.exists()  # moved into place with its summary
    assert "Traceback" not in err and "INTERRUPTED" in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["reason"] == name and 0 < s["steps"] < 27400 + 1545
    data = read_timeseries(tmp_path / "timeseries.csv")
    assert len(data["t"]) == s["steps"] + 1  # every computed row is on disk, none torn
    np.testing.assert_allclose(np.diff(data["t"]), 0.0002, rtol=1e-6)
