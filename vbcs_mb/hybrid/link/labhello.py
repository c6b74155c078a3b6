"""How the emulated lab (:class:`~vbcs_mb.hybrid.link.labserver.LabServer`) answers a HELLO: an authenticated
HELLO with a fresh nonce gets an offer (a session id and nonce of the lab's choosing, in a HELLO_ACK with the
measurement at rest); one while a session is open gets ERROR BUSY; a replayed nonce is not answered; a HELLO of
another protocol version gets ERROR BAD_VERSION in its own version (if it authenticates, or from a lab without
a key on loopback). :class:`Greeter` is the part of the server's class that does this, on its state and its
``_send`` / ``_note`` / ``_lookup``."""

from __future__ import annotations

import secrets
import time

from .auth import hello_key, nonce, session_key
from .labsession import LabSession, layout_mismatch
from .protocol import SAME_LAYOUT, VERSION, Code, Flag, MsgType, ProtocolError, pack_error, pack_hello_ack, pack_v1_error, \
    read_header, unpack


NONCES = 65536  # client nonces remembered (16 bytes each): a HELLO carrying one of them is a replay


class Greeter:
    """The HELLO side of a LabServer (see the module doc)."""

    def _hello(self, data, h, addr, now) -> None:
        if h.key_id != self.key.id:
            self.counts["unauthenticated"] += 1
            self._note("key", f"lab: dropped a HELLO from {where(addr)} under another key (key id {h.key_id:#010x}, "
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
            self._note("replay", f"lab: dropped a replayed HELLO from {where(addr)}", now)
            return
        self._nonces[m.nonce] = None
        if len(self._nonces) > NONCES:
            self._nonces.popitem(last=False)
        hkey = hello_key(self.key, m.nonce)
        if self.session is not None:
            s = self.session
            self._error(addr, 0, m.seq, Code.BUSY, f"session {s.id:#010x} from {where(s.addr)} holds the actuators "
                        f"(last datagram {now - s.rx:.1f} s ago); this lab ends a session after "
                        f"{self.hold_timeout:g} s without a datagram", hkey)
            return
        if self.offer is not None:
            self.counts["withdrawn"] += 1
            self._end(self.offer, f"offer withdrawn: a newer HELLO from {where(addr)}")
        try:
            site = self.factory()
        except Exception as e:  # the lab's own failure, reported to the client
            self._error(addr, 0, m.seq, Code.LAB_FAULT, f"cannot make the lab's site: {e}", hkey)
            return
        why = layout_mismatch(m.dt, m.actuators, site.dt, site.actuators)
        if why:
            self._error(addr, 0, m.seq, Code.BAD_LAYOUT, why, hkey)
            close_site(site)
            return
        try:
            site.connect()
            daq = site.get_daq()
        except Exception as e:
            self._error(addr, 0, m.seq, Code.LAB_FAULT, f"the lab's site failed to start: {e}", hkey)
            close_site(site)
            return
        sid, lab_nonce = self._fresh_id(), nonce()
        s = LabSession(sid, session_key(self.key, m.nonce, lab_nonce, sid), m.nonce, addr, site, daq.disp, daq.force,
                       now)
        s.age(m.send_ns, now)  # the client's clock against the lab's, from the HELLO on
        s.ack = pack_hello_ack(sid, m.seq, lab_nonce, s.rest_disp, s.rest_force, key=hkey)
        s.ack_replay = pack_hello_ack(sid, m.seq, lab_nonce, s.rest_disp, s.rest_force, key=hkey, flags=Flag.REPLAY)
        self.offer = s
        self.counts["offers"] += 1
        self.log(f"lab: offered session {sid:#010x} to {where(addr)}: {len(site.actuators)} actuators, "
                 f"dt {site.dt * 1e3:g} ms")
        self._send(addr, s.ack)

    def _fresh_id(self) -> int:
        while True:
            sid = secrets.randbits(32)
            if sid and self._lookup(sid) is None:
                return sid

    def _old_version(self, data, addr, version) -> None:
        self.counts["old_version"] += 1
        self._note("version", f"lab: dropped a protocol version {version} datagram from {where(addr)}: this lab "
                              f"speaks version {VERSION}; run the same vbcs version at both ends", time.monotonic())
        if version in SAME_LAYOUT and data[5] == MsgType.HELLO:  # laid out as ours: answer in its version,
            return self._other_hello(data, addr, version)  # if it authenticates
        # only a lab without a key answers: it listens on loopback, where no one off this host can send
        if not self.key.keyed and len(data) >= 16 and data[5] == MsgType.HELLO:
            self._send(addr, pack_v1_error(int.from_bytes(data[8:12], "little"), int.from_bytes(data[12:16], "little"),
                                           Code.BAD_VERSION, f"this lab speaks protocol version {VERSION}, the "
                                                             f"HELLO version {version}"))

    def _other_hello(self, data, addr, version) -> None:
        """A HELLO of another version laid out as ours (SAME_LAYOUT), under this lab's key (at most
        ``hello_rate`` a second are checked): ERROR BAD_VERSION in the HELLO's own version, under its K_h."""
        try:
            h = read_header(data, SAME_LAYOUT)
            if h.key_id != self.key.id or not self._hellos.take(time.monotonic()):
                return
            m = unpack(data, self.key, h)
        except ProtocolError:
            return
        self._send(addr, pack_error(0, m.seq, Code.BAD_VERSION, f"this lab speaks protocol version {VERSION}, the "
                                                                 f"HELLO version {version}",
                                    key=hello_key(self.key, m.nonce), version=version))


def where(addr) -> str:
    return f"{addr[0]}:{addr[1]}"


def close_site(site) -> None:
    """Release a session's site, whatever its close() raises (the session is over either way)."""
    try:
        site.close()
    except Exception:
        pass

