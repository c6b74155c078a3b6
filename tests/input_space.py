"""Solution verification over the input space: random set-ups, every engine's verified run
against the truth, right or refused.

A set-up (:class:`Draw`) is a bridge of 1 to 5 spans of the Case 1 section (25 m, 2303 kg/m,
8.323e9 N m^2), separate or continuous, damping 0 to 5 %, 10 to 100 elements per span; a
vehicle (``moving_force``, ``sdof``, ``quarter_car`` or ``train`` with 1 to 5 cars; the sdof's
and the quarter car's suspension damped at zeta_v 0 to 0.30); a speed of 20 to 420 km/h, dt of
0.25 to 5 ms; roughness none, ISO classes A to D (seeded) or a file (a class B or C profile
tabulated every 25 to 100 mm); ``run.tolerance`` 0.5 or 2 %; the contact law unilateral (the
default: rough tracks at speed lift wheels off) or linear. Each is run as
:func:`vbcs_mb.verified.run` does for ``vbcs run`` (``run.verify = "on"``) on every integrator
of the hand-coded engine and on the Exudyn engine, and :func:`outcome` sorts the result:

- ``refused``: a :class:`~vbcs_mb.errors.VbcsError` of one line (the loader, the pre-check,
  or the verification beyond its budget);
- ``complete`` (accepted): the run's true error on every channel the verification reports
  (:func:`vbcs_mb.verification.channels`) against a run of the same engine at a quarter of
  the reported run's step (``true``), and its midspan displacement against the independent
  modal solution (``rmsd``, :mod:`modal_reference`), both Eq. 17 in percent; each must be
  within ``run.tolerance`` (the reference also sees the modelling error: the modal cut-off,
  the FE mesh);
- anything else (a divergence, a failure, a traceback, a non-finite or absurd summary) is a
  defect, and :func:`check` raises AssertionError on it and on an accepted run out of tolerance.

The reference of a unilateral draw is :mod:`flight_reference` (the modal one with event-located
lift-off and landing: the same solution wherever every wheel stays on).

The run is cut at :data:`T_CAP` seconds of simulated time (the whole crossing and its tail
when shorter), which bounds the cost of a draw. The reference keeps the modes up to 1.25 times
the highest frequency the excitation holds (:func:`reference_modes`), integrated by RK45 at rtol 1e-8.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "input_space.toml"  # never written: names the models/ folder and relative files
T_CAP = 1.5  # s of simulated time per draw
TOLERANCES = (0.5, 2.0)  # %: run.tolerance
FINER = 4  # the truth of every channel: the same engine at a quarter of the reported run's step
ENGINES = (("handcoded", "central_difference"), ("handcoded", "cr"), ("handcoded", "newmark"), ("exudyn", None))
MODELS = ("moving_force", "sdof", "quarter_car", "train")
ROUGHNESS = ("none", "A", "B", "C", "D", "file")
LAWS = ("unilateral", "linear")
SPAN = dict(span_length=25.0, mass_per_length=2303.0, EI=8.323e9)


@dataclass(frozen=True)
class Draw:
    spans: int
    continuous: bool
    damping: float
    elements: int
    model: str
    cars: int
    speed_kmh: float
    dt: float
    roughness: str
    seed: int
    zeta_v: float = 0.0  # the suspension's damping ratio (sdof, quarter car)
    spacing: float = 0.1  # m, a file profile's point spacing
    tolerance: float = 0.5  # %, run.tolerance
    law: str = "unilateral"

    def label(self) -> str:
        kind = "continuous" if self.continuous and self.spans > 1 else "separate"
        veh = f"train x{self.cars}" if self.model == "train" else self.model
        if self.model in ("sdof", "quarter_car"):
            veh += f" zeta_v {self.zeta_v:.2f}"
        rough = f"file at {self.spacing * 1e3:.0f} mm" if self.roughness == "file" else self.roughness
        return (f"{self.spans} {kind} span(s), z {self.damping:.3f}, {self.elements} el/span, {veh}, "
                f"{self.speed_kmh:.0f} km/h, dt {self.dt * 1e3:.3g} ms, roughness {rough}, tol {self.tolerance:g} %, "
                f"{self.law} contact")


RANGES = dict(spans=(1, 5), damping=(0.0, 0.05), elements=(10, 100), cars=(1, 5), speed_kmh=(20.0, 420.0),
              dt=(2.5e-4, 5e-3), seed=(0, 2**16), zeta_v=(0.0, 0.30), spacing=(0.025, 0.1))
#: CI's share: the same space with the sizes that set a draw's cost narrowed (1-2 spans of 10-30 elements, trains
#: of 1-2 cars, a first step of 1-5 ms: the verification still refines to 0.25 ms and below where it must);
#: every model, speed, damping, roughness and tolerance as in RANGES
CI_RANGES = {**RANGES, "spans": (1, 2), "elements": (10, 30), "cars": (1, 2), "dt": (1e-3, 5e-3)}


def draws(ranges=None):
    """The hypothesis strategy of set-ups over ``ranges`` (default RANGES; the property test: hypothesis
    favours edges and small values)."""
    from hypothesis import strategies as st

    R = ranges or RANGES
    return st.builds(
        Draw,
        spans=st.integers(*R["spans"]), continuous=st.booleans(), damping=st.floats(*R["damping"]),
        elements=st.integers(*R["elements"]), model=st.sampled_from(MODELS), cars=st.integers(*R["cars"]),
        speed_kmh=st.floats(*R["speed_kmh"]), dt=st.floats(*R["dt"]), roughness=st.sampled_from(ROUGHNESS),
        seed=st.integers(*R["seed"]), zeta_v=st.floats(*R["zeta_v"]), spacing=st.floats(*R["spacing"]),
        tolerance=st.sampled_from(TOLERANCES), law=st.sampled_from(LAWS))


def uniform_draws(n: int, seed: int):
    """n independent set-ups, every input uniform over its range (the accuracy table)."""
    rng, R = np.random.default_rng(seed), RANGES
    for _ in range(n):
        yield Draw(int(rng.integers(R["spans"][0], R["spans"][1] + 1)), bool(rng.integers(2)),
                   float(rng.uniform(*R["damping"])), int(rng.integers(R["elements"][0], R["elements"][1] + 1)),
                   str(rng.choice(MODELS)), int(rng.integers(R["cars"][0], R["cars"][1] + 1)),
                   float(rng.uniform(*R["speed_kmh"])), float(rng.uniform(*R["dt"])), str(rng.choice(ROUGHNESS)),
                   int(rng.integers(*R["seed"])), float(rng.uniform(*R["zeta_v"])),
                   float(rng.uniform(*R["spacing"])), float(rng.choice(TOLERANCES)), str(rng.choice(LAWS)))


def roughness_file(folder: Path, seed: int, spacing: float = 0.1) -> Path:
    """A class B (even seeds) or C (odd) profile tabulated every ``spacing`` m over the whole track of any draw."""
    from vbcs_mb.roughness import ISO_CLASSES, HarmonicProfile

    path = Path(folder) / f"profile-{seed}-{spacing:.4f}.csv"
    if not path.exists():
        x = np.arange(-140.0, 420.0, spacing)
        r = HarmonicProfile.generate(ISO_CLASSES["C" if seed % 2 else "B"], seed)(x)
        np.savetxt(path, np.column_stack([x, r]), delimiter=",", header="x,r", comments="", fmt="%.9g")
    return path


def suspension(d: Draw) -> str:
    """The drawn suspension damping (zeta_v) as the model's damper: c = 2 zeta_v sqrt(k m)."""
    if d.model == "sdof":
        return f"\nc = {2 * d.zeta_v * math.sqrt(1.595e6 * 5750.0)!r}"
    if d.model == "quarter_car":
        return f"\nc_suspension = {2 * d.zeta_v * math.sqrt(1.6e6 * 5000.0)!r}"
    return ""


