"""The blueprint a recording opens with (rerun-sdk 0.46), laid out for a 1600 x 1000 window.

Top row: the side view of the whole train and bridge, with a close-up of one car beside it (the
notes stored in the file are its second tab); in a live view the operator's test status and
interlock margins take that place and the close-up becomes the side view's second tab. Bottom
row: the bridge, the vehicle, and in a hybrid test one tab per actuator, two plots per column,
further plots as tabs; three columns only where a third of the width still labels the test's time
axis three times (:func:`~vbcs_mb.record.axes.time_labels`), else two (the vehicle then is a tab
beside the actuators). ``ranges`` ({entity: (min, max)} of the plotted values, what the writer saw)
give every value axis an explicit range with three labelled ticks or more
(:func:`~vbcs_mb.record.axes.value_range`); without them rerun picks its own.
"""

from __future__ import annotations

from .axes import TIME_PAD, time_labels, value_range
from .channels import ACC30, EN_LIMITS
from .style import MAX_LEGEND

WIDTH = 1600  # px: the window the blueprint is laid out for
OPS_SHARE = 0.27  # of the width: a live view's operator plots (interlock margins, link) in the top row

LAB_LABELS = "/scene/world/labels/lab"  # labels of the specimen and its actuators: drawn in the close-up only
RULER_LABELS = "/scene/world/ruler/labels"  # the distances: the overview only (the actuators' labels hang there)


def _axis_y(entities, ranges):
    """The explicit value range of a plot of ``entities`` (None: rerun's own)."""
    import rerun.blueprint as rrb

    seen = [ranges[e] for e in entities if e in (ranges or {})]
    r = value_range(min(a for a, _ in seen), max(b for _, b in seen)) if seen else None
    return rrb.ScalarAxis(range=r) if r else None


def _span(layout) -> float:
    """s: what the time axes show, 0 to a little past the test's end (:data:`~vbcs_mb.record.axes.TIME_PAD`)."""
    return float(layout.setup.t_end) * (1 + TIME_PAD)


def _axis_x(layout):
    """Linked time axes (rerun then shows the timeline's range, which the EN limit lines carry to
    :func:`_span`; a view's own ``view_range`` is ignored under ``LinkToGlobal``)."""
    import rerun.blueprint as rrb

    return rrb.TimeAxis(link="LinkToGlobal")


def _plot(layout, entities, name, extra=0, legend=True, ranges=None):
    import rerun.blueprint as rrb

    n = sum(len(s.names) for s in layout.series if s.entity in entities) + extra
    return rrb.TimeSeriesView(origin="/", contents=[f"/{e}" for e in entities], name=name,
                              axis_x=_axis_x(layout), axis_y=_axis_y(entities, ranges),
                              plot_legend=rrb.PlotLegend(corner="RightTop", visible=legend and n <= MAX_LEGEND))


def _unit(layout, entity):
    return next(s.unit for s in layout.series if s.entity == entity)


def _column(name, plots):
    """Two rows: the first plot, then the second, or the rest as tabs."""
    import rerun.blueprint as rrb

    rest = plots[1:]
    return rrb.Vertical(plots[0], *(rest if len(rest) < 2 else [rrb.Tabs(*rest)]), name=name)


def _bridge(L, have, R):
    plots = []
    if "timeseries/midspan/disp" in have:
        plots.append(_plot(L, ["timeseries/midspan/disp"], "Midspan displacement (mm)", ranges=R))
    if L.acc is not None:
        # no legend: its six lines (raw, 30 Hz, four limits) hid a third of a narrow plot's record; the title says
        # (short: beside the velocity's tab in a third of 1600 px; hovering names a span's lines)
        plots.append(_plot(L, ["timeseries/midspan/acc", ACC30, EN_LIMITS],
                           "Midspan acc. (m/s²): raw, 30 Hz bold, EN limits", legend=False, ranges=R))
    if "timeseries/midspan/vel" in have:
        plots.append(_plot(L, ["timeseries/midspan/vel"], "Velocity (mm/s)", ranges=R))
    return plots


def _vehicle(L, have, R):
    v, plots = L.view, []
    focus = v.focus
    bodies = [e for k in v.cars if (e := f"timeseries/car{k}/body/disp") in have]
    if bodies:
        plots.append(_plot(L, bodies, "Car body displacement (mm)", ranges=R))
    if (e := f"timeseries/car{focus}/bogies/disp") in have:
        plots.append(_plot(L, [e], f"car{focus} bogie displacement (mm)", ranges=R))
    elif (e := f"timeseries/car{focus}/body/pitch") in have:
        plots.append(_plot(L, [e], f"car{focus} body pitch (mrad)", ranges=R))
    if (e := f"timeseries/car{focus}/contacts/force") in have:
        n = next(len(s.names) for s in L.series if s.entity == e)
        plots.append(_plot(L, [e], f"car{focus} contact forces (kN)" + (" - hover" if n > MAX_LEGEND else ""),
                           ranges=R))
    return plots


