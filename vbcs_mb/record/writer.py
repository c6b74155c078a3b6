"""The rerun side of a recording: a RecordingStream (to a file, or served to a live viewer) arranged by a Layout.

Everything goes out in columns (``send_columns`` on the ``sim_time`` timeline), never one
``log`` call per sample: a block of rows gives one call per time-series entity, a block of
side-view frames one call per geometry entity.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .axes import TIME_PAD
from .blueprint import LAB_LABELS, blueprint
from .channels import ACC30, EN_LIMITS
from .style import ACTUATOR, DECK, GROUND, LIMIT_5, LIMIT_35, SPRING, SURFACE, UNDEFORMED, car_color, shades, \
    span_colors


def _scalar_columns(S):
    """(n, k) values -> n rows of k scalars, built straight as arrow (rr.Scalars.columns does the same, slower)."""
    import pyarrow as pa
    import rerun as rr

    n, k = S.shape
    batch = rr.components.ScalarBatch(pa.array(np.ascontiguousarray(S, dtype=float).reshape(-1)))
    return [rr.ComponentColumn(rr.Scalars.descriptor_scalars(), batch, lengths=np.full(n, k, dtype=np.int32))]


def _strip_array(P):
    """(M, n, 2) points -> an arrow array of M line strips of n points (rerun's numpy path loops over strips)."""
    import pyarrow as pa
    import rerun as rr

    dtype = rr.components.LineStrip2DBatch._ARROW_DATATYPE
    M, n = P.shape[:2]
    values = pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(P, dtype=np.float32).reshape(-1)),
                                               type=dtype.value_type)
    return pa.ListArray.from_arrays(pa.array(np.arange(0, M * n + 1, n, dtype=np.int32)), values, type=dtype)


