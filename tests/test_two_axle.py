"""Vehicles from scripts: the shipped two-axle car (pitch, attachment offsets, two axles) on both engines.

Physics: its static axle loads follow the lever rule, its bounce and pitch frequencies the
2-DOF formulas, and the step that :func:`~vbcs_mb.vehicle.matrices.suggested_dt` gives for
a stiff wheel is the one at which the two engines' contact forces agree.
"""

import json
import subprocess
import sys
import warnings

import numpy as np
import pytest
from conftest import ROOT

from vbcs_mb.cli import main
from vbcs_mb.constants import G
from vbcs_mb.crosscheck import step_hint
from vbcs_mb.engines import make_engine
from vbcs_mb.errors import VbcsWarning
from vbcs_mb.output import read_timeseries
from vbcs_mb.provenance import Provenance
from vbcs_mb.run import simulate
from vbcs_mb.scenario.loader import load
from vbcs_mb.vehicle.builder import VehicleBuilder
from vbcs_mb.vehicle.matrices import contact_frequencies, suggested_dt, vehicle_system

SCENARIO = ROOT / "scenarios/two_axle.toml"
M, J, M_AXLE, A, B, KF, KW = 12000.0, 1.2e5, 1200.0, 3.0, 4.5, 1.2e6, 2.0e7  # the scenario's values


def series(k):
    return k * KW / (k + KW)  # a suspension in series with its wheel spring


# the rear suspension that makes the series stiffnesses uncouple bounce and pitch: k'_f a = k'_r b
K_REAR = series(KF) * A / B * KW / (KW - series(KF) * A / B)


@pytest.fixture(scope="module")
def free_vibration(tmp_path_factory):
    """Both engines: the car crosses a 10 m span, then a 5 mm cosine bump on the rigid exit ground
    (x = 11..12 m) at 36 km/h, undamped suspensions; free vibration from t = 2 s (rear axle past)."""
    tmp = tmp_path_factory.mktemp("two_axle")
    x = np.arange(-10.0, 60.0, 0.05)
    r = np.where((x > 11) & (x < 12), 0.005 * (1 - np.cos(2 * np.pi * (x - 11))), 0.0)
    np.savetxt(tmp / "bump.csv", np.c_[x, r], delimiter=",", header="x,r", comments="")
    sets = ["bridge.span_length=10.0", "bridge.elements_per_span=10", "bridge.damping_ratio=0", "run.speed_kmh=36",
            "run.t_end=4.5", f'roughness.file="{tmp / "bump.csv"}"', "vehicle.c_front=0", "vehicle.c_rear=0",
            "run.dt=0.00025",  # 1 ms: the undamped 30 Hz span drifts 1.6 % at midspan (refused, vbcs_mb/accuracy.py)
            f"vehicle.k_rear={K_REAR}"]
    scenario = load(SCENARIO, sets)
    setup = scenario.to_setup()
    out = {}
    for engine in ("handcoded", "exudyn"):
        simulate(make_engine(engine, setup), tmp / engine, Provenance.of(scenario))
        out[engine] = read_timeseries(tmp / engine / "timeseries.csv")
    return out


def frequency(t, y):
    """Hz from the upward zero crossings (linearly interpolated) of a free vibration."""
    s = np.signbit(y)
    i = np.nonzero(s[:-1] & ~s[1:])[0]
    tc = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    return (len(tc) - 1) / (tc[-1] - tc[0])


def test_static_axle_loads_follow_the_lever_rule(free_vibration):
    front, rear = M * G * B / (A + B) + M_AXLE * G, M * G * A / (A + B) + M_AXLE * G  # 82404 N, 58860 N
    v = load(SCENARIO).to_setup().vehicle
    np.testing.assert_allclose(vehicle_system(v).static_loads, [front, rear], rtol=1e-12)
    for engine, d in free_vibration.items():  # at rest in equilibrium at t = 0 (Exudyn: static solve to 1e-6)
        np.testing.assert_allclose([d["contact1.force"][0], d["contact2.force"][0]], [front, rear], rtol=1e-6,
                                   err_msg=engine)


