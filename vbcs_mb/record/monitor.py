"""The operator's views of a live test, computed in the live process from the rows it receives.

- ``/live/status`` (TextDocument, static: the viewer shows the latest wherever its time cursor is, so
  a test that has ended never reads RUNNING): the state of the test (running, ramping to safe, stopped
  and why, complete), the time, the largest interlock margins and tracking errors, the link;
- ``/live/margins`` (Scalars): stroke, velocity and force as fractions of their interlock limits,
  the largest over the actuators, with the limit (1) drawn;
- ``/live/band/act{a}`` (Scalars): the tracking-error band (+-, mm), drawn with the actuator's error;
- ``/live/link/rtt_us``, ``/live/link/held`` (Scalars): a remote lab's last round trip and the
  measurements held so far.

Definitions follow :class:`~vbcs_mb.hybrid.gate.CommandGate`: stroke |cmd - cmd at start|,
velocity |cmd rate|, force |measured - start| (|command| for force control).
"""

from __future__ import annotations

import time

import numpy as np

from .style import LIMIT, MEASURED

MARGINS = ("stroke", "velocity", "force")
MARGIN_COLORS = [(31, 119, 180), (255, 127, 14), (148, 103, 189), (214, 39, 40)]
STATUS_EVERY = 0.5  # s of wall time between status texts


