"""Rerun recordings (vbcs_mb.record), the viewer command (vbcs_mb.view) and the figure scripts (viz/).

Short coarse runs (t_end = 0.3 s, 10 elements per span) keep this module well under a minute.
"""

import argparse
import urllib.request

import numpy as np
import pyarrow as pa
import pytest
from conftest import ROOT, viz_script
from test_record_axes import labelled_ticks

from vbcs_mb.engines import make_engine
from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid.site import ActuatorSpec
from vbcs_mb.output import read_timeseries
from vbcs_mb.provenance import Provenance
from vbcs_mb.record import Recorder, default_exaggeration, nice, nice_floor
from vbcs_mb.record.axes import PLOT_HEIGHT, TIME_PAD
from vbcs_mb.run import simulate
from vbcs_mb.scenario.loader import load

COARSE = ["run.t_end=0.3", "bridge.elements_per_span=10"]


def run(case, out, overrides=(), record=True, **kw):
    """A short run of scenarios/<case>.toml into out/, with a recording out/<case>.rrd."""
    scenario = load(ROOT / "scenarios" / f"{case}.toml", COARSE + list(overrides))
    engine = make_engine("handcoded", scenario.to_setup())
    rec = Recorder.for_engine(out / f"{case}.rrd", engine, **kw) if record else None
    simulate(engine, out, Provenance.of(scenario), on_step=rec.on_step if rec else None)
    if rec:
        rec.close()
    return engine, rec


def entity(path, name, column):
    """(sim_time in s, values per row) of one temporal component of an entity, in time order."""
    from rerun.chunk import RrdReader

    chunks = RrdReader(path).stream().filter(content=name, is_static=False).to_chunks()
    assert chunks, f"no temporal data at {name}"
    rows = []
    for c in chunks:
        b = c.to_record_batch()
        if column in b.schema.names:
            t = b.column("sim_time").cast(pa.int64()).to_numpy()
            rows += list(zip(t, b.column(column).to_pylist()))
    rows.sort(key=lambda r: r[0])
    return np.array([r[0] for r in rows]) * 1e-9, [r[1] for r in rows]


def static_values(path, name, column):
    """The static values of one component of an entity (its rows' lists, concatenated)."""
    from rerun.chunk import RrdReader

    chunks = RrdReader(path).stream().filter(content=name, is_static=True).to_chunks()
    return [v for c in chunks if column in c.to_record_batch().schema.names
            for row in c.to_record_batch().column(column).to_pylist() for v in row]


def blueprint_fields(path, suffix):
    """{field: values} of the file's final blueprint, for the fields ending in ``suffix``. A file carries two:
    the one written before anything is logged (rerun's own value ranges, for a file cut short) and the one
    sent at its close, the value axes fixed around the data (record/axes.py)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    stores = reader.blueprints()
    assert len(stores) == 2, "the recording carries its first and its final blueprint"
    fields = []
    for store in stores:
        out = {}
        for c in reader.stream(store=store).to_chunks():
            b = c.to_record_batch()
            for f in b.schema.names:
                if f.endswith(suffix) or f.endswith(":range"):
                    out.setdefault(f, []).extend(v for row in b.column(f).to_pylist() for v in (row or []))
        fields.append(out)
    final = [f for f in fields if "ScalarAxis:range" in f]
    assert len(final) == 1, "one blueprint has value ranges"
    return {k: v for k, v in final[0].items() if k.endswith(suffix)}


def view_names(path):
    """Display names of the final blueprint's views and containers."""
    return [n for v in blueprint_fields(path, ":display_name").values() for n in v]


def csv10(x):
    """What timeseries.csv holds: 10 significant digits."""
    return np.array([float(f"{v:.10g}") for v in x])


def same_as_csv(logged, csv_values, scale=1.0):
    """The recording holds plotted values (mm, kN: ``scale`` x SI); back in SI they are the CSV's to its 10 digits."""
    np.testing.assert_allclose(np.asarray(logged, dtype=float) / scale, csv_values, rtol=1e-9, atol=1e-300)


