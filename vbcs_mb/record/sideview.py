"""Where the side view draws everything (m; x along the track, y up), from the setup alone.

Vertical displacements (deck, track, bounce, pitch, actuator strokes) are drawn ``E`` times
larger (:func:`~vbcs_mb.record.scales.default_exaggeration`): a 1-2-5 number that draws the static midspan
deflection about 1 m, but no larger than keeps every body clear of the track. The overview
(``/scene``) also stretches heights by ``stretch`` so the whole train and bridge fill a wide,
short panel; the close-up (``/scene/world/follow``) is true to scale apart from ``E``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..analysis import static_midspan_deflection
from .channels import actuator_names
from .scales import MAX_STRETCH, contact_groups, deck_exaggeration, is_smooth, track_grid
from .style import nice, nice_floor

LABEL_PX = 7.0  # px per character of a label in rerun's 2D views (measured: 6.2, with its padding)
OVERVIEW_PX = 800.0  # px: the overview's width at its narrowest (a live view at 1600 x 1000: half of it)

def _rect(half_l, half_h) -> tuple:
    """Local corners (..., 5) of closed rectangles, counter-clockwise from the rear bottom."""
    sx = np.array([-1.0, 1.0, 1.0, -1.0, -1.0])
    sy = np.array([-1.0, -1.0, 1.0, 1.0, -1.0])
    return np.multiply.outer(half_l, sx), np.multiply.outer(half_h, sy)


class SideView:
    """The drawing's geometry, built from the setup and the channel order; :meth:`frames` turns rows of
    channel values (and sampled deck deflections) into points."""

    def __init__(self, setup, channel_names, exaggeration, force_scale, specimen_car=None, actuators=None,
                 static_deflection=None, panel_aspect=6.0, deck_exaggeration=None):
        self.setup = replace(setup, profile=None)  # sampled below; the rest pickles light
        self.E, self.fscale = float(exaggeration), float(force_scale)
        d0 = static_midspan_deflection(setup) if static_deflection is None else static_deflection
        self.Ed = float(deck_exaggeration) if deck_exaggeration else _deck_factor(setup, d0, self.E)
        idx = {n: i for i, n in enumerate(channel_names)}
        col = lambda name: idx.get(name, -1)  # noqa: E731
        v, b = setup.vehicle, setup.bridge
        self.cars = sorted({p.car for p in v.bodies} | {c.car for c in v.contacts})
        ci = {k: i for i, k in enumerate(self.cars)}
        self.car_centre = np.array([v.car_centre(k) for k in self.cars])
        self.car_xcol = np.array([col(f"car{k}.x") for k in self.cars])
        bodies = v.bodies
        self.body_car = np.array([ci[p.car] for p in bodies], dtype=int)
        self.body_dx = np.array([p.x - v.car_centre(p.car) for p in bodies])
        self.body_h = np.array([p.height for p in bodies])
        self.body_half = np.array([[p.size[0] / 2, p.size[1] / 2] for p in bodies]).reshape(-1, 2)
        self.body_disp = np.array([col(f"{p.name}.disp") for p in bodies], dtype=int)
        self.body_pitch = np.array([col(f"{p.name}.pitch") for p in bodies], dtype=int)
        self.body_index = {p.name: i for i, p in enumerate(bodies)}
        supports = {i: [] for i in range(len(bodies))}  # where each body rests: its springs' top points
        for sp in v.springs:
            if sp.top in self.body_index:
                supports[self.body_index[sp.top]].append(sp.top_offset)
        self.body_supports = [np.array(sorted(set(supports[i]))) for i in range(len(bodies))]
        self.main_body = np.array([min((i for i in range(len(bodies)) if self.body_car[i] == c),
                                       key=lambda i: (bodies[i].role != "body", i), default=-1)
                                   for c in range(len(self.cars))], dtype=int)
        contacts = v.contacts
        self.contact_index = {c.name: i for i, c in enumerate(contacts)}
        self.contact_car = np.array([ci[c.car] for c in contacts], dtype=int)
        self.contact_dx = np.array([c.x - v.car_centre(c.car) for c in contacts])
        self.contact_disp = np.array([col(f"{c.name}.disp") for c in contacts], dtype=int)
        self.contact_force = np.array([col(f"{c.name}.force") for c in contacts], dtype=int)
        self.groups = contact_groups(v)  # one force arrow each
        self.group_car = np.array([self.contact_car[g[0]] for g in self.groups], dtype=int)
        self.springs = []  # (top body, its offset, ("body" | "contact", index), bottom offset)
        for s in v.springs:
            if s.top in self.body_index:
                bottom = ("body", self.body_index[s.bottom]) if s.bottom in self.body_index else \
                    ("contact", self.contact_index[s.bottom])
                self.springs.append((self.body_index[s.top], s.top_offset, bottom, s.bottom_offset))
        ne = max(b.elements_per_span, 20)
        self.deck_x = np.concatenate([s0 + np.linspace(0.0, b.span_length, ne + 1) for s0 in b.span_starts()])
        self.deck_pts = ne + 1
        self.rough = not is_smooth(setup.profile)
        self.surface_x = track_grid(setup) if self.rough else np.zeros(0)
        self.surface_r = np.asarray(setup.profile(self.surface_x), dtype=float) if self.rough else np.zeros(0)
        self.x_lo = float(self.surface_x[0]) if self.rough else float(track_grid(setup)[0])
        self.x_hi = max(setup.travelled(setup.t_end), b.length) + 2.0
        self.mid_cols = np.array([col(f"span{j}.mid.disp") for j in range(1, b.spans + 1)], dtype=int)
        self.W_deck, self.W_surface = self._linear_deck(self.deck_x), self._linear_deck(self.surface_x)
        self.specimen = specimen_car
        self.actuators = _actuator_layout(actuators, specimen_car, v, channel_names)
        self.act_meas = np.array([col(f"{a['name']}.meas") for a in self.actuators], dtype=int)
        self.static_deflection = d0
        self.floor = -max(1.5, 2.5 * self.Ed * self.static_deflection)
        self.focus = specimen_car if specimen_car in self.cars else self.cars[(len(self.cars) - 1) // 2]
        fi = self.cars.index(self.focus)
        ends = [self.body_dx[i] + sgn * self.body_half[i, 0] for i in np.flatnonzero(self.body_car == fi)
                for sgn in (-1, 1)] + [self.contact_dx[i] for i in np.flatnonzero(self.contact_car == fi)]
        self.focus_half_length = max(abs(e) for e in ends) if ends else 1.0
        (x0, x1), (y0, y1) = self.bounds(stretch=1.0)
        self.stretch = min(MAX_STRETCH, max(1.0, nice_floor((x1 - x0) / (panel_aspect * (y1 - y0)))))

    def _linear_deck(self, x) -> np.ndarray:
        """W (len(x), spans): piecewise-linear deck through zero at the supports and the midspan values."""
        b = self.setup.bridge
        W = np.zeros((len(x), b.spans))
        for j, s0 in enumerate(b.span_starts()):
            W[:, j] = np.interp(x, [s0, s0 + b.span_length / 2, s0 + b.span_length], [0.0, 1.0, 0.0], 0.0, 0.0)
        return W

    # --- static parts
    def vertical_range(self) -> tuple:
        """(low, high) of what is drawn (m, y up, true scale): the lab floor or the sagging deck, the roof."""
        top = max([h + hh[1] for h, hh in zip(self.body_h, self.body_half)], default=1.0)
        low = min(-1.0, -1.5 * self.Ed * self.static_deflection - 0.6)
        if self.actuators:
            low = min(low, self.floor - 0.3)
        return low, top + 0.8

    def bounds(self, stretch=None) -> tuple:
        """(x range, y range) of the overview: the whole train from its start to where its front ends (y stretched)."""
        s = self.stretch if stretch is None else stretch
        b = self.setup.bridge
        train = self.setup.vehicle.length + 2 * max([h[0] for h in self.body_half], default=0.0)
        margin = 0.02 * (b.length + train) + 1.0
        low, high = self.vertical_range()
        x0 = min(-train, self.x_lo + 2.0) - margin
        x1 = max(b.length, self.setup.travelled(self.setup.t_end)) + margin  # where the front is at the end
        return (x0, x1), (s * low, s * high)

    def closeup_bounds(self) -> tuple:
        """(x range, y range) of the close-up, in the frame following the focus car (m, y up, true heights)."""
        half = self.focus_half_length + 3.0
        return (-half, half), self.vertical_range()

    def supports(self) -> list:
        b = self.setup.bridge
        xs = sorted({float(x) for s0 in b.span_starts() for x in (s0, s0 + b.span_length)})
        return [np.array([[x, 0.0], [x - 0.35, -0.6], [x + 0.35, -0.6], [x, 0.0]]) for x in xs]

    def ruler(self) -> dict:
        """What the side views are read by: a distance ruler under the bridge (ticks every nice(length / 8) m,
        labelled), and beyond the bridge's end a vertical bar of 1 m drawn (= 1 / E m of displacement) and a
        force arrow of 1 m (= force_scale N), with one label for both. rerun hangs a point's label centred
        below the point, a fixed number of pixels (whatever the metres per pixel), so every label's point is
        where nothing is drawn below it: the tick labels on the ruler line (its ticks point up), the scales'
        label (three short lines) on the ground beyond the bridge, far enough past the last tick's label that
        its own left half, :data:`LABEL_PX` per character at the overview's narrowest (:data:`OVERVIEW_PX`:
        a live view's half of the width), clears the supports and the ruler.
        {"lines": strips, "labels": (points, texts), "scale": (point, text), "arrow": (origin, vector)}."""
        b = self.setup.bridge
        low = self.vertical_range()[0] + 0.15
        step = nice(b.length / 8)
        ticks = np.arange(0.0, b.length + step / 2, step)
        lines = [np.array([[0.0, low], [b.length, low]])] + [np.array([[x, low], [x, low + 0.2]]) for x in ticks]
        pts = [[x, low] for x in ticks]
        texts = [f"{x:g} m" for x in ticks]
        x0 = b.length + 2.0
        lines.append(np.array([[x0, 0.0], [x0, 1.0]]))
        lines += [np.array([[x0 - 0.3, y], [x0 + 0.3, y]]) for y in (0.0, 1.0)]
        text = (f"bar 1 m: deck {1e3 / self.Ed:.3g} mm,\nvehicle {1e3 / self.E:.3g} mm;\n"
                f"arrow 1 m: {self.fscale / 1e3:g} kN")
        (xa, xb), _ = self.bounds()
        half = 0.5 * LABEL_PX * max(len(t) for t in text.split("\n")) * (xb - xa) / OVERVIEW_PX
        last = 0.5 * LABEL_PX * len(texts[-1]) * (xb - xa) / OVERVIEW_PX  # the last tick label's half width
        xs = max(b.length + 0.5, ticks[-1] + last) + half
        scale = (np.array([[xs, 0.0]]), [text])
        return {"lines": lines, "labels": (np.array(pts), texts), "scale": scale,
                "arrow": ([x0 + 1.5, 1.0], [0.0, -1.0])}

    def ground(self) -> list:
        b = self.setup.bridge
        starts = b.span_starts()
        pieces = [(self.x_lo, 0.0)] + [(s + b.span_length, n) for s, n in zip(starts[:-1], starts[1:])]
        pieces.append((b.length, max(self.x_hi, b.length + 1.0)))
        return [np.array([[a, 0.0], [c, 0.0]]) for a, c in pieces if c > a]

    def car_groups(self, car_index) -> dict:
        """{"body": body indices, "bogies": ..., "{role}s": ...} of one car (index into self.cars)."""
        groups = {}
        for i in np.flatnonzero(self.body_car == car_index):
            role = self.setup.vehicle.bodies[i].role
            groups.setdefault("body" if role == "body" else f"{role}s", []).append(i)
        return {g: np.array(sel) for g, sel in groups.items()}

    # --- per-frame geometry from rows (G, channels) and times (G,)
    @staticmethod
    def _take(R, cols):
        """R[:, cols] with zeros where a column is missing (-1)."""
        out = R[:, np.maximum(cols, 0)] if len(cols) else np.zeros((len(R), 0))
        return np.where(cols >= 0, out, 0.0)

    def _deck_at(self, deck, X) -> np.ndarray:
        """Deck deflection (m) at track positions X (G, P) in each frame: the sampled deck, 0 off the spans."""
        return np.stack([np.interp(X[g], self.deck_x, deck[g], left=0.0, right=0.0) for g in range(len(X))]) \
            if X.size else np.zeros(X.shape)

    def _resting(self, deck, xb) -> tuple:
        """Per body, the line the deck under it is drawn by: (deflection at its centre, slope), (G, nb). The chord
        through the deck at its outermost supports (its springs' top points), raised to the deck's highest point
        above it along the body (a body over a support rests on the hump there), so the deck stays under it."""
        G, nb = xb.shape
        wq, slope = np.zeros((G, nb)), np.zeros((G, nb))
        for i in range(nb):
            off = self.body_supports[i]
            a, b = (off[0], off[-1]) if len(off) >= 2 else (0.0, 0.0)
            if b > a:
                W = self._deck_at(deck, xb[:, i:i + 1] + np.array([[a, b]]))
                slope[:, i] = (W[:, 1] - W[:, 0]) / (b - a)
                wq[:, i] = W[:, 0] - slope[:, i] * a
            else:
                wq[:, i] = self._deck_at(deck, xb[:, i:i + 1] + a)[:, 0]
            u = np.linspace(-self.body_half[i, 0], self.body_half[i, 0], 9)
            above = self._deck_at(deck, xb[:, i:i + 1] + u[None, :]) - (wq[:, i:i + 1] + slope[:, i:i + 1] * u)
            wq[:, i] += np.maximum(above.max(1), 0.0)
        return wq, slope

    def frames(self, t, R, deck=None, surface=None) -> dict:
        """Points of every drawn part. A vertical displacement u at x is drawn E_d w(x) + E (u - w(x)): the deck
        deflection w at E_d (its sag about 1 m), what the vehicle and the track do relative to it at E (the
        roughness, bounce, pitch, strokes); a body rests on the straight line through the deck under its
        supports (its springs' top points), so it follows the drawn deck without dipping into it."""
        s, E, Ed = self.setup, self.E, self.Ed
        G = len(t)
        shift = np.where(self.car_xcol >= 0, R[:, np.maximum(self.car_xcol, 0)],
                         self.car_centre + s.law.position(t)[:, None])  # (G, cars)
        out = {}
        mid = self._take(R, self.mid_cols)
        if deck is None:
            deck = mid @ self.W_deck.T
        out["deck"] = np.stack([np.broadcast_to(self.deck_x, deck.shape), Ed * deck], -1).reshape(
            G * s.bridge.spans, self.deck_pts, 2)
        if self.rough:
            if surface is None:
                surface = mid @ self.W_surface.T
            out["surface"] = np.stack([np.broadcast_to(self.surface_x, surface.shape),
                                       Ed * surface + E * self.surface_r], -1)
        xb = shift[:, self.body_car] + self.body_dx
        wq, slope = self._resting(deck, xb)
        yb = self.body_h + Ed * wq + E * (self._take(R, self.body_disp) - wq)
        th = Ed * slope + E * (self._take(R, self.body_pitch) - slope)
        c, sn = np.cos(th), np.sin(th)
        lx, ly = _rect(self.body_half[:, 0], self.body_half[:, 1])  # (nb, 5)
        X = xb[..., None] + lx * c[..., None] - ly * sn[..., None]
        Y = yb[..., None] + lx * sn[..., None] + ly * c[..., None]
        out["bodies"] = np.stack([X, Y], -1)  # (G, nb, 5, 2)
        xc = shift[:, self.contact_car] + self.contact_dx
        wc = self._deck_at(deck, xc)
        yc = Ed * wc + E * (self._take(R, self.contact_disp) - wc)
        f = self._take(R, self.contact_force) / self.fscale  # arrow length, m
        out["contact_xy"] = np.stack([xc, yc], -1)
        gx = np.stack([xc[:, g].mean(1) for g in self.groups], 1) if self.groups else np.zeros((G, 0))
        gy = np.stack([yc[:, g].mean(1) for g in self.groups], 1) if self.groups else np.zeros((G, 0))
        gf = np.stack([f[:, g].sum(1) for g in self.groups], 1) if self.groups else np.zeros((G, 0))
        out["arrow_origins"] = np.stack([gx, gy + gf], -1)  # one arrow per group, tip at its contacts' middle
        out["arrow_vectors"] = np.stack([np.zeros_like(gf), -gf], -1)

        def point(i, off, face):  # a point on body i's face (+1 top, -1 bottom) at along-body offset off
            h = face * self.body_half[i, 1]
            return np.stack([xb[:, i] + off * c[:, i] - h * sn[:, i], yb[:, i] + off * sn[:, i] + h * c[:, i]], -1)

        segs = []
        for top, off, (kind, j), boff in self.springs:
            p = point(top, off, -1)
            q = point(j, boff, +1) if kind == "body" else out["contact_xy"][:, j]
            segs.append(np.stack([p, q], 1))
        out["springs"] = np.stack(segs, 1) if segs else np.zeros((G, 0, 2, 2))
        if len(self.body_h):  # car labels above each car's main body (cars of contacts only: above them)
            mb = np.maximum(self.main_body, 0)
            has = self.main_body >= 0
            lx = np.where(has, xb[:, mb], shift)
            ly = np.where(has, yb[:, mb] + self.body_half[mb, 1] + 0.35, 1.0)
        else:
            lx, ly = shift, np.ones_like(shift)
        out["car_labels"] = np.stack([lx, ly], -1)
        if self.specimen in self.cars and self.main_body[self.cars.index(self.specimen)] >= 0:  # inside its body
            i = self.main_body[self.cars.index(self.specimen)]
            ys = yb[:, i] + 0.5 * self.body_half[i, 1] * c[:, i]  # the upper half: rerun draws a label below its point
            out["specimen_label"] = np.stack([xb[:, i] - 0.5 * self.body_half[i, 1] * sn[:, i], ys], -1)[:, None]
        strips, feet = [], []
        meas = self._take(R, self.act_meas)
        for a, spec in enumerate(self.actuators):
            if spec["kind"] == "vertical":  # a piston from the lab floor to the measured position, a beam across
                xs = xc[:, spec["contacts"]]
                xm = xs.mean(1)
                wm = self._deck_at(deck, xm[:, None])[:, 0]
                top = Ed * wm + E * (meas[:, a] - wm)
                strips.append(np.stack([np.stack([xm, np.full(G, self.floor)], -1), np.stack([xm, top], -1)], 1))
                strips.append(np.stack([np.stack([xs.min(1) - 0.3, top], -1), np.stack([xs.max(1) + 0.3, top], -1)], 1))
                feet.append(np.stack([xm, np.full(G, self.floor - 0.15)], -1))
            else:  # a horizontal piston at the car's end, at body height
                i = spec["body"]
                sign = 1.0 if spec["end"] == "front" else -1.0
                x0 = xb[:, i] + sign * self.body_half[i, 0]
                strips.append(np.stack([np.stack([x0, yb[:, i]], -1), np.stack([x0 + sign * 2.0, yb[:, i]], -1)], 1))
                strips.append(np.stack([np.stack([x0 + sign * 2.0, yb[:, i] - 0.4], -1),
                                        np.stack([x0 + sign * 2.0, yb[:, i] + 0.4], -1)], 1))
                feet.append(np.stack([x0 + sign * 2.0, yb[:, i] + 0.55], -1))
        out["actuators"] = np.stack(strips, 1) if strips else np.zeros((G, 0, 2, 2))
        out["actuator_labels"] = np.stack(feet, 1) if feet else np.zeros((G, 0, 2))
        out["follow"] = shift[:, self.cars.index(self.focus)]  # x of the focus car's centre
        return out

    def clearance(self, f) -> float:
        """Smallest drawn height (m) of a body's bottom edge above the drawn track (deck or surface) in frames f."""
        P = f["bodies"]  # (G, nb, 5, 2): corners 0, 1 are the bottom edge
        if not P.size:
            return float("inf")
        bottom = np.concatenate([P[:, :, :2], P[:, :, :2].mean(2, keepdims=True)], 2)  # two corners and the middle
        if "surface" in f:
            tx, ty = f["surface"][..., 0], f["surface"][..., 1]
            track = np.stack([np.interp(bottom[g, ..., 0], tx[g], ty[g]) for g in range(len(P))])
        else:
            deck = f["deck"].reshape(len(P), -1, 2)
            track = np.stack([_track_on_deck(bottom[g, ..., 0], deck[g], self.setup.bridge) for g in range(len(P))])
        return float(np.min(bottom[..., 1] - track))


def _track_on_deck(x, deck, bridge) -> np.ndarray:
    """Drawn track height at x: the deck strips on the spans, 0 on the ground between and around them."""
    out = np.zeros_like(x)
    n = deck.shape[0] // bridge.spans
    for j, s0 in enumerate(bridge.span_starts()):
        seg = deck[j * n:(j + 1) * n]
        on = (x >= s0) & (x <= s0 + bridge.span_length)
        out = np.where(on, np.interp(x, seg[:, 0], seg[:, 1]), out)
    return out


def _actuator_layout(actuators, specimen_car, vehicle, channel_names) -> list:
    """Actuators to draw: from ActuatorSpec-like objects (name, kind, contacts: indices into the specimen
    car's contacts, car, end), or, with only ``specimen_car``, the ``act{a}`` channels spread in equal
    consecutive groups over its contacts, front to back."""
    bodies = {b.car: i for i, b in reversed(list(enumerate(vehicle.bodies))) if b.role == "body"}
    mine = [i for i, c in enumerate(vehicle.contacts) if c.car == specimen_car]
    out = []
    if actuators:
        for a in actuators:
            if a.kind == "vertical":
                # ActuatorSpec.contacts index the specimen car's own contacts (vbcs_mb.hybrid.rig.layout)
                idx = [mine[j] for j in a.contacts] if mine else list(a.contacts)
                out.append({"name": a.name, "kind": "vertical", "contacts": idx})
            elif a.car in bodies:
                out.append({"name": a.name, "kind": "horizontal", "body": bodies[a.car], "end": a.end or "front"})
        return out
    names = actuator_names(channel_names)
    if specimen_car is None or not names or not mine or len(mine) % len(names):
        return out
    n = len(mine) // len(names)
    return [{"name": a, "kind": "vertical", "contacts": mine[i * n:(i + 1) * n]} for i, a in enumerate(names)]


_deck_factor = deck_exaggeration
