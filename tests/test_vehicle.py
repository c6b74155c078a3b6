"""Vehicle builder, presets and the linear vehicle equations."""

import numpy as np
import pytest
import scipy.linalg as sl
from conftest import ROOT, defaults
from hypothesis import given, settings
from hypothesis import strategies as st

from vbcs_mb.errors import ModelError
from vbcs_mb.vehicle.builder import VehicleBuilder
from vbcs_mb.vehicle.matrices import vehicle_system
from vbcs_mb.vehicle.models import find_model


def test_train_geometry_and_static_loads():
    p, build = defaults("train")
    v = build(p)
    x = np.array([c.x for c in v.contacts])
    assert len(x) == 80 and x[0] == 0.0
    np.testing.assert_allclose(np.diff(x), -1.5)  # docs/paper-readings.md: 1.5 m pitch, front to back
    assert [c.name for c in v.contacts[:2]] == ["contact1", "contact2"]
    s = vehicle_system(v)
    # (m_s / 16 + m_p / 4) g = 30.29 kN per contact (docs/paper-readings.md), exact for this determinate layout
    np.testing.assert_allclose(s.static_loads, (44600 / 16 + 1200 / 4) * 9.81, rtol=1e-12)
    assert s.n == 5 * 10 + 4  # bounce + pitch of body and 4 bogies per car; x of cars 2..5


def test_sdof_frequency():
    p, build = defaults("sdof")
    s = vehicle_system(build(p))
    f = np.sqrt(s.K[0, 0] / s.M[0, 0]) / (2 * np.pi)
    assert f == pytest.approx(2.65, abs=0.005)  # docs/paper-readings.md: 2.65 Hz


def test_train_body_bounce_frequency():
    # body bounce on 8 secondary springs (bogies 20x stiffer, so within ~1 % of sqrt(8 k_s / m_s) with the
    # series correction) and body pitch on the same springs at l = +-1.5 .. +-10.5 m (sum l^2 = 378 m^2)
    p, build = defaults("train")
    p["cars"] = 1
    s = vehicle_system(build(p))
    vert = [i for i, n in enumerate(s.dof_names) if not n.endswith(".x")]
    lam = sl.eigh(s.K[np.ix_(vert, vert)], s.M[np.ix_(vert, vert)], eigvals_only=True)
    series = 1 - 8 * 4.6e5 / (16 * 1.125e7)
    f_bounce = np.sqrt(8 * 4.6e5 / 44600 * series) / (2 * np.pi)
    f_pitch = np.sqrt(4.6e5 * 378.0 / 2.54e6 * series) / (2 * np.pi)
    np.testing.assert_allclose(np.sqrt(lam[:2]) / (2 * np.pi), sorted([f_bounce, f_pitch]), rtol=0.01)


def test_pitch_moment_arm_counts():
    # a body pitched by theta moves a point l ahead by l theta: K_theta,theta = sum k l^2
    b = VehicleBuilder()
    body = b.body("car1.body", 1, 1000.0, 500.0)
    for i, l in enumerate((-2.0, 2.0), start=1):
        c = b.contact(f"contact{i}", 1, l)
        b.spring_damper(f"s{i}", body, c, k=1e5, top_offset=l)
    s = vehicle_system(b.build())
    assert s.K.tolist() == [[2e5, 0.0], [0.0, 2 * 1e5 * 4.0]]
    np.testing.assert_allclose(s.static_loads, 1000 * 9.81 / 2)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda b: None, "vehicle 'vehicle' has no wheel contacts"),
        (lambda b: (b.contact("c", 1, 0.0), b.body("b", 1, 10.0), b.spring_damper("s", "b", "x", 1.0)),
         "spring-damper 's': bottom 'x' is neither a body nor a contact"),
        (lambda b: (b.contact("c", 1, 0.0), b.body("b", 1, 10.0), b.spring_damper("s", "b", "c", 1.0, top_offset=1.0)),
         "spring-damper 's' attaches 1.0 m off the centre of 'b', which has no pitch inertia"),
        (lambda b: (b.contact("c", 1, 0.0), b.body("b", 1, 10.0)), "body 'b' is attached to nothing"),
        (lambda b: (b.contact("c", 2, 0.0),), "vehicle 'vehicle': cars must be numbered 1..N, got [2]"),
    ],
)
def test_builder_errors(make, message):
    b = VehicleBuilder()
    make(b)
    with pytest.raises(ModelError) as e:
        b.build()
    assert str(e.value) == message


