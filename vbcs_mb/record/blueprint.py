"""The blueprint a recording opens with (rerun-sdk 0.46), laid out for a 1600 x 1000 window.

Top row: the side view of the whole train and bridge, with a close-up of one car beside it (the
notes stored in the file are its second tab); in a live view the operator's test status and
interlock margins take that place and the close-up becomes the side view's second tab. Bottom
row, at most three columns (narrower plots lose their axes' labels): the bridge, the vehicle, and
in a hybrid test one tab per actuator; two plots per column, further plots as tabs.
"""

from __future__ import annotations

from .channels import ACC30, EN_LIMITS
from .style import MAX_LEGEND

LAB_LABELS = "/scene/world/labels/lab"  # labels of the specimen and its actuators: drawn in the close-up only
RULER_LABELS = "/scene/world/ruler/labels"  # the distances: the overview only (the actuators' labels hang there)


def _plot(layout, entities, name, extra=0, legend=True):
    import rerun.blueprint as rrb

    n = sum(len(s.names) for s in layout.series if s.entity in entities) + extra
    return rrb.TimeSeriesView(origin="/", contents=[f"/{e}" for e in entities], name=name,
                              axis_x=rrb.TimeAxis(link="LinkToGlobal"),
                              plot_legend=rrb.PlotLegend(corner="RightTop", visible=legend and n <= MAX_LEGEND))


def _unit(layout, entity):
    return next(s.unit for s in layout.series if s.entity == entity)


def _column(name, plots):
    """Two rows: the first plot, then the second, or the rest as tabs."""
    import rerun.blueprint as rrb

    rest = plots[1:]
    return rrb.Vertical(plots[0], *(rest if len(rest) < 2 else [rrb.Tabs(*rest)]), name=name)


def _bridge(L, have):
    plots = []
    if "timeseries/midspan/disp" in have:
        plots.append(_plot(L, ["timeseries/midspan/disp"], "Midspan displacement (mm)"))
    if L.acc is not None:
        n = len(L.acc.cols)
        # no legend: its six lines (raw, 30 Hz, four limits) hid a third of a narrow plot's record; the title says
        plots.append(_plot(L, ["timeseries/midspan/acc", ACC30, EN_LIMITS],
                           "Midspan acceleration (m/s²): raw, 30 Hz bold, EN 1990 limits" if n < 2 else
                           "Midspan acceleration (m/s²): raw, 30 Hz bold, EN limits (hover)", legend=False))
    if "timeseries/midspan/vel" in have:
        plots.append(_plot(L, ["timeseries/midspan/vel"], "Midspan velocity (mm/s)"))
    return plots


def _vehicle(L, have):
    v, plots = L.view, []
    focus = v.focus
    bodies = [e for k in v.cars if (e := f"timeseries/car{k}/body/disp") in have]
    if bodies:
        plots.append(_plot(L, bodies, "Car body displacement (mm)"))
    if (e := f"timeseries/car{focus}/bogies/disp") in have:
        plots.append(_plot(L, [e], f"car{focus} bogie displacement (mm)"))
    elif (e := f"timeseries/car{focus}/body/pitch") in have:
        plots.append(_plot(L, [e], f"car{focus} body pitch (mrad)"))
    if (e := f"timeseries/car{focus}/contacts/force") in have:
        n = next(len(s.names) for s in L.series if s.entity == e)
        plots.append(_plot(L, [e], f"car{focus} contact forces (kN)" + (" - hover" if n > MAX_LEGEND else "")))
    return plots


def _actuators(L, have, live):
    import rerun.blueprint as rrb

    tabs = []
    for a, _, _, _, unit in L.monitors:
        xy = rrb.Spatial2DView(origin=f"/monitors/{a}", name=f"{a} measured vs target ({unit})",
                               time_ranges=rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.infinite(),
                                                                end=rrb.TimeRangeBoundary.cursor_relative()))
        track, err = f"timeseries/actuators/{a}/tracking", f"timeseries/actuators/{a}/error"
        parts = []
        if track in have:
            parts.append(_plot(L, [track], f"{a}: target, command, measured ({_unit(L, track)})"))
        if err in have:
            parts.append(_plot(L, [err] + ([f"live/band/{a}"] if live else []),
                               f"{a} tracking error ({_unit(L, err)})" + (" and band" if live else "")))
        tabs.append(rrb.Vertical(parts[0], rrb.Tabs(*parts[1:], xy), name=a) if parts else xy)
    return tabs


def blueprint(layout, live=False, limits=None):
    """The views; ``live`` adds the operator's (test status, interlock margins, link, tracking-error bands)."""
    import rerun.blueprint as rrb

    L, v = layout, layout.view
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
    have = {s.entity for s in L.series}
    columns = [_column(name, plots) for name, plots in (("Bridge", _bridge(L, have)), ("Vehicle", _vehicle(L, have)))
               if plots]
    tabs = _actuators(L, have, live)
    if tabs:
        columns.append(rrb.Tabs(*tabs, name="Actuators"))
    others = [s.entity for s in L.series if s.entity.startswith("timeseries/other/")]
    if others:
        columns.append(_plot(L, others, "Other channels"))
    if live:
        ops = [rrb.TextDocumentView(origin="/live/status", name="Test status")]
        if L.monitors:
            ops.append(rrb.TimeSeriesView(origin="/live/margins", name="Interlock margins (fraction of limit)",
                                          axis_x=rrb.TimeAxis(link="LinkToGlobal")))
        if limits and limits.get("remote"):
            ops.append(rrb.TimeSeriesView(origin="/live/link", name="Link: round trip (us), held steps",
                                          axis_x=rrb.TimeAxis(link="LinkToGlobal")))
        top = rrb.Horizontal(rrb.Tabs(side, closeup, about, name="Scene"), *ops,
                             column_shares=[5] + [5 / len(ops)] * len(ops))
    else:
        top = rrb.Horizontal(side, rrb.Tabs(closeup, about, name="Close-up"), column_shares=[7, 3])
    root = rrb.Vertical(top, rrb.Horizontal(*columns), row_shares=[1.2, 3])
    return rrb.Blueprint(root, rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline="sim_time"))