def scenario_text(d: Draw, folder: Path, integrator: str = "central_difference") -> str:
    rough = {"none": 'class = "none"', "file": f'file = "{roughness_file(folder, d.seed, d.spacing).as_posix()}"'}.get(
        d.roughness, f'class = "{d.roughness}"\nseed = {d.seed}')
    vehicle = f'model = "{d.model}"' + (f"\ncars = {d.cars}" if d.model == "train" else "") + suspension(d)
    return f"""[bridge]
spans = {d.spans}
span_length = {SPAN["span_length"]}
mass_per_length = {SPAN["mass_per_length"]}
EI = {SPAN["EI"]}
damping_ratio = {d.damping!r}
elements_per_span = {d.elements}
continuous = {"true" if d.continuous else "false"}
[vehicle]
{vehicle}
[run]
speed_kmh = {d.speed_kmh!r}
dt = {d.dt!r}
tolerance = {d.tolerance!r}
[roughness]
{rough}
[contact]
law = "{d.law}"
[handcoded]
integrator = "{integrator}"
"""


def load(d: Draw, folder: Path, integrator: str = "central_difference"):
    """The draw as a scenario, cut at T_CAP."""
    from vbcs_mb.scenario.loader import load_text

    sc = load_text(scenario_text(d, folder, integrator), SCENARIO)
    full = sc.to_setup().t_end
    return load_text(scenario_text(d, folder, integrator), SCENARIO, [f"run.t_end={T_CAP!r}"]) if full > T_CAP else sc