@pytest.mark.parametrize("engine", ["handcoded", "exudyn"])
def test_bounce_and_pitch_frequencies_are_the_2dof_values(free_vibration, engine):
    # uncoupled 2-DOF body on the series springs: bounce sqrt((k'_f + k'_r) / m), pitch
    # sqrt((k'_f a^2 + k'_r b^2) / J) -> 1.9957 Hz and 2.3188 Hz. Tolerance 0.1 %: the axles'
    # own inertia shifts the body modes by (f_body / f_axle)^2 ~ 1e-4 of the spring force, the
    # step's period error is (w dt)^2 / 24 ~ 1e-5; measured 0.011 % (bounce) and 0.03 % (pitch).
    bounce = np.sqrt((series(KF) + series(K_REAR)) / M) / (2 * np.pi)
    pitch = np.sqrt((series(KF) * A * A + series(K_REAR) * B * B) / J) / (2 * np.pi)
    d = free_vibration[engine]
    after = d["t"] > 2.0
    assert frequency(d["t"][after], d["car1.body.disp"][after]) == pytest.approx(bounce, rel=1e-3)
    assert frequency(d["t"][after], d["car1.body.pitch"][after]) == pytest.approx(pitch, rel=1e-3)
    assert np.ptp(d["car1.body.pitch"][after]) > 1e-4  # the bump did make it pitch (rad)


def test_contact_frequencies_of_the_two_axle_car():
    v = load(SCENARIO).to_setup().vehicle
    f = contact_frequencies(v)  # the axle (1200 kg) on its 2e7 N/m wheel spring, track held: 20.5 Hz
    assert f == pytest.approx({"contact1": np.sqrt(KW / M_AXLE) / (2 * np.pi)} | {"contact2": f["contact1"]})


def test_suggested_dt_keeps_the_phase_error_of_central_differences_below_its_budget():
    # central differences on w'' = -w^2 u: the step suggested for a 46 Hz wheel over 1.46 s must keep
    # the drift within 0.05 rad (its period is (w dt)^2 / 24 short); 5x that step must not
    v = load(SCENARIO, ["vehicle.k_wheel=1e8"]).to_setup().vehicle
    dt, name, f = suggested_dt(v, 1.4625)
    assert name == "contact1" and f == pytest.approx(np.sqrt(1e8 / M_AXLE) / (2 * np.pi))
    w = 2 * np.pi * f

    def drift(h):
        n = int(round(1.4625 / h))
        u = np.empty(n + 1)
        u[0], u[1] = 1.0, 1.0 - 0.5 * (w * h) ** 2  # Taylor start from rest at u = 1
        for k in range(1, n):
            u[k + 1] = (2 - (w * h) ** 2) * u[k] - u[k - 1]
        t = h * np.arange(n + 1)
        wd = np.arccos(1 - 0.5 * (w * h) ** 2) / h  # the discrete frequency, exact for this recurrence
        assert np.allclose(u, np.cos(wd * t), atol=1e-9)
        return (w - wd) * t[-1]

    assert abs(drift(dt)) == pytest.approx(0.05, rel=0.02)
    assert abs(drift(5 * dt)) > 1.0


def test_the_suggested_step_makes_the_engines_agree_on_stiff_wheels(tmp_path, capsys):
    # 1e8 N/m wheels: at dt = 1 ms the contact forces differ by 27 % RMSD (tolerance 10 %; measured
    # 27.0 % and 27.9 %), and `vbcs crosscheck` says which step resolves them; at the suggested 0.17 ms
    # they differ by 2.1 % (measured 2.09 % and 2.14 %: the step's drift and that of the bridge modes the
    # hand-coded engine drops, each held to 0.05 rad: vbcs_mb.engines.modes.contact_hz keeps 6 modes, to
    # 173 Hz; the static rule alone kept 3, to 58 Hz, and they differed by 16 %) and it says nothing more
    # (the tied wheels: under the default unilateral contact these axles hop off the rail ~114 times on class A,
    # and the hops need a far smaller step than the linear phase drift: between dt and dt / 2 the contact force
    # differs by 4.6 % at 0.17 ms and still 5.4 % at 0.085 ms, docs/vehicles.md)
    # (unverified runs: the step itself is compared; a verified run refines it until its own channels converge)
    sets = ["vehicle.k_wheel=1e8", "bridge.damping_ratio=0", "bridge.elements_per_span=10", 'contact.law="linear"',
            'run.verify="off"']
    setup = load(SCENARIO, sets).to_setup()
    dt, name, f = suggested_dt(setup.vehicle, setup.t_end)
    hint = f"{name} bounces at {f:.0f} Hz on its springs; run.dt <= {dt:.2g} s resolves it; try --set run.dt={dt:.2g}"
    assert hint.startswith("contact1 bounces at 46 Hz on its springs; run.dt <= 0.00017 s")
    rmsd = {}
    for step in (None, f"{dt:.2g}"):
        out = tmp_path / f"check-{step}"
        args = [a for s in sets + ([f"run.dt={step}"] if step else []) for a in ("--set", s)]
        rc = main(["crosscheck", str(SCENARIO), *args, "--out", str(out)])
        stdout = capsys.readouterr().out
        report = (out / "report.md").read_text()
        rmsd[step] = {r["channel"]: r["rmsd"] for r in json.loads((out / "summary.json").read_text())["rows"]}
        if step is None:
            assert rc == 1 and stdout.splitlines()[-1] == f"  {hint}"
            assert f"\n## Contact forces\n\n{hint.replace(name, f'`{name}`', 1)}.\n" in report
        else:
            assert rc == 0 and "bounces at" not in stdout + report
    assert rmsd[None]["contact1.force"] > 0.2 and rmsd[None]["contact2.force"] > 0.2
    assert rmsd[f"{dt:.2g}"]["contact1.force"] < 0.03 and rmsd[f"{dt:.2g}"]["contact2.force"] < 0.03


