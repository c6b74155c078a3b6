"""``vbcs vrths``: the RTHS benchmark's own problem through our hybrid layer, against its Table 3.

Silva, Gomez, Maghareh, Dyke & Spencer (MSSP 2020). Each building case (:mod:`.vrths_frame`)
runs at dt = 1 / 4096 s: the numerical substructure, the benchmark's sample controller,
the command gate (:class:`~vbcs_mb.hybrid.gate.CommandGate`: every command passes it and,
with ``out``, is logged), the virtual lab's :class:`~vbcs_mb.hybrid.lab.local.LocalSite` on
the benchmark's plant (:mod:`vbcs_mb.hybrid.lab.vrths`, its frame specimen), the gate's check
of what was measured. Step k (time t_k):

    target  y_k = x1 of the numerical substructure at t_k
    command u_k = controller(y_k, x_m(t_k))           -> gate -> site: held over [t_k, t_k+1)
    site    x_m(t_k+1), f_m(t_k+1)                     (measured at the step's end)
    numerical substructure t_k -> t_k+1 under a_g and f_m(t_k-1)   (the benchmark's unit delay)

The benchmark's limits are the gate's interlocks: stroke +-7 mm, force 8900 N (its F4_evaluation.m
refuses a run that reaches it; the plant saturates there too). Its 300 mm/s is on the actuator's
response, which the gate does not see: the run reports the largest measured rate. The criteria
J1-J9 are :mod:`vbcs_mb.metrics`'s, J1 over F4_evaluation.m's integer lags 0..49 samples.

The sensor noise is the benchmark's own sequence (:data:`NOMINAL`, :mod:`~vbcs_mb.hybrid.lab.vrths_noise`):
J3 and J5 are peaks of a noisy signal, and its Table 3 is the realisation of its seed 0 (case 1's J5 of
19.0 holds a 3.1-sigma draw at the error's peak; other seeds give 18.4 +- 0.15).
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import VbcsError
from ..hybrid.gate import AuditLog, CommandGate, Limits, ramp_to_safe
from ..hybrid.lab.local import LocalSite
from ..hybrid.lab.vrths import FrameLoad, VrthsParams, VrthsPlant
from ..hybrid.site import ActuatorSpec
from ..metrics import nrms_error, peak_error, tracking
from ..pacing import StopRun
from .vrths_frame import CASES, Frame, SampleController, Substructure, ground_motion, published, record_end

__all__ = ["LIMITS", "PERTURB", "NOMINAL", "run_case", "criteria", "table3", "perturbed", "markdown", "benchmark"]

LIMITS = Limits(stroke=7e-3, force=8900.0)  # the benchmark's Sec. 3.4 item 3
# the benchmark's perturbed plants (F1_input_file.m, paper Table 2): normal about the nominal values
PERTURB = {"beta1": {"dist": "normal", "mean": 425.0, "sigma": 3.3},
           "beta2": {"dist": "normal", "mean": 9.9976e4, "sigma": 3.3e3},
           "a3": {"dist": "normal", "mean": 3.3, "sigma": 1.3},
           "k_e": {"dist": "normal", "mean": 1.19e6, "sigma": 50e3}}
ACT = (ActuatorSpec("act1", "vertical"),)
# the benchmark's nominal plant with its own sensor noise: its generator, one sequence on both sensors, seed 0 its
# Table 3's (:mod:`~vbcs_mb.hybrid.lab.vrths_noise`)
NOMINAL = VrthsParams(noise_source="benchmark")
RAMP_TIME = 0.5  # s: the safe ramp to the start after the run (or an interlock), as hybrid.ramp_time


def ramp_text(ramp: dict) -> str:
    return "completed" if ramp["completed"] else f"not completed ({ramp['reason']})"


def criteria(x_m, target, floors, ref, dt) -> dict:
    """J1 (ms) and J2-J9 (%) of F4_evaluation.m: x_m the measured, target the numerical first floor,
    floors (N, 3) the numerical substructure, ref (N, 3) the reference."""
    j = tracking(x_m, target, dt, max_lag=49 * dt, min_lag=0.0, refine=False)
    return {"J1": j["J1_ms"], "J2": j["J2"], "J3": j["J3"],
            "J4": nrms_error(x_m, ref[:, 0]), "J5": peak_error(x_m, ref[:, 0]),
            "J6": nrms_error(floors[:, 1], ref[:, 1]), "J7": nrms_error(floors[:, 2], ref[:, 2]),
            "J8": peak_error(floors[:, 1], ref[:, 1]), "J9": peak_error(floors[:, 2], ref[:, 2])}


def run_case(case: int, params: VrthsParams | None = None, k_e=None, t_end=None, intensity=0.4, out=None) -> dict:
    """One building case (1-4) of the benchmark; ``params`` the plant (default :data:`NOMINAL`: the benchmark's
    noise, seed 0),
    ``k_e`` the specimen's stiffness (default nominal), ``t_end`` (s, default the record's end).
    Returns {"J": {J1..J9}, "force_max", "rate_max", "saturated", "safe_ramp", "steps", "seconds", "signals"};
    with ``out`` the commands go to ``out/commands.csv``. Whatever ends the run, the actuator is ramped
    back to its start through the gate (:func:`~vbcs_mb.hybrid.gate.ramp_to_safe`); an interlock then
    raises VbcsError naming it."""
    p = params or NOMINAL
    dt = 1.0 / p.rate
    frame = Frame.of(case, k_e)
    t_end = record_end() if t_end is None else float(t_end)
    n = int(np.floor(t_end / dt + 1e-9)) + 1
    t = np.arange(n) * dt
    ag = ground_motion(np.append(t, n * dt), intensity)
    ref = Substructure(frame.M, frame.C, frame.K, frame.M, dt).run(ag[:n])
    numerical = Substructure(*frame.numerical(), frame.M, dt)
    plant = VrthsPlant(p, FrameLoad(frame.m_e, frame.c_e, frame.k_e), dt, t_end)
    site, gate, ctrl = LocalSite(ACT, plant), CommandGate(ACT, LIMITS, dt), SampleController(dt)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        gate.audit = AuditLog(Path(out) / "commands.csv", ACT)
    site.connect()
    daq = site.get_daq()
    gate.arm(np.zeros(1), np.zeros(1))  # at rest at its zero
    ctrl.reset(0.0)
    x_m, target, floors, forces = np.empty(n), np.empty(n), np.empty((n, 3)), np.empty(n)
    f_prev, f_now = 0.0, float(daq.force[0])  # f at t_k-1 and t_k
    started, stop = time.perf_counter(), None
    try:
        for k in range(n):
            x_m[k], forces[k], floors[k] = daq.disp[0], daq.force[0], numerical.x
            target[k] = numerical.x[0]
            cmd = gate.admit(t[k] + dt, k + 1, "test", np.array([ctrl.step(target[k], x_m[k])]))
            site.set_trial(k + 1, t[k] + dt, cmd)
            daq = site.get_daq()
            gate.check_measurement(t[k] + dt, daq.disp, daq.force)
            numerical.step(ag[k], ag[k + 1], f_prev)
            f_prev, f_now = f_now, float(daq.force[0])
    except StopRun as e:
        stop = e
    finally:
        ramp = ramp_to_safe(site, gate, gate.start, RAMP_TIME)  # whatever ended the run, through the gate
        site.close()
        if gate.audit is not None:
            gate.audit.close()
    if stop is not None:
        raise VbcsError(f"vrths case {case}: {stop} (the benchmark's limits: stroke 7 mm, force 8900 N); the "
                        f"actuator ramped back to its start through the gate: {ramp_text(ramp)}")
    seconds = time.perf_counter() - started
    return {"J": criteria(x_m, target, floors, ref, dt), "force_max": plant.force_max, "safe_ramp": ramp,
            "rate_max": float(np.max(np.abs(np.diff(x_m))) / dt), "saturated": plant.saturated, "steps": n,
            "seconds": seconds, "signals": {"t": t, "x_m": x_m, "target": target, "floors": floors, "ref": ref,
                                            "force": forces}}


def markdown(ours: dict, pub: dict | None = None, spread: dict | None = None) -> str:
    """Ours against the published Table 3, every J of every case, and the largest difference; ``spread``
    {case: {J: (min, max)}} adds the range over the noise realisations."""
    pub = pub or published()
    head = "| case | | " + " | ".join(f"J{j}" for j in range(1, 10)) + " |"
    lines = ["J1 in ms, J2-J9 in %", "", head, "|" + " --- |" * 11]
    worst = 0.0
    for c in sorted(ours):
        d = [ours[c][f"J{j}"] - pub[c][f"J{j}"] for j in range(1, 10)]
        worst = max(worst, max(abs(x) for x in d))
        lines.append(f"| {c} | ours | " + " | ".join(f"{ours[c][f'J{j}']:.2f}" for j in range(1, 10)) + " |")
        if spread:
            lines.append(f"| {c} | ours, range | " + " | ".join(
                f"{spread[c][f'J{j}'][0]:.2f}-{spread[c][f'J{j}'][1]:.2f}" for j in range(1, 10)) + " |")
        lines.append(f"| {c} | published | " + " | ".join(f"{pub[c][f'J{j}']:.1f}" for j in range(1, 10)) + " |")
        lines.append(f"| {c} | difference | " + " | ".join(f"{x:+.2f}" for x in d) + " |")
    lines += ["", f"largest |difference|: {worst:.2f} (the issue's tolerance: 0.5)"]
    return "\n".join(lines) + "\n"


def table3(out=None, cases=CASES, params: VrthsParams | None = None, t_end=None, progress=None, seeds: int = 1) -> dict:
    """The benchmark's Table 3, ours: {"1": {"J1": ..., ..., "J9": ...}, ...}, each J the mean over ``seeds``
    realisations of the sensor noise (seeds params.seed, params.seed + 1, ...). With ``out`` writes
    ``out/vrths.json`` (that), ``out/vrths.md`` (against the published), ``out/case<N>/commands.csv`` (the
    first seed's) and ``out/vrths-runs.json`` (per case and seed: the J's, force and rate maxima, steps,
    seconds)."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= 1000:
        raise VbcsError(f"--seeds: expected a whole number of noise realisations in 1..1000, got {seeds!r}")
    p0 = params or NOMINAL
    ours, runs, spreads = {}, {}, {}
    for c in cases:
        rows = []
        for i in range(seeds):
            where = None if out is None or i else Path(out) / f"case{c}"
            r = run_case(c, replace(p0, seed=p0.seed + i), t_end=t_end, out=where)
            rows.append({"seed": p0.seed + i, "J": r["J"],
                         **{k: r[k] for k in ("force_max", "rate_max", "saturated", "steps", "seconds")}})
            if progress:
                progress(f"case {c}, noise seed {p0.seed + i}: " + ", ".join(f"{k} {v:.2f}" for k, v in r["J"].items())
                         + f" ({r['seconds']:.1f} s)")
        ours[str(c)] = {j: float(np.mean([row["J"][j] for row in rows])) for j in rows[0]["J"]}
        spreads[str(c)] = {j: (min(row["J"][j] for row in rows), max(row["J"][j] for row in rows))
                           for j in rows[0]["J"]}
        runs[str(c)] = rows
    if out is not None:
        out = Path(out)
        (out / "vrths.json").write_text(json.dumps(ours, indent=1) + "\n")
        (out / "vrths-runs.json").write_text(json.dumps(runs, indent=1) + "\n")
        if t_end is None:
            (out / "vrths.md").write_text("# The RTHS benchmark's Table 3: ours against the published\n\n"
                                          + markdown(ours, spread=spreads if seeds > 1 else None))
    return ours


