"""How a :class:`~vbcs_mb.hybrid.link.remote.UdpSite` opens a session with a lab: HELLO until HELLO_ACK
(the session and its key, :func:`~.auth.session_key`), then ARM until READY (the lab gets its site ready before
the first TRIAL) and ``PINGS`` ARMs paced at dt, whose round trips are the link's before the test. The stepping
(TRIAL / DAQ) is :mod:`.remote`'s; :class:`Handshake` is the part of its class that sets a session up, and
uses its socket helpers (``_send``, ``_recv``, ``_next_seq``, ``_abort``)."""

from __future__ import annotations

import socket
import time

import numpy as np

from ...errors import LabLinkError
from ..site import Daq
from .address import is_loopback, resolve
from .auth import hello_key, nonce, session_key
from .protocol import Code, Flag, MsgType, pack_arm, pack_hello

RCVBUF = 1 << 21  # bytes of socket receive buffer asked for (a burst of junk must not push out the DAQs)
ARM_RESEND = 0.25  # s between re-sends of an unanswered ARM (the lab may take seconds to get ready)
PINGS = 20  # ARMs after READY, paced at dt: the link's round trip before the test
PING_WAIT = 0.25  # s, the most one ping waits for its READY


class Handshake:
    """connect() and arm() of a UdpSite (see the module doc)."""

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
                    raise LabLinkError(f"{self.url}: the lab refused the session: {m.reason} [{code_name(m.code)}]")
                else:
                    self.counts["foreign"] += 1
        self._abort()
        if busy is not None:
            raise LabLinkError(f"{self.url}: the lab is busy: {busy} [BUSY]")
        why = refused or (f"no answer to HELLO in {self.connect_timeout:g} s ({self.connect_attempts} attempts); a "
                          f"lab answers only a HELLO under its own key: check --key / hybrid.key_file at both ends")
        raise LabLinkError(f"{self.url}: lab unreachable: {why}")

    def arm(self, pings: int = PINGS) -> None:
        """ARM (flag PACED in real time) until READY, re-sent every ARM_RESEND s for at most ``link_timeout``:
        the lab gets ready to answer every TRIAL within a step (a fresh lab's first step is otherwise late
        by 0.3-1.5 s). READY's measurement is the start. Then ``pings`` ARMs paced at dt, each answered at
        once: their round trips (``stats()["arm"]``) are the link's before the test. LabLinkError if the
        lab does not get ready or refuses."""
        if self._sock is None or not self.session:
            raise LabLinkError(f"{self.url}: arm() before connect()")
        flags = Flag.PACED if self.realtime else 0
        seq, t0 = self._next_seq(), time.monotonic()
        t_end, sent = t0 + self.link_timeout, 0
        while True:
            self._send(pack_arm(self.session, seq, key=self._skey, flags=flags | (Flag.RESENT if sent else 0)))
            sent += 1
            m = self._ready(seq, min(t_end, time.monotonic() + ARM_RESEND))
            if m is not None:
                break
            if time.monotonic() >= t_end:
                raise LabLinkError(f"{self.url}: the lab did not get ready: no READY to {sent} ARMs in "
                                   f"{self.link_timeout:g} s (hybrid.link_timeout)")
        ready = time.monotonic() - t0
        self._last = Daq(0, 0.0, m.disp.copy(), m.force.copy())
        rtt, start = [], time.perf_counter()
        for i in range(pings):
            time.sleep(max(0.0, start + i * self.dt - time.perf_counter()))
            seq, sent_ns = self._next_seq(), time.monotonic_ns()
            self._send(pack_arm(self.session, seq, key=self._skey, flags=flags))
            if self._ready(seq, time.monotonic() + PING_WAIT) is not None:
                rtt.append((time.monotonic_ns() - sent_ns) / 1e3)
        self._arm = {"ready_s": ready, "arms_sent": sent, "pings": pings, "pings_answered": len(rtt),
                     "ping_rtt_us": percentiles(rtt)}

    def _ready(self, seq, deadline):
        """The READY of ARM ``seq`` before ``deadline``, or None; an ERROR from the lab is LabLinkError."""
        self._overdue = 0
        while True:
            try:
                m = self._recv(deadline, self._skey)
            except ConnectionRefusedError:
                self.counts["refused"] += 1
                continue
            if m is None:
                return None
            if m.type == MsgType.ERROR:
                raise LabLinkError(f"{self.url}: the lab refused to arm: {m.reason} [{code_name(m.code)}]")
            if m.type == MsgType.READY and m.n == self.n and m.seq == seq:
                return m
            self.counts["duplicates" if m.type == MsgType.READY and m.seq < seq else "foreign"] += 1


def percentiles(us) -> dict:
    """p50, p99 and max of round trips (us), or Nones."""
    a = np.asarray(us, dtype=float)
    return {"p50": float(np.percentile(a, 50)) if a.size else None,
            "p99": float(np.percentile(a, 99)) if a.size else None, "max": float(a.max()) if a.size else None}


def code_name(code: int) -> str:
    try:
        return Code(code).name
    except ValueError:
        return f"code {code}"
