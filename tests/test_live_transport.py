"""What a recording costs the loop: simulate hands its hook the row it recorded, so the hook does not sample
the engine (and the hybrid driver) a second time; a two-argument hook is called as before."""

import numpy as np
from conftest import ROOT

from vbcs_mb.engines import make_engine
from vbcs_mb.run import simulate
from vbcs_mb.scenario.loader import load

CASE1 = ROOT / "scenarios/case1.toml"


def test_a_hook_with_a_row_parameter_gets_the_recorded_rows():
    setup = load(CASE1, ["run.t_end=0.05"]).to_setup()
    got, plain = [], []

    def hook(engine, k, row=None):
        got.append((k, np.array(row)))

    r = simulate(make_engine("handcoded", setup), on_step=hook)
    simulate(make_engine("handcoded", setup), on_step=lambda engine, k: plain.append(k))
    names = [n for n in r.channels if n != "t"]
    rows = np.column_stack([r.channels[n] for n in names])
    assert [k for k, _ in got] == plain == list(range(1, 51))
    assert all(np.array_equal(row, rows[k]) for k, row in got)  # exactly what timeseries.csv holds, t aside


def test_the_recording_hook_does_not_sample_again(tmp_path, monkeypatch):
    from vbcs_mb.record.recorder import Recorder

    setup = load(CASE1, ["run.t_end=0.05"]).to_setup()
    engine = make_engine("handcoded", setup)
    calls = []
    real = type(engine).sample
    monkeypatch.setattr(type(engine), "sample", lambda self: calls.append(1) or real(self))
    simulate(make_engine("handcoded", setup), on_step=lambda engine, k: None)
    itself = len(calls)  # what simulate samples for its own rows (51 of them)
    rec = Recorder(tmp_path / "x.rrd", setup)
    rec.start(engine)  # its first row, sampled once
    before = len(calls)
    simulate(engine, on_step=rec.on_step)
    rec.close()
    assert len(calls) - before == itself and rec.rows_logged == 51  # the hook took simulate's rows: no sampling
