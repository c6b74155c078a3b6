"""``vbcs envelope``: the EN 1991-2 high-speed check of a bridge, HSLM-A1 to A10 over a speed range.

EN 1991-2 6.4.6 asks for the deck's response to the ten universal trains HSLM-A
(Annex E) at every speed up to 1.2 times the line's maximum; EN 1990 A2.4.4.2.1 limits
the peak deck acceleration (frequencies up to 30 Hz) to 3.5 m/s^2 on ballasted track and
5 m/s^2 on direct-fastened track. The scenario gives the bridge (and dt, roughness, ...);
its vehicle must be the HSLM model (``vehicle.model = "hslm"``, key ``vehicle.train``).
Every train at every speed is one crossing of the fast path (:mod:`.fast`: exact modal
oscillators under the moving axle forces), so the default grid, A1-A10 every 5 km/h from
100 to 420 km/h (650 crossings), takes seconds. Output in ``--out``:

* ``sweep.csv``, ``sweep.json``: one row per train and speed, the columns of ``vbcs sweep``;
* ``envelope.csv``: per speed, the maximum over the trains of the 30 Hz deck acceleration,
  the DAF and the midspan displacement, each with the train that sets it;
* ``envelope.png``: the envelope against speed, every train behind it, with the limits.

The command (its arguments and printing) is :mod:`vbcs_mb.cli.envelope`; :func:`vbcs_mb.api.envelope` is this
module's :func:`run`.
"""

from __future__ import annotations

import csv
from pathlib import Path

from .grid import SweepError

TRAINS = "A1,A2,A3,A4,A5,A6,A7,A8,A9,A10"
SPEEDS = "100:420:5"
TRAIN, SPEED = "vehicle.train", "run.speed_kmh"
ENVELOPE = ("max_deck_acceleration_30hz", "daf", "peak_midspan_disp")


def run(scenario, trains, speeds, overrides=(), out="results/envelope", progress=False, plots=True,
        design_speed=None):
    """The check from Python: a core.SweepResult with ``envelope`` (rows of envelope.csv) and ``plots``."""
    from ..resultfolder import sweep_folder
    from ..scenario.loader import load
    from .core import plan
    from .fast import ENGINE, run_fast

    from ..scenario.loader import parse_override

    for o in overrides:
        key = ".".join(parse_override(scenario, o)[:2])
        if key in (TRAIN, SPEED):
            raise SweepError(f"--set {key}: vbcs envelope sets it for every crossing; use "
                             f"{'--trains' if key == TRAIN else '--speeds'} instead")
    base = load(scenario, list(overrides))
    if "train" not in base.section("vehicle"):
        raise SweepError(f"{scenario}: vehicle.model: vbcs envelope runs the HSLM-A trains and needs "
                         f"vehicle.model = \"hslm\", got '{base['vehicle.model']}' (for another moving-force "
                         f"vehicle: vbcs sweep SCENARIO --param run.speed_kmh --values LIST --fast)")
    pl = plan(scenario, [(TRAIN, trains), (SPEED, speeds)], None, list(overrides), ENGINE, out, keep=True)
    lock = sweep_folder(out, "envelope")  # checked and locked until envelope.csv and .png are written too
    try:
        res = run_fast(pl, progress, lock=False)
        rows = [dict(zip((TRAIN, SPEED), (v for _, v in p.values)), **res.rows[p.index]) for p in pl.points
                if res.rows.get(p.index, {}).get("status") == "ok"]
        res.envelope = envelope(rows)
        write_table(Path(out) / "envelope.csv", res.envelope)
        if plots and rows:
            design = design_speed or max(float(v) for v in speeds) / 1.2  # the grid's top taken as 1.2 x the line's
            res.plots = [plot(Path(out) / "envelope.png", rows, res.envelope, Path(scenario).stem,
                              base.to_setup().bridge, list(overrides), design)]
        else:
            res.plots = []
    finally:
        lock.release()
    return res


