"""The documentation that is generated stays current."""

import subprocess
import sys

import pytest

from conftest import ROOT


def test_scenario_keys_doc_is_current():
    out = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "keys"], capture_output=True, text=True, check=True)
    doc = (ROOT / "docs/scenario-keys.md").read_text()
    assert out.stdout.strip() in doc, "docs/scenario-keys.md is stale: regenerate it with `vbcs keys`"


def test_readme_commands_match_ci():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci/run").read_text()
    assert 'pip install -e ".[test]" && vbcs run scenarios/case1.toml' in readme
    assert "python -m pytest -q" in readme and "pytest -q" in ci


def api_page_test(tmp_path):
    """docs/api.md's python blocks, one doctest (``tmp``: a scratch folder), run where ``scenarios/`` is ours."""
    import doctest
    import re

    text = (ROOT / "docs/api.md").read_text()
    source = "\n".join(re.findall(r"```python\n(.*?)```", text, re.S))
    return doctest.DocTestParser().get_doctest(source, {"tmp": tmp_path}, "docs/api.md", str(ROOT / "docs/api.md"), 0)


@pytest.mark.heavy
def test_the_api_pages_examples_run_as_shown(tmp_path, monkeypatch):
    import doctest
    import io

    for folder in ("scenarios", "models"):
        (tmp_path / folder).symlink_to(ROOT / folder)
    monkeypatch.chdir(tmp_path)
    test = api_page_test(tmp_path)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report = io.StringIO()
    runner.run(test, out=report.write)
    assert runner.failures == 0 and runner.tries > 15, report.getvalue()


def test_the_api_page_shows_every_function_of_the_api():
    import inspect

    import vbcs_mb.api as vb

    public = {n for n, f in vars(vb).items() if inspect.isfunction(f) and f.__module__ == vb.__name__
              and not n.startswith("_")}
    text = (ROOT / "docs/api.md").read_text()
    assert not {n for n in public if f"vb.{n}(" not in text}


def test_every_path_docs_architecture_names_exists():
    # the module paths of docs/architecture.md (`hybrid/rig.py`, `hybrid/ident/`, the layout's tree): each exists
    # in the repository or under vbcs_mb/, so the map cannot drift from the code unnoticed
    import re

    text = (ROOT / "docs/architecture.md").read_text()
    named = set(re.findall(r"`((?:[\w.]+/)*[\w]+(?:\.py|/))[`.:']", text))
    named |= {f"vbcs_mb/{m}" if not m.startswith("vbcs_mb") else m
              for m in re.findall(r"^  ((?:[\w]+/)+|[\w]+\.py)\s", text, re.M)}
    named |= {f"engines/{m}" for m in re.findall(r"^  engines/stepping\.py, (\w+\.py)", text, re.M)}
    missing = sorted(p for p in named if not ((ROOT / p).exists() or (ROOT / "vbcs_mb" / p).exists()))
    assert len(named) > 60 and not missing, missing