def reference_modes(setup) -> int:
    """Modes per span of the reference: up to 1.25 x the highest frequency the excitation holds
    (the roughness' top v n_upper, at least 300 Hz), 4..40. Modes above it (an engine may keep
    them: the hand-coded one to 1 / (4 dt)) carry a static share of the midspan deflection
    of ~1 / (6 N^3) (N >= 9: < 2.5e-4) and are not excited."""
    f1 = setup.bridge.frequency(1)
    n_upper = 2.83
    top = 1.25 * max(setup.speed * n_upper, 300.0)
    return int(np.clip(math.ceil(math.sqrt(top / f1)), 4, 40))


class FineProfile:
    """A harmonic profile's r and r' on a 2 mm grid, cubic Hermite in between: relative error
    (2 pi dx / lambda)^4 / 384 = 4e-9 in r at the shortest wavelength (0.35 m), ~1e-6 in r'.
    1024 harmonics at every contact cost the reference ~1 ms per right-hand side; this, ~20 us."""

    def __init__(self, profile, x_min, x_max, dx=2e-3):
        self.x0, self.dx = x_min, dx
        x = x_min + dx * np.arange(int(np.ceil((x_max - x_min) / dx)) + 2)
        self.r, self.rx = (np.asarray(a, dtype=float) for a in profile.evaluate(x))

    def evaluate(self, x):
        s = (np.asarray(x, dtype=float) - self.x0) / self.dx
        k = np.clip(np.floor(s).astype(int), 0, self.r.size - 2)
        u = np.clip(s - k, 0.0, 1.0)
        r0, r1, d0, d1 = self.r[k], self.r[k + 1], self.rx[k] * self.dx, self.rx[k + 1] * self.dx
        u2, u3 = u * u, u * u * u
        r = (1 - 3 * u2 + 2 * u3) * r0 + (u - 2 * u2 + u3) * d0 + (3 * u2 - 2 * u3) * r1 + (u3 - u2) * d1
        rx = ((-6 * u + 6 * u2) * (r0 - r1) + (1 - 4 * u + 3 * u2) * d0 + (3 * u2 - 2 * u) * d1) / self.dx
        return r, rx

    def __call__(self, x):
        return self.evaluate(x)[0]

    def slope(self, x):
        return self.evaluate(x)[1]


def reference(setup, t):
    """The independent modal solution sampled at the times t (RK45 at rtol 1e-8: on these
    problems faster than DOP853, whose high order gains nothing at the kinks of a tabulated
    profile and the stiff top modes of a damped bridge; agreement between the two ~1e-9)."""
    from vbcs_mb.roughness import HarmonicProfile

    if setup.contact_law == "linear":
        from modal_reference import solve
    else:
        from flight_reference import solve

    prof = setup.profile
    if isinstance(prof, HarmonicProfile):
        prof = FineProfile(prof, -setup.vehicle.length - 2.0, setup.bridge.length + setup.speed * float(t[-1]) + 2.0)
    return solve(setup.vehicle, setup.bridge, setup.speed, prof, t, modes=reference_modes(setup),
                 method="RK45", rtol=1e-8)


