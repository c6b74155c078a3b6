"""Before the first command of a test: the loaded plant, the compensation designed on it, the loop check.

:func:`prepare` is what :func:`~.experiment.assemble` does before anything moves:

1. **the plant** (``hybrid.plant_file``): ``"auto"`` identifies it on the test's own site
   (:func:`~.ident.session.identify`: its own session, through the gate with the test's limits,
   ramped to safe and closed; a virtual lab, deterministic, is identified once per process);
   a path reads a plant file (``vbcs identify``); ``""`` none: the compensators then invert
   Eq. 15 and there is no loop check (the former behaviour);
2. **the design** (``hybrid.compensation = "inverse"`` and ``compensation_design = "plant"``, a
   band > 0): :func:`~.design.design` picks band, taps and notches from the plant;
3. **the loop check** (``hybrid.loop_check``: ``"nominal"``, ``"perturb"`` or ``"off"``): the
   frozen loop's growth along the crossing (:mod:`.loopcheck`), integrated: a loop that would
   amplify a disturbance more than ``hybrid.loop_limit`` times over the crossing is refused
   (:class:`~.loopcheck.LoopRefused`, one line). The limit (400) is measured on Case 2's
   ``--perturb`` draws: their loops ran up to 362; draw 7's, 1241, grew its 26.6 Hz mode until a
   wheel lifted (docs/actuator-csi.md). ``"nominal"`` checks the plant just identified, the lab the
   test runs; ``"perturb"`` checks the corners of the ``[perturb]`` box too (a plant file identified
   before the lab may have drifted): the numerical side's keys change the substructure, the lab's
   keys (on the virtual servo-hydraulic lab) its model (:func:`~.ident.model.servo_model`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from .gate import AuditLog
from .loopcheck import LoopRefused, amplification, growth_along
from .substructure import FrozenSubstructure, crossing_times

__all__ = ["Prepared", "prepare", "loop_plant", "write_identification", "prepared_summary"]

TIMES = 10  # frozen positions along the crossing (nominal)
CORNER_TIMES = 5  # per [perturb] corner
_IDENTIFIED = {}  # a deterministic virtual lab's plant, by the scenario's digest


@dataclass
class Prepared:
    plant: object = None
    design: object = None
    check: dict = field(default_factory=dict)
    audit: list = field(default_factory=list)  # the identification's commands: (t, k, phase, cmd)


class MemoryAudit:
    """The identification's audit log, kept until the test's folder exists (then ``identify/commands.csv``)."""

    def __init__(self):
        self.rows = []

    def write(self, t, k, phase, cmd) -> None:
        self.rows.append((t, k, phase, np.array(cmd, dtype=float)))


def loop_plant(scenario, setup, cfg, xs, make_site, limits, log=None):
    """(the plant or None, the identification's audit rows): step 1 of the module doc; ``limits``:
    the gate's :class:`~.gate.Limits`."""
    from .ident.plant import load_plant
    from .ident.session import IdentifyOptions, identify

    if not cfg.plant_file:
        return None, []
    names = [a.name for a in xs.actuators if a.control == "disp"]
    if cfg.plant_file != "auto":
        from pathlib import Path

        path = Path(cfg.plant_file)
        if not path.is_absolute() and getattr(scenario, "path", None):
            path = Path(scenario.path).parent / path
        plant = load_plant(path, setup.dt, names)
        plant.source = str(path)
        return plant, []
    key = scenario.digest() if cfg.site == "local" else None
    if key in _IDENTIFIED:  # nothing is sent: the folder gets plant.json, no identify/commands.csv
        plant = _IDENTIFIED[key]
        plant.source = "earlier in this process (the same virtual lab; no command sent for this test)"
        if log:
            log(f"identified: the plant of this virtual lab identified {plant.source}")
        return plant, []
    audit = MemoryAudit()
    plant = identify(make_site(), limits, setup.dt, IdentifyOptions.from_hybrid(cfg), cfg.ramp_time, audit,
                     log=log)
    plant.site, plant.scenario = cfg.site, str(getattr(scenario, "path", ""))
    plant.source = "identified before this test (identify/commands.csv)"
    if key is not None:
        _IDENTIFIED[key] = plant
    if log:
        log(f"identified: order {plant.order}, fit {plant.fit['nrmse']:.2%}, modes "
            + ", ".join(f"{m['hz']:.2f} Hz ({m['damping']:.1%})" for m in plant.modes if 0 < m['hz'] <= 100))
    return plant, audit.rows


def _corners(scenario, limit=4):
    """The corners of the [perturb] box as ({dotted key: value}, name): every corner up to ``limit``
    keys, else each key at each end."""
    ranges = scenario.section("perturb")
    keys = sorted(ranges)
    if not keys:
        return []
    if len(keys) <= limit:
        picks = [{k: ranges[k][i] for k, i in zip(keys, c)} for c in itertools.product(*[(0, 1)] * len(keys))]
    else:
        picks = [{k: ranges[k][i]} for k in keys for i in (0, 1)]
    return [(p, ", ".join(f"{k} = {v:g}" for k, v in p.items())) for p in picks]


def _with(scenario, values: dict):
    """The scenario with dotted keys set (values already checked: they come from its [perturb] ranges)."""
    from dataclasses import replace

    new = {s: dict(v) for s, v in scenario.values.items()}
    for dotted, v in values.items():
        section, key = dotted.split(".", 1)
        new[section][key] = float(v)
    return replace(scenario, values=new)


def designed(cfg) -> bool:
    """Whether the test's compensator is designed on the plant: inverse compensation, design "plant",
    a band (``compensation_band_hz = 0`` asks for the exact, unbounded compensators of Eq. 15)."""
    return cfg.compensation == "inverse" and cfg.compensation_design == "plant" and cfg.compensation_band_hz > 0


def _check(case, comp):
    name, sub, plant, times = case
    if len(times) == 0:  # the specimen never reaches the bridge in this test: nothing closes the loop
        return {"case": name, "amplification": 1.0, "exponent": 0.0, "growth_per_s": 0.0, "hz": 0.0, "t": 0.0}
    g = growth_along(sub, times, plant, comp)
    a = amplification(times, g)
    i = int(np.argmax(g[:, 0]))
    return {"case": name, "amplification": float(np.exp(a)), "exponent": a, "growth_per_s": float(g[i, 0]),
            "hz": float(g[i, 1]), "t": float(times[i])}


def prepare(scenario, setup, cfg, xs, make_site, controller_for, limits, corner=None, log=None) -> Prepared:
    """Steps 1-3 of the module doc; ``controller_for(design)`` builds the test's controller (its
    compensator is what is checked), ``limits`` the gate's, ``corner(scenario)`` -> (setup, its
    experimental setup, the lab's own model or None) for a ``[perturb]`` corner. Raises
    :class:`~.loopcheck.LoopRefused` before anything moves."""
    plant, audit = loop_plant(scenario, setup, cfg, xs, make_site, limits, log)
    out = Prepared(plant, None, {}, audit)
    if plant is None or cfg.loop_check == "off" and not designed(cfg):
        return out
    sub = FrozenSubstructure(setup, xs)
    cases = [("nominal", sub, plant, crossing_times(sub, TIMES))]
    if cfg.loop_check == "perturb":
        cases += _perturbed(scenario, plant, corner)
    limit = np.log(cfg.loop_limit)

    def worst(comp):
        return max((_check(c, comp) for c in cases), key=lambda c: c["exponent"])

    if designed(cfg):
        from .design import design

        def loop(comp):
            w = worst(comp)
            return w["exponent"], w["exponent"] <= limit

        out.design = design(plant, setup, sub, loop, log=log)
    if cfg.loop_check == "off":
        return out
    comp = controller_for(out.design).ctl.compensator
    checks = [_check(c, comp) for c in cases]
    w = max(checks, key=lambda c: c["exponent"])
    out.check = {"limit": cfg.loop_limit, "worst": w, "checks": checks}
    if log:
        log(f"loop check: amplification over the crossing {w['amplification']:.3g} (limit {cfg.loop_limit:g}), "
            f"{len(checks)} case(s); fastest growth {w['growth_per_s']:.3g} 1/s at {w['hz']:.3g} Hz")
    if w["exponent"] > limit:
        where = "" if w["case"] == "nominal" else f" with {w['case']}"
        raise LoopRefused(
            f"loop check: the compensated loop grows at {w['growth_per_s']:.3g} 1/s at {w['hz']:.3g} Hz "
            f"(vehicle at t = {w['t']:.3g} s{where}), amplifying a disturbance {w['amplification']:.3g} times "
            f"over the crossing, more than hybrid.loop_limit = {cfg.loop_limit:g}: nothing was sent; "
            f"{_advice(cfg, out.design)}")
    return out


def _advice(cfg, design) -> str:
    if cfg.compensation == "none" or (design is not None and design.band == 0):
        return ("even the uncompensated loop is too lively: check the identified plant (vbcs identify) and the "
                "[perturb] ranges (or hybrid.loop_check = \"nominal\")")
    if cfg.compensation == "inverse" and cfg.compensation_design != "plant":
        return ("let the design choose band and notches (hybrid.compensation_design = \"plant\"), or lower "
                "hybrid.compensation_band_hz")
    return ("lower hybrid.compensation_band_hz, or use hybrid.compensation = \"inverse\" (designed on the "
            "identified plant)")


def _perturbed(scenario, plant, corner):
    """The loop's cases at the [perturb] corners: (name, substructure, plant, times)."""
    cases = []
    for values, name in _corners(scenario):
        st, xs, model = corner(_with(scenario, values))
        sub = FrozenSubstructure(st, xs)
        cases.append((name, sub, model if model is not None else plant, crossing_times(sub, CORNER_TIMES)))
    return cases


def write_identification(prep: Prepared | None, out, actuators) -> None:
    """The identification before the test, into the result folder ``out``: ``identify/plant.json`` and the
    commands it sent, ``identify/commands.csv`` (the audit log's format, for ``actuators``)."""
    if prep is None or prep.plant is None:
        return
    (out / "identify").mkdir(exist_ok=True)
    prep.plant.save(out / "identify" / "plant.json")
    if prep.audit:
        log = AuditLog(out / "identify" / "commands.csv", actuators)
        for row in prep.audit:
            log.write(*row)
        log.close()


def prepared_summary(prep: Prepared | None) -> dict:
    """The summary's part of the preparation: the plant (order, fit, site, its modes in the excited band), the
    design and the loop check; ``{"plant": None}`` when nothing was identified."""
    if prep is None or prep.plant is None:
        return {"plant": None}
    p = prep.plant
    out = {"plant": {"order": p.order, "fit": {k: v for k, v in p.fit.items() if k != "scores"}, "site": p.site,
                     "source": getattr(p, "source", ""),
                     "modes": [m for m in p.modes if 0 < m["hz"] <= float(p.excitation.get("f_max_hz", 0) or 1e9)]}}
    if prep.design is not None:
        out["design"] = prep.design.as_dict()
    if prep.check:
        out["loop_check"] = prep.check
    return out
