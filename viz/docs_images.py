"""Regenerate every picture of README.md and docs/ from the code (PNG into docs/img/).

    python viz/docs_images.py                 # all of them (needs Debian's chromium for the rerun views)
    python viz/docs_images.py hslm_envelope.png crosscheck-case1.png   # some
    python viz/docs_images.py --list          # what each shows

Each picture is made the way a user makes it: the same runs (``vbcs_mb.api``, the CLI's functions), the
same figure code (``viz/figures.py``, ``vbcs envelope``, ``vbcs sweep``, ``vbcs crosscheck``), the rerun
views served by the bundled web viewer and rendered by headless Chromium at 1600 x 1000
(``viz/screenshot.py``). Runs are deterministic (seeded roughness); the screenshots are paused at a fixed
time. ``tests/test_docs_images.py`` fails when README.md or docs/ reference a picture that is missing or
that this script does not make, or when docs/img/ holds one nobody references. Cost: see docs/recordings.md
("Pictures").
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"
SIZE = (1600, 1000)


def _viz(name):
    spec = importlib.util.spec_from_file_location(f"vbcs_viz_{name}", ROOT / "viz" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _scenario(name, overrides=()):
    from vbcs_mb import api

    return api.load(ROOT / "scenarios" / name, list(overrides))


def _shot(rrd, png, at):
    """The recording in the bundled web viewer, headless Chromium, paused at sim_time ``at`` s."""
    shots = _viz("screenshot")
    from vbcs_mb.view import free_port, serve, stop

    server, url = serve(rrd, free_port(), free_port())
    try:
        shots.screenshot(url, png, wait=20.0, size=SIZE, at=at, t_end=shots.recording_end(rrd), timeout=300.0,
                         settle=1200.0)
    finally:
        stop(server)


# --- the pictures ------------------------------------------------------------------------------------
def rerun_case2(work, png):
    """Case 2 recorded with `vbcs run --rerun`, in the web viewer at t = 2.5 s."""
    from vbcs_mb import api

    api.run(_scenario("case2.toml"), out=work / "case2", rerun=work / "case2.rrd")
    _shot(work / "case2.rrd", png, 2.5)


def rerun_case1(work, png):
    """Case 1 recorded with `vbcs run --rerun`, at t = 0.45 s (the car at midspan)."""
    from vbcs_mb import api

    api.run(_scenario("case1.toml"), out=work / "case1", rerun=work / "case1.rrd")
    _shot(work / "case1.rrd", png, 0.45)


def _hybrid(work, case):
    from vbcs_mb import api

    out, rrd = work / f"{case}-hybrid", work / f"{case}-hybrid.rrd"
    if not (out / "summary.json").exists():
        api.hybrid(_scenario(f"{case}.toml"), compensation="inverse", out=out, rerun=rrd)
    return out, rrd


def rerun_hybrid_case1(work, png):
    """`vbcs hybrid scenarios/case1.toml --compensation inverse --rerun`, at t = 0.45 s."""
    _, rrd = _hybrid(work, "case1")
    _shot(rrd, png, 0.45)


def rerun_hybrid_case2(work, png):
    """`vbcs hybrid scenarios/case2.toml --compensation inverse --rerun`, at t = 2.5 s."""
    _, rrd = _hybrid(work, "case2")
    _shot(rrd, png, 2.5)


def rerun_live(work, png):
    """The live view of `vbcs hybrid scenarios/case2.toml --compensation inverse --realtime --rerun-live`,
    opened after the test ended (a viewer that joined late: the whole test, COMPLETE), at t = 2.5 s."""
    from vbcs_mb import api
    from vbcs_mb.record.live import LiveOptions
    from vbcs_mb.view import free_port

    shots = _viz("screenshot")
    while True:
        opts = LiveOptions("127.0.0.1", free_port(), free_port(), hold=0.1)
        if opts.history_port != opts.port:
            break
    end = {}

    def log(line):  # called once the test is over and its results are written, before the view closes
        if line.startswith("live view: the test is over"):
            shots.screenshot(opts.url(), png, wait=90.0, size=SIZE, at=2.5, t_end=end["t"], timeout=300.0,
                             settle=1200.0)

    sc = _scenario("case2.toml")
    from vbcs_mb.record.axes import TIME_PAD

    end["t"] = sc.to_setup().t_end * (1 + TIME_PAD)  # the time panel's end: the EN limit lines run to there
    api.hybrid(sc, compensation="inverse", realtime=True, reference=False, out=work / "case2-live", live=opts,
               log=log)


def case1_hybrid_midspan(work, png):
    """viz/figures.py compare: Case 1's hybrid test (inverse compensation) against its numerical reference,
    midspan displacement and acceleration (raw and 30 Hz low-passed metrics)."""
    figures = _viz("figures")
    out, _ = _hybrid(work, "case1")
    test, ts = figures.read_result(out)
    ref, _ = figures.read_result(out / "reference")
    fig = figures.overlay_figure(["span1.mid.disp", "span1.mid.acc"], test, ref, ("hybrid (inverse)", "numerical reference"),
                                 title="Case 1: hybrid test against its numerical reference" + figures._about(ts))
    fig.savefig(png, dpi=110)


def actuator_square_wave(work, png):
    """viz/figures.py actuator: the actuator model's square-wave response (paper Fig. 7)."""
    _viz("figures").actuator_figure(out=png.parent)


