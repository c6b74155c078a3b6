"""A peer benchmark: OpenSeesPy's moving-load model of the same bridge against ``vbcs run``.

    pip install openseespy                 # optional: not a dependency of vbcs-mb, nor of its tests
    python benchmarks/opensees_peer.py [--dt 0.001,0.0005] [--repeat 3] [--reference-dt 0.000125]

The case: a 3-span continuous deck (3 x 20 m, 15 t/m, EI = 1.6e10 N m^2, 1 % Rayleigh damping,
20 elements per span: scenarios/hslm_a1.toml's deck, continuous over three spans) under HSLM-A4
at its first resonance, v = n0 D (4.06 Hz x 21 m = 307 km/h), smooth track: moving axle forces.

- **vbcs**: ``vbcs run`` on that scenario, the whole command in a fresh process (imports, build,
  stepping, summary, ``timeseries.csv``), the hand-coded engine's defaults (central differences,
  the FE modes up to 1 / (4 dt)).
- **OpenSeesPy**: the textbook moving-load model in a fresh process (import, model, loads,
  analysis): ``elasticBeamColumn`` elements with consistent mass on the same nodes, pinned at the
  first support and on rollers at the others, the same Rayleigh coefficients (on the current
  stiffness), every axle's force spread over its element's nodes with the cubic Hermite shape
  functions (forces and moments, the consistent load of the vbcs engines) as one ``Path`` time
  series per loaded nodal DOF, ``Newmark`` average acceleration, ``Linear -factorOnce`` with a
  banded SPD solver, the midspan deflections read after every step.

It prints, per time step, both wall times (best of ``--repeat``), their ratio, and the two
answers' difference: the peak midspan deflection of each (largest over the spans) and the RMS
of their difference over the record relative to that peak; and each answer's error against a
converged one (``vbcs run`` at ``--reference-dt``, which changes by less than 1e-4 of the peak
when halved). Measured figures: docs/performance.md.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SCENARIO = """\
[bridge]
spans = 3
span_length = 20.0
mass_per_length = 15000.0
EI = 1.6e10
damping_ratio = 0.01
elements_per_span = 20
continuous = true

[vehicle]
model = "moving_force"    # HSLM-A4's axles (vbcs_mb.vehicle.hslm), as models/hslm.py builds them
loads = {loads}
positions = {positions}

[run]
speed_kmh = {speed_kmh!r}
dt = {dt!r}

[roughness]
class = "none"
"""


def resonance_kmh() -> float:
    """v = n0 D of HSLM-A4 (D = 21 m) over the deck's first frequency, km/h."""
    from vbcs_mb.bridge.spec import BridgeSpec

    return 3.6 * 21.0 * BridgeSpec(3, 20.0, 15000.0, 1.6e10, 0.01, 20, 0.0, True).frequency(1)


def write_scenario(folder: Path, dt: float) -> Path:
    from vbcs_mb.vehicle.hslm import axles

    loads, positions = axles("A4")
    path = Path(folder) / f"hslm_a4_3span_dt{dt:g}.toml"
    path.write_text(SCENARIO.format(speed_kmh=round(float(resonance_kmh()), 3), dt=dt, loads=repr(list(loads)),
                                    positions=repr(list(positions))))
    return path


def _wall(cmd, env=None) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env={**os.environ, **(env or {})})
    return time.perf_counter() - t0


def vbcs_run(scenario: Path, out: Path, repeat: int) -> tuple:
    """(best wall time of the whole command, midspan deflections (steps + 1, spans))."""
    cmd = [sys.executable, "-m", "vbcs_mb.cli", "run", str(scenario), "--out", str(out)]
    _wall(cmd)  # warm numba's cache: a fresh install's one-off compile is not the figure
    best = min(_wall(cmd) for _ in range(repeat))
    from vbcs_mb.output import read_timeseries

    ts = read_timeseries(out / "timeseries.csv")
    return best, np.column_stack([ts[f"span{j}.mid.disp"] for j in (1, 2, 3)])


def opensees_run(scenario: Path, out: Path, repeat: int) -> tuple:
    """(best wall time of this script's --opensees child, its midspan deflections)."""
    cmd = [sys.executable, __file__, "--opensees", str(scenario), str(out)]
    best = min(_wall(cmd, _opensees_env()) for _ in range(repeat))
    return best, np.load(out)


def _opensees_env() -> dict:
    """openseespylinux's LAPACK needs the BLAS beside it, which its run path does not name."""
    try:
        import importlib.util

        spec = importlib.util.find_spec("openseespylinux")
    except ImportError:
        return {}
    if spec is None or not spec.submodule_search_locations:
        return {}
    lib = Path(list(spec.submodule_search_locations)[0]) / "lib"
    old = os.environ.get("LD_LIBRARY_PATH", "")
    return {"LD_LIBRARY_PATH": f"{lib}:{old}" if old else str(lib)} if lib.is_dir() else {}


