"""The engine registry: every engine is one module plus one entry here.

An entry names the engine, the class that implements :class:`~vbcs_mb.engines.base.Engine`
(imported only when the engine is built, so a scenario can be read without numba or
Exudyn), and the engine's own settings: the scenario section of the same name
(``[handcoded]``, ``[exudyn]``), validated like every other section. How to add an engine:
docs/architecture.md.

>>> sorted(ENGINES)
['exudyn', 'handcoded']
>>> options(ENGINES["handcoded"], {})["integrator"]
'central_difference'
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from ..errors import ModelError, ScenarioError, StabilityError, VbcsError
from ..params import Param


@dataclass(frozen=True)
class EngineEntry:
    name: str
    target: str  # "module:Class"
    doc: str
    options: dict  # name -> Param: the scenario section [name]


ENGINES: dict = {}


def register(name: str, target: str, doc: str, options: dict) -> None:
    ENGINES[name] = EngineEntry(name, target, doc, options)


register("handcoded", "vbcs_mb.engines.handcoded:HandcodedEngine", "beam FE + linear vehicle (the paper's equations)", {
    "integrator": Param("central_difference", "-", "central_difference (the paper's), cr (Chen-Ricles) or newmark "
                                                   "(average acceleration)", "choice", "central_difference|cr|newmark"),
    "modal_cutoff_hz": Param("auto", "Hz", "keep the bridge's FE modes up to this frequency; 0 = every FE DOF; "
                                           "\"auto\": every mode carrying more than a tenth of run.tolerance of the "
                                           "static midspan deflection, and every mode up to 1.25 x max(30 Hz, the "
                                           "vehicle's highest mode), whatever dt", "float|auto",
                             "nonneg"),
})
register("exudyn", "vbcs_mb.engines.exudyn_engine:ExudynEngine", "Exudyn multibody reference (rigid bodies on ANCF "
                                                                 "spans)", {
    "newton_tolerance": Param(1e-6, "-", "Newton relative tolerance (looser gives wrong results: docs/exudyn.md); "
                                         "with contact = \"staggered\" it is tested on every 8th step, the steps "
                                         "between accepted after one iteration with the kept Jacobian "
                                         "(exudyn_solver.NewtonCheck)", "float", "positive"),
    "spectral_radius": Param(0.9, "-", "generalized-alpha spectral radius at infinity (numerical damping of high "
                                       "modes)", "float", "fraction"),
    "contact": Param("staggered", "-", "how the contact law acts: \"staggered\" (applied between steps from the "
                                       "predicted state: fast) or \"monolithic\" (the contact springs are unilateral "
                                       "connectors solved in Exudyn's Newton iteration: the reference for lift-off; "
                                       "slower); docs/exudyn.md", "choice", "staggered|monolithic"),
})


def options(entry: EngineEntry, given: dict) -> dict:
    """The engine's settings: its defaults, overridden by ``given`` (already validated)."""
    return {k: given.get(k, p.default) for k, p in entry.options.items()}


def engine_class(name: str):
    if name not in ENGINES:
        raise VbcsError(f"unknown engine '{name}', expected one of: {', '.join(ENGINES)}")
    module, cls = ENGINES[name].target.split(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except ImportError as e:
        raise VbcsError(f"the {name} engine is not available: {e}") from None


def make_engine(name: str, setup):
    """Build an engine by name from a Setup (its settings from ``setup.options[name]``); a vehicle it
    cannot model names the scenario's vehicle.model, a step its integrator cannot take names run.dt."""
    import numpy as np

    cls = engine_class(name)
    try:
        # a non-finite or absurd input (an API user's profile of 1e308) is the divergence guard's to report in
        # one line at the first step, not numpy warnings from the build's pre-checks
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            return cls(setup, **options(ENGINES[name], setup.options.get(name, {})))
    except ModelError as e:
        raise ScenarioError(setup.source, "vehicle.model", str(e)) from None
    except StabilityError as e:
        raise ScenarioError(setup.source, "run.dt", str(e)) from None