def _actuators(L, have, live, R):
    import rerun.blueprint as rrb

    tabs = []
    for a, _, _, _, unit in L.monitors:
        xy = rrb.Spatial2DView(origin=f"/monitors/{a}", name=f"{a} measured vs target ({unit})",
                               time_ranges=rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.infinite(),
                                                                end=rrb.TimeRangeBoundary.cursor_relative()))
        track, err = f"timeseries/actuators/{a}/tracking", f"timeseries/actuators/{a}/error"
        parts = []
        if track in have:
            parts.append(_plot(L, [track], f"{a}: target, command, measured ({_unit(L, track)})", ranges=R))
        if err in have:
            parts.append(_plot(L, [err] + ([f"live/band/{a}"] if live else []),
                               f"{a} tracking error ({_unit(L, err)})" + (" and band" if live else ""), ranges=R))
        tabs.append(rrb.Vertical(parts[0], rrb.Tabs(*parts[1:], xy), name=a) if parts else xy)
    return tabs


def columns_for(span, n, width=WIDTH, labels=3):
    """How many of ``n`` plot columns side by side keep ``labels`` time labels on each over ``span`` s (at
    least 1).

    >>> columns_for(1.25, 3), columns_for(6.0, 3), columns_for(1.25, 2), columns_for(1.6, 2)
    (2, 3, 2, 1)
    """
    while n > 1 and time_labels(span, width / n) < labels:
        n -= 1
    return n


def _bottom(L, live, R):
    """The plot columns: bridge, vehicle, the actuators' tabs, other channels; those beyond what the width
    allows (:func:`columns_for`) become tabs of the last column, the actuators' first."""
    import rerun.blueprint as rrb

    have = {s.entity for s in L.series}
    cols = [(name, _column(name, plots), None) for name, plots in (("Bridge", _bridge(L, have, R)),
                                                                  ("Vehicle", _vehicle(L, have, R))) if plots]
    tabs = _actuators(L, have, live, R)
    if tabs:
        cols.append(("Actuators", rrb.Tabs(*tabs, name="Actuators"), tabs))
    others = [s.entity for s in L.series if s.entity.startswith("timeseries/other/")]
    if others:
        cols.append(("Other", _plot(L, others, "Other channels", ranges=R), None))
    n = columns_for(_span(L), len(cols))
    if n < len(cols):
        rest = sorted(cols[n - 1:], key=lambda c: c[0] != "Actuators")
        cols = cols[:n - 1] + [("Plots", rrb.Tabs(*[t for _, c, ts in rest for t in (ts or [c])], name="Plots"), None)]
    return [c for _, c, _ in cols]


def blueprint(layout, live=False, limits=None, ranges=None):
    """The views; ``live`` adds the operator's (test status, interlock margins, link, tracking-error bands);
    ``ranges`` ({entity: (min, max)} plotted) fix the value axes."""
    import rerun.blueprint as rrb

    L, v, R = layout, layout.view, ranges
    E = f"deck x{L.deck_exaggeration:g}, vehicle x{L.exaggeration:g}"
    (x0, x1), (y0, y1) = v.bounds()
    side = rrb.Spatial2DView(origin="/scene", contents=["/scene/**", f"- {LAB_LABELS}/**"],
                             name=f"Side view ({E}" + (f", heights x{v.stretch:g})" if v.stretch > 1 else ")"),
                             visual_bounds=rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0]))
    (cx0, cx1), (cy0, cy1) = v.closeup_bounds()
    closeup = rrb.Spatial2DView(origin="/scene/world/follow", contents=["/scene/**", f"- {RULER_LABELS}"],
                                name=f"car{v.focus} close-up ({E})",
                                visual_bounds=rrb.VisualBounds2D(x_range=[cx0, cx1], y_range=[-cy1, -cy0]))
    about = rrb.TextDocumentView(origin="/info", name="About")
    columns = _bottom(L, live, R)
    if live:
        status = rrb.TextDocumentView(origin="/live/status", name="Test status")
        plots = []
        if L.monitors:
            plots.append(rrb.TimeSeriesView(origin="/live/margins", name="Interlock margins (fraction of limit)",
                                            axis_x=_axis_x(L)))
        if limits and limits.get("remote"):
            plots.append(rrb.TimeSeriesView(origin="/live/link", name="Link: round trip (us), held steps",
                                            axis_x=_axis_x(L)))
        # the scene half the width, the plots OPS_SHARE, the status the rest (the plots are tabs beside the
        # status where that is too narrow for three time labels)
        if not plots:
            ops, shares = [status], [5, 5]
        elif time_labels(_span(L), WIDTH * OPS_SHARE / len(plots)) < 3:
            ops, shares = [rrb.Tabs(status, *plots, name="Operator")], [5, 5]
        else:
            ops, shares = [status, *plots], [5, 5 - OPS_SHARE * 10] + [OPS_SHARE * 10 / len(plots)] * len(plots)
        top = rrb.Horizontal(rrb.Tabs(side, closeup, about, name="Scene"), *ops, column_shares=shares)
    else:
        top = rrb.Horizontal(side, rrb.Tabs(closeup, about, name="Close-up"), column_shares=[7, 3])
    root = rrb.Vertical(top, rrb.Horizontal(*columns), row_shares=[1.2, 3])
    return rrb.Blueprint(root, rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline="sim_time"))