def roughness_paper_seed1(work, png):
    """viz/figures.py roughness --class paper --seed 1 (paper Fig. 9)."""
    _viz("figures").roughness_figure("paper", 1, out=png.parent)


def hslm_envelope(work, png):
    """`vbcs envelope scenarios/hslm_a1.toml --design-speed 300`: HSLM-A1..A10, 100-420 km/h."""
    from vbcs_mb.sweep import envelope
    from vbcs_mb.sweep.grid import parse_values

    res = envelope.run(ROOT / "scenarios/hslm_a1.toml", parse_values(envelope.TRAINS),
                       parse_values(envelope.SPEEDS), out=work / "envelope", design_speed=300.0)
    shutil.copyfile(res.plots[0], png)


def hslm_sweep(work, png):
    """`vbcs sweep scenarios/hslm_a1.toml --param vehicle.train --values A1,...,A10 --param run.speed_kmh
    --values 100:300:5 --fast`: deck_acceleration.png."""
    from vbcs_mb.cli import main

    out = work / "hslm-sweep"
    assert main(["sweep", str(ROOT / "scenarios/hslm_a1.toml"), "--param", "vehicle.train", "--values",
                 "A1,A2,A3,A4,A5,A6,A7,A8,A9,A10", "--param", "run.speed_kmh", "--values", "100:300:5", "--fast",
                 "--out", str(out), "--quiet"]) == 0
    shutil.copyfile(out / "deck_acceleration.png", png)


def crosscheck_case1(work, png):
    """`vbcs crosscheck scenarios/case1.toml`: overlay.png (the hand-coded engine against Exudyn)."""
    from vbcs_mb import api

    api.crosscheck(_scenario("case1.toml"), out=work / "crosscheck")
    shutil.copyfile(work / "crosscheck/overlay.png", png)


def _ident_case2(work):
    """viz/ident_figures.py on Case 2, servo-hydraulic (both pictures at once, into ``work``)."""
    out = work / "ident"
    if not (out / "loop-nyquist-case2.png").is_file():
        _viz("ident_figures").case2_figures(out)
    return out


def ident_bode_case2(work, png):
    """viz/ident_figures.py: Case 2's servo-hydraulic plant, identified against the virtual lab's exact model."""
    shutil.copyfile(_ident_case2(work) / png.name, png)


def loop_nyquist_case2(work, png):
    """viz/ident_figures.py: the eigenloci of Case 2's compensated loop, Eq. 15's 6 Hz inverse and the design."""
    shutil.copyfile(_ident_case2(work) / png.name, png)


IMAGES = {  # file in docs/img: its maker (its docstring says what it shows)
    "ident-bode-case2.png": ident_bode_case2,
    "loop-nyquist-case2.png": loop_nyquist_case2,
    "hslm_envelope.png": hslm_envelope,
    "hslm_sweep.png": hslm_sweep,
    "crosscheck-case1.png": crosscheck_case1,
    "actuator-square-wave.png": actuator_square_wave,
    "roughness-paper-seed1.png": roughness_paper_seed1,
    "case1-hybrid-midspan.png": case1_hybrid_midspan,
    "rerun-case1.png": rerun_case1,
    "rerun-case2.png": rerun_case2,
    "rerun-hybrid-case1.png": rerun_hybrid_case1,
    "rerun-hybrid-case2.png": rerun_hybrid_case2,
    "rerun-live.png": rerun_live,
}
BROWSER = {n for n in IMAGES if n.startswith("rerun-")}  # need chromium


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", help=f"pictures to make (default: all {len(IMAGES)})")
    ap.add_argument("--out", default=str(IMG), help="folder (default: docs/img)")
    ap.add_argument("--list", action="store_true", help="say what each picture shows and stop")
    ap.add_argument("--no-browser", action="store_true", help="skip the rerun views (no chromium)")
    a = ap.parse_args(argv)
    if a.list:
        for n, f in IMAGES.items():
            print(f"{n}: {' '.join(f.__doc__.split())}")
        return 0
    unknown = [n for n in a.names if n not in IMAGES]
    if unknown:
        print(f"docs_images: unknown picture(s) {', '.join(unknown)}; --list shows them", file=sys.stderr)
        return 2
    names = a.names or list(IMAGES)
    if a.no_browser:
        names = [n for n in names if n not in BROWSER]
    elif any(n in BROWSER for n in names) and shutil.which("chromium") is None:
        print("docs_images: the rerun views need chromium (apt-get install -y chromium), or --no-browser",
              file=sys.stderr)
        return 2
    import matplotlib

    matplotlib.use("Agg")
    from vbcs_mb.threads import pin

    pin()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from vbcs_mb.errors import VbcsError

    total, failed = time.monotonic(), []
    with tempfile.TemporaryDirectory(prefix="vbcs-docs-images-") as tmp:
        for n in names:
            t0 = time.monotonic()
            try:
                IMAGES[n](Path(tmp), out / n)
            except VbcsError as e:  # a run the code refuses (one line): the picture stays as it was, the rest go on
                failed.append(n)
                print(f"docs_images: {n} not made: {e}", file=sys.stderr, flush=True)
                continue
            print(f"{out / n}: {time.monotonic() - t0:.0f} s", flush=True)
    print(f"{len(names) - len(failed)} picture(s) in {time.monotonic() - total:.0f} s"
          + (f"; not made: {', '.join(failed)}" if failed else ""))
    return 2 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