def test_the_hint_names_another_integrator_when_central_differences_cannot_take_the_step():
    # on every FE DOF (no modal cut-off) central differences need dt < 5 us: 0.17 ms would be refused
    sets = ["vehicle.k_wheel=1e8", "handcoded.modal_cutoff_hz=0"]
    hint = step_hint(load(SCENARIO, sets).to_setup())
    assert hint.endswith('try --set run.dt=0.00017; central differences would refuse that step here: also '
                         '--set handcoded.integrator="cr" (or "newmark")')
    assert step_hint(load(SCENARIO, sets[:1]).to_setup()).endswith("try --set run.dt=0.00017")  # "auto": it takes it
    assert step_hint(load(SCENARIO, sets + ['handcoded.integrator="cr"']).to_setup()).endswith("run.dt=0.00017")
    assert step_hint(load(SCENARIO, sets[:1] + ["run.dt=1e-4"]).to_setup()) is None  # already small enough


def test_the_two_axle_car_builds_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error", VbcsWarning)
        load(SCENARIO).to_setup()


def pitchless_car():
    b = VehicleBuilder("flat_car")
    body = b.body("car1.body", car=1, mass=40000.0)  # no inertia=: it cannot pitch
    for i, x in enumerate((4.0, -4.0), start=1):
        c = b.contact(f"contact{i}", car=1, x=x)
        b.spring_damper(f"car1.spring{i}", top=body, bottom=c, k=1e6)
    return b.build()


def test_the_builder_warns_about_a_pitchless_body_held_at_two_x():
    with pytest.warns(VbcsWarning) as w:
        pitchless_car()
    assert [str(x.message) for x in w] == [
        "vehicle 'flat_car': body 'car1.body' has no pitch inertia but is held at x = -4, 4 m: it only bounces, "
        "as if it could not pitch; give it inertia= to model its pitch"]


def test_the_cli_prints_the_warning_once(tmp_path):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "flat_car.py").write_text(
        "from vbcs_mb.vehicle.builder import VehicleBuilder\nPARAMETERS = {}\n\n\ndef build(p):\n"
        "    for _ in range(2):  # built twice: the same warning twice\n        b = VehicleBuilder('flat_car')\n"
        "        body = b.body('car1.body', car=1, mass=40000.0)\n"
        "        for i, x in enumerate((4.0, -4.0), start=1):\n"
        "            b.spring_damper(f's{i}', top=body, bottom=b.contact(f'contact{i}', car=1, x=x), k=1e6)\n"
        "        v = b.build()\n    return v\n")
    (tmp_path / "flat.toml").write_text('[vehicle]\nmodel = "flat_car"\n[run]\nt_end = 0.05\n')
    r = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "run", "flat.toml", "--out", "out"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ("vbcs: warning: vehicle 'flat_car': body 'car1.body' has no pitch inertia but is held at "
                        "x = -4, 4 m: it only bounces, as if it could not pitch; give it inertia= to model its pitch\n")
