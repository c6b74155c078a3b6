"""The lab side of the remote-lab protocol, emulated: a LocalSite-like site behind a UDP port.

``LabServer(site_factory, key=...)`` listens on ``udp://127.0.0.1:PORT`` (port 0: any free one, see
``server.url``). What a real lab controller must do the same way (``docs/protocol.md``):

* every datagram is authenticated before it is acted on; one that is malformed, does not
  authenticate, names an unknown session or comes from another address than its session's is
  dropped and counted, never answered. The cheap checks (length, magic, version, type, session
  id, source address) come before the HMAC; HELLOs are verified at most ``hello_rate`` per second;
* an authenticated HELLO with a fresh nonce gets an *offer*: a session id and nonce of the lab's
  choosing, in a HELLO_ACK with the measurement at rest. The session opens with its first TRIAL,
  which only the holder of the key and of that HELLO's nonce can make: a replayed HELLO opens nothing
  (and a nonce already seen is not answered at all). While a session is open another HELLO gets
  ERROR BUSY; nothing a stranger sends ends or takes over a session;
* a repeated TRIAL (same seq) gets the same DAQ again (flag REPLAY), never a second step; an older
  one is dropped; a step that never arrived is stepped with the last command held;
* every command is checked against the lab's own :class:`~vbcs_mb.hybrid.link.limits.Envelope`: one
  outside it is not applied, the client gets ERROR ENVELOPE, the session ends;
* whatever ends a session (BYE, refusal, the watchdog after ``hold_timeout`` s without a datagram,
  the lab stopping), the lab ramps its actuators from the last command to rest within its envelope
  (over ``ramp_time`` s at least), then releases the site.

The server runs in a thread (``start()``/``stop()``, or ``with LabServer(...) as lab:``);
:func:`run_lab` runs one in the calling thread for ``vbcs lab``.
"""

from __future__ import annotations

import collections
import secrets
import socket
import threading
import time


from .address import SiteUrl, is_loopback, parse_site_url, resolve
from .auth import as_key, hello_key, nonce, session_key, weakness
from .labsession import LabSession, Refusal, layout_mismatch
from .limits import Envelope
from ...errors import LabLinkError
from .ratelimit import Console, TokenBucket
from .protocol import (VERSION, Code, Flag, MsgType, ProtocolError, pack_bye, pack_error,
                       pack_hello_ack, pack_v1_error, read_header, unpack)

__all__ = ["LabServer", "run_lab", "serve", "layout_mismatch", "check_listen"]

RCVBUF = 1 << 22  # bytes of receive buffer asked for: a burst of junk must not push out the session's datagrams
NONCES = 65536  # client nonces remembered (16 bytes each): a HELLO carrying one of them is a replay
ENDED = 8  # ended sessions remembered, to tell their client why (ERROR NO_SESSION)


