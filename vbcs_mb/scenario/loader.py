"""Read, override and validate a scenario; turn it into a :class:`~vbcs_mb.setup.Setup`.

Every problem raises :class:`~vbcs_mb.errors.ScenarioError` naming the file, the
key and what was expected; an unknown name comes with a did-you-mean hint.

>>> s = load_text('[run]\\nspeed_kmh = 100\\n[vehicle]\\nmodel = "sdof"\\nmass = 5750.0\\n', "demo.toml")
>>> s["run.speed_kmh"], s["vehicle.mass"], s["bridge.elements_per_span"]
(100.0, 5750.0, 50)
"""

from __future__ import annotations

import difflib
import functools
import hashlib
import json
import math
import os
import time
import tomllib
from dataclasses import dataclass, replace

import numpy as np
from pathlib import Path

from ..bridge.spec import BridgeSpec
from ..errors import ScenarioError, VbcsError
from ..params import check_value
from ..setup import Setup
from ..vehicle.models import Model, find_model, model_dirs
from .ranges import SECTION as PERTURB
from .ranges import check_ranges
from .schema import MOVED, SECTIONS


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: every key resolved (defaults filled in), plus its vehicle model."""

    path: Path
    values: dict
    model: Model  # the vehicle model: a script or a preset

    def __getitem__(self, dotted: str):
        section, key = dotted.split(".", 1)
        return self.values[section][key]

    def section(self, name: str) -> dict:
        return dict(self.values.get(name, {}))

    def digest(self) -> str:
        """SHA-256 of the resolved values and of the contents of every file the run reads
        (:meth:`input_files`): the same scenario hashes the same, and an edited roughness file or model
        script hashes differently under the same names (a sweep then runs it again). ``run.allow_large``
        is left out: it lets a run start, it does not change its result; ``run.tolerance`` (which, with
        verification, can change the step) stays in."""
        values = {**self.values, "run": {k: v for k, v in self.values["run"].items()
                                         if k not in ("allow_large",)}}
        if not values.get("output", {}).get("stations"):  # no stations: the digest of before the key existed
            values.pop("output", None)
        values["input files"] = {key: file_sha256(path) for key, path in self.input_files().items()}
        return hashlib.sha256(json.dumps(values, sort_keys=True, default=str).encode()).hexdigest()

    def input_files(self) -> dict:
        """{key: path} of the files a run of this scenario reads besides the scenario itself: the roughness
        profile (``roughness.file``) and the vehicle's model script (``vehicle.model``; a preset is code of
        the package). A new key that names an input file belongs here."""
        files = {}
        if self.values["roughness"]["file"]:
            files["roughness.file"] = _file(self.path, self.values["roughness"]["file"])
        source = getattr(self.model, "source", "")
        if source and Path(source).suffix == ".py":
            files["vehicle.model"] = Path(source)
        return files

    def changes(self, skip=()) -> list:
        """``section.key=value`` overrides (TOML values) of every key this scenario holds differently from its
        file: what ``--set`` or :func:`vbcs_mb.api.load`'s keywords changed; keys in ``skip`` left out; [] when
        the file cannot be read any more."""
        from ..params import toml_literal

        try:
            base = load(self.path).values
        except (VbcsError, OSError, TypeError):
            return []
        return [f"{sec}.{k}={toml_literal(v)}" for sec, table in self.values.items() for k, v in table.items()
                if f"{sec}.{k}" not in skip and base.get(sec, {}).get(k, object()) != v]

    def bridge(self) -> BridgeSpec:
        return BridgeSpec(**self.values["bridge"])

    def engine_options(self) -> dict:
        """{engine: its section's values} for every registered engine."""
        from ..engines import ENGINES

        return {name: self.section(name) for name in ENGINES}

    def speed(self) -> float:
        return self["run.speed_kmh"] / 3.6

    def motion(self):
        """The motion law (:class:`~vbcs_mb.motion.Motion`), or None for a constant speed (the default)."""
        from ..motion import Motion

        if self["run.speed_profile"]:
            return Motion.from_csv(_file(self.path, self["run.speed_profile"]))
        a = self["run.acceleration"]
        return None if a == 0 else Motion.accelerating(self.speed(), a)

    def to_setup(self) -> Setup:
        from ..roughness import make_profile

        vehicle = self.model.vehicle({k: v for k, v in self.values["vehicle"].items() if k != "model"}, self.path)
        v = self.speed()
        r = self.values["roughness"]
        bridge = self.bridge()
        profile = make_profile(r["class"], r["seed"], _file(self.path, r["file"]), r["n_lower"], r["n_upper"],
                               r["bands"], r["n0"], r["waviness"], scenario_file=str(self.path))
        tol = self["run.tolerance"]
        motion = self.motion()
        v = v if motion is None else float(motion.v[0])  # the speed at the entry
        setup = Setup(vehicle, bridge, v, 1.0, self["run.t_end"], profile, self.engine_options(), str(self.path),
                      None if tol == "auto" else float(tol), self["run.dt"] == "auto", self["run.verify"], self["contact.law"], motion=motion)
        if setup.t_end == "auto":
            setup = replace(setup, t_end=self._auto_end(setup))
        dt = self["run.dt"]
        if dt == "auto":
            v_max = setup.v_max
            dt = 1.0 / (10.0 * v_max * r["n_upper"])  # paper Eq. (13) at the highest speed: the verification's start
            if not 0 < dt < math.inf:
                raise ScenarioError(self.path, "run.dt", f'"auto" (1 / (10 v n_upper), paper Eq. 13) gives {dt:g} s '
                                                         f"at the highest speed {v_max * 3.6:g} km/h; expected a "
                                                         "positive step")
            if self["run.verify"] != "off":
                from ..accuracy import floor3

                dt = floor3(dt)
        setup = replace(setup, dt=dt, stations=self.stations(bridge))
        crossing = setup.t_end - self._tail(bridge) if self["run.t_end"] == "auto" else math.inf
        if crossing < dt:
            what = f"the crossing ({bridge.length:g} m of bridge + {vehicle.length:g} m of vehicle)"
            if motion is not None:
                how = "comes to rest" if setup.crossing_time == math.inf else "is over"
                raise ScenarioError(self.path, "run.acceleration", f"expected an acceleration at which {what} takes "
                                    f"at least one step of {dt:g} s, got {self['run.acceleration']:g} m/s^2 (it "
                                    f"{how} after {crossing:.3g} s)")
            fastest = (bridge.length + vehicle.length) / dt * 3.6
            raise ScenarioError(self.path, "run.speed_kmh", f"expected a speed at which {what} takes at least "
                                f"one step of {dt:g} s (at most {fastest:.4g} km/h), got {self['run.speed_kmh']:g}")
        if setup.t_end < dt:
            raise ScenarioError(self.path, "run.t_end",
                                f"expected at least one step (dt = {dt:g} s), got {setup.t_end:g} s")
        return setup

    def stations(self, bridge) -> tuple:
        """The output stations (:mod:`vbcs_mb.bridge.stations`) of ``output.stations`` on ``bridge``."""
        from ..bridge.stations import parse

        try:
            return parse(self["output.stations"], bridge)
        except ValueError as e:
            raise ScenarioError(self.path, "output.stations", str(e)) from None

    def _tail(self, bridge) -> float:
        from ..analysis import free_vibration_tail

        tail = self["run.tail"]
        return free_vibration_tail(bridge) if tail == "auto" else tail

    def _auto_end(self, setup) -> float:
        """``run.t_end = "auto"``: when the last contact leaves the bridge, or (a braking train that comes to
        rest before) when it stops, plus ``run.tail``."""
        crossing = setup.crossing_time
        rest = setup.law.rest
        if not crossing < math.inf and rest is not None:
            crossing = rest[0]
        if not crossing < math.inf:
            what = f"the crossing ({setup.bridge.length:g} m of bridge + {setup.vehicle.length:g} m of vehicle)"
            raise ScenarioError(self.path, "run.speed_kmh", f"expected a speed at which {what} takes a finite "
                                f"time, got {self['run.speed_kmh']:g}")
        return crossing + self._tail(setup.bridge)


def load(path, overrides=(), values=None) -> Scenario:
    """Read a TOML scenario file, apply ``--set section.key=value`` overrides and ``values``
    ({"section.key": value}, already Python values), validate."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(path, None, "file not found")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ScenarioError(path, None, f"cannot read the file: {e.strerror}") from None
    return load_text(decode(data, path), path, overrides, values)


def decode(data: bytes, path) -> str:
    """A scenario file's bytes as text: UTF-8 (a leading byte-order mark is allowed)."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise ScenarioError(path, None, "expected UTF-8 text, got UTF-16 (it starts with a UTF-16 byte-order mark)")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ScenarioError(path, None, f"expected UTF-8 text, got byte 0x{data[e.start]:02x} at offset {e.start}"
                            ) from None


