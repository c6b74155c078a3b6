"""The plots' axes at the 1600 x 1000 window the blueprint is laid out for: at least three labelled ticks on
every time axis (columns by the test's duration) and on every value axis (explicit ranges around the data,
vbcs_mb/record/axes.py), checked against rerun's labelling rule (powers of ten, labels a minimum distance
apart) counted tick by tick."""

import math

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from vbcs_mb.engines.base import channel_names
from vbcs_mb.record import Layout
from vbcs_mb.record.axes import PLOT_MARGIN, TICK_PX, TIME_PAD, TIME_PX, time_labels, value_range
from vbcs_mb.record.blueprint import OPS_SHARE, WIDTH, blueprint
from vbcs_mb.record.channels import ACC30, EN_LIMITS
from vbcs_mb.scenario.loader import load


def labelled_ticks(lo, hi, height, gap=TICK_PX):
    """The most multiples of one power of ten inside (lo, hi) that are ``gap`` px apart or more, counted."""
    best = 0
    for e in range(-9, 10):
        d = 10.0 ** e
        if d * height / (hi - lo) >= gap:
            best = max(best, sum(1 for k in range(math.ceil(lo / d), math.floor(hi / d) + 1) if lo < k * d < hi))
    return best


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e4, 1e4), st.floats(1e-4, 1e4), st.floats(150.0, 600.0))
def test_a_value_range_holds_the_data_and_three_labelled_ticks(lo, span, height):
    hi = lo + span
    a, b = value_range(lo, hi, height)
    assert a < lo and b > hi and math.isclose(a + b, lo + hi, rel_tol=1e-9, abs_tol=1e-9 * span)
    assert labelled_ticks(a, b, height) >= 3
    # and it is not wider than it must be: the data's padded span, or 3.3 ticks of the decade it labels
    d = 10.0 ** math.ceil(math.log10(1.08 * span / (height / TICK_PX)) - 1e-12)
    assert b - a <= max(1.08 * span, 3.3 * d) * (1 + 1e-9) + 1e-12 * (abs(a) + abs(b))


def test_no_data_leaves_rerun_its_own_range():
    assert value_range(np.inf, -np.inf) is None and value_range(np.nan, 1.0) is None
    a, b = value_range(2.0, 2.0)  # a constant: a range around it
    assert a < 2.0 < b


def test_time_labels_follow_rerun_s_decades():
    # Case 1 (1.21 s) in a third of 1600 px: 100 ms ticks 35 px apart, unlabelled -> +0s, +1s only
    assert time_labels(1.21, WIDTH / 3) == 2
    assert time_labels(1.21, WIDTH / 2) == 13  # 100 ms ticks 63 px apart
    assert time_labels(5.79, WIDTH / 3) == 6
    for t_end, width in [(0.4, 300.0), (1.21, 800.0), (44.0, 533.0), (5.79, 432.0)]:
        n = time_labels(t_end, width)
        step = next(s for s in (1e-3, 1e-2, 0.1, 1.0, 10.0, 60.0) if s * (width - PLOT_MARGIN) / t_end >= TIME_PX)
        assert n == math.floor(t_end / step + 1e-9) + 1


def hybrid_layout(case, overrides=()):
    setup = load(ROOT / "scenarios" / f"{case}.toml", list(overrides)).to_setup()
    car = {"case1": 1, "case2": 3}[case]
    acts = [f"act{j}" for j in range(1, 2 if case == "case1" else 11)]
    names = list(channel_names(setup)) + [f"{a}.{q}" for a in acts for q in ("target", "cmd", "meas", "force")]
    return Layout(setup, names, specimen_car=car)


def time_series(c):
    if type(c).__name__ == "TimeSeriesView":
        return [c]
    return [v for x in getattr(c, "contents", None) or [] for v in time_series(x)]


@pytest.mark.parametrize("case, columns", [("case1", 2), ("case2", 3)])
@pytest.mark.parametrize("live", [False, True])
def test_every_plot_is_wide_enough_for_its_time_axis_and_has_a_value_range(case, columns, live):
    L = hybrid_layout(case)
    ranges = {s.entity: (-1.0, 2.0) for s in L.series} | {ACC30: (-0.5, 0.5), EN_LIMITS: (-5.0, 5.0)}
    ranges |= {f"live/band/{a}": (-20.0, 20.0) for a, *_ in L.monitors}
    top, bottom = blueprint(L, live=live, ranges=ranges).root_container.contents
    assert len(bottom.contents) == columns  # Case 1's 1.21 s needs half the width for its 100 ms labels
    span = float(L.setup.t_end) * (1 + TIME_PAD)  # the time axes' range (the EN lines' end, writer.py)
    plots = time_series(bottom)
    assert len(plots) >= 6
    for p in plots:
        assert time_labels(span, WIDTH / columns) >= 3, p.name
        assert p.properties["TimeAxis"].link.as_arrow_array().to_pylist() == [2]  # LinkToGlobal
        lo, hi = p.properties["ScalarAxis"].range.as_arrow_array().to_pylist()[0]
        assert labelled_ticks(lo, hi, 280.0) >= 3, p.name
    margins = [p for p in time_series(top) if "margins" in str(p.name)]
    assert len(margins) == live
    if live:  # its own column beside the status where that labels its time axis three times, else a tab
        own = any(type(c).__name__ == "TimeSeriesView" for c in top.contents)
        assert own == (time_labels(span, WIDTH * OPS_SHARE) >= 3) == (case == "case2")


def test_without_ranges_rerun_picks_its_own():
    L = hybrid_layout("case2")
    _, bottom = blueprint(L).root_container.contents
    assert all("ScalarAxis" not in p.properties for p in time_series(bottom))


def test_a_live_view_without_actuators_has_the_status_beside_the_scene():
    setup = load(ROOT / "scenarios/case1.toml", ["run.t_end=0.1"]).to_setup()
    top, _ = blueprint(Layout(setup, channel_names(setup)), live=True, ranges={}).root_container.contents
    assert [type(c).__name__ for c in top.contents] == ["Tabs", "TextDocumentView"]
