"""The specimen's wheels in the hybrid test (docs/vehicles.md, docs/actuators.md): in the Eq. 15 virtual lab
they stand on the actuators' rail segments and lift off them as the fully numerical reference's lift off
the rail (the same flights, one actuator lag later); the servo-hydraulic lab model ties them to the
actuators, so where a wheel would pull its segment the test stops through the interlock machinery, with
the reason, and ramps down through the gate to the end."""

import json

import numpy as np
import pytest
from conftest import ROOT

from vbcs_mb import api
from vbcs_mb.hybrid.experiment import HybridStopped
from vbcs_mb.scenario.loader import load


@pytest.fixture(scope="module")
def bump(tmp_path_factory):
    """Case 1 over a 5 cm, 5.8 m bump: the sprung mass is thrown off it at 100 km/h (actuator rates < 1 m/s)."""
    d = tmp_path_factory.mktemp("bump")
    x = np.arange(-10.0, 60.0, 0.05)
    u = (x - 5.0) / 5.8
    r = np.where((u > 0) & (u < 1), 0.025 * (1 - np.cos(2 * np.pi * u)), 0.0)
    np.savetxt(d / "bump.csv", np.column_stack([x, r]), delimiter=",", header="x,r", comments="", fmt="%.9g")
    path = d / "bump.toml"
    path.write_text((ROOT / "scenarios" / "case1.toml").read_text())
    return path


def test_the_eq15_specimen_lifts_off_its_rail_segment_as_the_reference_off_the_rail(bump, tmp_path):
    r = api.hybrid(load(bump, ['roughness.file="bump.csv"']), "handcoded", out=tmp_path / "h")
    s = r.summary
    ref = json.loads((tmp_path / "h" / "reference" / "summary.json").read_text())
    ours, theirs = s["wheels"]["contact1"], ref["wheels"]["contact1"]
    assert s["status"] == "complete" and ours["separations"] == theirs["separations"] == 3
    assert np.min(r["contact1.force"]) == 0.0 and np.min(r["act1.force"]) == 0.0  # an open contact carries nothing
    lag = np.array([a[0] - b[0] for a, b in zip(ours["flights"], theirs["flights"])])
    assert np.all((lag > 0) & (lag < 0.03))  # s: the Eq. 15 actuator's lag, 15 ms
    for t_off, t_on, x_off, x_on in ours["flights"][:2]:  # positions from the numerical substructure's contact
        assert x_off == pytest.approx(100 / 3.6 * t_off, abs=1e-6) and x_on == pytest.approx(100 / 3.6 * t_on, abs=1e-6)
    assert s["separations"] == 3 and "warnings" not in s


def test_the_servo_hydraulic_lab_stops_safely_where_a_wheel_would_pull_its_segment(bump, tmp_path):
    with pytest.raises(HybridStopped) as err:
        api.hybrid(load(bump, ['roughness.file="bump.csv"', 'hybrid.actuator="servo_hydraulic"',
                                 # the stop's time was measured on the uncompensated loop
                                 'hybrid.compensation="none"', 'hybrid.plant_file=""']), "handcoded",
                   out=tmp_path / "h")
    s = err.value.result.summary
    assert s["status"] == "interrupted" and "the specimen's contact1 would pull its rail segment" in s["reason"]
    assert 0.34 < s["t_end"] < 0.36 and "hybrid.actuator = \"eq15\"" in s["reason"]
    assert s["hybrid"]["safe_ramp"]["completed"]  # the ramp through the gate went on to its end
