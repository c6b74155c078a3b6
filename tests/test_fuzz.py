"""A fuzzer that reaches the engines: scenario bytes, --set values and model scripts nobody wrote.

Each example writes a scenario file (bytes: valid TOML over a small valid base, or
corrupted, or in another encoding, or raw), draws ``--set`` overrides (NaN, inf, huge and
tiny numbers, junk text) and sometimes a model script (misbehaving on purpose, or a
vehicle built from drawn numbers), then does what ``vbcs run`` does: load, build the
set-up, check resources, build the engine and step it (``run.t_end`` is cut to STEPS
steps after the check, so the check still sees the real duration). The outcome
must be exit 0 with finite results on disk, or exit 2 with exactly one line on stderr;
any other exception fails the test.

CI runs a fixed, derandomized share (about a minute on the 2-core development machine);
``VBCS_HYPOTHESIS_EXAMPLES=N`` runs N examples per test instead.
"""

import contextlib
import io
import json
import math
import os
from collections import Counter
from dataclasses import replace

import numpy as np
from conftest import ROOT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vbcs_mb.cli import guarded
from vbcs_mb.engines import make_engine
from vbcs_mb.estimate import Limits, check_resources
from vbcs_mb.output import read_timeseries
from vbcs_mb.provenance import Provenance
from vbcs_mb.run import simulate
from vbcs_mb.scenario.loader import load
from vbcs_mb.scenario.schema import SECTIONS
from vbcs_mb.vehicle.presets import PRESETS

STEPS = {"handcoded": 400, "exudyn": 20}  # steps taken after the check (a few hundred: divergence shows)
# tight limits keep each example small: a run the estimate finds above these is refused (exit 2)
LIMITS = Limits(output=2e7, setup_seconds=0.5)
MEMORY = 3e8  # bytes the fuzzed runs may plan to use


def examples(n):
    return int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", n))


def fuzz_settings(n):
    return settings(max_examples=examples(n), deadline=None, derandomize=True, database=None,
                    suppress_health_check=list(HealthCheck))


# --- values, as TOML text -------------------------------------------------------------------
FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, -0.0, 1e308, -1e308, 1e-300, 5e-324, 1e-12, 1e12, 1e7, 0.5, 2.0, 100.0]))
INTS = st.one_of(st.integers(-10, 10**3), st.sampled_from([0, -1, 10**7, 10**20, 99999999999999999999, 2**63]))
ANY = st.one_of(FLOATS, INTS, st.booleans(), st.text(max_size=6), st.just("auto"),
                st.lists(FLOATS, min_size=0, max_size=3))


def mostly(usual, rare, odds=9):
    """``usual`` odds times in odds + 1, else ``rare`` (st.one_of would merge equal strategies)."""
    return st.integers(0, odds).flatmap(lambda i: rare if i == 0 else usual)


def scaled(default):
    """Around a key's default (x 1e-3 .. 1e3, sign kept): valid mostly, extreme often enough."""
    return st.floats(-3, 3).map(lambda e: float(default) * 10.0 ** e)


def value_for(p):
    """A value for a key of kind p.kind: of its type 9 times in 10 (plausible or extreme), else anything."""
    if p.kind in ("float", "float|auto"):
        typed = st.one_of(scaled(p.default if isinstance(p.default, float) and p.default else 1.0), FLOATS,
                          st.just("auto") if p.kind == "float|auto" else FLOATS)
    elif p.kind == "int":
        typed = st.one_of(st.integers(1, 8), INTS)
    elif p.kind == "bool":
        typed = st.booleans()
    elif p.kind == "choice":
        typed = st.sampled_from(p.rule.split("|"))
    elif p.kind == "floats":
        typed = st.lists(st.one_of(scaled(1e4), FLOATS), min_size=1, max_size=3)
    else:
        typed = st.just(p.default)
    return mostly(typed, ANY)


def toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else "inf" if v == math.inf else "-inf" if v == -math.inf else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is a JSON string for these characters
    if isinstance(v, list):
        return "[" + ", ".join(toml(x) for x in v) + "]"
    return str(v)


TYPED = {f"{s}.{k}": p for s, table in SECTIONS.items() if s != "hybrid" for k, p in table.items()
         if k not in ("model", "file")}
