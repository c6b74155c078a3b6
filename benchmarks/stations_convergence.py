"""The measurements behind docs/stations.md: how a station's moment and reaction converge.

    python benchmarks/stations_convergence.py        # a few minutes on a loaded 2-core machine

1. Static: the quarter span's and the midspan's moment influence lines, and a support's reaction,
   against the FE on a mesh 4x finer (``bridge.stations.mesh_error``), 5 to 80 elements per span.
2. Dynamic: one force at 100 km/h over a 25 m span (2 % damping), full FE, Chen-Ricles, 0.25 ms,
   10 to 80 elements against 160: RMSD of the quarter span's moment and displacement, the entry
   support's reaction low-passed at 30 Hz, and the raw reaction's peak.
3. The modal basis (the hand-coded default) against the full FE, 40 elements: the mode-acceleration
   recovery of moments and reactions.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from engine_contract import EI, L, M, setup  # noqa: E402

from vbcs_mb.analysis import lowpass  # noqa: E402
from vbcs_mb.bridge import stations as stn  # noqa: E402
from vbcs_mb.bridge.spec import BridgeSpec  # noqa: E402
from vbcs_mb.engines import make_engine  # noqa: E402
from vbcs_mb.run import simulate  # noqa: E402

FULL_FE = {"handcoded": {"modal_cutoff_hz": 0, "integrator": "cr"}}
NAMES = ["span1@0.25", "span1@0.5", "support1"]


def rmsd(a, b) -> float:
    return 100 * float(np.sqrt(np.mean((a - b) ** 2) / np.mean(b ** 2)))


def static_table():
    for name, st in (("quarter span M", stn.Station("q", 0, L / 4)), ("midspan M", stn.Station("m", 0, L / 2)),
                     ("support R", stn.Station("support1", -1, 0.0, 0))):
        errs = [stn.mesh_error(BridgeSpec(1, L, M, EI, elements_per_span=ne), st) for ne in (5, 10, 20, 40, 80)]
        print(f"static {name} (%) at 5..80 elements:", [round(e, 3) for e in errs])


def crossing(ne, options, dt=2.5e-4):
    s = replace(setup(ne=ne, speed_kmh=100.0, dt=dt, damping_ratio=0.02), options=options)
    return simulate(make_engine("handcoded", replace(s, stations=stn.parse(NAMES, s.bridge))))


def dynamic_table():
    runs = {ne: crossing(ne, FULL_FE) for ne in (10, 20, 40, 80, 160)}
    ref, dt = runs[160], 2.5e-4
    for ne in (10, 20, 40, 80):
        r = runs[ne]
        print(f"dynamic, {ne} elements: M {rmsd(r['span1@0.25.M'], ref['span1@0.25.M']):.3g} %, disp "
              f"{rmsd(r['span1@0.25.disp'], ref['span1@0.25.disp']):.2g} %, R (30 Hz) "
              f"{rmsd(lowpass(r['support1.R'], dt), lowpass(ref['support1.R'], dt)):.3g} %, raw R peak "
              f"{np.max(r['support1.R']) / 1e3:.1f} kN")


def modal_table():
    full, modal = crossing(40, FULL_FE), crossing(40, {})
    print("modal (mode acceleration) against full FE, 40 elements:",
          {n: round(rmsd(modal[n], full[n]), 3) for n in ("span1@0.25.M", "span1@0.5.M", "span1@0.25.disp")},
          "R (30 Hz):", round(rmsd(lowpass(modal["support1.R"], 2.5e-4), lowpass(full["support1.R"], 2.5e-4)), 3))


if __name__ == "__main__":
    static_table()
    dynamic_table()
    modal_table()