def from_dict(sections: dict, path=None) -> Scenario:
    """A scenario built in code: ``{section: {key: value}}`` as a TOML file would hold it (keys left out take
    their defaults), validated as a file is. ``path``: where it counts as being, for its relative files and
    ``models/`` folders and in error messages (default ``<scenario>`` in the working directory).

    >>> sc = from_dict({"bridge": {"span_length": 20.0}, "vehicle": {"model": "sdof", "mass": 4000.0}})
    >>> sc["bridge.span_length"], sc["vehicle.mass"], sc["run.speed_kmh"]
    (20.0, 4000.0, 100.0)
    """
    import copy

    if not isinstance(sections, dict) or not all(isinstance(t, dict) for t in sections.values()):
        raise ScenarioError(path or "<scenario>", None, "expected {section: {key: value}}, e.g. "
                                                        "{\"run\": {\"speed_kmh\": 120}}")
    return validate(copy.deepcopy(sections), Path(path) if path else Path.cwd() / "<scenario>")


def to_toml(scenario: Scenario) -> str:
    """The scenario's resolved values as a TOML file (every key, defaults included; relative files made absolute),
    which :func:`load` reads back to the same scenario (the same digest)."""
    from ..params import toml_literal

    lines = []
    for section, table in scenario.values.items():
        lines.append(f"[{section}]")
        for key, value in table.items():
            if ((key.endswith("file") or (section, key) == ("run", "speed_profile")) and isinstance(value, str) and value
                    and value != "auto"):  # hybrid.plant_file = "auto"
                value = str(_file(scenario.path, value).resolve())
            lines.append(f"{json.dumps(key) if '.' in key else key} = {toml_literal(value)}")
        lines.append("")
    return "\n".join(lines)


