"""The typed settings made once from a scenario: HybridConfig ([hybrid]), LabConfig ([lab]), Provenance."""

import dataclasses
import doctest
import typing

import pytest
from conftest import ROOT

from vbcs_mb import provenance
from vbcs_mb.engines import make_engine
from vbcs_mb.hybrid import config
from vbcs_mb.hybrid.config import HybridConfig, LabConfig
from vbcs_mb.provenance import Provenance
from vbcs_mb.run import simulate
from vbcs_mb.scenario.loader import load, load_text
from vbcs_mb.scenario.schema import SECTIONS

CASE1 = ROOT / "scenarios/case1.toml"
TYPES = {"float": {float}, "int": {int}, "bool": {bool}, "str": {str}, "choice": {str}, "float|auto": {float, str}}


def test_doctests_pass():
    for module in (config, provenance):
        result = doctest.testmod(module)
        assert result.failed == 0 and result.attempted > 0, module.__name__


@pytest.mark.parametrize("cls, section", [(HybridConfig, "hybrid"), (LabConfig, "lab")])
def test_a_field_per_scenario_key_of_its_kind(cls, section):
    """Every key of the section is a field, and nothing else; its type is the key's kind (a resolved
    [lab] limit is a number: "auto" is the [hybrid] interlock's)."""
    hints = typing.get_type_hints(cls)
    assert set(hints) == set(SECTIONS[section])
    for name, p in SECTIONS[section].items():
        kind = "float" if cls is LabConfig else p.kind
        assert set(typing.get_args(hints[name]) or (hints[name],)) == TYPES[kind], name


def test_made_from_the_scenario_with_the_command_lines_choices():
    sc = load(CASE1, ["hybrid.filter_hz=20", 'hybrid.site="udp://127.0.0.1:9100"'])
    cfg = HybridConfig.from_scenario(sc)
    assert cfg.as_dict() == sc.section("hybrid")
    assert HybridConfig.from_scenario(sc, compensation="inverse", site="local").as_dict() == {
        **sc.section("hybrid"), "compensation": "inverse", "site": "local"}
    assert HybridConfig.from_scenario(sc, compensation=None, site="") == cfg  # not given: the scenario's own
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.compensation = "inverse"
    with pytest.raises(TypeError, match="unexpected keyword argument 'stroke'"):
        HybridConfig.from_section({**sc.section("hybrid"), "stroke": 0.1})


def test_lab_limits_auto_take_the_interlocks():
    sc = load_text('[vehicle]\nmodel = "sdof"\n[hybrid]\nvelocity_limit = 0.5\n[lab]\nforce_limit = 1e5\n', "demo.toml")
    lab = LabConfig.from_scenario(sc)
    assert (lab.stroke_limit, lab.velocity_limit, lab.acceleration_limit, lab.force_limit) == (
        SECTIONS["hybrid"]["stroke_limit"].default, 0.5, SECTIONS["hybrid"]["acceleration_limit"].default, 1e5)
    assert (lab.hold_timeout, lab.ramp_time) == (SECTIONS["lab"]["hold_timeout"].default,
                                                  SECTIONS["lab"]["ramp_time"].default)


def test_the_summary_carries_the_provenance():
    sc = load(CASE1, ["run.t_end=0.01", "roughness.seed=11"])
    prov = Provenance.of(sc)
    assert (prov.source, prov.scenario_sha256, prov.seed) == (str(CASE1), sc.digest(), 11)
    s = simulate(make_engine("handcoded", sc.to_setup()), None, prov).summary
    assert (s["scenario"], s["scenario_sha256"], s["seed"], s["versions"]) == (
        str(CASE1), sc.digest(), 11, prov.versions)
    bare = simulate(make_engine("handcoded", sc.to_setup())).summary  # a setup alone: its source, no digest
    assert (bare["scenario"], bare["scenario_sha256"], bare["seed"]) == (str(CASE1), None, None)
