"""The public API's types check (mypy, configured in pyproject.toml's [tool.mypy]: the modules a script or
notebook imports). One mypy run, without a cache (as on a fresh CI clone), over those modules plus a small
script that uses the API wrongly: the only error must be the script's, so the check is both clean and awake."""

import re
import subprocess
import sys
import tomllib

from conftest import ROOT

MISUSE = '''\
import vbcs_mb.api as vb

checked: int = vb.check("scenarios/case1.toml")  # a dict, not an int
'''


def test_the_public_api_type_checks_and_its_annotations_are_seen(tmp_path):
    files = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]["files"]
    script = tmp_path / "misuse.py"
    script.write_text(MISUSE)
    p = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache"), "--no-error-summary",
                        "--hide-error-context", *files, str(script)], cwd=ROOT, capture_output=True, text=True)
    assert "No module named mypy" not in p.stderr, "mypy is a test dependency: pip install -e '.[test]'"
    errors = [line for line in p.stdout.splitlines() if re.search(r":\d+: error:", line)]
    assert len(errors) == 1 and errors[0].startswith(f"{script}:3: error: Incompatible types in assignment"), \
        p.stdout + p.stderr