def perturbed(n: int = 20, seed: int = 0, out=None, cases=CASES, t_end=None, progress=None) -> dict:
    """The benchmark's robustness runs: n draws of :data:`PERTURB` (normal, :func:`~.draws.draws`) per case;
    returns {case: {J: {n, mean, std, min, max}}} (:func:`~.perturb.spread`), written to
    ``out/vrths-perturbed.json`` with the draws. Draw i's sensor noise has seed i + 1."""
    from .draws import draws
    from .perturb import spread

    plans = draws(PERTURB, n, seed)
    report, rows_all = {}, {}
    for c in cases:
        rows = []
        for i, d in enumerate(plans):
            p = replace(NOMINAL, beta1=d["beta1"], beta2=d["beta2"], a3=d["a3"], seed=i + 1)
            rows.append(run_case(c, p, k_e=d["k_e"], t_end=t_end)["J"])
            if progress:
                progress(f"case {c} draw {i}: J2 {rows[-1]['J2']:.2f}, J4 {rows[-1]['J4']:.2f}")
        report[str(c)] = spread(rows, [f"J{j}" for j in range(1, 10)])
        rows_all[str(c)] = rows
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "vrths-perturbed.json").write_text(json.dumps(
            {"draws": plans, "seed": seed, "spread": report, "runs": rows_all}, indent=1) + "\n")
    return report