class LabServer:
    """site_factory: () -> a LocalSite-like object (``actuators``, ``dt``, ``connect``, ``set_trial``,
    ``get_daq``, ``close``), called once per offered session. key: the link's key (None: none, loopback
    only). envelope: the lab's own limits (default: none). hold_timeout: s without a datagram that end
    a session, or withdraw an offer not taken up; max_gap: most missing steps filled by holding."""

    def __init__(self, site_factory, listen: str = "udp://127.0.0.1:0", *, key=None, envelope: Envelope = None,
                 hold_timeout: float = 10.0, ramp_time: float = 0.5, max_gap: int = 100, poll: float = 0.05,
                 hello_rate: float = 20.0, log=None):
        self.factory, self.listen = site_factory, parse_site_url(listen)
        if self.listen.scheme != "udp":
            raise LabLinkError(f"the lab listens on udp://HOST:PORT, not {listen!r}")
        self.key, self.envelope = as_key(key), envelope or Envelope()
        self.hold_timeout, self.ramp_time = float(hold_timeout), float(ramp_time)
        if not (0 < self.hold_timeout <= 3600 and 0 < self.ramp_time <= 60):  # as lab.hold_timeout, lab.ramp_time
            raise LabLinkError(f"expected 0 < hold_timeout <= 3600 s and 0 < ramp_time <= 60 s, got {hold_timeout!r}, "
                               f"{ramp_time!r}")
        self.max_gap, self.poll = int(max_gap), float(poll)
        self.log = Console(log or (lambda msg: None))
        self.url = str(self.listen)
        self.session = self.offer = None
        self._ended = collections.OrderedDict()  # session id -> ended _Session
        self._nonces = collections.OrderedDict()
        self._hellos = TokenBucket(hello_rate, max(1.0, hello_rate))
        self.should_abort = lambda: False  # run_lab: a forced exit (a third Ctrl-C or SIGTERM)
        self.unsafe = []  # sessions whose ramp to rest did not complete: why
        self._sock = None
        self._thread = None
        self._stop = threading.Event()
        self.counts = dict.fromkeys(
            ("sessions offers trials steps replays stale filled errors refused ramps ramp_steps expired withdrawn "
             "malformed unauthenticated unknown_session wrong_source rate_limited replayed_hello old_version "
             "ignored too_old").split(), 0)

    # -- life cycle -----------------------------------------------------------------------------------------
    def bind(self) -> str:
        """Open the socket; returns the address actually listened on (port 0 -> the one chosen). Refuses
        an address off loopback without a key."""
        if self._sock is None:
            family, addr = check_listen(self.listen, self.key)
            sock = socket.socket(family, socket.SOCK_DGRAM)
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
                sock.bind(addr)
            except OSError as e:
                sock.close()
                raise LabLinkError(f"cannot listen on {self.listen}: {e.strerror or e}") from None
            sock.settimeout(self.poll)
            self._sock = sock
            host, port = sock.getsockname()[:2]
            self.url = str(SiteUrl("udp", host, port))
        return self.url

    def start(self) -> "LabServer":
        """Serve in a daemon thread."""
        self.bind()
        self._stop.clear()
        self._thread = threading.Thread(target=self.serve_forever, name=f"lab {self.url}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        for s in (self.session, self.offer):
            if s is not None:
                self._end(s, "lab stopped")
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def serve_forever(self, stop_event: threading.Event | None = None) -> None:
        """Answer datagrams until ``stop_event`` (or :meth:`stop`) is set; each wait is ``poll`` s at most."""
        self.bind()
        stop = stop_event or self._stop
        while not stop.is_set() and not self._stop.is_set():
            try:
                data, addr = self._sock.recvfrom(65536)
            except TimeoutError:
                data = None
            except OSError:  # e.g. ICMP unreachable from a client that went away, or the socket closed
                if self._sock is None or self._sock.fileno() < 0:
                    return
                data = None
            now = time.monotonic()
            self.watchdog(now)  # before the datagram: one queued while the lab stalled must not count as heard
            if data is not None:
                self.handle(data, addr, now)
            if self.should_abort():  # a forced exit during a ramp: stop serving
                return

    def watchdog(self, now: float) -> None:
        """End the session (or withdraw the offer) not heard from for ``hold_timeout`` s: ramp to rest."""
        for s in (self.session, self.offer):
            if s is not None and now - s.rx > self.hold_timeout:
                self.counts["expired" if s.started else "withdrawn"] += 1
                self._end(s, f"no datagram for {self.hold_timeout:g} s (the lab's watchdog)")

    def stats(self) -> dict:
        return dict(self.counts)

    # -- one datagram ---------------------------------------------------------------------------------------
    def handle(self, data: bytes, addr, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        try:
            h = read_header(data)
        except ProtocolError as e:
            self.counts["malformed"] += 1
            if e.reason == "version":
                self._old_version(data, addr, e.version)
            return
        if h.type == MsgType.HELLO:
            return self._hello(data, h, addr, now)
        if h.type not in (MsgType.TRIAL, MsgType.BYE, MsgType.ERROR):  # HELLO_ACK, DAQ: not for a lab
            self.counts["ignored"] += 1
            return
        s = self._lookup(h.session)
        if s is None:
            self.counts["unknown_session"] += 1
            return
        if tuple(addr[:2]) != tuple(s.addr[:2]):
            self.counts["wrong_source"] += 1
            return
        try:
            m = unpack(data, s.key, h)
        except ProtocolError:
            self.counts["unauthenticated"] += 1
            return
        if s.ended:  # its own client, authenticated: tell it why
            if m.type == MsgType.TRIAL:
                self._error(s.addr, s.id, m.seq, Code.NO_SESSION, f"session {s.id:#010x} has ended: {s.ended}; "
                                                                   f"connect again", s.key, m.k, m.t)
            elif m.type == MsgType.BYE:
                self._send(s.addr, pack_bye(s.id, m.seq, key=s.key))
            return
        age = s.age(m.send_ns, now)
        if age > self.hold_timeout:  # sent longer ago than the watchdog allows: stale, whatever its arrival
            self.counts["too_old"] += 1
            self._end(s, f"a {m.type.name} sent {age:.3g} s ago, more than {self.hold_timeout:g} s (the lab's "
                         f"watchdog): not applied")
            return
        s.rx = now
        if m.type == MsgType.TRIAL:
            if s is self.offer:
                self.offer, self.session, s.started = None, s, True
                self.counts["sessions"] += 1
                self.log(f"lab: session {s.id:#010x} from {_where(s.addr)} started")
            self._trial(s, m)
        elif m.type == MsgType.BYE:
            self._end(s, "BYE")
            self._send(s.addr, pack_bye(s.id, m.seq, key=s.key))
        else:
            self._end(s, f"the client reported an error: {m.reason}")

    def _hello(self, data, h, addr, now) -> None:
        if h.key_id != self.key.id:
            self.counts["unauthenticated"] += 1
            self._note("key", f"lab: dropped a HELLO from {_where(addr)} under another key (key id {h.key_id:#010x}, "
                              f"this lab's {self.key.id:#010x})", now)
            return
        if not self._hellos.take(now):
            self.counts["rate_limited"] += 1
            return
        try:
            m = unpack(data, self.key, h)
        except ProtocolError:
            self.counts["unauthenticated"] += 1
            return
        for s in (self.offer, self.session):
            if s is not None and m.nonce == s.client_nonce:
                if s is self.offer and tuple(addr[:2]) == tuple(s.addr[:2]):  # a re-send: the same answer
                    self.counts["replays"] += 1
                    self._send(addr, s.ack_replay)
                else:
                    self.counts["replayed_hello"] += 1
                return
        if m.nonce in self._nonces:
            self.counts["replayed_hello"] += 1
            self._note("replay", f"lab: dropped a replayed HELLO from {_where(addr)}", now)
            return
        self._nonces[m.nonce] = None
        if len(self._nonces) > NONCES:
            self._nonces.popitem(last=False)
        hkey = hello_key(self.key, m.nonce)
        if self.session is not None:
            s = self.session
            self._error(addr, 0, m.seq, Code.BUSY, f"session {s.id:#010x} from {_where(s.addr)} holds the actuators "
                        f"(last datagram {now - s.rx:.1f} s ago); this lab ends a session after "
                        f"{self.hold_timeout:g} s without a datagram", hkey)
            return
        if self.offer is not None:
            self.counts["withdrawn"] += 1
            self._end(self.offer, f"offer withdrawn: a newer HELLO from {_where(addr)}")
        try:
            site = self.factory()
        except Exception as e:  # the lab's own failure, reported to the client
            self._error(addr, 0, m.seq, Code.LAB_FAULT, f"cannot make the lab's site: {e}", hkey)
            return
        why = layout_mismatch(m.dt, m.actuators, site.dt, site.actuators)
        if why:
            self._error(addr, 0, m.seq, Code.BAD_LAYOUT, why, hkey)
            _close(site)
            return
        try:
            site.connect()
            daq = site.get_daq()
        except Exception as e:
            self._error(addr, 0, m.seq, Code.LAB_FAULT, f"the lab's site failed to start: {e}", hkey)
            _close(site)
            return
        sid, lab_nonce = self._fresh_id(), nonce()
        s = LabSession(sid, session_key(self.key, m.nonce, lab_nonce, sid), m.nonce, addr, site, daq.disp, daq.force,
                       now)
        s.age(m.send_ns, now)  # the client's clock against the lab's, from the HELLO on
        s.ack = pack_hello_ack(sid, m.seq, lab_nonce, s.rest_disp, s.rest_force, key=hkey)
        s.ack_replay = pack_hello_ack(sid, m.seq, lab_nonce, s.rest_disp, s.rest_force, key=hkey, flags=Flag.REPLAY)
        self.offer = s
        self.counts["offers"] += 1
        self.log(f"lab: offered session {sid:#010x} to {_where(addr)}: {len(site.actuators)} actuators, "
                 f"dt {site.dt * 1e3:g} ms")
        self._send(addr, s.ack)

    def _trial(self, s: LabSession, m) -> None:
        out = s.trial(m, self.envelope, self.max_gap, self.counts)
        if isinstance(out, Refusal):
            self.counts["refused"] += out.code == Code.ENVELOPE
            self._error(s.addr, s.id, m.seq, out.code, out.reason, s.key, m.k, m.t)
            if out.end:
                self._end(s, out.end)
        elif out is not None:
            self._send(s.addr, out)

    # -- helpers --------------------------------------------------------------------------------------------
    def _end(self, s: LabSession, why: str) -> None:
        """End a session or withdraw an offer: ramp to rest (if it moved anything), release the site, remember why."""
        if s is self.session:
            self.session = None
        if s is self.offer:
            self.offer = None
        try:
            steps = s.ramp_to_rest(self.envelope, self.ramp_time, self.counts, self.should_abort)
            ramp = f" (ramped to rest in {steps} steps)" if steps else ""
        except Exception as e:  # noqa: BLE001 - the site failed (or a forced exit): say so, never "at rest"
            self.unsafe.append(f"session {s.id:#010x}: the ramp to rest failed: {type(e).__name__}: {e}")
            ramp = f" (the ramp to rest failed: {type(e).__name__}: {e}; NOT at rest)"
        _close(s.site)
        s.site, s.ended = None, why
        self._ended[s.id] = s
        if len(self._ended) > ENDED:
            self._ended.popitem(last=False)
        self.log(f"lab: session {s.id:#010x} ended: {why}{ramp}")

    def _lookup(self, sid):
        for s in (self.session, self.offer):
            if s is not None and s.id == sid:
                return s
        return self._ended.get(sid)

    def _fresh_id(self) -> int:
        while True:
            sid = secrets.randbits(32)
            if sid and self._lookup(sid) is None:
                return sid

    def _old_version(self, data, addr, version) -> None:
        self.counts["old_version"] += 1
        self._note("version", f"lab: dropped a protocol version {version} datagram from {_where(addr)}: this lab "
                              f"speaks version {VERSION}; run the same vbcs version at both ends", time.monotonic())
        # only a lab without a key answers: it listens on loopback, where no one off this host can send
        if not self.key.keyed and len(data) >= 16 and data[5] == MsgType.HELLO:
            self._send(addr, pack_v1_error(int.from_bytes(data[8:12], "little"), int.from_bytes(data[12:16], "little"),
                                           Code.BAD_VERSION, f"this lab speaks protocol version {VERSION}, the "
                                                             f"HELLO version {version}"))

    def _note(self, kind: str, msg: str, now: float, every: float = 5.0) -> None:
        """Log at most one line of a kind per ``every`` s (a flood must not flood the console)."""
        self.log.note(kind, msg, now, every)

    def _error(self, addr, sid, seq, code, reason, key, k=0, t=0.0) -> None:
        self.counts["errors"] += 1
        line = f"lab: ERROR to {_where(addr)} [{Code(code).name}]: {reason}"
        if code in (Code.ENVELOPE, Code.LAB_FAULT):  # each ends a session: always shown
            self.log(line)
        else:  # NO_SESSION to replays, BUSY to HELLOs, ...: one a second of each
            self._note(f"error {int(code)}", line, time.monotonic(), every=1.0)
        self._send(addr, pack_error(sid, seq, code, reason, key=key, k=k, t=t))

    def _send(self, addr, data: bytes) -> None:
        try:
            self._sock.sendto(data, addr)
        except (OSError, AttributeError):  # the client went away (or the lab stopped); the watchdog cleans up
            pass


def check_listen(listen, key):
    """(family, sockaddr) to listen on; LabLinkError if it is off loopback and there is no key."""
    url = parse_site_url(listen) if isinstance(listen, str) else listen
    family, addr = resolve(url)
    key = as_key(key)
    if not is_loopback(addr) and not key.keyed:
        raise LabLinkError(f"{url}: not a loopback address: a lab on the network needs a key (--key FILE; make one "
                           f"with vbcs lab --make-key FILE)")
    if not is_loopback(addr) and weakness(key.secret):
        raise LabLinkError(f"{url}: not a loopback address: a lab on the network needs a key no one can guess, this "
                           f"one is weak ({weakness(key.secret)}); make one with vbcs lab --make-key FILE")
    return family, addr


def _close(site) -> None:
    try:
        site.close()
    except Exception:
        pass


def _where(addr) -> str:
    return f"{addr[0]}:{addr[1]}"


def run_lab(url: str, site_factory, stop_event: threading.Event | None = None, *, log=None, should_abort=None,
            **options) -> dict:
    """Serve the lab on ``url`` in this thread until ``stop_event`` is set (or Ctrl-C); returns the counters
    and ``unsafe``: the sessions whose ramp to rest did not complete (empty: every actuator is at rest).
    ``should_abort()``: a forced exit, asked before each step of a ramp to rest (and then serving stops).
    ``options``: :class:`LabServer`'s (key, envelope, hold_timeout, ramp_time, max_gap, poll, hello_rate)."""
    server = LabServer(site_factory, url, log=log, **options)
    if should_abort is not None:
        server.should_abort = should_abort
    where = server.bind()
    keyed = f"key id {server.key.id:#010x}" if server.key.keyed else "NO KEY: not authenticated"
    (log or (lambda msg: None))(f"lab: listening on {where} (protocol version {VERSION}, {keyed}; envelope: "
                                f"{server.envelope.describe()}; hold {server.hold_timeout:g} s)")
    try:
        server.serve_forever(stop_event)
    finally:
        server.stop()
    return {**server.stats(), "unsafe": list(server.unsafe)}


serve = run_lab  # serve(address, site_factory): the same