OWN = {name: {f"vehicle.{k}": p for k, p in table.items()} for name, (table, _) in PRESETS.items()}
OWN["quarter_car"] = {"vehicle.body_mass": SECTIONS["bridge"]["span_length"], "vehicle.k_tyre": TYPED["bridge.EI"]}


def entry(model):
    """(dotted key, value): a key of the scenario or of its model, typed; rarely a wrong key or anything."""
    keys = TYPED | OWN.get(model, {})
    typed = st.sampled_from(sorted(keys)).flatmap(lambda k: st.tuples(st.just(k), value_for(keys[k])))
    wrong = st.tuples(st.sampled_from(["run.sped", "hybrid.pid_kp", "bridge", "roughness.file", "vehicle.cars"]), ANY)
    return mostly(typed, wrong)

# a small valid base, so that most examples get past the loader and into an engine
BASE = {"bridge.elements_per_span": 4, "bridge.span_length": 10.0, "run.speed_kmh": 100.0, "run.dt": 0.001}
MODELS = ["sdof", "moving_force", "train", "quarter_car", "fuzzed"]
QUARTER_CAR = ROOT / "models" / "quarter_car.py"


@st.composite
def scenario_bytes(draw, model):
    entries = dict(BASE)
    entries["vehicle.model"] = model
    for key, value in draw(st.lists(entry(model), max_size=3)):
        entries[key] = value
    if model == "train":
        entries.setdefault("vehicle.cars", 1)
    sections = {}
    for dotted, value in entries.items():
        section, _, key = dotted.partition(".")
        sections.setdefault(section, []).append(f"{key or 'x'} = {toml(value)}")
    text = "\n".join(f"[{s}]\n" + "\n".join(lines) for s, lines in sections.items()) + "\n"
    kind = draw(st.sampled_from(["utf-8"] * 16 + ["utf-8-sig", "corrupt", "utf-16", "latin-1", "raw"]))
    if kind == "raw":
        return draw(st.binary(max_size=64))
    if kind == "corrupt":
        data = text.encode()
        at = draw(st.integers(0, len(data)))
        return data[:at] + draw(st.binary(min_size=1, max_size=4)) + data[at:]
    return text.encode(kind, errors="replace")




def overrides(model):
    return mostly(entry(model).map(lambda kv: f"{kv[0]}={toml(kv[1])}"), st.text(max_size=12))

BUILDER = '''
from vbcs_mb.params import Param
from vbcs_mb.vehicle.builder import VehicleBuilder
PARAMETERS = {{}}
def build(p):
    b = VehicleBuilder("fuzzed")
    body = b.body("car1.body", 1, mass={m1!r}, inertia={j!r}, x={xb!r})
    axle = b.body("car1.axle", 1, mass={m2!r})
    front = b.contact("contact1", 1, x={x1!r})
    rear = b.contact("contact2", 1, x={x2!r})
    b.spring_damper("car1.front", top=body, bottom=front, k={k1!r}, c={c1!r}, top_offset={o1!r})
    b.spring_damper("car1.rear", top=body, bottom=axle, k={k2!r}, c={c2!r}, top_offset={o2!r})
    b.spring_damper("car1.tyre", top=axle, bottom=rear, k={k3!r})
    return b.build()
'''
PHYSICAL = mostly(st.floats(1.0, 1e7), FLOATS, 3)
BAD_SCRIPTS = [
    "PARAMETERS = {}\ndef build(p):\n    raise RuntimeError('no')\n",
    "PARAMETERS = {}\ndef build(p):\n    return None\n",
    "PARAMETERS = {}\ndef build(p):\n    return 'a vehicle'\n",
    "PARAMETERS = {}\nbuild = 42\n",
    "PARAMETERS = {}\ndef build():\n    return None\n",
    "import sys\nPARAMETERS = {}\ndef build(p):\n    sys.exit(0)\n",
    "import sys\nsys.exit(3)\n",
    "raise ImportError('missing')\n",
    "PARAMETERS = [1]\ndef build(p):\n    return None\n",
    "PARAMETERS = {'mass': 5.0}\ndef build(p):\n    return None\n",
    "from vbcs_mb.params import Param\nPARAMETERS = {'mass': Param('x', 'kg', 'm')}\ndef build(p):\n    return None\n",
    "from vbcs_mb.params import Param\nPARAMETERS = {'mass': Param(1.0, 'kg', 'm', 'weird')}\n"
    "def build(p):\n    return None\n",
    "PARAMETERS = {}\ndef build(p):\n    raise GeneratorExit\n",
    "def build(p:\n",
    "PARAMETERS = {}\n",
]
SCRIPTS = st.one_of(st.sampled_from(BAD_SCRIPTS), st.fixed_dictionaries(
    {k: PHYSICAL for k in ("m1", "j", "m2", "k1", "c1", "k2", "c2", "k3")}
    | {k: FLOATS for k in ("xb", "x1", "x2", "o1", "o2")}).map(lambda d: BUILDER.format(**d)))


