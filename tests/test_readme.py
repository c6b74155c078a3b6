"""The README's promises that can be run: its Python API example runs as printed."""

import re
import subprocess
import sys

import pytest
from conftest import ROOT


def readme_block(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(rf"<!-- {marker}[^>]*-->\s*```python\n(.*?)```", text, re.S)
    assert m, f"README.md has no python block marked {marker}"
    return m.group(1)


@pytest.mark.heavy
def test_api_example_runs(tmp_path):
    code = readme_block("api-example")
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    status, daf, acc = r.stdout.splitlines()[0].split()
    assert status == "complete" and 1.0 < float(daf) < 2.0 and float(acc) > 0
    assert float(r.stdout.splitlines()[1]) < -2e-3  # the deck is pressed down by more than the static 2.2 mm
    rmsd, j1 = map(float, r.stdout.splitlines()[2].split())
    # inverse compensation: the midspan within 1 %; the actuator's lag (14.3 ms uncompensated) compensated inside
    # the 6 Hz band only, so the broadband J1 is a few ms (docs/actuators.md)
    assert rmsd < 0.01 and 0.0 < j1 < 14.3
    import ast

    metrics = ast.literal_eval(r.stdout.splitlines()[3])  # Result.compare: the summary's metric, recomputed
    assert metrics["span1.mid.disp"]["rmsd"] == pytest.approx(rmsd, rel=1e-6)
    assert r.stdout.splitlines()[4].split()[0] == "True"
    assert (tmp_path / "results/fast/summary.json").exists()


@pytest.mark.parametrize("line", [ln for ln in re.search(r"<!-- one-line-errors[^>]*-->\s*```\n(.*?)```",
                                                            (ROOT / "README.md").read_text(), re.S).group(1).splitlines()])
def test_the_readmes_one_line_errors_are_what_vbcs_check_prints(line):
    # each line names its key: give `vbcs check` that key with the line's value and compare what it prints
    head = line.removesuffix(" ...")
    key = re.match(r"vbcs: error: \S+: (\S+):", line).group(1)
    value = {"run.sped_kmh": "100", "run.dt": "0.01"}[key]
    p = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "check", "scenarios/case1.toml", "--set", f"{key}={value}"],
                       cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == "" and len(p.stderr.splitlines()) == 1
    assert p.stderr.startswith(head) if line.endswith(" ...") else p.stderr.strip() == head
