"""The command line's one table of commands, its --version, and the one home of the toolkit's errors."""

import argparse
import ast
import subprocess
import sys
import tomllib

import pytest
from conftest import ROOT

from vbcs_mb import cli, errors


def _registered(module: str) -> set:
    import importlib

    sub = argparse.ArgumentParser().add_subparsers()
    importlib.import_module(module).register(sub)
    return set(sub.choices)


def test_the_command_table_is_what_the_modules_register():
    by_module = {m: _registered(m) for m in cli.PLUGINS}
    assert {c: m for m, cs in by_module.items() for c in cs} == cli.COMMANDS


@pytest.mark.parametrize("command", sorted(cli.COMMANDS))
def test_each_command_parses_from_its_own_module_alone(command):
    ap = cli.parser(command)
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    assert command in sub.choices and set(sub.choices) == _registered(cli.COMMANDS[command])


def test_version_is_the_projects():
    want = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    p = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "--version"], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0 and p.stdout.strip() == f"vbcs {want}"


def test_every_error_the_toolkit_raises_on_purpose_lives_in_vbcs_mb_errors():
    # a direct subclass of VbcsError anywhere else would be a user-facing error outside vbcs_mb.errors;
    # refinements of those (an engine's solver error, a sweep's special case) may live beside their code
    outside = []
    for path in (ROOT / "vbcs_mb").rglob("*.py"):
        if path.name == "errors.py" and path.parent.name == "vbcs_mb":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and any(getattr(b, "id", getattr(b, "attr", None)) == "VbcsError"
                                                      for b in node.bases):
                outside.append(f"{path.relative_to(ROOT)}:{node.name}")
    assert not outside
    for name in ("HybridStopped", "RecordingError", "SweepError", "LabLinkError", "VerificationRefused",
                 "ScenarioError", "ResourceError", "DivergedError", "RunFailed", "KeyFileError", "MetricError"):
        assert issubclass(getattr(errors, name), errors.VbcsError)


def test_one_list_of_compensator_names_feeds_the_schema_the_factory_the_help_and_the_tables():
    from vbcs_mb.hybrid.control import COMPENSATORS
    from vbcs_mb.hybrid.names import COMPENSATIONS
    from vbcs_mb.scenario.schema import SECTIONS
    from vbcs_mb.studies import tables

    assert tuple(COMPENSATORS) == COMPENSATIONS == tables.COMPENSATIONS
    assert SECTIONS["hybrid"]["compensation"].rule == "|".join(COMPENSATIONS)
    ap = cli.parser("hybrid")
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    help_ = next(a.help for a in sub.choices["hybrid"]._actions if "--compensation" in a.option_strings)
    assert all(name in help_ for name in COMPENSATIONS)


@pytest.mark.parametrize("command", sorted(cli.COMMANDS))
def test_every_command_has_quiet_and_version(command, capsys):
    ap = cli.parser(command)
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    options = {o for a in sub._actions for o in a.option_strings}
    assert {"--quiet", "--version"} <= options
    with pytest.raises(SystemExit) as e:
        ap.parse_args([command, "--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("vbcs ")


def test_quiet_keeps_the_result_line_and_drops_progress(capsys, tmp_path):
    from vbcs_mb.cli import common

    rc = cli.main(["run", str(ROOT / "scenarios" / "case1.toml"), "--set", "bridge.elements_per_span=10",
                   "--set", "run.verify=off", "--out", str(tmp_path / "r"), "--quiet"])
    assert rc == 0 and common.QUIET
    out = capsys.readouterr().out
    assert out.startswith("handcoded: ") and "results in" in out
    common.say("progress")
    assert capsys.readouterr().out == ""
    cli.main(["keys"])
    assert not common.QUIET


def test_argument_parsing_lives_in_cli_only():
    # the command line parses and prints; below it, functions take plain values: no module outside vbcs_mb/cli/
    # defines a command's add_arguments or handler, imports argparse or names its Namespace
    found = []
    for path in sorted((ROOT / "vbcs_mb").rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel.parts[1] == "cli":
            continue
        tree = ast.parse(path.read_text())
        for node in tree.body:
            if isinstance(node, ast.FunctionDef) and node.name in ("add_arguments", "handler", "run_cli"):
                found.append(f"{rel}: def {node.name}")
        for node in ast.walk(tree):
            if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "argparse" for a in node.names):
                found.append(f"{rel}: import argparse")
            elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "argparse":
                found.append(f"{rel}: from argparse import ...")
            elif isinstance(node, (ast.Name, ast.Attribute)) and getattr(node, "id", getattr(node, "attr", "")) \
                    == "Namespace":
                found.append(f"{rel}: Namespace")
    assert not found, found


def test_the_perturb_option_default_is_the_studys():
    from vbcs_mb.cli import hybrid
    from vbcs_mb.studies import perturb

    assert hybrid.DEFAULT_DRAWS == perturb.DEFAULT_DRAWS


def test_the_lab_commands_limit_options_are_the_labs():
    from vbcs_mb.cli import lab
    from vbcs_mb.hybrid.link import labrun

    assert lab.LIMITS == labrun.LIMITS


# what the command line may take from the library besides vbcs_mb.api: errors, and the small helpers that parse
# an option or format a line (each named, so a new composition in cli/ fails this test and goes behind the API)
CLI_HELPERS = {
    "vbcs_mb.errors": "the exceptions it turns into one line",
    "vbcs_mb.threads": "one BLAS thread before anything runs",
    "vbcs_mb.hybrid.names": "the compensators' names for --compensation's help",
    "vbcs_mb.sweep.grid": "parse_values / check_key: --values and --param",
    "vbcs_mb.sweep.envelope": "the envelope's default trains and speeds, its column names and limits for the line",
    "vbcs_mb.studies.perturb": "spread_table: the spread as markdown",
    "vbcs_mb.wheels": "lift_off_line: the run line's wheel note",
    "vbcs_mb.estimate": "size: bytes as text",
    "vbcs_mb.record.hold": "the live view's default hold, for --help",
    "vbcs_mb.record.live": "LiveOptions from --rerun-live",
    "vbcs_mb.sweep.speedup": "python -m vbcs_mb.sweep --bench (a developer's entry point)",
    "vbcs_mb.sweep.plots": "python -m vbcs_mb.sweep --plot DIR (a developer's entry point)",
}


def test_the_command_line_calls_the_api_and_only_named_helpers():
    from test_import_graph import import_graph

    graph = import_graph()
    used = {m for name, targets in graph.items() if name.startswith("vbcs_mb.cli") for m in targets
            if not m.startswith("vbcs_mb.cli") and m != "vbcs_mb"}
    packages = {m for m in used if any(h.startswith(m + ".") for h in CLI_HELPERS)}  # run before their modules
    assert "vbcs_mb.api" in used
    assert not used - packages - {"vbcs_mb.api"} - set(CLI_HELPERS), used - packages - set(CLI_HELPERS)


def test_perturb_writes_into_out_as_given_and_names_its_default():
    from vbcs_mb.cli.hybrid import hybrid_out, perturb_out

    case1 = str(ROOT / "scenarios" / "case1.toml")
    sc = {"hybrid.compensation": "inverse"}
    given = cli.parser("hybrid").parse_args(["hybrid", case1, "--perturb", "3", "--out", "results/perturb"])
    assert perturb_out(given, hybrid_out(given, sc)).as_posix() == "results/perturb"
    default = cli.parser("hybrid").parse_args(["hybrid", case1, "--perturb", "3"])
    assert perturb_out(default, hybrid_out(default, sc)).as_posix() == "results/case1-hybrid-inverse-perturb"