def envelope(rows: list) -> list:
    """Per speed (ascending): the maximum over the trains of each ENVELOPE metric and the train that sets it."""
    by_speed = {}
    for r in rows:
        by_speed.setdefault(float(r[SPEED]), []).append(r)
    out = []
    for v in sorted(by_speed):
        line = {SPEED: v}
        for m in ENVELOPE:
            top = max(by_speed[v], key=lambda r: r[m])
            line[m], line[f"{m}_train"] = top[m], top[TRAIN]
        out.append(line)
    return out


def write_table(path: Path, env: list) -> None:
    cols = [SPEED] + [c for m in ENVELOPE for c in (m, f"{m}_train")]
    with open(path, "w", encoding="utf-8", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        w.writerows({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()} for r in env)


def limits():
    from .plots import LIMITS

    return LIMITS


def plot(path: Path, rows: list, env: list, name: str, bridge=None, overrides=(), design_speed=None) -> Path:
    """envelope.png: deck acceleration (with the EN 1990 A2 limits, clipped so they stay readable) and DAF
    against speed; every train behind the envelope, its resonance speeds v = f0 D / k marked in its colour,
    the 1.2 x design-speed line, the speeds where wheels lost contact (a ``separations`` column) and the
    bridge's span, f0 and damping in the title."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from . import annotate as an

    fig = Figure(figsize=(9.0, 7.5), dpi=120)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1, sharex=True)
    trains = list(dict.fromkeys(r[TRAIN] for r in rows))
    colors = [f"C{i % 10}" for i in range(len(trains))]
    v = [r[SPEED] for r in env]
    for ax, m, label in ((axes[0], "max_deck_acceleration_30hz", "deck acceleration, 30 Hz (m/s²)"),
                         (axes[1], "daf", "DAF (max |disp| / quasi-static)")):
        for t, c in zip(trains, colors):
            pts = sorted((r[SPEED], r[m]) for r in rows if r[TRAIN] == t)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "-", lw=0.8, color=c, alpha=0.6, label=f"HSLM-{t}")
        ax.plot(v, [r[m] for r in env], "k-", lw=2.0, label="envelope (max over the trains)")
        top = max(env, key=lambda r: r[m])
        ax.plot([top[SPEED]], [top[m]], "ko", ms=5)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if bridge is not None:
            an.mark_resonances(ax, bridge.frequency(1), trains, colors, (min(v), max(v)))
        an.mark_design_speed(ax, design_speed)
        an.mark_separations(ax, an.separation_speeds(rows))
    acc = max(env, key=lambda r: r["max_deck_acceleration_30hz"])
    for y, text in limits():
        axes[0].axhline(y, color="C3" if y < 4 else "0.35", ls="--", lw=1.4, label=f"EN 1990 A2 limit: {text}")
    an.clip_acceleration(axes[0], acc["max_deck_acceleration_30hz"], acc[SPEED])
    for ax, m, top in ((axes[0], "max_deck_acceleration_30hz", acc), (axes[1], "daf", max(env, key=lambda r: r["daf"]))):
        if top[m] <= ax.get_ylim()[1]:  # else the clip note says it
            ax.annotate(f" max {top[m]:.3g} ({top[m + '_train']}, {top[SPEED]:g} km/h) ", (top[SPEED], top[m]),
                        fontsize=8, ha="right" if top[SPEED] > (v[0] + v[-1]) / 2 else "left", va="bottom")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, ncol=4, loc="lower center", frameon=False)
    axes[1].set_xlabel("speed (km/h)")
    head = f"{an.title(name, 'exact modal solution', overrides)}: EN 1991-2 HSLM-A envelope, {len(rows)} crossings"
    fig.suptitle(head + (f"\n{an.bridge_line(bridge)}" if bridge is not None else ""), fontsize=10)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(path)
    return path
