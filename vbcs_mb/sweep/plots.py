"""Engineering plots of a speed sweep: DAF and 30 Hz deck acceleration against speed.

``daf.png`` and ``deck_acceleration.png`` in the sweep folder, drawn from sweep.csv
(runs with status ``ok``). With several roughness seeds per speed, the line is the
median over seeds and the shaded band the 5-95 % percentiles; with one seed, the
values themselves. Other swept keys give one curve each. The deck-acceleration plot
carries the EN 1990 Annex A2 (A2.4.4.2.1) limits: 3.5 m/s^2 for ballasted track and
5 m/s^2 for direct-fastened track (frequencies up to 30 Hz, or 1.5 n0).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

SPEED = "run.speed_kmh"
LIMITS = ((3.5, "ballasted track, 3.5 m/s²"), (5.0, "direct-fastened track, 5 m/s²"))  # EN 1990 A2.4.4.2.1
BAND = (5.0, 95.0)


def curves(rows: list, keys: list, metric: str) -> dict:
    """{label: (speeds, median, low, high, n_seeds)} over the rows with status ok."""
    others = [k for k in keys if k != SPEED]
    groups = {}
    for r in rows:
        if r.get("status") != "ok" or r.get(metric, "") == "":
            continue
        label = ", ".join(f"{k.split('.', 1)[1]} = {r[k]}" for k in others)
        groups.setdefault(label, {}).setdefault(float(r[SPEED]), []).append(float(r[metric]))
    out = {}
    for label, by_speed in groups.items():
        v = np.array(sorted(by_speed))
        vals = [np.array(by_speed[s]) for s in v]
        med = np.array([np.median(x) for x in vals])
        lo = np.array([np.percentile(x, BAND[0]) for x in vals])
        hi = np.array([np.percentile(x, BAND[1]) for x in vals])
        out[label] = (v, med, lo, hi, max(len(x) for x in vals))
    return out


def plot(out_dir, rows=None, keys=None, title=None) -> list:
    """Draw ``daf.png`` and ``deck_acceleration.png`` in ``out_dir``; return their paths.

    Nothing is drawn (returns []) unless ``run.speed_kmh`` is a swept key. The title names the scenario,
    the engine and the ``--set`` overrides, and the bridge (span, f0, damping); a swept HSLM train gets its
    resonance speeds v = f0 D / k marked; speeds with wheel separations (``separations > 0``) are marked.
    """
    from . import annotate as an
    from .core import read_csv

    out_dir = Path(out_dir)
    manifest = {}
    if (out_dir / "sweep.json").is_file():
        manifest = json.loads((out_dir / "sweep.json").read_text())
    if keys is None:
        keys = list(manifest.get("params", {}))
    if rows is None:
        rows = read_csv(out_dir / "sweep.csv")
    if SPEED not in keys:
        return []
    bridge = an.bridge_of(manifest["scenario"], manifest.get("set", ())) if manifest.get("scenario") else None
    if title is None:
        name = Path(manifest.get("scenario", "sweep")).stem
        title = an.title(name, manifest.get("engine", "handcoded"), manifest.get("set", ()))
        if bridge is not None:
            title += "\n" + an.bridge_line(bridge)
    trains = None
    if "vehicle.train" in keys and bridge is not None:
        trains = bridge.frequency(1)
    paths = []
    for metric, fname, ylabel, limits in (
        ("daf", "daf.png", "DAF = max |midspan disp| / max |quasi-static|", ()),
        ("max_deck_acceleration_30hz", "deck_acceleration.png", "max deck acceleration, 30 Hz low-pass (m/s²)",
         LIMITS),
    ):
        paths.append(_draw(out_dir / fname, curves(rows, keys, metric), ylabel, limits, title, trains,
                           an.separation_speeds(rows)))
    return paths


def _draw(path: Path, data: dict, ylabel: str, limits, title: str, f0=None, separated=()) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from . import annotate as an

    fig = Figure(figsize=(8.0, 5.0), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colors = [f"C{i % 10}" for i in range(len(data))]
    speeds = [float(x) for d in data.values() for x in d[0]] or [0.0, 1.0]
    for (label, (v, med, lo, hi, n)), c in zip(data.items(), colors):
        name = label or None
        if n > 1:
            ax.fill_between(v, lo, hi, color=c, alpha=0.2, lw=0,
                            label=f"{label + ': ' if label else ''}{BAND[0]:g}-{BAND[1]:g} % over {n} seeds")
            ax.plot(v, med, "-", color=c, lw=1.5, label=f"{label + ': ' if label else ''}median")
        else:
            ax.plot(v, med, ".-", color=c, lw=1.2, ms=4, label=name)
    if f0 is not None:  # swept trains: their resonance speeds
        an.mark_resonances(ax, f0, [lb.split("= ")[-1] for lb in data], colors, (min(speeds), max(speeds)))
    an.mark_separations(ax, separated)
    ymax = max([float(np.max(d[3])) for d in data.values()] or [1.0])
    for y, text in limits:
        ax.axhline(y, color="C3" if y < 4 else "0.35", ls="--", lw=1.4, label=f"EN 1990 A2 limit: {text}")
    if limits:
        top = max(data.items(), key=lambda kv: float(np.max(kv[1][3])), default=None)
        where = float(top[1][0][int(np.argmax(top[1][3]))]) if top else None
        an.clip_acceleration(ax, ymax, where)
    ax.set_xlabel("speed (km/h)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper left", ncol=2 if len(data) > 5 else 1)
    fig.tight_layout()
    fig.savefig(path)
    return path
