"""The code is lint-clean (ruff with pyproject.toml's rules: pyflakes and syntax errors) in every folder we ship."""

import re
import subprocess
import sys

from conftest import ROOT

FOLDERS = ("vbcs_mb", "tests", "viz", "models", "benchmarks")


def test_ruff_finds_nothing():
    p = subprocess.run([sys.executable, "-m", "ruff", "check", "--output-format", "concise", *FOLDERS], cwd=ROOT,
                       capture_output=True, text=True)
    assert "No module named ruff" not in p.stderr, "ruff is a test dependency: pip install -e '.[test]'"
    assert p.returncode == 0, p.stdout + p.stderr


def test_no_module_is_over_400_lines():
    # small modules: a file that grows past this has two roles; split it by role (docs/architecture.md)
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / "vbcs_mb").rglob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 400}
    assert not long


# a tracker's issue number rots (the tracker moves, the number says nothing to a reader): code and tests say
# what they guard instead. Another project's tracker is cited by its full address (https://github.com/...).
CITATION = re.compile(r"\b[Ii]ssues?\s+#?\d+|(?<![\w&#/])#\d{1,4}\b|\bPR\s*#?\d+")


def test_no_comment_cites_a_tracker_issue_number():
    found = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}" for folder in ("vbcs_mb", "tests")
             for p in sorted((ROOT / folder).rglob("*.py"))
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if CITATION.search(line)]
    assert not found, "\n".join(found)


def test_the_citation_rule_catches_what_it_is_for():
    cited = ("# issue" + " 10: r ran", "(Issue" + " 11 item 7)", "see " + "#" + "20", "PR" + " 31")  # split: not a citation here
    assert all(CITATION.search(s) for s in cited)
    assert not any(CITATION.search(s) for s in ("color #1f77b4", "HSLM-A1", "numba/issues/1833", "x#2"))
