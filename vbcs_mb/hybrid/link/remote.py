"""A remote lab over UDP: :class:`UdpSite` is a :class:`~vbcs_mb.hybrid.site.Site` like ``LocalSite``,
so moving from the virtual lab to a real one changes the site address (and names the key), nothing else.

Lock-step, one TRIAL and one DAQ per step, every datagram authenticated (protocol:
:mod:`vbcs_mb.hybrid.link.protocol`, ``docs/protocol.md``). The policy when the network misbehaves:

* unreachable lab, refused HELLO, busy lab -> :class:`LabLinkError` from ``connect()``, before the test starts;
* off real time (``realtime=False``, a run without ``--realtime``): the loop is not bound to the wall clock,
  so a step waits for its DAQ, re-sending its TRIAL (same seq: the lab never steps twice) with a growing
  interval, at most ``MAX_RESENDS`` times and ``link_timeout`` s in all; then :class:`LabLinkError`;
* in real time: a DAQ not there within ``step_timeout`` -> the last measurement is held (``held``); more
  than ``max_hold`` consecutive steps without a DAQ -> :class:`LabLinkError` (the loop stops);
* a DAQ of an earlier step (late, duplicated, reordered), of another session, malformed or not
  authenticated -> discarded and counted, never used;
* an authenticated ERROR from the lab during the test -> :class:`LabLinkError` with the lab's reason
  (sanitised: printable, at most 240 characters).

No wait is unbounded: each socket wait has the remaining time of its window as timeout.

Why not TCP: a lost segment stalls the stream for a retransmission timeout (>= 200 ms on
Linux) and every later step with it; a real-time loop at 1 ms would rather hold one
measurement and go on, which only datagrams allow.
"""

from __future__ import annotations

import array
import socket
import time

import numpy as np

from ...errors import LabLinkError, VbcsError
from .address import SiteUrl, is_loopback, parse_site_url, resolve
from .auth import NO_KEY, as_key, hello_key, link_key, nonce, session_key
from .protocol import (Code, Flag, MsgType, ProtocolError, VERSION, pack_bye, pack_hello,
                       pack_trial, read_header, unpack)
from ..site import Daq

__all__ = ["SiteUrl", "UdpSite", "open_site", "parse_site_url", "LabLinkError", "link_key", "site_options"]

MAX_RESENDS = 64  # re-sends of one TRIAL off real time (the interval doubles from step_timeout up to 0.25 s)
MAX_RESEND_INTERVAL = 0.25  # s
RCVBUF = 1 << 21  # bytes of socket receive buffer asked for (a burst of junk must not push out the DAQs)


def open_site(url: str, actuators, dt: float, local_factory=None, **options):
    """The site a scenario names: ``"local"`` -> ``local_factory()`` (the virtual lab, a LocalSite),
    ``"udp://HOST:PORT"`` -> :class:`UdpSite` (``options`` are its keywords). Not connected yet."""
    where = parse_site_url(url)
    if where.scheme == "local":
        if local_factory is None:
            raise VbcsError("site 'local' needs the virtual lab (local_factory)")
        return local_factory()
    return UdpSite(url, actuators, dt, **options)


def site_options(cfg, realtime: bool, key) -> dict:
    """:class:`UdpSite` keywords from a test's :class:`~vbcs_mb.hybrid.config.HybridConfig`."""
    return dict(key=key, realtime=bool(realtime), max_hold=cfg.max_hold, step_timeout=cfg.step_timeout,
                link_timeout=cfg.link_timeout)


