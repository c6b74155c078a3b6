"""The API functions of the commands that had none (keys, bench, serve_lab, make_key, view): plain values in,
plain data out, the command's refusals as its one-line errors."""

import pytest
from conftest import ROOT

import vbcs_mb.api as vb
from vbcs_mb.errors import VbcsError

TINY = """\
[bridge]
span_length = 20.0
elements_per_span = 8

[vehicle]
model = "sdof"
mass = 4000.0

[run]
speed_kmh = 200.0
verify = "off"
t_end = 0.2
"""


def test_bench_returns_its_stepping_rows(tmp_path, capsys):
    (tmp_path / "tiny.toml").write_text(TINY)
    r = vb.bench(engines=["handcoded"], cases="tiny", repeat=1, scenarios=tmp_path, table=False)
    assert r["table"] is None and len(r["stepping"]) == 1
    row = r["stepping"][0]
    assert (row["case"], row["engine"], row["steps"]) == ("tiny", "handcoded", 200)  # t_end / dt = 0.2 s / 1 ms
    assert row["us_per_step"] > 0 and row["real_time_factor"] == pytest.approx(1e3 / row["us_per_step"], rel=1e-6)
    assert "| tiny | handcoded |" in capsys.readouterr().out


def test_keys_of_one_model_is_its_parameter_table():
    text = vb.keys("quarter_car", ROOT / "scenarios" / "case1.toml")
    assert text.splitlines()[1].startswith('`[vehicle: model = "quarter_car"') and "| `body_mass` |" in text
    assert "`[run]`" not in text and "`[run]`" in vb.keys()


def test_serve_lab_refuses_an_unknown_limit_and_a_bad_one_before_it_listens():
    with pytest.raises(VbcsError, match="lab limits: unknown strok_limit; expected some of stroke_limit"):
        vb.serve_lab(ROOT / "scenarios" / "case1.toml", "udp://127.0.0.1:0", limits={"strok_limit": 0.1})
    with pytest.raises(VbcsError, match="lab.stroke_limit"):
        vb.serve_lab(ROOT / "scenarios" / "case1.toml", "udp://127.0.0.1:0", limits={"stroke_limit": -1})


def test_make_key_never_replaces_a_file(tmp_path):
    key = vb.make_key(tmp_path / "k")
    assert key.id and (tmp_path / "k").stat().st_mode & 0o777 == 0o600
    with pytest.raises(VbcsError, match="the file exists; a key is never overwritten"):
        vb.make_key(tmp_path / "k")
