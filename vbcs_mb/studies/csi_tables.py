"""``vbcs tables --csi``: what control-structure interaction changes, every compensator, Cases 1 and 2.

For each case and compensator: the virtual lab with paper Eq. 15 and with the
servo-hydraulic actuator (CSI), both nominal, and the servo-hydraulic one over N draws of
the scenario's ``[perturb]`` ranges (mean +- standard deviation, and the worst draw). All
runs go through the sweep machinery (resumable, parallel: ``runs/<id>/`` under ``out``).
Columns: the RTHS benchmark's criteria, the worst actuator or span
(:data:`vbcs_mb.sweep.worker.HYBRID_METRICS`) and the paper's RMSD of the midspan
displacement.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

from ..hybrid.names import COMPENSATIONS

COLUMNS = (("J1_ms", "J1 (ms)"), ("J2", "J2 (%)"), ("J3", "J3 (%)"), ("J4", "J4 (%)"), ("J6", "J6 (%)"),
           ("rmsd_midspan", "midspan RMSD (%)"))
ACTUATORS = (("eq15", "Eq. 15"), ("servo_hydraulic", "CSI"))


def _nominal(scenario: Path, out: Path, engine, workers, progress, overrides=()) -> dict:
    """{(actuator, compensation): row} of the nominal runs."""
    from ..sweep.core import plan, run_sweep

    axes = [("hybrid.actuator", [a for a, _ in ACTUATORS]), ("hybrid.compensation", list(COMPENSATIONS))]
    pl = replace(plan(scenario, axes, overrides=list(overrides), engine=engine, out=out), kind="hybrid")
    res = run_sweep(pl, workers=workers, progress=progress)
    return {tuple(v for _, v in p.values): res.rows.get(p.index, {"status": "pending"}) for p in pl.points}


def _cell(row, key) -> str:
    if row.get("status") != "ok":
        return "stopped" if row.get("status") == "failed" else "-"
    v = row.get(key)
    return "-" if v is None else f"{v:.2f}"


def _spread_cell(s) -> str:
    if not s or s["n"] == 0:
        return "-"
    worst = s["max"] if abs(s["max"]) >= abs(s["min"]) else s["min"]
    return f"{s['mean']:.2f} ± {s['std']:.2f} ({worst:.2f})"


def run_csi_tables(scenarios: Path, out: Path, cases=("case1", "case2"), draws=20, seed=0, engine="handcoded",
                   workers=None, progress=False, overrides=()) -> str:
    """Run every case and compensator (module doc); return the markdown tables (also written to out/csi-tables.md;
    ``out`` is checked and locked first: :func:`~.tables.written_table`)."""
    from .tables import written_table

    return written_table(Path(out), "csi-tables.md", lambda: _tables(scenarios, out, cases, draws, seed, engine,
                                                                       workers, progress, overrides))


def _tables(scenarios, out, cases, draws, seed, engine, workers, progress, overrides) -> str:
    from .perturb import perturbed

    workers = workers if workers is not None else (os.cpu_count() or 1)
    lines = []
    for case in cases:
        scenario = Path(scenarios) / f"{case}.toml"
        nominal = _nominal(scenario, Path(out) / case / "nominal", engine, workers, progress, overrides)
        pert = {}
        for comp in COMPENSATIONS:
            sets = [*overrides, 'hybrid.actuator="servo_hydraulic"', f'hybrid.compensation="{comp}"']
            pert[comp] = perturbed(scenario, draws, seed, sets, engine, Path(out) / case / "perturbed" / comp, workers,
                                   progress=progress)
        lines += [f"\n**{case}: Eq. 15 against the servo-hydraulic actuator (CSI), nominal and over {draws} draws "
                  f"of [perturb] (mean ± std (worst)); J: the worst actuator or span**\n",
                  "| compensator | actuator | " + " | ".join(label for _, label in COLUMNS) + " |",
                  "| --- | --- | " + " | ".join("---" for _ in COLUMNS) + " |"]
        for comp in COMPENSATIONS:
            for a, label in ACTUATORS:
                row = nominal[(a, comp)]
                lines.append(f"| {comp} | {label} | " + " | ".join(_cell(row, k) for k, _ in COLUMNS) + " |")
            p = pert[comp]
            stopped = f", {len(p['failed'])} stopped" if p["failed"] else ""
            lines.append(f"| {comp} | CSI, perturbed ({p['completed']}{stopped}) | "
                         + " | ".join(_spread_cell(p["spread"].get(k)) for k, _ in COLUMNS) + " |")
    return "\n".join(lines) + "\n"
