"""The live view (vbcs_mb.record.live): entities reach a connected client while a hybrid test runs, a viewer
killed mid-test changes nothing, the rings drop rather than wait, and the options parse."""

import argparse
import signal
import subprocess
import sys
import threading
import time
import urllib.request

import numpy as np
import pytest
from conftest import ROOT
from test_record_viz import entity, same_as_csv

from vbcs_mb.errors import VbcsError
from vbcs_mb.output import read_timeseries
from vbcs_mb import api
from vbcs_mb.cli.live import add_arguments, options_from_args
from vbcs_mb.record.live import LiveOptions, Ring
from vbcs_mb.view import free_port, rerun_executable

CASE1 = ROOT / "scenarios/case1.toml"


def live_options(**kw):
    kw.setdefault("hold", 0.0)  # tests close the view at once after the test
    while True:
        opts = LiveOptions("127.0.0.1", free_port(), free_port(), **kw)
        if opts.port != opts.history_port:
            return opts


class Client:
    """rerun's own executable as a headless recording client: ``rerun --connect URL --save FILE``."""

    def __init__(self, grpc, path):
        self.path = path
        self.proc = subprocess.Popen([str(rerun_executable()), "--connect", grpc, "--save", str(path)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def stop(self, sig=signal.SIGINT):
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def run_hybrid(out, live=None, on_url=None, realtime=True, rerun=None, extra=()):
    """Case 1's hybrid test (inverse compensation, no reference run), optionally with a live view; its summary.
    ``on_url(line)`` gets the live view's address line, before the test starts."""
    def log(line):
        if on_url is not None and line.startswith("live view: open "):
            on_url(line)

    return api.hybrid(api.load(CASE1, list(extra)), "handcoded", compensation="inverse", realtime=realtime,
                      reference=False, out=out, rerun=rerun, live=live, log=log).summary


def static_texts(path, name="/live/status"):
    """Every static TextDocument logged at ``name``, in order."""
    from rerun.chunk import RrdReader

    chunks = RrdReader(path).stream().filter(content=name, is_static=True).to_chunks()
    return [t for c in chunks for row in c.to_record_batch().column("TextDocument:text").to_pylist() for t in row]


def history_of(opts):
    with urllib.request.urlopen(f"http://127.0.0.1:{opts.history_port}/history.rrd", timeout=60) as r:
        return r.read()


def test_a_viewer_that_joins_after_the_test_gets_all_of_it_and_a_connected_one_the_stream(tmp_path):
    opts, got = live_options(series_hz=1000.0, hold=0.5), {}  # every step

    def log(line):
        if line.startswith("live view: open "):  # before the test starts
            got["client"] = Client(f"rerun+http://127.0.0.1:{opts.port}/proxy", tmp_path / "client.rrd")
        elif line.startswith("live view: the test is over; still serving "):  # the results are written
            assert (tmp_path / "out/summary.json").exists()
            (tmp_path / "history.rrd").write_bytes(history_of(opts))

    try:
        s = api.hybrid(api.load(CASE1), "handcoded", compensation="inverse", realtime=True, reference=False,
                       out=tmp_path / "out", live=opts, log=log).summary
    finally:
        got["client"].stop()
    rrd = tmp_path / "history.rrd"
    t, rows = entity(rrd, "/timeseries/actuators/act1/tracking", "Scalars:scalars")
    n = s["steps"]  # 1209: the crossing (0.9 s) and its free-vibration tail (run.tail)
    assert n > 900 and len(t) == n + 1 and len(rows[0]) == 3  # every step from t = 0, target/command/measured
    assert np.allclose(np.diff(t), 1e-3) and t[0] == 0.0
    csv = read_timeseries(tmp_path / "out/timeseries.csv")
    same_as_csv([r[2] for r in rows], csv["act1.meas"], 1e3)  # the test's own numbers, in mm
    t, _ = entity(rrd, "/scene/world/bridge/deck", "LineStrips2D:strips")
    assert len(t) == n // 40 + 1  # 25 Hz frames at dt = 1 ms, from t = 0
    t, margins = entity(rrd, "/live/margins", "Scalars:scalars")
    assert len(margins[0]) == 4 and max(m[0] for m in margins) > 0  # stroke, velocity, force, limit = 1
    assert all(m[3] == 1.0 for m in margins) and all(0 <= m[i] < 1 for m in margins for i in range(3))
    _, band = entity(rrd, "/live/band/act1", "Scalars:scalars")
    assert band[0] == pytest.approx([20.0, -20.0], rel=1e-12)  # mm: the gate's tracking limit, 0.02 m
    texts = static_texts(rrd)
    assert len(texts) == 1 and texts[0].startswith("## COMPLETE")  # static: the viewer shows nothing else
    assert "Interlock margins" in texts[0] and "Live view: skipped 0 rows, 0 frames" in texts[0]
    assert f"t = {n * 1e-3:.3f} s" in texts[0]
    # the client connected before the start received the stream live, ending with the test's end and state
    t, _ = entity(tmp_path / "client.rrd", "/timeseries/actuators/act1/tracking", "Scalars:scalars")
    assert t[-1] == pytest.approx(n * 1e-3)
    heads = [x.split("\n", 1)[0] for x in static_texts(tmp_path / "client.rrd")]
    assert heads[-1] == "## COMPLETE" and "## RUNNING" in heads


def test_killing_the_viewer_mid_test_changes_nothing(tmp_path):
    opts, got = live_options(), {}

    def connect(line):
        got["client"] = Client(f"rerun+http://127.0.0.1:{opts.port}/proxy", tmp_path / "client.rrd")
        threading.Timer(0.4, got["client"].stop, args=(signal.SIGKILL,)).start()  # mid-test (1.2 s, paced)

    s_live = run_hybrid(tmp_path / "live", opts, connect, rerun=tmp_path / "live.rrd")
    s_plain = run_hybrid(tmp_path / "plain", rerun=tmp_path / "plain.rrd")
    assert got["client"].proc.returncode == -9
    a, b = (tmp_path / "live/timeseries.csv").read_bytes(), (tmp_path / "plain/timeseries.csv").read_bytes()
    assert a == b  # bit-identical time series
    for key in ("peaks", "daf", "tracking", "max_deck_acceleration_30hz"):
        assert s_live[key] == s_plain[key], key
    # and the file recording is the same with and without the live view (recording ids differ, data do not)
    for ent, col in (("/timeseries/actuators/act1/tracking", "Scalars:scalars"),
                     ("/scene/world/bridge/deck", "LineStrips2D:strips")):
        ta, ra = entity(tmp_path / "live.rrd", ent, col)
        tb, rb = entity(tmp_path / "plain.rrd", ent, col)
        assert np.array_equal(ta, tb) and ra == rb, ent


def test_no_viewer_at_all_and_the_address_is_printed(tmp_path, capsys):
    from vbcs_mb.cli import main

    o = live_options()
    web, grpc = o.web_port, o.port
    assert main(["run", str(CASE1), "--out", str(tmp_path), "--set", "run.t_end=0.3", "--rerun-live",
                 f"localhost:{grpc}", "--rerun-live-web-port", str(web), "--rerun-live-hold", "0"]) == 0
    out = capsys.readouterr().out
    assert (f"live view: open http://localhost:{web}/?url=http://localhost:{web + 1}/history.rrd"
            f"&url=rerun%2Bhttp://localhost:{grpc}/proxy") in out
    assert "still serving" not in out  # --rerun-live-hold 0: closed at once


def test_ring_drops_the_oldest_rows_and_never_waits():
    w = Ring(3, 8)
    try:
        r = Ring(3, 8, w.name)
        for i in range(5):
            w.put([i, i, i])
        rows, lost = r.read()
        assert rows[:, 0].tolist() == [0, 1, 2, 3, 4] and lost == 0
        t0 = time.perf_counter()
        for i in range(5, 105):  # a reader that fell behind by 100 rows
            w.put([i, i, i])
        assert (time.perf_counter() - t0) / 100 < 1e-4  # ~1 us a row
        rows, lost = r.read()
        assert rows[:, 0].tolist() == list(range(98, 105)) and lost == 93  # the newest capacity - 1 rows
        assert r.dropped == 93
        r.close()
    finally:
        w.close()


def test_live_options():
    ap = argparse.ArgumentParser()
    add_arguments(ap)
    assert options_from_args(ap.parse_args([])) is None
    o = options_from_args(ap.parse_args(["--rerun-live"]))
    assert (o.host, o.port, o.web_port) == ("127.0.0.1", 9876, 9090)
    o = options_from_args(ap.parse_args(["--rerun-live", "0.0.0.0:9100", "--rerun-live-web-port", "9101"]))
    assert (o.host, o.port, o.web_port) == ("0.0.0.0", 9100, 9101)
    with pytest.raises(VbcsError, match="expected HOST:PORT"):
        options_from_args(ap.parse_args(["--rerun-live", "localhost:x"]))
    with pytest.raises(VbcsError, match="two different ports"):
        options_from_args(ap.parse_args(["--rerun-live", ":9090"]))
    with pytest.raises(VbcsError, match="two different ports"):  # 9091 serves the history
        options_from_args(ap.parse_args(["--rerun-live", ":9091"]))
    assert o.hold is None and o.history_port == 9102
    assert options_from_args(ap.parse_args(["--rerun-live", "--rerun-live-hold", "2.5"])).hold == 2.5
    with pytest.raises(VbcsError, match="--rerun-live-hold: expected seconds >= 0, got -1"):
        options_from_args(ap.parse_args(["--rerun-live", "--rerun-live-hold", "-1"]))


class Terminal:
    """stdin of an operator at a terminal: a pipe that says it is a tty."""

    def __init__(self):
        import os

        r, self.w = os.pipe()
        self.f = os.fdopen(r)

    def isatty(self):
        return True

    def fileno(self):
        return self.f.fileno()

    def readline(self):
        return self.f.readline()

    def press_enter(self):
        import os

        os.write(self.w, b"\n")


def test_the_view_stays_up_until_enter_on_a_terminal_and_a_bounded_time_without_one(monkeypatch):
    from vbcs_mb.record import hold

    lines = []
    term = Terminal()
    threading.Timer(0.5, term.press_enter).start()
    t0 = time.monotonic()
    hold.wait_for_close("URL", None, lines.append, term)  # no limit on a terminal: until Enter
    assert 0.4 < time.monotonic() - t0 < 5
    assert lines == ["live view: the test is over; still serving URL: press Enter or Ctrl-C to close it"]
    monkeypatch.setattr(hold, "HOLD", 0.3)  # 60 s without a terminal
    t0 = time.monotonic()
    hold.wait_for_close("URL", None, lines.append, open("/dev/null"))
    assert 0.25 < time.monotonic() - t0 < 3
    assert lines[-1] == "live view: the test is over; still serving URL for 0.3 s (--rerun-live-hold): Ctrl-C closes it"
    threading.Timer(0.3, lambda: signal.raise_signal(signal.SIGINT)).start()  # Ctrl-C ends the wait, no exception
    t0 = time.monotonic()
    hold.wait_for_close("URL", 30.0, lines.append, open("/dev/null"))
    assert time.monotonic() - t0 < 5
    hold.wait_for_close("URL", 0.0, lines.append, term)  # 0: nothing said, no wait
    assert len(lines) == 3


def test_a_closed_live_view_can_be_started_again_at_once_on_the_same_ports():
    import socket

    from vbcs_mb.record import recording
    from vbcs_mb.scenario.loader import load

    setup = load(CASE1, ["run.t_end=0.1"]).to_setup()
    opts = live_options()
    for attempt in range(2):
        with recording(None, setup, live=opts) as rec:
            clients = []
            for port in (opts.port, opts.web_port, opts.history_port):  # connections the servers will close
                c = socket.create_connection(("127.0.0.1", port), timeout=10)
                clients.append(c)
            with urllib.request.urlopen(f"http://127.0.0.1:{opts.web_port}/", timeout=20) as r:
                assert r.status == 200
        rec.linger()  # hold 0: closes
        for c in clients:
            c.close()
    assert rec.live.closed


def test_a_taken_port_is_one_line_before_the_test_starts(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("0.0.0.0", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "hybrid", str(CASE1), "--out", str(tmp_path),
                            "--no-reference", "--rerun-live", f"127.0.0.1:{port}"], capture_output=True, text=True,
                           timeout=120)
    assert r.returncode == 2 and r.stderr.strip() == (f"vbcs: error: live rerun view: port {port} (gRPC) is in use; "
                                                      "choose another with --rerun-live HOST:PORT / "
                                                      "--rerun-live-web-port")
    assert not (tmp_path / "timeseries.csv").exists()  # refused before the test started


def test_the_status_shows_an_interlock_stop_and_the_safe_ramp(tmp_path):
    opts, got = live_options(), {}

    def connect(line):
        got["client"] = Client(f"rerun+http://127.0.0.1:{opts.port}/proxy", tmp_path / "client.rrd")
        time.sleep(1.0)  # connected before the test starts (it stops within a few steps)

    # the uncompensated loop without identification: the interlock stops the test itself, not the identification
    extra = ["hybrid.stroke_limit=1e-4", 'hybrid.compensation="none"', 'hybrid.plant_file=""']
    try:
        with pytest.raises(VbcsError, match="hybrid test stopped safely: interlock"):
            run_hybrid(tmp_path / "out", opts, connect, realtime=False, extra=extra)
    finally:
        time.sleep(1.0)
        got["client"].stop()
    texts = static_texts(tmp_path / "client.rrd")
    heads = [x.split("\n", 1)[0] for x in texts]
    assert "## RAMPING TO SAFE" in heads and heads[-1] == "## STOPPED"
    last = texts[-1]
    assert "interlock at t = " in last and "exceeds the stroke limit 0.0001 m" in last


def test_the_live_process_stops_serving_when_the_test_process_dies(tmp_path):
    port, web = free_port(), free_port()
    code = f"""
import os, sys, time
sys.path.insert(0, {str(ROOT)!r})
from vbcs_mb.record import recording
from vbcs_mb.record.live import LiveOptions
from vbcs_mb.scenario.loader import load
if __name__ == "__main__":
    setup = load({str(CASE1)!r}).to_setup()
    rec = recording(None, setup, live=LiveOptions("127.0.0.1", {port}, {web}))
    print(rec.live.proc.pid, flush=True)
    os._exit(9)  # the test's process dies without closing anything
"""
    script = tmp_path / "die.py"
    script.write_text(code)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    child = int(r.stdout.split()[0])
    end = time.monotonic() + 15
    while time.monotonic() < end:
        try:
            with open(f"/proc/{child}/stat") as f:
                if f.read().split()[2] == "Z":
                    break
        except FileNotFoundError:
            break
        time.sleep(0.2)
    else:
        raise AssertionError("the live process outlived its parent by 15 s")