@pytest.fixture(scope="module")
def case1(tmp_path_factory):
    out = tmp_path_factory.mktemp("case1")
    engine, rec = run("case1", out)
    return out, engine, rec


@pytest.fixture(scope="module")
def case2(tmp_path_factory):
    out = tmp_path_factory.mktemp("case2")
    engine, rec = run("case2", out, background=True)  # the writer in a child process
    return out, engine, rec


def test_case1_midspan_history_equals_csv(case1):
    out, engine, rec = case1
    csv = read_timeseries(out / "timeseries.csv")
    t, rows = entity(out / "case1.rrd", "/timeseries/midspan/disp", "Scalars:scalars")
    assert len(t) == len(csv["t"]) == 301  # t = 0 and 300 steps
    np.testing.assert_allclose(t, csv["t"], rtol=0, atol=1e-12)  # ns timeline
    same_as_csv([r[0] for r in rows], csv["span1.mid.disp"], 1e3)  # mm
    for ent, ch, scale in (("/timeseries/midspan/acc", "span1.mid.acc", 1.0),
                           ("/timeseries/car1/contacts/force", "contact1.force", 1e-3),  # kN
                           ("/timeseries/car1/body/disp", "car1.body.disp", 1e3)):
        _, rows = entity(out / "case1.rrd", ent, "Scalars:scalars")
        same_as_csv([r[0] for r in rows], csv[ch], scale)


def test_case1_deck_acceleration_30hz_is_the_summarys_with_the_en_limits(case1):
    import json

    from vbcs_mb.analysis import lowpass_from_rest

    out, engine, rec = case1
    csv = read_timeseries(out / "timeseries.csv")
    t, rows = entity(out / "case1.rrd", "/timeseries/midspan/acc30", "Scalars:scalars")
    a30 = np.array([r[0] for r in rows])
    ref = lowpass_from_rest(csv["span1.mid.acc"], 1e-3)  # the last settle time (3 / 30 Hz) left out
    assert len(t) == len(ref) == 301 - 100 and t[0] == 0.0
    np.testing.assert_allclose(a30, ref, rtol=1e-6, atol=1e-9 * np.max(np.abs(ref)))
    summary = json.loads((out / "summary.json").read_text())
    assert np.max(np.abs(a30)) == pytest.approx(summary["max_deck_acceleration_30hz"], rel=1e-9)
    assert np.max(np.abs(a30)) < np.max(np.abs(csv["span1.mid.acc"]))  # the low-pass takes the wheel harmonics
    t, lim = entity(out / "case1.rrd", "/timeseries/midspan/en1990", "Scalars:scalars")
    # EN 1990 A2.4.4.2.1, m/s^2; the lines run a little past the end (the linked time axes' range, TIME_PAD)
    assert np.allclose(t, [0.0, 0.3 * (1 + TIME_PAD)], atol=1e-9) and lim[0] == [3.5, 5.0, -3.5, -5.0]


def test_case1_geometry_rows_follow_the_geometry_rate(case1):
    out, engine, rec = case1
    assert rec.every == 20  # 50 Hz at dt = 1 ms
    frames = 300 // 20 + 1  # t = 0, 0.02, ..., 0.3
    t, strips = entity(out / "case1.rrd", "/scene/world/bridge/deck", "LineStrips2D:strips")
    assert len(t) == frames and np.allclose(np.diff(t), 0.02)
    assert len(strips[0]) == 1 and len(strips[0][0]) == 21  # one span, nodes every 25/20 m
    t, boxes = entity(out / "case1.rrd", "/scene/world/vehicle/car1/body", "LineStrips2D:strips")
    assert len(t) == frames and len(boxes[0][0]) == 5  # a closed rectangle
    t, arrows = entity(out / "case1.rrd", "/scene/world/vehicle/car1/forces", "Arrows2D:vectors")
    assert len(t) == frames
    # the arrow is the contact force at that time, at 1 m per force_scale N, pointing down
    csv = read_timeseries(out / "timeseries.csv")
    f = csv["contact1.force"][::20]
    np.testing.assert_allclose([-a[0][1] for a in arrows], f / rec.force_scale, rtol=1e-6)  # float32 points
    # the drawn deck at midspan is the midspan deflection times the exaggeration (Hermite-exact at a node)
    deck = np.array(strips[-1][0])
    assert deck[10, 0] == pytest.approx(12.5)
    assert rec.layout.deck_exaggeration == 500.0  # nice(1 m / 2.21 mm): the sag drawn 1.1 m
    assert deck[10, 1] == pytest.approx(500.0 * csv["span1.mid.disp"][-1], rel=1e-5, abs=1e-6)