def benchmark(out=None, cases=CASES, seed: int = 0, perturb: int | None = None, perturb_seed: int = 0, t_end=None,
              progress=None, seeds: int = 1) -> dict:
    """``vbcs vrths``: :func:`table3` (sensor noise seeds ``seed`` .. ``seed + seeds - 1``, the J's their
    mean) and, with ``perturb`` = n, :func:`perturbed`;
    with ``out`` the files of both and ``out/summary.json`` (last: the folder is then complete). Returns
    {"table3": ours, "published", "max_difference", "markdown" (:func:`markdown`), "perturbed"?, "seconds"}."""
    from ..output import write_summary
    from ..provenance import versions

    started = time.perf_counter()
    params = replace(NOMINAL, seed=seed)
    ours = table3(out, cases, params, t_end, progress, seeds)
    pub = published()
    worst = max(abs(ours[c][j] - pub[c][j]) for c in ours for j in ours[c])
    report = {"table3": ours, "published": {c: pub[c] for c in ours}, "max_difference": worst, "seed": seed,
              "seeds": seeds, "t_end": t_end, "markdown": markdown(ours)}
    if perturb:
        report["perturbed"] = perturbed(perturb, perturb_seed, out, cases, t_end, progress)
    report["seconds"] = time.perf_counter() - started
    if out is not None:
        write_summary(Path(out) / "summary.json", {**report, "versions": versions()})
    return report