@dataclass
class Row:
    """One engine on one draw (errors in percent, Eq. 17)."""

    engine: str
    integrator: str | None
    status: str  # complete | refused | defect
    rmsd: float | None = None  # midspan displacement against the modal reference (worst loaded span)
    true: float | None = None  # the largest true error over the verified channels (against a finer run)
    true_channel: str | None = None
    estimate: float | None = None  # the run's own estimate of the governing channel
    estimate_there: float | None = None  # the run's estimate of true_channel
    runs: int = 0
    dt_reported: float | None = None
    cost: float | None = None  # wall time of all the runs / that of the first (the unverified run)
    unnecessary: bool | None = None  # a refusal whose would-be result was within tolerance
    message: str | None = None
    wall: float = 0.0


def midspan_rmsd(result, ref, spans: int) -> float:
    """Largest midspan-displacement RMSD over the spans that carry load (reference peak >= 1/4 of the largest)."""
    from vbcs_mb.metrics import rmsd

    peaks = [np.abs(ref[f"span{j}.mid.disp"]).max() for j in range(1, spans + 1)]
    return max(rmsd(result[f"span{j}.mid.disp"], ref[f"span{j}.mid.disp"])
               for j in range(1, spans + 1) if peaks[j - 1] >= 0.25 * max(peaks))