def test_case1_blueprint_and_exaggeration_are_in_the_recording(case1):
    out, engine, rec = case1
    # nice(1 m / 2.21 mm) = 500 would draw the deflection ~1.1 m, but 4.5 mm of roughness under a body 0.5 m
    # above the rail limits it to 50 (scales.default_exaggeration)
    assert rec.exaggeration == 50.0 == default_exaggeration(engine.setup)
    names = view_names(out / "case1.rrd")
    for n in ("Side view (deck x500, vehicle x50)", "car1 close-up (deck x500, vehicle x50)", "Midspan displacement (mm)",
              "Midspan acc. (m/s²): raw, 30 Hz bold, EN limits", "Car body displacement (mm)",
              "car1 contact forces (kN)", "About"):
        assert n in names
    text = static_values(out / "case1.rrd", "/info/readme", "TextDocument:text")[0]
    assert "Deck deflection drawn **x500**" in text and "**x50**" in text and "50 kN" in text
    # the final blueprint fixes every plot's value axis around its data, with three labelled ticks or more
    ranges = blueprint_fields(out / "case1.rrd", "ScalarAxis:range")["ScalarAxis:range"]
    assert len(ranges) == 5  # midspan displacement, acceleration, velocity; car body; contact forces
    csv = read_timeseries(out / "timeseries.csv")
    for channel, scale in (("span1.mid.disp", 1e3), ("contact1.force", 1e-3)):
        x = scale * csv[channel]
        assert sum(lo < x.min() and x.max() < hi for lo, hi in ranges) >= 1, channel
    assert all(labelled_ticks(lo, hi, PLOT_HEIGHT) >= 3 for lo, hi in ranges)


def test_case2_background_recording(case2):
    out, engine, rec = case2
    csv = read_timeseries(out / "timeseries.csv")
    assert rec.rows_logged == len(csv["t"]) == 301 and rec.frames_logged == 16
    t, rows = entity(out / "case2.rrd", "/timeseries/midspan/disp", "Scalars:scalars")
    assert len(rows[0]) == 5  # five spans in one entity
    for j in range(5):
        same_as_csv([r[j] for r in rows], csv[f"span{j + 1}.mid.disp"], 1e3)
    _, rows = entity(out / "case2.rrd", "/timeseries/car3/contacts/force", "Scalars:scalars")
    same_as_csv([r[0] for r in rows], csv["contact33.force"], 1e-3)  # 16 contacts per car
    t, strips = entity(out / "case2.rrd", "/scene/world/bridge/deck", "LineStrips2D:strips")
    assert len(t) == 16 and len(strips[0]) == 5
    _, bogies = entity(out / "case2.rrd", "/scene/world/vehicle/car5/bogies", "LineStrips2D:strips")
    assert len(bogies[0]) == 4
    assert "Side view (deck x100, vehicle x20, heights x5)" in view_names(out / "case2.rrd")
    _, arrows = entity(out / "case2.rrd", "/scene/world/vehicle/car3/forces", "Arrows2D:vectors")
    csv_f = sum(csv[f"contact{c}.force"][-1] for c in range(33, 37))  # car 3's first bogie: contacts 33-36
    assert len(arrows[-1]) == 4  # one arrow per bogie, not one per wheel (16)
    assert -arrows[-1][0][1] == pytest.approx(csv_f / rec.force_scale, rel=1e-5)


