"""What the recordings draw and how they fail: drawn bodies clear the drawn track, one colour per
car, the engines' deck_deflection, a failing or dead writer process, and `vbcs view` on signals."""

import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT
from test_record_viz import COARSE, static_values

from vbcs_mb.engines import make_engine
from vbcs_mb.engines.base import channel_names
from vbcs_mb.record import Layout, Recorder, RecordingError
from vbcs_mb.record.sideview import LABEL_PX, OVERVIEW_PX
from vbcs_mb.record.style import car_color
from vbcs_mb.scenario.loader import load


def drawn(case, overrides=()):
    """(layout, side-view frames) of a whole run of scenarios/<case>.toml, as a recording draws them."""
    setup = load(ROOT / "scenarios" / f"{case}.toml", list(overrides)).to_setup()
    engine = make_engine("handcoded", setup)
    L = Layout(setup, engine.channel_names)
    v = L.view
    t, rows, deck, surf = [], [], [], []
    for k in range(setup.n_steps + 1):
        if k:
            engine.step()
        if k % L.every == 0:
            t.append(engine.t)
            rows.append(engine.sample().copy())
            deck.append(engine.deck_deflection(v.deck_x))
            if v.rough:
                surf.append(engine.deck_deflection(v.surface_x))
    return L, v.frames(np.array(t), np.array(rows), np.array(deck), np.array(surf) if surf else None)


@pytest.mark.parametrize("case", ["case1", "case2"])
def test_drawn_bodies_never_cross_the_drawn_track(case):
    L, f = drawn(case)
    clear = L.view.clearance(f)
    # the whole crossing, every frame, both corners and the middle of every body's bottom edge
    assert clear > 0.05, f"{case}: a body dips {clear:.3f} m into the track at x{L.exaggeration:g}"
    # and the factor is the largest 1-2-5 number that does: the next one up would cross (Case 2), or it is
    # the deflection's own nice(1 m / d) (nothing larger is wanted)
    assert L.exaggeration == {"case1": 50.0, "case2": 20.0}[case]


def test_case2_at_the_old_exaggeration_crossed_the_track():
    """Why Case 2 is drawn x20: at the former x100 the 22.8 m bodies dip through the track over a sagging span."""
    setup = load(ROOT / "scenarios/case2.toml").to_setup()
    engine = make_engine("handcoded", setup)
    for _ in range(2000):
        engine.step()
    L = Layout(setup, engine.channel_names, exaggeration=100.0)
    f = L.view.frames(np.array([engine.t]), engine.sample()[None], engine.deck_deflection(L.view.deck_x)[None])
    assert L.view.clearance(f) < 0


def test_one_colour_per_car_in_every_view(tmp_path):
    setup = load(ROOT / "scenarios/case2.toml", COARSE).to_setup()
    engine = make_engine("handcoded", setup)
    rec = Recorder.for_engine(tmp_path / "c.rrd", engine)
    rec.close()
    p = tmp_path / "c.rrd"
    labels = static_values(p, "/scene/world/labels/cars", "Points2D:labels")
    label_colors = static_values(p, "/scene/world/labels/cars", "Points2D:colors")
    assert labels == [f"car{k}" for k in range(1, 6)]
    for k in range(1, 6):
        rgba = int.from_bytes(bytes(car_color(k)) + b"\xff", "big")
        assert static_values(p, f"/timeseries/car{k}/body/disp", "SeriesLines:colors") == [rgba]
        assert static_values(p, f"/scene/world/vehicle/car{k}/body", "LineStrips2D:colors") == [rgba]
        assert static_values(p, f"/scene/world/vehicle/car{k}/forces", "Arrows2D:colors") == [rgba]
        assert label_colors[k - 1] == rgba
    assert len({car_color(k) for k in range(1, 6)}) == 5


@pytest.fixture(scope="module")
def two_engines():
    setup = load(ROOT / "scenarios/case1.toml", COARSE + ["roughness.class=\"none\""]).to_setup()
    engines = [make_engine(name, setup) for name in ("handcoded", "exudyn")]
    for e in engines:
        for _ in range(250):  # the load near 3/4 span
            e.step()
    yield setup, engines
    for e in engines:
        e.close()


def test_deck_deflection_is_the_midspan_channel_and_zero_off_the_spans(two_engines):
    setup, engines = two_engines
    b = setup.bridge
    for e in engines:
        w = e.deck_deflection(np.array([-3.0, 0.0, b.span_length / 2, b.span_length, b.span_length + 2.0]))
        mid = e.sample()[e.channel_names.index("span1.mid.disp")]
        assert w[0] == 0.0 and w[4] == 0.0, e.name  # approach and exit: rigid ground
        assert abs(w[1]) < 1e-12 and abs(w[3]) < 1e-12, e.name  # supports
        assert w[2] == pytest.approx(mid, rel=1e-12, abs=1e-15), e.name  # the same Hermite interpolation
        assert e.deck_deflection(np.zeros((2, 3))).shape == (2, 3)


def test_deck_deflection_agrees_between_engines(two_engines):
    setup, (hand, exu) = two_engines
    x = np.linspace(0.0, setup.bridge.span_length, 41)
    wh, we = hand.deck_deflection(x), exu.deck_deflection(x)
    assert wh.min() < -1e-3  # the deck is loaded (m, up)
    # the crosscheck's tolerance for midspan displacements is 1 % RMSD; the whole deflected shape agrees as well
    assert np.max(np.abs(wh - we)) < 0.01 * np.max(np.abs(wh))


def vbcs(*args, env_extra=None, timeout=300):
    env = dict(os.environ, **(env_extra or {}))
    return subprocess.run([sys.executable, "-c", *args], capture_output=True, text=True, timeout=timeout, env=env)


