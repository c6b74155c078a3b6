"""The bundled web viewer as users without a display see it: a short hybrid recording served from a file and
live, opened in headless Chromium through the DevTools protocol, must draw every view of its blueprint.

Needs Debian's ``chromium`` (``.ci/run`` installs it); skipped, saying so, where it cannot be installed.
"""

import shutil
import time

import numpy as np
import pytest
from conftest import ROOT, viz_script

from vbcs_mb.hybrid.experiment import assemble
from vbcs_mb.provenance import Provenance
from vbcs_mb.record import Recorder, recording
from vbcs_mb.record.live import LiveOptions
from vbcs_mb.run import simulate
from vbcs_mb.scenario.loader import load
from vbcs_mb.view import free_port, serve, stop

pytestmark = pytest.mark.skipif(shutil.which("chromium") is None,
                                reason="no Chromium on this machine (Debian: apt-get install -y chromium)")
SIZE = (1600, 1000)
LOAD = 120.0  # s: SwiftShader renders WebGL2 on the CPU; on a loaded 2-core machine the viewer takes 10-60 s


@pytest.fixture(scope="module")
def shots():
    return viz_script("screenshot")


def hybrid_case1(t_end=0.4):
    scenario = load(ROOT / "scenarios/case1.toml", [f"run.t_end={t_end}", "bridge.elements_per_span=10"])
    exp = assemble(scenario, "handcoded", compensation="inverse", reference=False)
    return scenario, exp.engine, exp.driver, exp.setup, exp.site, exp.exp_setup.car


def panels(live):
    """(name, rectangle as fractions of the page, what drawn data looks like) of the blueprint's views
    (vbcs_mb/record/blueprint.py: top row 1.2 / 4.2 of the height, three columns below: 0.4 s of Case 1
    label their time axes in a third of the width; the live margins take OPS_SHARE = 27 %)."""
    top = 36 / SIZE[1], 1.2 / 4.2  # under the viewer's top bar; the top row's share of the rest
    y0, y1, y2 = top[0], top[0] + top[1] * (1 - 2 * top[0]), 1 - top[0]
    if live:  # the scene (tabs: side view, close-up, About), the test status, the interlock margins
        out = [("side view", (0.0, y0 + 0.03, 0.5, y1), "colour"), ("test status", (0.5, y0, 0.73, y1), "text"),
               ("margins", (0.73, y0, 1.0, y1), "colour")]
    else:
        out = [("side view", (0.0, y0, 0.7, y1), "colour"), ("close-up", (0.7, y0 + 0.03, 1.0, y1), "colour")]
    edges = np.linspace(0, 1, 4)
    out += [(name, (a, y1, b, y2), "colour") for (a, b), name in zip(zip(edges[:-1], edges[1:]),
                                                                     ["bridge", "vehicle", "actuators"])]
    return out


def check_drawn(im, live):
    w, h = im.size
    px = np.asarray(im, dtype=int)
    assert px.std() > 20, "blank screenshot"
    for name, (fx0, fy0, fx1, fy1), kind in panels(live):
        box = px[int(fy0 * h) + 30:int(fy1 * h) - 5, int(fx0 * w) + 5:int(fx1 * w) - 5]  # below the view's title
        if kind == "text":  # dark text on white
            n = int((box.sum(-1) < 250).sum())
        else:  # coloured pixels: lines, boxes, series
            n = int(((box.max(-1) - box.min(-1)) > 80).sum())
        # an empty view is grey-on-white ("No data available."); 300 px is a few short strokes of a series
        assert n > 300, f"{name}: nothing drawn ({n} {'dark' if kind == 'text' else 'coloured'} pixels)"


def wait_drawn(b, shots, live):
    end, last = time.monotonic() + LOAD, None
    while time.monotonic() < end:
        im = b.image()
        if shots.time_bar(im)[0] is not None:
            time.sleep(3.0)  # the time bar comes with the data; let the views draw it
            im = b.image()
            try:
                check_drawn(im, live)
                return im
            except AssertionError as e:
                last = e
        time.sleep(2.0)
    raise last or AssertionError("the viewer never drew its time panel")


@pytest.mark.heavy
def test_a_recording_from_a_file_is_drawn(tmp_path, shots):
    scenario, engine, driver, setup, site, car = hybrid_case1()
    rec = Recorder.for_engine(tmp_path / "h.rrd", engine, driver=driver, setup=setup, specimen_car=car)
    simulate(engine, tmp_path, Provenance.of(scenario), driver=driver, summary_setup=setup, on_step=rec.on_step)
    rec.close()
    site.close()
    server, url = serve(tmp_path / "h.rrd", free_port(), free_port())
    try:
        with shots.Browser(url, SIZE) as b:
            im = wait_drawn(b, shots, live=False)
            im.save(tmp_path / "file.png")
    finally:
        stop(server)


@pytest.mark.heavy
def test_a_viewer_that_joins_after_the_live_test_sees_all_of_it(tmp_path, shots):
    """The live view stays up after its test; a browser opened only then draws the whole test from t = 0."""
    scenario, engine, driver, setup, site, car = hybrid_case1()
    opts = LiveOptions("127.0.0.1", free_port(), free_port(), hold=0.0)
    with recording(None, setup, live=opts, driver=driver, channel_names=list(engine.channel_names) +
                   list(driver.names), specimen_car=car, actuators=driver.acts) as rec:
        simulate(engine, tmp_path, Provenance.of(scenario), driver=driver, summary_setup=setup,
                 on_step=rec.bind(engine, driver))
        rec.status("complete")
    site.close()
    try:  # the test is over (its live process finished sending); the view is still served
        with shots.Browser(rec.live.url, SIZE) as b:
            im = wait_drawn(b, shots, live=True)
            im.save(tmp_path / "live.png")
            _, x0, x1, _ = shots.time_bar(im)
            assert x1 - x0 > SIZE[0] // 2  # the time panel spans the whole test
    finally:
        rec.linger()  # hold 0: closes it
    assert rec.live.closed