class UdpSite:
    """The lab at ``url``, seen through UDP. ``actuators`` and ``dt`` are what this side expects;
    the lab refuses a HELLO whose layout or dt differ from its own.

    key: the link's key (:class:`~vbcs_mb.hybrid.link.auth.Key`, raw bytes or None; a lab off loopback needs one);
    realtime: strict timing (hold, ``max_hold``) if True, else wait and re-send (``link_timeout``);
    step_timeout: s to wait for each step's DAQ in real time (default ``timeout_fraction * dt``), and the
    first re-send interval off real time; max_hold: consecutive steps without a DAQ that hold the last
    measurement before LabLinkError (real time); link_timeout: s a step waits for its DAQ off real time;
    connect_timeout, connect_attempts: the HELLO is sent ``connect_attempts`` times, evenly over
    ``connect_timeout`` s; resend: TRIAL re-sends (same seq) within a real-time step, evenly over its window.
    """

    def __init__(self, url: str, actuators, dt: float, *, key=None, realtime: bool = True,
                 step_timeout: float | None = None, timeout_fraction: float = 0.5, max_hold: int = 5,
                 link_timeout: float = 10.0, connect_timeout: float = 2.0, connect_attempts: int = 8, resend: int = 0,
                 close_timeout: float = 0.5):
        self.url = parse_site_url(url)
        if self.url.scheme != "udp":
            raise VbcsError(f"UdpSite needs a udp://HOST:PORT address, not {url!r}")
        self.actuators, self.dt = tuple(actuators), float(dt)
        self.key, self.realtime = as_key(key), bool(realtime)
        self.step_timeout = float(step_timeout) if step_timeout is not None else timeout_fraction * self.dt
        self.max_hold, self.resend, self.link_timeout = int(max_hold), int(resend), float(link_timeout)
        self.connect_timeout, self.connect_attempts = float(connect_timeout), max(1, int(connect_attempts))
        self.close_timeout = float(close_timeout)
        if not (0 < self.step_timeout <= 10 and 0 < self.link_timeout <= 3600 and 0 < self.connect_timeout <= 3600
                and 0 <= self.max_hold <= 100_000 and 0 <= self.resend <= 1000):  # socket timeouts: bounded (OverflowError)
            raise VbcsError(f"UdpSite {self.url}: expected 0 < step_timeout <= 10 s, 0 < link_timeout and "
                            f"connect_timeout <= 3600 s, 0 <= max_hold <= 100000 and 0 <= resend <= 1000")
        self.n = len(self.actuators)
        self.held = False  # whether the last get_daq() returned a held measurement
        self._sock = None
        self._reset_session()

    # -- the Site protocol --------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open a session: HELLO until HELLO_ACK (at most ``connect_timeout``); LabLinkError if none."""
        self.close()
        self._reset_session()
        family, addr = resolve(self.url)
        if not self.key.keyed and not is_loopback(addr):
            raise LabLinkError(f"{self.url}: a lab off loopback needs the link's key (--key FILE or hybrid.key_file): "
                               f"without one, anyone on the network could drive its actuators")
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
            sock.connect(addr)  # the kernel drops datagrams from elsewhere; ICMP "port unreachable" is reported
        except OSError as e:
            sock.close()
            raise LabLinkError(f"{self.url}: cannot reach the lab: {e.strerror or e}") from None
        self._sock = sock
        client_nonce = nonce()
        hkey = hello_key(self.key, client_nonce)
        seq = self._next_seq()
        t_end = time.monotonic() + self.connect_timeout
        slot = self.connect_timeout / self.connect_attempts
        refused = busy = None
        for attempt in range(self.connect_attempts):
            flags = Flag.RESENT if attempt and not busy else 0
            if busy:  # the lab has used that nonce up: ask anew
                client_nonce = nonce()
                hkey = hello_key(self.key, client_nonce)
            try:
                sock.send(pack_hello(seq, self.dt, self.actuators, client_nonce, key=self.key, flags=flags))
            except ConnectionRefusedError:
                refused = "connection refused (no lab listening on that port?)"
            except OSError as e:
                self._abort()
                raise LabLinkError(f"{self.url}: cannot send to the lab: {e.strerror or e}") from None
            deadline = min(t_end, time.monotonic() + slot)
            while True:
                try:
                    m = self._recv(deadline, hkey, connecting=True)
                except ConnectionRefusedError:
                    refused = "connection refused (no lab listening on that port?)"
                    self._sleep_until(deadline)
                    break
                if m is None:
                    break
                if m.seq != seq:
                    self.counts["foreign"] += 1
                elif m.type == MsgType.HELLO_ACK and m.session:
                    if m.n != self.n:
                        self._abort()
                        raise LabLinkError(f"{self.url}: the lab acknowledged {m.n} actuators, {self.n} expected")
                    self.session, self._skey = m.session, session_key(self.key, client_nonce, m.nonce, m.session)
                    self._last = Daq(0, 0.0, m.disp.copy(), m.force.copy())
                    return
                elif m.type == MsgType.ERROR and m.code == Code.BUSY:
                    busy = m.reason  # another session holds the actuators: ask again until connect_timeout
                    self._sleep_until(deadline)
                    break
                elif m.type == MsgType.ERROR:
                    self._abort()
                    raise LabLinkError(f"{self.url}: the lab refused the session: {m.reason} [{_code_name(m.code)}]")
                else:
                    self.counts["foreign"] += 1
        self._abort()
        if busy is not None:
            raise LabLinkError(f"{self.url}: the lab is busy: {busy} [BUSY]")
        why = refused or (f"no answer to HELLO in {self.connect_timeout:g} s ({self.connect_attempts} attempts); a "
                          f"lab answers only a HELLO under its own key: check --key / hybrid.key_file at both ends")
        raise LabLinkError(f"{self.url}: lab unreachable: {why}")

    def set_trial(self, k: int, t: float, command) -> None:
        """Send TRIAL k; :meth:`get_daq` then waits for its DAQ."""
        if self._sock is None:
            raise LabLinkError(f"{self.url}: set_trial before connect()")
        cmd = np.asarray(command, dtype=float)
        if cmd.shape != (self.n,):
            raise VbcsError(f"{self.url}: command of step {k} has shape {cmd.shape}, expected ({self.n},)")
        if not np.isfinite(cmd).all():
            raise VbcsError(f"{self.url}: command of step {k} is not finite: {cmd.tolist()}")
        seq = self._next_seq()
        self._pending = (seq, int(k), float(t))
        self._cmd = cmd.copy()
        self._t_sent = time.monotonic_ns()
        self._send(pack_trial(self.session, seq, k, t, cmd, key=self._skey))
        self.counts["sent"] += 1

    def get_daq(self) -> Daq:
        """The DAQ of the last TRIAL. Off real time: waited for (re-sending the TRIAL) up to ``link_timeout``.
        In real time: none within ``step_timeout`` of the TRIAL's sending, nor queued when that time is past ->
        the last measurement, held: the current k and t, ``self.held`` True."""
        if self._pending is None:
            return self._last
        seq, k, t = self._pending
        self._overdue = 0
        m = self._wait(seq, k, t) if not self.realtime else self._strict(seq, k, t)
        if m is not None:
            return self._accept(m, seq)
        # no DAQ in the window (real time)
        self._pending = None
        self._missed.add(seq)
        self._consecutive += 1
        if self._consecutive > self.max_hold:
            raise LabLinkError(f"{self.url}: no measurement from the lab for {self._consecutive} consecutive steps "
                               f"(k={k - self._consecutive + 1}..{k}, {self.step_timeout * 1e3:g} ms each): link lost "
                               f"(max_hold={self.max_hold}); real time is strict: relax hybrid.step_timeout or "
                               f"hybrid.max_hold, or run without --realtime")
        self.counts["held"] += 1
        self.counts["max_consecutive_held"] = max(self.counts["max_consecutive_held"], self._consecutive)
        self.held = True
        self._last = Daq(k, t, self._last.disp.copy(), self._last.force.copy())
        return self._last

    def close(self) -> None:
        """BYE (the lab brings its actuators to rest), wait at most ``close_timeout`` for its BYE; release."""
        if self._sock is None:
            return
        try:
            if not self.session:
                return
            seq = self._next_seq()
            self._send(pack_bye(self.session, seq, key=self._skey))
            deadline, self._overdue = time.monotonic() + self.close_timeout, 0
            while True:
                try:
                    m = self._recv(deadline, self._skey)
                except ConnectionRefusedError:
                    break
                if m is None or m.type in (MsgType.BYE, MsgType.ERROR):
                    break
                unread = self._pending is not None and m.seq == self._pending[0]
                if m.type == MsgType.DAQ and m.seq < seq and not unread:
                    self._stale(m)  # stragglers before the lab's BYE still count
        finally:
            self._abort()

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()

    # -- counters -----------------------------------------------------------------------------------------
    def stats(self) -> dict:
        """Counters of this session. Steps: ``received`` (DAQ in time) + ``held`` (+1 if it ended in
        LabLinkError). Discarded DAQs: ``late`` (first copy after its window), ``duplicates`` (another
        copy of one already had), ``reordered`` (those of them that came after a newer DAQ). ``lost``:
        trials whose DAQ never came. ``resent``: TRIAL re-sends. Dropped datagrams: ``malformed``,
        ``unauthenticated``, ``foreign`` (another session or an unexpected type). ``rtt_*_us``: TRIAL sent ->
        DAQ received, accepted steps (off real time, re-sent steps included: the time until the DAQ came)."""
        out = dict(self.counts)
        out["lost"] = len(self._missed)
        rtt = np.frombuffer(self._rtt, dtype=np.int64) if len(self._rtt) else np.zeros(0, np.int64)
        for name, q in (("p50", 50), ("p99", 99)):
            out[f"rtt_{name}_us"] = float(np.percentile(rtt, q)) / 1e3 if rtt.size else None
        out["rtt_max_us"] = float(rtt.max()) / 1e3 if rtt.size else None
        return out

    # -- internals ----------------------------------------------------------------------------------------
    def _reset_session(self) -> None:
        self.session, self._seq, self._skey = 0, 0, NO_KEY
        self._pending, self._cmd, self._t_sent = None, None, 0
        self._last = Daq(0, 0.0, np.zeros(self.n), np.zeros(self.n))
        self._consecutive, self._top = 0, 0
        self._accepted, self._missed = set(), set()
        self._rtt = array.array("q")
        self._overdue = 0
        self.counts = dict(sent=0, received=0, late=0, duplicates=0, reordered=0, held=0, resent=0, malformed=0,
                           unauthenticated=0, foreign=0, refused=0, max_consecutive_held=0)

    def _strict(self, seq, k, t):
        """Real time: the DAQ within step_timeout (``resend`` re-sends evenly in it), or None."""
        start = self._t_sent / 1e9
        for i in range(self.resend + 1):
            if i:
                self._resend(seq, k, t)
            m = self._await(seq, k, start + self.step_timeout * (i + 1) / (self.resend + 1))
            if m is not None:
                return m
        return None

    def _wait(self, seq, k, t):
        """Off real time: the DAQ, re-sending the TRIAL at doubling intervals; LabLinkError after link_timeout."""
        start = self._t_sent / 1e9
        t_end, interval, resends = start + self.link_timeout, self.step_timeout, 0
        while True:
            m = self._await(seq, k, min(start + interval, t_end))
            if m is not None:
                return m
            now = time.monotonic()
            if now >= t_end:
                self._pending = None
                self._missed.add(seq)
                raise LabLinkError(f"{self.url}: no measurement from the lab for step k={k} in {self.link_timeout:g} s "
                                   f"({resends} re-sends of its TRIAL): link lost (hybrid.link_timeout = "
                                   f"{self.link_timeout:g} s)")
            if resends < MAX_RESENDS:
                self._resend(seq, k, t)
                resends += 1
            start, interval = now, min(2.0 * interval, MAX_RESEND_INTERVAL)

    def _await(self, seq, k, deadline):
        """The DAQ of (seq, k) before ``deadline``, or None; discards and counts everything else."""
        while True:
            try:
                m = self._recv(deadline, self._skey)
            except ConnectionRefusedError:  # ICMP port unreachable: nobody listens there now
                self.counts["refused"] += 1
                continue
            if m is None:
                return None
            if m.type == MsgType.ERROR:
                self._pending = None
                raise LabLinkError(f"{self.url}: the lab stopped the test at step k={k}: {m.reason} "
                                   f"[{_code_name(m.code)}]")
            if m.type != MsgType.DAQ or m.n != self.n:
                self.counts["foreign"] += 1
                continue
            if m.seq == seq and m.k == k:
                return m
            if m.seq >= seq:  # not an answer to anything sent: a lab bug
                self.counts["foreign"] += 1
                continue
            self._stale(m)

    def _resend(self, seq, k, t) -> None:
        self._send(pack_trial(self.session, seq, k, t, self._cmd, key=self._skey, flags=Flag.RESENT))
        self.counts["resent"] += 1

    def _next_seq(self) -> int:
        self._seq += 1
        if self._seq >= 2**32:
            raise LabLinkError(f"{self.url}: sequence numbers exhausted (2^32 datagrams); connect() again")
        return self._seq

    def _send(self, data: bytes) -> None:
        try:
            self._sock.send(data)
        except ConnectionRefusedError:  # an earlier datagram bounced; this one may still arrive
            self.counts["refused"] += 1
        except OSError as e:
            raise LabLinkError(f"{self.url}: cannot send to the lab: {e.strerror or e}") from None

    def _recv(self, deadline: float, key, connecting: bool = False):
        """The next datagram of this session (while ``connecting``: any) that authenticates under ``key``,
        before ``deadline`` (time.monotonic), or None. The others are counted and dropped."""
        while True:
            # past the deadline: still read what is already queued (non-blocking, 256 at most), wait no longer
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._overdue += 1
                if self._overdue > 256:
                    return None
            self._sock.settimeout(max(0.0, remaining))
            try:
                data = self._sock.recv(65536)
            except (TimeoutError, BlockingIOError):
                return None
            try:
                head = read_header(data)
            except ProtocolError as e:
                if e.reason == "version" and connecting:
                    self._abort()
                    raise LabLinkError(f"{self.url}: the lab speaks protocol version {e.version}, this client "
                                       f"version {VERSION}: run the same vbcs version at both ends") from None
                self.counts["malformed"] += 1
                continue
            if not connecting and head.session != self.session:
                self.counts["foreign"] += 1
                continue
            if not connecting and head.type == MsgType.HELLO_ACK:  # a late copy of the offer (a re-sent HELLO's
                self.counts["duplicates"] += 1  # answer), keyed for the handshake: ignored, not an attack
                continue
            try:
                return unpack(data, key, head)
            except ProtocolError as e:
                self.counts["unauthenticated" if e.reason == "auth" else "malformed"] += 1

    def _accept(self, m, seq: int) -> Daq:
        self._rtt.append(time.monotonic_ns() - self._t_sent)
        self._pending = None
        self._accepted.add(seq)
        self._top = max(self._top, seq)
        if len(self._accepted) > 8192:  # forget old steps; a copy older than that counts as a duplicate
            self._accepted = {s for s in self._accepted if s > seq - 4096}
        self._consecutive = 0
        self.held = False
        self.counts["received"] += 1
        self._last = Daq(m.k, m.t, m.disp.copy(), m.force.copy())
        return self._last

    def _stale(self, m) -> None:
        if m.seq < self._top:
            self.counts["reordered"] += 1
        if m.seq in self._missed:
            self._missed.discard(m.seq)
            self._accepted.add(m.seq)
            self.counts["late"] += 1
        else:
            self.counts["duplicates"] += 1
        self._top = max(self._top, m.seq)

    def _sleep_until(self, deadline: float) -> None:
        time.sleep(max(0.0, deadline - time.monotonic()))

    def _abort(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock, self._pending = None, None


def _code_name(code: int) -> str:
    try:
        return Code(code).name
    except ValueError:
        return f"code {code}"