class RrdWriter:
    """Writes a Layout's entities to ``path`` (an .rrd file); :meth:`open_stream` makes the RecordingStream.

    The deck acceleration's 30 Hz low-pass (``ACC30``, the summary's ``max_deck_acceleration_30hz``) is the
    zero-phase one of the summary, sent by :meth:`close` over the whole record; a live view (``live=True``)
    sends a causal one as it goes (:meth:`log_acc30`), named so."""

    def __init__(self, path, layout, rec=None, live=False):
        import rerun as rr

        self.rr, self.layout, self.live = rr, layout, live
        self.path = Path(path) if path else None
        self._amp = np.zeros(len(layout.monitors))
        self._acc_t, self._acc = [], []  # the raw deck acceleration, for the zero-phase low-pass at close
        self.extent = {}  # entity: [min, max] of the values plotted, for the value axes' ranges
        self.rows_logged = self.frames_logged = 0
        self.closed = False
        if rec is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            rec = self.open_stream(layout)
            rec.save(self.path, default_blueprint=blueprint(layout))  # before anything is logged
        self.rec = rec
        rec.send_recording_name(layout.name)
        self._log_static()

    @staticmethod
    def open_stream(layout, recording_id=None):
        import rerun as rr

        rec = rr.RecordingStream("vbcs", recording_id=recording_id)
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        return rec

    def _log_static(self) -> None:
        rr, rec, L = self.rr, self.rec, self.layout
        v = L.view
        ui = rr.Radius.ui_points
        rec.log("info/readme", rr.TextDocument(L.readme(), media_type=rr.MediaType.MARKDOWN), static=True)
        for s in L.series:
            colors = list(s.colors) or shades((90, 90, 90), len(s.cols))
            kw = {"widths": list(s.widths)} if s.widths else {}
            rec.log(s.entity, rr.SeriesLines(names=list(s.names), colors=colors, **kw), static=True)
        if L.acc is not None:
            n = len(L.acc.cols)
            how = "30 Hz causal" if self.live else "30 Hz"
            rec.log(ACC30, rr.SeriesLines(names=[f"{x.split()[0]} {how}" for x in L.acc.names],
                                          colors=span_colors(L.setup.bridge.spans)[:n], widths=[2.0] * n), static=True)
            rec.log(EN_LIMITS, rr.SeriesLines(names=["EN 1990: 3.5 ballasted", "EN 1990: 5 direct fastening",
                                                     "-3.5", "-5"], colors=[LIMIT_35, LIMIT_5, LIMIT_35, LIMIT_5],
                                              widths=[1.5] * 4), static=True)
            # to a little past the end: with linked time axes rerun shows the timeline's range, and so a label
            # on a tick near the test's end is not cut off by the plot's edge (axes.TIME_PAD)
            t_end = max(float(L.setup.t_end), float(L.setup.dt)) * (1 + TIME_PAD)
            self.seen(EN_LIMITS, np.array([-5.0, 5.0]))
            rec.send_columns(EN_LIMITS, indexes=[rr.TimeColumn("sim_time", duration=[0.0, t_end])],
                             columns=_scalar_columns(np.tile([3.5, 5.0, -3.5, -5.0], (2, 1))))
        # y up: the 2D view draws y downwards, so the world frame is flipped (and heights stretched) once here
        rec.log("scene/world", rr.Transform3D(scale=[1.0, -v.stretch, 1.0]), static=True)
        rec.log("scene/world", rr.AnyValues(exaggeration=L.exaggeration, deck_exaggeration=L.deck_exaggeration,
                                            force_scale_N_per_m=L.force_scale,
                                            overview_height_stretch=v.stretch,
                                            units="m, x along the track, y up"), static=True)
        b = L.setup.bridge
        rec.log("scene/world/bridge/undeformed",
                rr.LineStrips2D([np.array([[s0, 0.0], [s0 + b.span_length, 0.0]]) for s0 in b.span_starts()],
                                colors=[UNDEFORMED], radii=ui(1.0), draw_order=1.0), static=True)
        rec.log("scene/world/bridge/supports", rr.LineStrips2D(v.supports(), colors=[GROUND], radii=ui(1.0)),
                static=True)
        rec.log("scene/world/bridge/deck", rr.LineStrips2D.from_fields(colors=[DECK], radii=ui(2.5), draw_order=3.0),
                static=True)
        if v.rough:
            rec.log("scene/world/track/surface", rr.LineStrips2D.from_fields(colors=[SURFACE], radii=ui(1.0),
                                                                             draw_order=2.0), static=True)
        else:
            rec.log("scene/world/track/ground", rr.LineStrips2D(v.ground(), colors=[GROUND], radii=ui(1.5)),
                    static=True)
        r = v.ruler()  # distances, the vertical scale (1 m drawn) and the force scale
        rec.log("scene/world/ruler/lines", rr.LineStrips2D(r["lines"], colors=[GROUND], radii=ui(1.0)), static=True)
        rec.log("scene/world/ruler/arrow", rr.Arrows2D(origins=[r["arrow"][0]], vectors=[r["arrow"][1]],
                                                       colors=[GROUND], radii=ui(1.5)), static=True)
        for part in ("labels", "scale"):  # distances (the overview only), what the bar and the arrow stand for
            rec.log(f"scene/world/ruler/{part}", rr.Points2D(r[part][0], labels=r[part][1], colors=[GROUND],
                                                             radii=ui(0.1), show_labels=True), static=True)
        for ic, k in enumerate(v.cars):
            lab, color = k == L.specimen_car, car_color(k)
            for group, sel in v.car_groups(ic).items():
                c = color if group == "body" else shades(color, 3)[0]
                rec.log(f"scene/world/vehicle/car{k}/{group}", rr.LineStrips2D.from_fields(
                    colors=[c], radii=ui((3.0 if lab else 2.0) if group == "body" else 1.5), draw_order=5.0),
                    static=True)
            rec.log(f"scene/world/vehicle/car{k}/springs", rr.LineStrips2D.from_fields(
                colors=[SPRING], radii=ui(1.0), draw_order=4.0), static=True)
            rec.log(f"scene/world/vehicle/car{k}/forces", rr.Arrows2D.from_fields(
                colors=[color], radii=ui(1.5), draw_order=6.0), static=True)
        rec.log("scene/world/labels/cars", rr.Points2D.from_fields(
            labels=[f"car{k}" for k in v.cars], colors=[car_color(k) for k in v.cars], radii=ui(0.5),
            show_labels=True, draw_order=8.0), static=True)
        if v.actuators:
            rec.log("scene/world/lab/actuators", rr.LineStrips2D.from_fields(colors=[ACTUATOR], radii=ui(3.0),
                                                                            draw_order=7.0), static=True)
            rec.log(f"{LAB_LABELS[1:]}/actuators", rr.Points2D.from_fields(
                labels=[a["name"] for a in v.actuators], colors=[ACTUATOR], radii=ui(0.5), show_labels=True,
                draw_order=8.0), static=True)
        if L.specimen_car is not None:
            rec.log(f"{LAB_LABELS[1:]}/specimen", rr.Points2D.from_fields(
                labels=[f"car{L.specimen_car}: the specimen, in the lab"], colors=[car_color(L.specimen_car)],
                radii=ui(0.5), show_labels=True, draw_order=8.0), static=True)
        for a, *_ in L.monitors:
            rec.log(f"monitors/{a}/world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
            rec.log(f"monitors/{a}/world/trace", rr.Points2D.from_fields(colors=[ACTUATOR], radii=ui(1.5)),
                    static=True)

    def log_block(self, t, rows) -> None:
        """Log n steps at once: t (n,) in s, rows (n, len(channel_names)) in channel order."""
        rr, rec, L = self.rr, self.rec, self.layout
        t = np.asarray(t, dtype=float)
        rows = np.asarray(rows, dtype=float)
        if not len(t):
            return
        index = [rr.TimeColumn("sim_time", duration=t)]
        for s in L.series:
            S = rows[:, s.cols]
            if s.minus:
                S = S - rows[:, s.minus]
            S = s.scale * S if s.scale != 1 else S
            self.seen(s.entity, S)
            rec.send_columns(s.entity, indexes=index, columns=_scalar_columns(S))
        if L.acc is not None and not self.live:
            self._acc_t.append(t)
            self._acc.append(rows[:, L.acc.cols])
        for j, (a, ic, im, scale, _) in enumerate(L.monitors):
            P = scale * rows[:, [ic, im]]
            self._amp[j] = max(self._amp[j], float(np.max(np.abs(P))))
            rec.send_columns(f"monitors/{a}/world/trace", indexes=index, columns=rr.Points2D.columns(positions=P))
        self.rows_logged += len(t)

    def log_geometry(self, t, rows, deck=None, surface=None) -> None:
        """Log side-view frames: t (G,), rows (G, channels); ``deck`` (G, len(view.deck_x)) and ``surface``
        (G, len(view.surface_x)) are sampled deck deflections (m), else piecewise linear through the midspans."""
        rr, rec, v = self.rr, self.rec, self.layout.view
        t = np.asarray(t, dtype=float)
        G = len(t)
        if not G:
            return
        f = v.frames(t, np.asarray(rows, dtype=float), deck, surface)
        index = [rr.TimeColumn("sim_time", duration=t)]

        def strips(entity, P, per_row):
            rec.send_columns(entity, indexes=index,
                             columns=rr.LineStrips2D.columns(strips=_strip_array(P)).partition(np.full(G, per_row)))

        def points(entity, P):
            rec.send_columns(entity, indexes=index, columns=rr.Points2D.columns(
                positions=P.reshape(-1, 2)).partition(np.full(G, P.shape[1])))

        strips("scene/world/bridge/deck", f["deck"], v.setup.bridge.spans)
        zeros = np.zeros(G)
        rec.send_columns("scene/world/follow", indexes=index, columns=rr.Transform3D.columns(
            translation=np.stack([f["follow"], zeros, zeros], -1), scale=np.tile([1.0, -1.0, 1.0], (G, 1))))
        if "surface" in f:
            strips("scene/world/track/surface", f["surface"], 1)
        for ic, k in enumerate(v.cars):
            for group, sel in v.car_groups(ic).items():
                strips(f"scene/world/vehicle/car{k}/{group}", f["bodies"][:, sel].reshape(-1, 5, 2), len(sel))
            sp = [i for i, s in enumerate(v.springs) if v.body_car[s[0]] == ic]
            if sp:
                strips(f"scene/world/vehicle/car{k}/springs", f["springs"][:, sp].reshape(-1, 2, 2), len(sp))
            cc = np.flatnonzero(v.group_car == ic)
            if len(cc):
                rec.send_columns(f"scene/world/vehicle/car{k}/forces", indexes=index,
                                 columns=rr.Arrows2D.columns(origins=f["arrow_origins"][:, cc].reshape(-1, 2),
                                                             vectors=f["arrow_vectors"][:, cc].reshape(-1, 2))
                                 .partition(np.full(G, len(cc))))
        points("scene/world/labels/cars", f["car_labels"])
        if f["actuators"].shape[1]:
            strips("scene/world/lab/actuators", f["actuators"].reshape(-1, 2, 2), f["actuators"].shape[1])
            points(f"{LAB_LABELS[1:]}/actuators", f["actuator_labels"])
        if "specimen_label" in f:
            points(f"{LAB_LABELS[1:]}/specimen", f["specimen_label"])
        self.frames_logged += G

    def seen(self, entity, S) -> None:
        """Widen ``entity``'s extent to the finite values of ``S``."""
        S = np.asarray(S, dtype=float)
        S = S[np.isfinite(S)]
        if S.size:
            lo, hi = self.extent.get(entity, (np.inf, -np.inf))
            self.extent[entity] = (min(lo, float(S.min())), max(hi, float(S.max())))

    def send_blueprint(self, limits=None, active=True) -> None:
        """The blueprint again, its value axes fixed around what was logged (:func:`~.axes.value_range`),
        made the default (and the active one if ``active``): what the viewer opens with once the record is
        complete (a file's first blueprint, rerun's own ranges, stays in a file cut short)."""
        ranges = dict(self.extent)
        if self.live and limits and limits.get("band"):  # the tracking-error band, drawn with the error (mm)
            ranges.update({f"live/band/{a}": (-1e3 * limits["band"], 1e3 * limits["band"]) for a in limits["names"]})
        self.rec.send_blueprint(blueprint(self.layout, live=self.live, limits=limits, ranges=ranges),
                                make_active=active, make_default=True)

    def log_acc30(self, t, S) -> None:
        """Deck accelerations low-passed at 30 Hz (n, spans) at times t (n,) s."""
        if len(t):
            self.seen(ACC30, S)
            self.rec.send_columns(ACC30, indexes=[self.rr.TimeColumn("sim_time", duration=np.asarray(t, float))],
                                  columns=_scalar_columns(np.asarray(S, dtype=float)))

    def _zero_phase_acc30(self) -> None:
        """The summary's 30 Hz low-pass of the whole record (its last settle time left out, as there)."""
        from ..analysis import lowpass_from_rest

        if not self._acc:
            return
        t, A = np.concatenate(self._acc_t), np.concatenate(self._acc)
        F = np.column_stack([lowpass_from_rest(A[:, j], self.layout.setup.dt) for j in range(A.shape[1])])
        self.log_acc30(t[:len(F)], F)
        self._acc_t, self._acc = [], []

    def log_ideal(self) -> None:
        """The XY monitors' line measured = target, over 1.1 x the largest value logged (static)."""
        rr = self.rr
        for j, (a, *_) in enumerate(self.layout.monitors):
            m = 1.1 * self._amp[j] or 1.0
            self.rec.log(f"monitors/{a}/world/ideal",
                         rr.LineStrips2D([[[-m, -m], [m, m]]], colors=[UNDEFORMED], labels=["measured = target"]),
                         static=True)

    def close(self) -> None:
        """Write the monitors' ideal lines, flush, write the footer and close the file (idempotent)."""
        if self.closed:
            return
        self._zero_phase_acc30()
        self.log_ideal()
        self.send_blueprint()
        self.rec.flush()
        self.rec.disconnect()
        self.closed = True