def test_model_scripts_build():
    dirs = [ROOT / "models"]
    for name in ("quarter_car", "train_short_bogies", "train", "sdof", "moving_force"):
        m = find_model(name, dirs)
        v = m.build({k: p.default for k, p in m.parameters.items()})
        assert v.contacts and vehicle_system(v).static_loads.min() > 0
    q = find_model("quarter_car", dirs)
    v = q.build({k: p.default for k, p in q.parameters.items()})
    assert vehicle_system(v).static_loads[0] == pytest.approx((5000 + 750) * 9.81)
    short = find_model("train_short_bogies", dirs)
    v = short.build({k: p.default for k, p in short.parameters.items()})
    assert len(v.contacts) == 48 and v.contacts[0].x - v.contacts[1].x == pytest.approx(1.2)


def test_split_off_a_carriage():
    p, build = defaults("train")
    rest, own = build(p).without_car(3)
    assert len(rest.contacts) == 80 and len(own.contacts) == 16
    assert {b.car for b in own.bodies} == {3} and 3 not in {b.car for b in rest.bodies}
    assert all(c.load == 0 for c in rest.contacts if c.car == 3)


def _dense_k_c(v):
    """K and C as sums of dense outer products, spring by spring then coupler by coupler (the definition)."""
    from vbcs_mb.vehicle.matrices import dof_index, point_row

    idx = dof_index(v)
    n = len(idx)
    K, C = np.zeros((n, n)), np.zeros((n, n))
    for s in v.springs:
        r = point_row(idx, n, s.top, s.top_offset) - point_row(idx, n, s.bottom, s.bottom_offset)
        K += s.k * np.outer(r, r)
        C += s.c * np.outer(r, r)
    for k in v.couplers:
        r = np.zeros(n)
        for car, sign in ((k.front_car, 1.0), (k.rear_car, -1.0)):
            if (f"car{car}", "x") in idx:
                r[idx[(f"car{car}", "x")]] = sign
        K += k.k * np.outer(r, r)
        C += k.c * np.outer(r, r)
    return K, C


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(1, 3), st.lists(st.integers(-12, 12), min_size=2, max_size=2, unique=True),
       st.lists(st.integers(-8, 8), min_size=2, max_size=4, unique=True), st.floats(1e3, 1e8),
       st.one_of(st.just(0.0), st.floats(1.0, 1e6)), st.one_of(st.just(0.0), st.floats(1.0, 1e5)))
def test_vehicle_matrices_are_the_dense_sums_to_the_bit(cars, secondary, primary, k_p, c_s, coupler_c):
    # the matrices are accumulated over each spring's nonzeros only: the same doubles as the dense sums
    p, build = defaults("train")
    p.update(cars=cars, secondary_offsets=[x / 4 for x in secondary], primary_offsets=[x / 4 for x in primary],
             k_p=k_p, c_s=c_s, coupler_c=coupler_c)  # offsets of 0 among them (a point at a body's centre)
    v = build(p)
    s = vehicle_system.__wrapped__(v)  # not a remembered one
    K, C = _dense_k_c(v)
    assert s.K.tobytes() == K.tobytes() and s.C.tobytes() == C.tobytes()


@pytest.mark.parametrize("value, message", [
    (float("nan"), "a finite number"), (2e30, "a number of magnitude at most 1e+30"),
    (-1e-31, "0 or a number of magnitude at least 1e-30"), (float("-inf"), "a finite number")])
def test_builder_refuses_an_unusable_number_and_a_duplicate_name(value, message):
    b = VehicleBuilder()
    b.contact("c", 1, 0.0)
    b.body("b", 1, 10.0)
    b.spring_damper("s", "b", "c", 1.0, c=value)
    with pytest.raises(ModelError) as e:
        b.build()
    assert str(e.value) == f"spring-damper 's': c must be {message}, got {value}"
    b = VehicleBuilder()
    b.contact("c", 1, 0.0)
    b.body("b", 1, 10.0, size=(1.0, value))
    with pytest.raises(ModelError) as e:
        b.build()
    assert str(e.value) == f"body 'b': size must be {message}, got (1.0, {value})"
    b = VehicleBuilder()
    b.contact("s", 1, 0.0)
    b.body("b", 1, 10.0)
    b.spring_damper("s", "b", "s", 1.0)
    b.spring_damper("b", "b", "s", 1.0)
    with pytest.raises(ModelError) as e:
        b.build()
    assert str(e.value) == "vehicle 'vehicle': duplicate part name 'b'"


def test_a_built_vehicle_is_normalised_as_it_is():
    # normalised() of what the builder built returns it (checked already): the same values a rebuild gives
    from vbcs_mb.vehicle import builder

    p, build = defaults("train")
    v = build(p)
    assert builder.normalised(v) is v
    b = VehicleBuilder(v.name, list(v.bodies), list(v.contacts), list(v.springs), list(v.couplers))
    assert b.build_checked() == v  # what the full normalisation gives
    hand = builder.Vehicle(v.bodies, v.contacts, v.springs, v.couplers, v.name)  # equal, not the builder's
    assert builder.normalised(hand) == v and builder.normalised(hand) is not hand