def true_errors(setup, engine: str, res, out_dt: float, h: float) -> dict:
    """{channel: % error} of ``res`` (rows on out_dt) against the same engine at h / FINER (same model)."""
    from dataclasses import replace

    import vbcs_mb.verification as vf
    from vbcs_mb.engines import make_engine
    from vbcs_mb.run import simulate

    eng = make_engine(engine, replace(setup, dt=h / FINER, verify="level"))
    try:
        fine = simulate(eng, None, analyse=False)
    finally:
        eng.close()
    stride = int(round(out_dt / (h / FINER)))
    n = min(len(res.channels["t"]) - 1, (len(fine.channels["t"]) - 1) // stride)  # rounding of t_end / dt
    res = replace(res, channels=vf.on_grid(res.channels, 1, n))
    A, B = vf.reported(setup, res, out_dt), vf.compared_run(setup, fine.channels, h / FINER, stride, n)
    return {k: vf._rel(A[k] - B[k], float(np.linalg.norm(B[k]))) for k in A}


def run_one(d: Draw, folder: Path, engine: str, integrator: str | None, judge_refusals: bool = True):
    """(Row, result or None) of one engine on one draw, verified as ``vbcs run`` does; never raises on a
    toolkit error. ``judge_refusals``: measure whether a verification's refusal was unnecessary (its finest
    run against one at a quarter of its step: the costliest run of a draw, for the table only)."""
    import time

    import vbcs_mb.verification as vf
    from vbcs_mb import verified
    from vbcs_mb.errors import VbcsError
    from vbcs_mb.provenance import Provenance

    t0 = time.perf_counter()
    try:
        sc = load(d, folder, integrator or "central_difference")
        setup = sc.to_setup()
    except VbcsError as e:
        return Row(engine, integrator, "refused", message=str(e), wall=time.perf_counter() - t0), None
    try:
        res = verified.run(setup, engine, Provenance.of(sc))
    except verified.VerificationRefused as e:
        row = Row(engine, integrator, "refused", message=str(e), wall=time.perf_counter() - t0)
        if judge_refusals:
            h, fin = e.finest
            tru = true_errors(setup, engine, fin, h, h)
            row.unnecessary = max(tru.values()) <= d.tolerance
        return row, None
    except VbcsError as e:
        from vbcs_mb.errors import DivergedError, RunFailed

        if isinstance(e, (DivergedError, RunFailed)):  # after the first step: never acceptable
            return Row(engine, integrator, "defect", message=f"{type(e).__name__}: {e}",
                       wall=time.perf_counter() - t0), None
        return Row(engine, integrator, "refused", message=str(e), wall=time.perf_counter() - t0), None
    v = res.summary["verification"]
    row = Row(engine, integrator, res.status, estimate=v["governing"]["error"], runs=v["runs"],
              dt_reported=v["dt_reported"], wall=time.perf_counter() - t0)
    runs = res.summary["timing"]["runs"]
    row.cost = sum(r["wall_time"] for r in runs) / max(runs[0]["wall_time"], 1e-9)
    tru = true_errors(setup, engine, res, res.summary["dt"], v["dt_reported"])
    # an advisory channel (the raw acceleration's peak) is not judged, but never silent: whenever its true error is
    # above the tolerance the run must carry its warning (verification.advisories); the judged channels as before
    for name in [k for k in tru if vf.advisory(k)]:
        if tru[name] > d.tolerance and not any(name in w for w in res.summary.get("warnings") or []):
            row.status, row.message = "defect", f"{name} {tru[name]:.3g} % off without a warning"
        del tru[name]
    row.true_channel = max(tru, key=tru.get)
    row.true, row.estimate_there = tru[row.true_channel], v["channels"][row.true_channel]["error"]
    return row, res


def outcome(d: Draw, folder: Path, engines=ENGINES, judge_refusals: bool = True) -> list:
    """Rows for every engine on one draw (the reference computed once, if any engine completed),
    with one BLAS thread: on this loaded 2-core machine OpenBLAS' threads make the small products
    of a step (a harmonic profile at the contacts) 10-300x slower."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # not a dependency: only slower without it
        from contextlib import nullcontext as threadpool_limits
    with threadpool_limits(1):
        return _outcome(d, folder, engines, judge_refusals)


def _outcome(d: Draw, folder: Path, engines, judge_refusals: bool) -> list:
    rows, results = [], []
    for engine, integrator in engines:
        row, res = run_one(d, folder, engine, integrator, judge_refusals)
        rows.append(row)
        results.append(res)
    done = [r for r in results if r is not None]
    if done:
        setup = load(d, folder).to_setup()
        refs = {}  # by time grid (an engine's pre-check can start it on a finer one)
        for row, res in zip(rows, results):
            if res is None:
                continue
            key = (len(res.t), float(res.t[-1]))
            if key not in refs:
                refs[key] = reference(setup, res.t)
            ref = refs[key]
            bad = _absurd(res)
            if bad:
                row.status, row.message = "defect", bad
            elif row.status == "defect":  # found by run_one (an advisory channel off without its warning)
                continue
            elif row.status == "complete":
                row.rmsd = 100.0 * midspan_rmsd(res, ref, setup.bridge.spans)
            else:
                row.status, row.message = "defect", f"status {row.status}: {res.summary.get('reason')}"
    return rows


def outside(row, tolerance: float) -> bool:
    """An accepted run whose true error (any channel) or midspan error against the reference is beyond tolerance."""
    return row.status == "complete" and (row.true > tolerance or row.rmsd > tolerance)


def _absurd(res) -> str | None:
    """Why a finished run's result cannot be right (non-finite channels, a summary that is not strict JSON)."""
    for name, x in res.channels.items():
        if not np.all(np.isfinite(x)):
            return f"{name} is not finite"
    try:
        json.dumps(res.summary, allow_nan=False, default=float)
    except ValueError as e:
        return f"summary is not strict JSON: {e}"
    return None


def check(d: Draw, folder: Path, engines=ENGINES) -> list:
    """:func:`outcome`, asserting the property: refused in one line, or accepted and within run.tolerance on
    every channel (the true error) and on the midspan displacement against the independent reference
    (refusals are not judged: whether one was necessary is the table's figure, not the property)."""
    rows = outcome(d, folder, engines, judge_refusals=False)
    for r in rows:
        what = f"{r.engine}/{r.integrator or '-'} on {d.label()}"
        assert r.status in ("complete", "refused"), f"{what}: {r.message}"
        if r.status == "refused":
            assert "\n" not in r.message and r.message, f"{what}: refusal is not one line: {r.message!r}"
        else:
            assert r.true <= d.tolerance, (f"{what}: accepted with {r.true_channel} {r.true:.3g} % off (estimated "
                                           f"{r.estimate_there:.3g} %) > run.tolerance {d.tolerance:g} %")
            assert r.rmsd <= d.tolerance, f"{what}: midspan RMSD {r.rmsd:.3g} % against the reference > {d.tolerance:g} %"
    return rows


def record(d: Draw, rows) -> dict:
    return {"draw": asdict(d), "rows": [asdict(r) for r in rows]}