def test_a_failing_writer_is_one_line_and_exit_2_with_the_results_written(tmp_path):
    """The rerun 0.46 failure mode (an API error in the writer child as it starts) must not hang the run."""
    code = f"""
import vbcs_mb.record.layout as L
init = L.Layout.__init__
def broken(self, *a, **k):
    init(self, *a, **k)
    self.view.stretch = "not a number"  # the child's first log raises a TypeError
L.Layout.__init__ = broken
from vbcs_mb.cli import main
raise SystemExit(main(["run", {str(ROOT / "scenarios/case1.toml")!r}, "--out", {str(tmp_path / "out")!r},
                       "--rerun", {str(tmp_path / "x.rrd")!r}]))
"""
    t0 = time.monotonic()
    r = vbcs(code)
    assert time.monotonic() - t0 < 60
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vbcs: error: rerun recording ") and "TypeError" in err[0], r.stderr
    assert (tmp_path / "out/timeseries.csv").stat().st_size > 1000 and (tmp_path / "out/summary.json").exists()


def test_a_dead_writer_process_is_reported_within_seconds(tmp_path):
    setup = load(ROOT / "scenarios/case1.toml", COARSE).to_setup()
    rec = Recorder(tmp_path / "d.rrd", setup, background=True)
    rec.writer.proc.kill()
    rec.writer.proc.join(10)
    t0 = time.monotonic()
    dead = r"writer process ended \(exit code -9\)"
    with pytest.raises(RecordingError, match=dead):  # noticed at the next send
        rec.log_block(np.zeros(1), np.zeros((1, len(rec.channel_names))))
    with pytest.raises(RecordingError, match=dead):
        rec.close()
    assert time.monotonic() - t0 < 5  # no wait on a queue nobody reads


def _port_taken(port):
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_view_stops_its_server_child_on_signals(tmp_path, sig):
    from vbcs_mb.view import free_port

    setup = load(ROOT / "scenarios/case1.toml", COARSE).to_setup()
    Recorder(tmp_path / "v.rrd", setup).close()
    web, grpc = free_port(), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "vbcs_mb.cli", "view", str(tmp_path / "v.rrd"), "--web",
                             "--web-port", str(web), "--grpc-port", str(grpc), "--no-browser"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line, end = "", time.monotonic() + 60
        while "http://" not in line and time.monotonic() < end:
            line = proc.stdout.readline()
        assert "http://" in line and _port_taken(web) and _port_taken(grpc)
        proc.send_signal(sig)
        assert proc.wait(20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    end = time.monotonic() + 10
    while (_port_taken(web) or _port_taken(grpc)) and time.monotonic() < end:
        time.sleep(0.2)
    assert not _port_taken(web) and not _port_taken(grpc), "the rerun server child outlived vbcs view"


@pytest.mark.parametrize("case", ["case1", "case2"])
def test_the_ruler_labels_hang_where_nothing_is_drawn_under_them(case):
    """rerun draws a point's label a fixed number of pixels below the point, whatever the view's scale: the tick
    labels sit on the ruler line (its ticks point up), the scales' one label on the ground under the bar and the
    arrow (which stand on it); the ruler runs under the supports and the deck's drawn sag."""
    setup = load(ROOT / "scenarios" / f"{case}.toml").to_setup()
    v = Layout(setup, channel_names(setup)).view
    r = v.ruler()
    line, ticks = r["lines"][0], r["lines"][1:len(r["labels"][1]) + 1]
    y = line[0, 1]
    assert np.all(line[:, 1] == y) and line[0, 0] == 0.0 and line[1, 0] == setup.bridge.length
    assert all(t[:, 1].min() == y and t[:, 1].max() > y for t in ticks)  # up from the line
    pts, texts = r["labels"]
    assert np.allclose(pts[:, 1], y) and np.allclose(pts[:, 0], [t[0, 0] for t in ticks])
    assert texts[0] == "0 m" and all(t.endswith(" m") for t in texts)
    assert y < min(s[:, 1].min() for s in v.supports()) - 0.5 and y < -1.5 * v.Ed * v.static_deflection
    (sx, sy), = r["scale"][0]
    bar_and_arrow = np.concatenate(r["lines"][len(ticks) + 1:] + [np.array([r["arrow"][0]]),
                                                                 np.add(r["arrow"][0], r["arrow"][1])[None]])
    assert sy == 0.0 and bar_and_arrow[:, 1].min() == 0.0 and sx > setup.bridge.length
    text, = r["scale"][1]
    assert text == (f"bar 1 m: deck {1e3 / v.Ed:.3g} mm,\nvehicle {1e3 / v.E:.3g} mm;\n"
                    f"arrow 1 m: {v.fscale / 1e3:g} kN")
    assert {"case1": "deck 2 mm,\nvehicle 20 mm;\narrow 1 m: 50 kN",
            "case2": "deck 10 mm,\nvehicle 50 mm;\narrow 1 m: 100 kN"}[case] in text
    # the label, centred under its point, clears the last tick's label and the supports, and stays in the view,
    # at the overview's narrowest (metres per pixel of the x range over OVERVIEW_PX)
    (x0, x1), _ = v.bounds()
    mpp = (x1 - x0) / OVERVIEW_PX
    half = 0.5 * LABEL_PX * max(len(t) for t in text.split("\n")) * mpp
    assert sx - half >= max(setup.bridge.length + 0.5, pts[-1, 0] + 0.5 * LABEL_PX * len(texts[-1]) * mpp) - 1e-9
    assert sx + half < x1