def opensees_child(scenario: Path, out: Path) -> None:
    """The OpenSeesPy model of ``scenario`` (module docstring); saves the midspan deflections to ``out``."""
    import openseespy.opensees as ops

    from vbcs_mb import api
    from vbcs_mb.bridge.geometry import hermite, locate
    from vbcs_mb.vehicle.matrices import vehicle_system

    setup = api.load(scenario).to_setup()
    b, dt, V = setup.bridge, setup.dt, setup.speed
    n = setup.n_steps
    ne = b.spans * b.elements_per_span
    h = b.span_length / b.elements_per_span
    E = 3.0e10
    ops.wipe()
    ops.model("basic", "-ndm", 2, "-ndf", 3)
    for i in range(ne + 1):
        ops.node(i + 1, i * h, 0.0)
    supports = [j * b.elements_per_span for j in range(b.spans + 1)]
    for k, i in enumerate(supports):
        ops.fix(i + 1, 1 if k == 0 else 0, 1, 0)
    ops.geomTransf("Linear", 1)
    for e in range(ne):
        ops.element("elasticBeamColumn", e + 1, e + 1, e + 2, 1.0, E, b.EI / E, 1, "-mass", b.mass_per_length,
                    "-cMass")
    a0, a1 = b.rayleigh()
    ops.rayleigh(a0, a1, 0.0, 0.0)
    # every axle's Hermite-consistent nodal loads at every step: (steps, nodes, [force, moment])
    t = dt * np.arange(1, n + 1)
    cx = np.array([c.x for c in setup.vehicle.contacts])
    P = vehicle_system(setup.vehicle).static_loads
    F = np.zeros((n, ne + 1, 2))
    for c in range(len(cx)):
        on, e, xi = locate(b, cx[c] + V * t)
        N = hermite(xi, h)[0] * on[:, None]  # (steps, 4): w_i, theta_i, w_j, theta_j
        for node, dof, col in ((0, 0, 0), (0, 1, 1), (1, 0, 2), (1, 1, 3)):
            np.add.at(F, (np.arange(n), e + node, dof), -P[c] * N[:, col])
    tag = 0
    for node in range(ne + 1):
        for dof in range(2):
            hist = F[:, node, dof]
            if not np.any(hist):
                continue
            tag += 1
            ops.timeSeries("Path", tag, "-dt", dt, "-values", 0.0, *hist.tolist())
            ops.pattern("Plain", tag, tag)
            ops.load(node + 1, 0.0, *((1.0, 0.0) if dof == 0 else (0.0, 1.0)))  # unit load times the series
    ops.constraints("Plain")
    ops.numberer("RCM")
    ops.system("BandSPD")
    ops.test("NormDispIncr", 1e-12, 10)
    ops.algorithm("Linear", "-factorOnce")
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")
    mids = [j * b.elements_per_span + b.elements_per_span // 2 + 1 for j in range(b.spans)]
    w = np.zeros((n + 1, len(mids)))
    for k in range(1, n + 1):
        if ops.analyze(1, dt) != 0:
            raise SystemExit(f"OpenSees: the analysis failed at step {k}")
        w[k] = [ops.nodeDisp(m, 2) for m in mids]
    np.save(out, w)


def compare(a, b) -> tuple:
    """(peak |a|, peak |b|, RMS of a - b over the record / peak |b|); over every span's midspan."""
    m = min(len(a), len(b))
    a, b = a[:m], b[:m]
    peak_b = float(np.max(np.abs(b)))
    return float(np.max(np.abs(a))), peak_b, float(np.sqrt(np.mean((a - b) ** 2)) / peak_b)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dt", default="0.001,0.0005", help="comma-separated time steps (s)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each command (the best wall time is taken)")
    ap.add_argument("--reference-dt", type=float, default=1.25e-4, help="the converged answer's step (s)")
    ap.add_argument("--opensees", nargs=2, metavar=("SCENARIO", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.opensees:
        opensees_child(Path(args.opensees[0]), Path(args.opensees[1]))
        return 0
    try:
        subprocess.run([sys.executable, "-c", "import openseespy.opensees"], check=True, capture_output=True,
                       env={**os.environ, **_opensees_env()})
    except subprocess.CalledProcessError:
        print("openseespy is not installed (or does not import here): pip install openseespy", file=sys.stderr)
        return 2
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} (1 min); "
          f"HSLM-A4 at {resonance_kmh():.1f} km/h over 3 x 20 m continuous")
    with tempfile.TemporaryDirectory(prefix="vbcs-peer-") as tmp:
        tmp = Path(tmp)
        _, ref = vbcs_run(write_scenario(tmp, args.reference_dt), tmp / "ref", 1)
        stride = lambda dt: int(round(dt / args.reference_dt))  # noqa: E731 - reference samples at a run's steps
        print("| dt (ms) | vbcs run (s) | OpenSeesPy (s) | ratio | peak vbcs (mm) | peak OpenSees (mm) | "
              "RMS difference / peak | vbcs error | OpenSees error |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        for dt in (float(x) for x in args.dt.split(",")):
            scenario = write_scenario(tmp, dt)
            tv, wv = vbcs_run(scenario, tmp / f"vbcs{dt:g}", args.repeat)
            to, wo = opensees_run(scenario, tmp / f"ops{dt:g}.npy", args.repeat)
            po, pv, diff = compare(wo, wv)
            r = ref[::stride(dt)]
            ev, eo = compare(wv, r)[2], compare(wo, r)[2]
            print(f"| {dt * 1e3:g} | {tv:.2f} | {to:.2f} | {to / tv:.1f}x | {pv * 1e3:.3f} | {po * 1e3:.3f} | "
                  f"{diff:.2e} | {ev:.2e} | {eo:.2e} |", flush=True)
    print(f"machine after: load average {os.getloadavg()[0]:.2f}; errors: RMS against vbcs at dt = "
          f"{args.reference_dt * 1e3:g} ms, over the peak")
    return 0


if __name__ == "__main__":
    sys.exit(main())