class FakeDriver:
    """The hybrid driver's interface (names, before_step, sample, acts) with a known actuator:
    target = contact1.disp, command = 1.1 target, measured = 0.9 target, force = contact1.force."""

    acts = (ActuatorSpec("act1", "vertical", "disp", (0,)),)
    names = ["act1.target", "act1.cmd", "act1.meas", "act1.force"]

    def before_step(self, engine, k):
        pass

    def sample(self, engine):
        w, f = engine.sample()[engine.channel_names.index("contact1.disp")], engine.R[0]
        return np.array([w, 1.1 * w, 0.9 * w, f])


def test_hybrid_monitors(tmp_path):
    scenario = load(ROOT / "scenarios/case1.toml", COARSE)
    engine = make_engine("handcoded", scenario.to_setup())
    driver = FakeDriver()
    rec = Recorder.for_engine(tmp_path / "h.rrd", engine, driver=driver, specimen_car=1)
    simulate(engine, tmp_path, Provenance.of(scenario), on_step=rec.on_step, driver=driver)
    rec.close()
    csv = read_timeseries(tmp_path / "timeseries.csv")
    _, rows = entity(tmp_path / "h.rrd", "/timeseries/actuators/act1/tracking", "Scalars:scalars")
    same_as_csv([r[2] for r in rows], csv["act1.meas"], 1e3)  # target, command, measured (mm)
    _, err = entity(tmp_path / "h.rrd", "/timeseries/actuators/act1/error", "Scalars:scalars")
    np.testing.assert_allclose([e[0] * 1e-3 for e in err], csv["act1.meas"] - csv["act1.target"], atol=1e-12)
    t, xy = entity(tmp_path / "h.rrd", "/monitors/act1/world/trace", "Points2D:positions")
    assert len(t) == 301  # one point per step, in mm: (target, measured)
    np.testing.assert_allclose([p[0][1] / p[0][0] for p in xy[1:] if abs(p[0][0]) > 1e-3], 0.9, rtol=1e-5)
    t, act = entity(tmp_path / "h.rrd", "/scene/world/lab/actuators", "LineStrips2D:strips")
    assert len(t) == 16 and len(act[0]) == 2  # piston and loading beam
    names = view_names(tmp_path / "h.rrd")
    assert {"act1: target, command, measured (mm)", "act1 tracking error (mm)", "act1 measured vs target (mm)"} \
        <= set(names)
    assert static_values(tmp_path / "h.rrd", "/scene/world/labels/lab/specimen", "Points2D:labels") \
        == ["car1: the specimen, in the lab"]  # drawn in the close-up only (blueprint.LAB_LABELS)


def test_recorder_rejects_other_channels(tmp_path):
    scenario = load(ROOT / "scenarios/case1.toml", COARSE)
    engine = make_engine("handcoded", scenario.to_setup())
    rec = Recorder(tmp_path / "x.rrd", engine.setup, engine.channel_names[:-1])
    with pytest.raises(ValueError, match="other channels"):
        rec.start(engine)
    rec.close()


def test_background_writer_errors_reach_the_caller(tmp_path):
    from vbcs_mb.record import RecordingError

    rec = Recorder(tmp_path / "bad.rrd", load(ROOT / "scenarios/case1.toml", COARSE).to_setup(), background=True)
    rec.log_block(np.arange(3.0), np.zeros((3, 2)))  # too few columns: fails in the writer process
    with pytest.raises(RecordingError, match=r"failed in its writer process: IndexError: [^\n]*$") as e:
        rec.close()
    assert isinstance(e.value, VbcsError) and "Traceback" in e.value.details


def test_nice_numbers():
    assert [nice(x) for x in (453.0, 81.0, 30.3, 1.0, 0.7)] == [500.0, 100.0, 20.0, 1.0, 0.5]
    assert [nice_floor(x) for x in (453.0, 81.0, 30.3, 100.0, 0.7)] == [200.0, 50.0, 20.0, 100.0, 0.5]


# --- vbcs view -----------------------------------------------------------------------------
def test_view_serves_the_web_viewer(case1):
    from vbcs_mb.view import free_port, serve, stop

    out, _, _ = case1
    web, grpc = free_port(), free_port()
    proc, url = serve(out / "case1.rrd", web, grpc)
    try:
        assert url == f"http://127.0.0.1:{web}/?url=rerun%2Bhttp://127.0.0.1:{grpc}/proxy"
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read(2000).lower()
    finally:
        stop(proc)
    assert proc.poll() is not None