def load_text(text: str, path, overrides=(), values=None) -> Scenario:
    path = Path(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(path, None, f"TOML syntax error: {e}") from None
    except RecursionError:  # arrays or tables nested thousands deep: no scenario key is
        raise ScenarioError(path, None, "TOML nested too deeply (no scenario value is more than a list of "
                                        "numbers)") from None
    items = [parse_override(path, item) for item in overrides]
    for name, value in (values or {}).items():
        section, dot, key = str(name).partition(".")
        if not dot or not section or not key or "." in key:
            raise ScenarioError(path, name, "expected a section.key name, e.g. run.speed_kmh")
        items.append((section, key, value))
    for section, key, value in items:
        raw.setdefault(section, {})
        if not isinstance(raw[section], dict):
            raise ScenarioError(path, section, "expected a [section] table")
        raw[section][key] = value
    return validate(raw, path)


def parse_override(path, item: str):
    """``section.key=value`` -> (section, key, value); value read as TOML, else a bare string."""
    name, eq, text = item.partition("=")
    section, dot, key = name.strip().partition(".")
    nested = section == "perturb" and key.count(".") == 1  # perturb.vehicle.k=[low, high]
    if not eq or not dot or not section or not key or ("." in key and not nested):
        raise ScenarioError(path, f"--set {item}", "expected section.key=value, e.g. run.speed_kmh=120")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        value = text.strip()
    return section, key, value


def validate(raw: dict, path) -> Scenario:
    for section in raw:
        if section not in SECTIONS and section != PERTURB:
            raise ScenarioError(path, f"[{section}]", "unknown section" + _hint(section, [*SECTIONS, PERTURB]))
        if not isinstance(raw[section], dict):
            raise ScenarioError(path, section, "expected a [section] table")
    values, tables = {}, {}
    for section, table in SECTIONS.items():
        given = dict(raw.get(section, {}))
        if section == "vehicle":
            name = check_value(path, "vehicle.model", given.get("model", table["model"].default), table["model"])
            model = find_model(name, model_dirs(path), path)
            table = {"model": table["model"], **model.parameters}
        values[section] = {k: check_value(path, f"{section}.{k}", given.pop(k, p.default), p) for k, p in table.items()}
        tables[section] = table
        for k in given:
            if (section, k) in MOVED:
                raise ScenarioError(path, f"{section}.{k}", f"this key is now {MOVED[section, k]} (an engine's own "
                                                            "setting)")
            raise ScenarioError(path, f"{section}.{k}", "unknown key" + _hint(k, table))
    if PERTURB in raw:  # robustness ranges: {"section.key": [low, high]} (vbcs_mb.scenario.ranges)
        values[PERTURB] = {k: v if isinstance(v, dict) else list(v)
                           for k, v in check_ranges(raw[PERTURB], tables, path).items()}
    _cross_checks(values, path)
    if values["run"]["speed_profile"]:  # the profile is the speed: a second source of it would be ignored
        for k in ("speed_kmh", "acceleration"):
            if values["run"][k] != SECTIONS["run"][k].default:
                raise ScenarioError(path, f"run.{k}", f"expected it unset ({SECTIONS['run'][k].default:g}) with "
                                                      "run.speed_profile (the profile gives the speed at every "
                                                      f"time), got {values['run'][k]:g}")
    return Scenario(path, values, model)


def _cross_checks(values, path) -> None:
    r = values["roughness"]
    if r["n_upper"] <= r["n_lower"]:
        raise ScenarioError(path, "roughness.n_upper", f"expected more than n_lower = {r['n_lower']}, got {r['n_upper']}")
    sp = values["run"]["speed_profile"]
    if sp and not _file(path, sp).is_file():
        raise ScenarioError(path, "run.speed_profile", f"file not found: {_file(path, sp)}")
    if r["file"] and not _file(path, r["file"]).is_file():
        what = "file not found" if not _file(path, r["file"]).exists() else "not a regular file"
        raise ScenarioError(path, "roughness.file", f"{what}: {_file(path, r['file'])}")
    b = values["bridge"]
    if b["continuous"] and b["spans"] == 1:
        b["continuous"] = False
    with np.errstate(all="ignore"):
        f1 = (np.pi / np.float64(b["span_length"])) ** 2 * np.sqrt(np.float64(b["EI"]) / b["mass_per_length"]) / (2 * np.pi)
    if not (np.isfinite(f1) and f1 > 0):
        raise ScenarioError(path, "bridge", f"span_length = {b['span_length']:g} m, EI = {b['EI']:g} N m^2 and "
                                            f"mass_per_length = {b['mass_per_length']:g} kg/m give a first frequency of "
                                            f"{f1:g} Hz: expected a finite, positive frequency")


def file_sha256(path) -> str:
    """SHA-256 of a file's bytes, read in 1 MiB blocks ("unreadable: why" if it cannot be read); read once
    per process while the file's size, times and inode stay (a sweep hashes its profile for every point).

    A file changed less than ``_RACY_S`` (2 s) ago is read again every time, as git treats a "racily clean"
    entry: where the file system's clock is coarse (a few ms before Linux 6.13), two writes of the same
    size inside one tick leave size, times and inode alike, and a cached digest would resume the old
    file's result."""
    try:
        st = os.stat(path)
    except OSError as e:
        return f"unreadable: {e.strerror or e}"
    key = (str(path), st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino)
    if time.time_ns() - max(st.st_mtime_ns, st.st_ctime_ns) < _RACY_S * 1e9:
        return _sha256.__wrapped__(*key)
    return _sha256(*key)


_RACY_S = 2.0


@functools.lru_cache(maxsize=64)
def _sha256(path: str, size: int, mtime_ns: int, ctime_ns: int, ino: int) -> str:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as e:
        return f"unreadable: {e.strerror or e}"
    return h.hexdigest()


def _file(scenario: Path, name: str):
    if not name:
        return None
    p = Path(name)
    return p if p.is_absolute() else scenario.parent / p


def _hint(name, options) -> str:
    close = difflib.get_close_matches(name, list(options), n=1)
    return f", did you mean '{close[0]}'?" if close else f" (expected one of: {', '.join(options)})"
