"""The blueprint a recording opens with (rerun-sdk 0.46): an overview of the whole train and bridge
on top with a close-up of one car beside it (the notes stored in the file are its second tab); below,
the bridge's and the vehicle's signals, one tab per actuator in a hybrid test, and in a live view the
operator's column (test status, interlock margins, link)."""

from __future__ import annotations

from .channels import QUANTITY
from .style import MAX_LEGEND

LAB_LABELS = "/scene/world/labels/lab"  # labels of the specimen and its actuators: drawn in the close-up only


def _plot(layout, entities, name):
    import rerun.blueprint as rrb

    n = sum(len(s.names) for s in layout.series if s.entity in entities)
    return rrb.TimeSeriesView(origin="/timeseries", contents=[f"/{e}" for e in entities], name=name,
                              axis_x=rrb.TimeAxis(link="LinkToGlobal"),
                              plot_legend=rrb.PlotLegend(corner="RightTop", visible=n <= MAX_LEGEND))


def blueprint(layout, live=False, limits=None):
    """The views; ``live`` adds the operator's (test status, interlock margins, link, tracking-error bands)."""
    import rerun.blueprint as rrb

    L, v = layout, layout.view
    E = f"x{L.exaggeration:g}"
    (x0, x1), (y0, y1) = v.bounds()
    side = rrb.Spatial2DView(origin="/scene", contents=["/scene/**", f"- {LAB_LABELS}/**"],
                             name=f"Side view (displacements {E}" + (f", heights x{v.stretch:g})" if v.stretch > 1 else ")"),
                             visual_bounds=rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0]))
    (cx0, cx1), (cy0, cy1) = v.closeup_bounds()
    closeup = rrb.Spatial2DView(origin="/scene/world/follow", contents=["/scene/**"],
                                name=f"car{v.focus} close-up (displacements {E})",
                                visual_bounds=rrb.VisualBounds2D(x_range=[cx0, cx1], y_range=[-cy1, -cy0]))
    have = {s.entity for s in L.series}
    many = lambda name, n: name + (" - hover for names" if n > MAX_LEGEND else "")  # noqa: E731
    mid = {q: _plot(L, [f"timeseries/midspan/{q}"], f"Midspan {label} ({QUANTITY[q]})")
           for q, label in (("disp", "displacement"), ("vel", "velocity"), ("acc", "acceleration"))
           if f"timeseries/midspan/{q}" in have}
    focus, vehicle = v.focus, []
    bodies = [e for k in v.cars if (e := f"timeseries/car{k}/body/disp") in have]
    if bodies:
        vehicle.append(_plot(L, bodies, "Car body displacement (m)"))
    if f"timeseries/car{focus}/bogies/disp" in have:
        vehicle.append(_plot(L, [f"timeseries/car{focus}/bogies/disp"], f"car{focus} bogie displacement (m)"))
    elif f"timeseries/car{focus}/body/pitch" in have:
        vehicle.append(_plot(L, [f"timeseries/car{focus}/body/pitch"], f"car{focus} body pitch (rad)"))
    if (e := f"timeseries/car{focus}/contacts/force") in have:
        n = next(len(s.names) for s in L.series if s.entity == e)
        vehicle.append(_plot(L, [e], many(f"car{focus} contact forces (N)", n)))
    # two rows per column (tall enough for the y axis to label its ticks); further plots as tabs
    columns = []
    for name, plots in (("Bridge", [mid[q] for q in ("disp", "acc", "vel") if q in mid]), ("Vehicle", vehicle)):
        if plots:
            rest = plots[1:]
            columns.append(rrb.Vertical(plots[0], *(rest if len(rest) < 2 else [rrb.Tabs(*rest)]), name=name))
    tabs = []
    for a, _, _, _, unit in L.monitors:
        xy = rrb.Spatial2DView(origin=f"/monitors/{a}", name=f"{a}: measured vs target ({unit})",
                               time_ranges=rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.infinite(),
                                                                end=rrb.TimeRangeBoundary.cursor_relative()))
        parts = [_plot(L, [e] + ([f"live/band/{a}"] if live and e.endswith("/error") else []), title)
                 for e, title in ((f"timeseries/actuators/{a}/tracking", f"{a}: target, command, measured"),
                                  (f"timeseries/actuators/{a}/error",
                                   f"{a}: tracking error" + (" and its band" if live else ""))) if e in have]
        tabs.append(rrb.Vertical(parts[0], rrb.Horizontal(*parts[1:], xy), name=a) if parts else xy)
    if tabs:
        columns.append(rrb.Tabs(*tabs, name="Actuators"))
    others = [s.entity for s in L.series if s.entity.startswith("timeseries/other/")]
    if others:
        columns.append(_plot(L, others, "Other channels"))
    about = rrb.TextDocumentView(origin="/info", name="About")
    if live:
        ops = [rrb.TextDocumentView(origin="/live/status", name="Test status")]
        if L.monitors:
            ops.append(rrb.TimeSeriesView(origin="/live/margins", name="Interlock margins (fraction of limit)",
                                          axis_x=rrb.TimeAxis(link="LinkToGlobal")))
        if limits and limits.get("remote"):
            ops.append(rrb.TimeSeriesView(origin="/live/link", name="Link: round trip (us), held steps",
                                          axis_x=rrb.TimeAxis(link="LinkToGlobal")))
        columns.append(rrb.Vertical(*ops, name="Operator"))
    top = rrb.Horizontal(side, rrb.Tabs(closeup, about, name="Close-up"), column_shares=[7, 3])
    root = rrb.Vertical(top, rrb.Horizontal(*columns), row_shares=[1.1, 3])
    return rrb.Blueprint(root, rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed", timeline="sim_time"))
