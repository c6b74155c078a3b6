"""One session at the lab: its site, keys and DAQ cache; how a TRIAL is stepped within the lab's envelope,
and the ramp to rest when the session ends. The network side (authentication, who may send what)
is :mod:`vbcs_mb.hybrid.link.labserver`'s."""

from __future__ import annotations

import collections
from typing import NamedTuple

import numpy as np

from .protocol import Code, Flag, pack_daq

CACHE = 16  # DAQs kept for replay


class Refusal(NamedTuple):
    """An ERROR for the client; ``end``: if not empty, the session ends for this reason."""

    code: int
    reason: str
    end: str = ""


class LabSession:
    """``site``: connected, at rest (``disp``, ``force`` measured). Not started until its first TRIAL."""

    def __init__(self, sid: int, key, client_nonce: bytes, addr, site, disp, force, now: float):
        self.id, self.key, self.client_nonce, self.addr, self.site = sid, key, client_nonce, addr, site
        self.rest_disp, self.rest_force = np.array(disp, dtype=float), np.array(force, dtype=float)
        ctl = np.array([a.control == "force" for a in site.actuators])
        self.rest_cmd = np.where(ctl, self.rest_force, self.rest_disp)
        self.last_seq, self.last_k, self.last_t = 0, 0, 0.0
        self.last_cmd, self.last_rate = self.rest_cmd.copy(), np.zeros(len(ctl))
        self.cache = collections.OrderedDict()  # seq -> (k, t, disp, force) of the last DAQs
        self.rx, self.started, self.ended = now, False, ""
        self.ack = self.ack_replay = b""
        self.offset = None  # s: the least (lab's clock - client's send time) seen, for age()

    def age(self, send_ns: int, now: float) -> float:
        """How long ago (s) the client sent a datagram stamped ``send_ns`` (its own monotonic clock, ns), by
        the lab's clock ``now``: (now - sent) less the least such difference of this session so far (the
        fastest transit plus the clocks' offset), so a datagram that queued while the lab or the network
        stalled is as old as it really is, whenever it arrives. The clocks' drift (ppm) adds ~0.1 ms a minute."""
        d = now - send_ns * 1e-9
        if self.offset is None or d < self.offset:
            self.offset = d
        return d - self.offset

    def trial(self, m, envelope, max_gap: int, counts: dict):
        """Step TRIAL ``m``: the DAQ datagram to send, a :class:`Refusal`, or None (a stale TRIAL, dropped)."""
        counts["trials"] += 1
        hit = self.cache.get(m.seq)
        if hit is not None:  # a duplicate or a re-send: the same DAQ, no second step
            counts["replays"] += 1
            return pack_daq(self.id, m.seq, *hit, key=self.key, flags=Flag.REPLAY)
        if m.seq <= self.last_seq:  # overtaken by a newer TRIAL: applying it would move the actuators back
            counts["stale"] += 1
            return None
        acts, dt = self.site.actuators, self.site.dt
        if m.n != len(acts):
            return Refusal(Code.BAD_MESSAGE, f"TRIAL of {m.n} commands for {len(acts)} actuators; not applied")
        if m.k <= self.last_k:
            return Refusal(Code.BAD_MESSAGE, f"step k={m.k} after k={self.last_k}: steps must increase; not applied")
        if m.k - self.last_k - 1 > max_gap:
            return Refusal(Code.BAD_MESSAGE, f"step k={m.k} after k={self.last_k}: more than {max_gap} steps "
                                             f"missing; not applied")
        if not np.isfinite(m.values).all() or not np.isfinite(m.t):
            return Refusal(Code.BAD_MESSAGE, f"command or time of step k={m.k} is not finite; not applied")
        held = m.k > self.last_k + 1  # the lab held the set-point through missing steps: at rest there
        why = envelope.refuse(m.values, self.last_cmd, 0.0 * self.last_rate if held else self.last_rate, dt,
                              self.rest_cmd, acts)
        if why:
            return _envelope(m.k, why)
        try:
            for j in range(self.last_k + 1, m.k):  # steps that never arrived: hold the last command through them
                self.site.set_trial(j, m.t - (m.k - j) * dt, self.last_cmd)
                counts["filled"] += 1
            self.site.set_trial(m.k, m.t, m.values)
            daq = self.site.get_daq()
        except Exception as e:
            return Refusal(Code.LAB_FAULT, f"the lab failed at step k={m.k}: {e}", f"lab fault at step k={m.k}: {e}")
        counts["steps"] += 1
        self.last_rate, self.last_cmd = (m.values - self.last_cmd) / dt, m.values
        self.last_seq, self.last_k, self.last_t = m.seq, m.k, m.t
        why = envelope.refuse_measurement(daq.force, self.rest_force, acts)
        if why:
            return _envelope(m.k, why, applied=True)
        entry = (m.k, m.t, np.asarray(daq.disp, dtype=float), np.asarray(daq.force, dtype=float))
        self.cache[m.seq] = entry
        if len(self.cache) > CACHE:
            self.cache.popitem(last=False)
        return pack_daq(self.id, m.seq, *entry, key=self.key)

    def ramp_to_rest(self, envelope, ramp_time: float, counts: dict, should_abort=None) -> int:
        """From the last command to rest within ``envelope`` (at least ``ramp_time`` s), if anything moved;
        returns the steps of the ramp. ``should_abort()``, asked before each step, ends it early: then
        :class:`RampStopped` (the actuators hold the last command sent)."""
        if not self.started:
            return 0
        dt, steps = self.site.dt, 0
        plan = envelope.ramp(self.last_cmd, self.last_rate, self.rest_cmd, dt, self.site.actuators, ramp_time)
        for i, row in enumerate(plan, start=1):
            if should_abort is not None and should_abort():
                raise RampStopped(f"stopped after {steps} of at most {plan.max_steps} steps; the actuators hold "
                                  f"their last set-point")
            self.site.set_trial(self.last_k + i, self.last_t + i * dt, row)
            self.site.get_daq()
            self.last_cmd, steps = row, i
            counts["ramp_steps"] += 1
        counts["ramps"] += 1
        return steps


class RampStopped(Exception):
    """The lab's ramp to rest was stopped before it reached rest (the lab was forced to exit)."""


def layout_mismatch(dt, actuators, lab_dt, lab_actuators) -> str:
    """Why a HELLO's (dt, actuators) do not fit the lab's, or "" if they do (names are not compared)."""
    if not abs(dt - lab_dt) <= 1e-9 * lab_dt:
        return f"dt {dt * 1e3:g} ms in HELLO, {lab_dt * 1e3:g} ms at the lab"
    if len(actuators) != len(lab_actuators):
        return f"{len(actuators)} actuators in HELLO, {len(lab_actuators)} at the lab"
    for i, (a, b) in enumerate(zip(actuators, lab_actuators)):
        if (a.kind, a.control) != (b.kind, b.control):
            return (f"actuator {i} ({a.name}): {a.kind}/{a.control} in HELLO, {b.kind}/{b.control} at the lab "
                    f"({b.name})")
    return ""


def _envelope(k, why, applied=False) -> Refusal:
    done = "" if applied else "not applied; "
    return Refusal(Code.ENVELOPE, f"step k={k}: {why}: {done}actuators ramped to rest within the lab's limits; "
                                  f"session ended", f"refused step k={k}: {why}")
