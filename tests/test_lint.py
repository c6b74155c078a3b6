"""The code is lint-clean (ruff with pyproject.toml's rules: pyflakes and syntax errors) in every folder we ship."""

import subprocess
import sys

from conftest import ROOT

FOLDERS = ("vbcs_mb", "tests", "viz", "models", "benchmarks")


def test_ruff_finds_nothing():
    p = subprocess.run([sys.executable, "-m", "ruff", "check", "--output-format", "concise", *FOLDERS], cwd=ROOT,
                       capture_output=True, text=True)
    assert "No module named ruff" not in p.stderr, "ruff is a test dependency: pip install -e '.[test]'"
    assert p.returncode == 0, p.stdout + p.stderr
