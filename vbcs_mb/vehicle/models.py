"""Find a vehicle model by name: a script in ``models/`` or a built-in preset.

A model script defines ``PARAMETERS`` (name -> :class:`~vbcs_mb.params.Param`) and
``build(p) -> Vehicle`` using :class:`~vbcs_mb.vehicle.builder.VehicleBuilder`; a
scenario names it with ``vehicle.model = "<file stem>"``. Scripts are searched only in
:func:`model_dirs`: ``models/`` beside the scenario, ``models/`` beside the scenario's
folder, and ``./models`` in the working directory; then the presets (``moving_force``,
``sdof``, ``train``). A name is a file stem, never a path.

A model script is code: naming it in a scenario runs it, like any Python file. What it
does wrong is reported as one line naming the script and the function
(:class:`~vbcs_mb.errors.ScenarioError` on ``vehicle.model``); what it does on purpose
(files, network, an endless loop) is its author's business.
"""

from __future__ import annotations

import difflib
import importlib.util
from dataclasses import dataclass
from pathlib import Path

from ..errors import ModelError, ScenarioError
from ..params import KINDS, RULES, Param, check_value
from .builder import Vehicle, normalised
from .presets import PRESETS

PRESET_SOURCE = "vbcs_mb.vehicle.presets"


@dataclass(frozen=True)
class Model:
    name: str
    parameters: dict
    build: object
    source: str

    def vehicle(self, p: dict, scenario="<scenario>") -> Vehicle:
        """``build(p)``, checked: any failure is one ScenarioError naming the script and the function."""
        try:
            v = self.build(p)
        except (ModelError, ValueError) as e:
            if self.source == PRESET_SOURCE:  # "vehicle.key: message" names its key
                key, sep, rest = str(e).partition(": ")
                named = sep and key.startswith("vehicle.") and " " not in key
                raise ScenarioError(scenario, key if named else "vehicle", rest if named else str(e)) from None
            raise self._error(scenario, f"build() failed: {e}") from None
        except SystemExit as e:
            raise self._error(scenario, f"build() called sys.exit({e.code!r})") from None
        except KeyboardInterrupt:
            raise
        except BaseException as e:  # a user's script: report, don't crash
            raise self._error(scenario, f"build() raised {type(e).__name__}: {e}") from None
        if not isinstance(v, Vehicle):
            raise self._error(scenario, f"build() returned {_what(v)}, expected a Vehicle (return b.build() of a "
                                        "VehicleBuilder)")
        if self.source == PRESET_SOURCE:
            return v  # made by the builder
        try:  # checked and normalised like what the builder builds, however the script made it
            return normalised(v)
        except ModelError as e:
            raise self._error(scenario, f"build() returned a vehicle the builder would refuse: {e}") from None

    def _error(self, scenario, message) -> ScenarioError:
        return ScenarioError(scenario, "vehicle.model", f"model script {self.source}: {message}")


def model_dirs(scenario=None) -> list:
    """Where scripts are looked for: ``models/`` beside the scenario and beside its folder, then ``./models``."""
    dirs = []
    if scenario is not None:
        path = Path(scenario)
        dirs += [path.parent / "models", path.parent.parent / "models"]
    return dirs + [Path.cwd() / "models"]


def find_model(name: str, dirs, scenario="<scenario>") -> Model:
    if not name or "/" in name or "\\" in name or name.startswith(".") or Path(name).is_absolute():
        raise ScenarioError(scenario, "vehicle.model", f"expected the name of a script in models/ or of a preset, "
                                                       f"not a path, got {name!r}")
    for d in dirs:
        script = Path(d) / f"{name}.py"
        if script.is_file():
            return load_script(script, scenario)
    if name in PRESETS:
        table, build = PRESETS[name]
        return Model(name, table, build, PRESET_SOURCE)
    known = sorted(set(PRESETS) | {p.stem for d in dirs if Path(d).is_dir() for p in Path(d).glob("*.py")})
    close = difflib.get_close_matches(name, known, n=1)
    hint = f", did you mean '{close[0]}'?" if close else f"; known models: {', '.join(known)}"
    raise ScenarioError(scenario, "vehicle.model", f"unknown model '{name}'{hint}")


def load_script(path: Path, scenario="<scenario>") -> Model:
    """Import a model script and check its ``PARAMETERS`` and ``build``."""
    def bad(message):
        return ScenarioError(scenario, "vehicle.model", f"model script {path}: {message}")

    spec = importlib.util.spec_from_file_location(f"vbcs_models.{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except SystemExit as e:
        raise bad(f"called sys.exit({e.code!r}) while loading") from None
    except KeyboardInterrupt:
        raise
    except BaseException as e:  # a user's script: report, don't crash
        raise ScenarioError(scenario, "vehicle.model",
                            f"model script {path} failed to load: {type(e).__name__}: {e}") from None
    for attr in ("PARAMETERS", "build"):
        if not hasattr(module, attr):
            raise ScenarioError(scenario, "vehicle.model", f"model script {path} defines no {attr}")
    table, build = module.PARAMETERS, module.build
    if not callable(build):
        raise bad(f"build must be a function build(p) -> Vehicle, got {_what(build)}")
    check_parameters(table, bad)
    return Model(path.stem, table, build, str(path))


def check_parameters(table, bad) -> None:
    """A model's PARAMETERS: a dict of names to Params whose defaults pass their own rules."""
    if not isinstance(table, dict):
        raise bad(f"PARAMETERS must be a dict of name -> Param, got {_what(table)}")
    for name, p in table.items():
        if not isinstance(name, str) or not name.isidentifier() or name == "model":
            raise bad(f"PARAMETERS: {name!r} is not a usable key (a Python identifier other than 'model')")
        if not isinstance(p, Param):
            raise bad(f"PARAMETERS['{name}'] must be a Param(default, unit, doc, kind, rule), got {_what(p)}")
        if p.kind not in KINDS:
            raise bad(f"PARAMETERS['{name}']: unknown kind {p.kind!r}, expected one of {', '.join(KINDS)}")
        if p.kind != "choice" and p.rule.partition("<=")[0] not in RULES:
            raise bad(f"PARAMETERS['{name}']: unknown rule {p.rule!r}, expected one of {', '.join(map(repr, RULES))}")
        try:
            check_value("<default>", f"vehicle.{name}", p.default, p)
        except ScenarioError as e:
            raise bad(f"PARAMETERS['{name}']: its default fails its own rule: {e.message}") from None


def _what(x) -> str:
    if x is None:
        return "None"
    text = repr(x)
    return f"{type(x).__name__} {text[:40] + '...' if len(text) > 40 else text}"