# --- one example, as `vbcs run` would do it -----------------------------------------------------
def run_briefly(path, sets, out, engine):
    scenario = load(path, sets)
    setup = scenario.to_setup()
    check_resources(setup, engine, out=out, allow_large=scenario["run.allow_large"], limits=LIMITS, memory=MEMORY)
    short = replace(setup, t_end=min(setup.t_end, STEPS[engine] * setup.dt))
    simulate(make_engine(engine, short), out, Provenance.of(scenario))
    return 0


def attempt(folder, data, sets, model, script, engine):
    path = folder / "fuzz.toml"
    path.write_bytes(data)
    if script is not None:
        (folder / "models").mkdir()
        (folder / "models" / f"{model}.py").write_text(script)
    out = folder / "out"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = guarded(run_briefly, path, sets, out, engine)
    return rc, err.getvalue(), out


def check_outcome(rc, err, out):
    """exit 0 with finite results, or exit 2 with one line; returns the outcome's name."""
    assert rc in (0, 2), (rc, err)
    lines = err.split("\n")
    assert lines[-1] == "" and all(line.startswith("vbcs: warning: ") for line in lines[:-2]), err
    if rc == 2:
        assert lines[-2].startswith("vbcs: error: ") and len(lines[-2].splitlines()) == 1, err
        return "refused"
    assert len(lines) == 1 or lines[-2].startswith("vbcs: warning: "), err
    data = read_timeseries(out / "timeseries.csv")
    values = np.array(list(data.values()))
    assert values.shape[1] >= 2 and np.all(np.isfinite(values)), "non-finite results"
    summary = json.loads((out / "summary.json").read_text(), parse_constant=lambda c: math.nan)
    numbers = [v for v in _leaves(summary) if isinstance(v, float)]
    assert all(math.isfinite(v) for v in numbers), "non-finite summary"
    return "stepped"


def _leaves(x):
    if isinstance(x, dict):
        for v in x.values():
            yield from _leaves(v)
    elif isinstance(x, list):
        for v in x:
            yield from _leaves(v)
    else:
        yield x


def fuzz(tmp_path_factory, engine, n):
    seen = Counter()

    @fuzz_settings(n)
    @given(st.data())
    def one(data):
        model = data.draw(st.sampled_from(MODELS))
        script = {"fuzzed": lambda: data.draw(SCRIPTS), "quarter_car": QUARTER_CAR.read_text}.get(model, lambda: None)()
        blob = data.draw(scenario_bytes(model))
        sets = data.draw(st.lists(overrides(model), max_size=2))
        rc, err, out = attempt(tmp_path_factory.mktemp("fuzz"), blob, sets, model, script, engine)
        seen[check_outcome(rc, err, out)] += 1

    one()
    return seen


def test_fuzzed_runs_on_the_handcoded_engine(tmp_path_factory):
    seen = fuzz(tmp_path_factory, "handcoded", 400)
    # the fuzzer must reach the engine, not only the loader: a share of examples is stepped
    # (measured 17-25 %; the rest are refused, most by the loader)
    assert seen["stepped"] >= 0.1 * sum(seen.values()), seen


def test_fuzzed_runs_on_the_exudyn_engine(tmp_path_factory):
    seen = fuzz(tmp_path_factory, "exudyn", 200)
    assert seen["stepped"] >= 0.1 * sum(seen.values()), seen