class OperatorPanel:
    """Computes and logs the operator's views to ``rec``; ``history`` (a :class:`~.history.History`) keeps a
    copy of every series and the last status for viewers that join late."""

    def __init__(self, layout, rec, history=None):
        import rerun as rr

        self.rr, self.rec, self.layout, self.history = rr, rec, layout, history
        self.idx = {n: i for i, n in enumerate(layout.channel_names)}
        self.state, self.lim, self.t = "waiting: the test has not started", {}, 0.0
        self.worst = {m: (0.0, "") for m in MARGINS}
        self.err = {}
        self.link = (np.nan, np.nan)
        self._last_cmd = None
        self._next_status = 0.0
        self.t_end = layout.setup.t_end

    def set_limits(self, lim: dict) -> None:
        rr, rec = self.rr, self.rec
        self.lim = lim
        if not lim:
            return
        rec.log("live/margins", rr.SeriesLines(names=list(MARGINS) + ["limit"], colors=MARGIN_COLORS,
                                               widths=[1.5, 1.5, 1.5, 1.0]), static=True)
        for a in lim["names"]:
            rec.log(f"live/band/{a}", rr.SeriesLines(names=["+ band", "- band"], colors=[LIMIT, LIMIT]), static=True)
        rec.log("live/link/rtt_us", rr.SeriesLines(names=["round trip (us)"], colors=[MEASURED]), static=True)
        rec.log("live/link/held", rr.SeriesLines(names=["held measurements"], colors=[LIMIT]), static=True)
        col = lambda a, q: self.idx.get(f"{a}.{q}", -1)  # noqa: E731
        self.cols = {q: np.array([col(a, q) for a in lim["names"]]) for q in ("target", "cmd", "meas", "force")}
        self.disp = np.array([c == "disp" for c in lim["control"]])

    def send(self, entity, t, S):
        """Rows S (n, k) of one Scalars entity at times t (n,) s."""
        from .writer import _scalar_columns

        self.rec.send_columns(entity, indexes=[self.rr.TimeColumn("sim_time", duration=t)],
                              columns=_scalar_columns(np.asarray(S, dtype=float)))

    def _columns(self, entity, t, S):
        self.send(entity, t, S)
        if self.history is not None:
            self.history.scalars(entity, t, S)

    def log_rows(self, t, rows, link, sent=None, lost=0) -> None:
        """A block of consecutive rows (n, channels) at times t (n,), with the link samples (n, 2); margins
        from every row, logged where ``sent`` (the rows the live view shows); ``lost`` rows before the block."""
        self.t = float(t[-1])
        self.link = tuple(link[-1])
        if not self.lim:
            return
        if lost:
            self._last_cmd = None  # no rate across a gap
        L, c = self.lim, self.cols
        cmd, force = rows[:, c["cmd"]], rows[:, c["force"]]
        start_cmd, start_force = np.array(L["start_cmd"]), np.array(L["start_force"])
        prev = self._last_cmd if self._last_cmd is not None else cmd[:1]
        rate = np.abs(np.diff(np.vstack([prev, cmd]), axis=0)) / L["dt"]
        self._last_cmd = cmd[-1:]
        frac = {"stroke": np.where(self.disp, np.abs(cmd - start_cmd), 0.0) / L["stroke"],
                "velocity": np.where(self.disp, rate, 0.0) / L["velocity"],
                "force": np.where(self.disp, np.abs(force - start_force), np.abs(cmd)) / L["force"]}
        S = np.column_stack([frac[m].max(axis=1) for m in MARGINS] + [np.ones(len(t))])
        sent = np.ones(len(t), bool) if sent is None else sent
        if sent.any():
            self._columns("live/margins", t[sent], S[sent])
        for m in MARGINS:
            last = frac[m][-1]
            a = int(np.argmax(last))
            self.worst[m] = (float(last[a]), L["names"][a])
        meas = rows[:, c["meas"]]
        target = rows[:, c["target"]]
        for a, name in enumerate(L["names"]):
            if self.disp[a] and c["target"][a] >= 0 and c["meas"][a] >= 0:
                self.err[name] = float(np.max(np.abs(meas[:, a] - target[:, a])))
                if L["band"]:
                    ends = t[[0, -1]]
                    b = 1e3 * L["band"]  # mm, as the tracking error it is drawn with
                    self._columns(f"live/band/{name}", ends, np.array([[b, -b]] * 2))
        if L.get("remote"):
            ok = np.isfinite(link[:, 0])
            if ok.any():
                self._columns("live/link/rtt_us", t[ok], link[ok, :1])
            self._columns("live/link/held", t[-1:], link[-1:, 1:])

    def text(self, dropped_rows=0, dropped_frames=0) -> str:
        head = self.state.split(":", 1)
        lines = [f"## {head[0].strip().upper()}"]
        if len(head) > 1:
            lines.append(head[1].strip())
        lines.append(f"t = {self.t:.3f} s of {self.t_end:.3f} s ({100 * self.t / max(self.t_end, 1e-9):.0f} %)")
        if self.lim and self.worst["stroke"][1]:
            lines.append("")
            lines.append("Interlock margins (of the limits): " + ", ".join(
                f"{m} {100 * v:.0f} % ({a})" for m, (v, a) in self.worst.items()))
            if self.err:
                a = max(self.err, key=self.err.get)
                band = f", band +-{self.lim['band'] * 1e3:g} mm" if self.lim["band"] else ""
                lines.append(f"Tracking error: max {self.err[a] * 1e3:.3f} mm ({a}) in the last block{band}")
            if self.lim.get("remote"):
                rtt, held = self.link
                lines.append(f"Link ({self.lim['site']}): round trip {rtt:.0f} us, held {held:.0f} steps")
            else:
                lines.append(f"Link: {self.lim['site'] or 'none'} (in-process, no network)")
        lines.append(f"Live view: skipped {dropped_rows} rows, {dropped_frames} frames")  # the loop never waits for it
        return "\n\n".join(x for x in lines if x)

    def log_status(self, dropped_rows=0, dropped_frames=0, force=False) -> None:
        now = time.monotonic()
        if not force and now < self._next_status and self.state == getattr(self, "_shown", None):
            return
        self._next_status, self._shown = now + STATUS_EVERY, self.state
        text = self.text(dropped_rows, dropped_frames)
        self.show(text)
        if self.history is not None:
            self.history.status = text

    def show(self, text: str) -> None:
        """The status text, static: it replaces the previous one whatever time the viewer shows."""
        self.rec.log("live/status", self.rr.TextDocument(text, media_type=self.rr.MediaType.MARKDOWN), static=True)
