"""vbcs crosscheck: both engines agree on the shipped cases; the report states its tolerances."""

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT

from vbcs_mb.crosscheck import TOLERANCES, table


@pytest.mark.heavy
def test_case2_crosscheck_passes_with_report(tmp_path):
    # the engines compared at the same step (each one's own verification is tested elsewhere: its runs at
    # halved steps would cost Exudyn's 0.4 ms a step three to seven times over)
    r = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "crosscheck", str(ROOT / "scenarios/case2.toml"),
                        "--out", str(tmp_path), "--set", 'run.verify="off"'], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    report = (tmp_path / "report.md").read_text()
    assert "**Verdict: PASS**" in report and "![overlay](overlay.png)" in report
    for p, tol, _ in TOLERANCES:
        assert f"| `{p}` |" in report  # the report states every tolerance
    rows = [line for line in report.splitlines() if line.startswith("| span") or line.startswith("| car")
            or line.startswith("| contact")]
    assert len(rows) >= 5 * 3 + 5 * 10 + 160  # every span, body, bogie and contact channel
    assert (tmp_path / "overlay.png").stat().st_size > 10_000
    assert (tmp_path / "handcoded/timeseries.csv").exists() and (tmp_path / "exudyn/summary.json").exists()


def test_a_disagreement_fails_its_row():
    t = np.linspace(0, 1, 1001)
    ref = {"t": t, "span1.mid.disp": -np.sin(np.pi * t) * 1e-3, "car1.body.disp": np.sin(3 * t) * 1e-3}
    hand = {"t": t, "span1.mid.disp": 1.02 * ref["span1.mid.disp"], "car1.body.disp": ref["car1.body.disp"]}
    rows = {r["channel"]: r for r in table(hand, ref, 1e-3, {})}
    assert not rows["span1.mid.disp"]["ok"] and abs(rows["span1.mid.disp"]["rmsd"] - 0.02) < 1e-12
    assert rows["car1.body.disp"]["ok"]