def test_view_command_and_errors(tmp_path):
    from vbcs_mb import view
    from vbcs_mb.cli import view as view_command

    ap = argparse.ArgumentParser()
    view_command.register(ap.add_subparsers(dest="command"))
    args = ap.parse_args(["view", "x.rrd", "--web-port", "9191", "--no-browser"])
    assert args.file == "x.rrd" and args.web_port == 9191 and args.open_browser is False and callable(args.func)
    with pytest.raises(VbcsError, match="no recording"):
        view.view(tmp_path / "missing.rrd")


# --- viz/figures.py ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def figures():
    return viz_script("figures")


def titles(fig):
    return [ax.get_title() for ax in fig.axes]


def test_actuator_figure(figures, tmp_path):
    fig = figures.actuator_figure(out=tmp_path)
    assert titles(fig) == ["Square-wave response", "First rising edge"]
    assert (tmp_path / "actuator-square-wave.png").stat().st_size > 10_000


def test_roughness_figure(figures, tmp_path):
    fig = figures.roughness_figure("A", 1, length=1500.0, out=tmp_path)
    assert titles(fig) == ["Roughness profile (class A, seed 1)", "Displacement PSD vs ISO 8608 classes"]
    assert fig.axes[1].get_xscale() == "log" and (tmp_path / "roughness-A-seed1.png").exists()


def test_compare_figures(figures, case1, tmp_path):
    out, _, _ = case1
    other = tmp_path / "fine"
    run("case1", other, ["bridge.elements_per_span=20"], record=False)
    figs = figures.compare_figures(other, out, tmp_path / "png", labels=("20 elements", "10 elements"))
    assert set(figs) == {"midspan-disp", "midspan-vel", "midspan-acc", "body-disp", "car1-contact-force"}
    name, score = titles(figs["midspan-disp"])[0].split("\n")
    assert name == "span1.mid.disp" and score.startswith("20 elements: PVE ") and "RMSD" in score
    legend = [t.get_text() for t in figs["midspan-disp"].legends[0].get_texts()]
    assert legend == ["10 elements", "20 elements"]  # the figure's: no legend over the data
    assert "raw: PVE" in titles(figs["midspan-acc"])[0] and "\n30 Hz low-pass: PVE" in titles(figs["midspan-acc"])[0]
    assert figs["midspan-disp"].axes[0].get_ylabel() == "mm"
    assert "scenarios/case1.toml" in figs["midspan-disp"].get_suptitle()
    assert sorted(p.name for p in (tmp_path / "png").iterdir()) == sorted(f"compare-{g}.png" for g in figs)


# --- the commands' --rerun option ---------------------------------------------------------
def test_run_and_hybrid_commands_write_recordings(tmp_path):
    import subprocess
    import sys

    base = [sys.executable, "-m", "vbcs_mb.cli"]
    r = subprocess.run(base + ["run", str(ROOT / "scenarios/case1.toml"), "--out", str(tmp_path / "run"),
                               "--rerun", str(tmp_path / "case1.rrd")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    csv = read_timeseries(tmp_path / "run/timeseries.csv")
    t, rows = entity(tmp_path / "case1.rrd", "/timeseries/midspan/disp", "Scalars:scalars")
    same_as_csv([v[0] for v in rows], csv["span1.mid.disp"], 1e3)
    assert view_names(tmp_path / "case1.rrd")  # the blueprint is there
    r = subprocess.run(base + ["hybrid", str(ROOT / "scenarios/case2.toml"), "--set", 'hybrid.plant_file=""', "--out",
                               str(tmp_path / "hyb"),
                               "--set", "run.t_end=0.5", "--no-reference", "--rerun", str(tmp_path / "case2.rrd")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    t, rows = entity(tmp_path / "case2.rrd", "/timeseries/actuators/act1/tracking", "Scalars:scalars")
    assert len(t) == 501 and len(rows[0]) == 3  # target, command, measured at every step
