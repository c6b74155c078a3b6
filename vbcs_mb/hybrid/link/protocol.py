"""The remote-lab wire protocol, version 2: one UDP datagram per message, authenticated (``docs/protocol.md``).

Every datagram is a fixed 48-byte little-endian header, a payload whose length follows from
the message type and ``n``, and a 32-byte HMAC-SHA256 tag over everything before it, under a
key derived from the link's key file (:mod:`vbcs_mb.hybrid.link.auth`). The client says HELLO
(with a fresh nonce), the lab answers HELLO_ACK with a session id of its choosing (or ERROR);
then, once per step, TRIAL (n commands) -> DAQ (n displacements then n forces), the DAQ
echoing the TRIAL's ``seq``, ``k`` and ``t``; BYE ends the session.

Reading is two steps, so a receiver can drop most junk before computing a tag:
:func:`read_header` (length, magic, version, type: cheap) then :func:`unpack` (the tag, the payload).

>>> from vbcs_mb.hybrid.link.auth import Key
>>> key = Key.from_secret(bytes(32))
>>> b = pack_trial(7, 3, 1, 1e-3, [0.002, -0.001], key=key, send_ns=0)
>>> len(b), b[:4], b[4]
(96, b'VBHT', 2)
>>> m = unpack(b, key)
>>> m.type.name, m.session, m.seq, m.k, m.t, m.values.tolist()
('TRIAL', 7, 3, 1, 0.001, [0.002, -0.001])
>>> unpack(b, Key.from_secret(bytes(range(32))))
Traceback (most recent call last):
...
vbcs_mb.errors.ProtocolError: TRIAL datagram does not authenticate (key id 0x3c4a88ce in the header, this end's 0xe5ef67dc)
"""

from __future__ import annotations

import enum
import hmac
import struct
import time
import zlib
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ...errors import ProtocolError
from ..site import ActuatorSpec
from .auth import NONCE_BYTES, Key

MAGIC = b"VBHT"  # bytes 0-3 of every datagram, in every version
VERSION = 2  # byte 4
HEADER = struct.Struct("<4sBBHIIQdQHHI")  # magic version type flags session seq k t send_ns n code key_id
HEADER_SIZE = HEADER.size  # 48
_KTS = struct.Struct("<QdQ")  # k t send_ns, at offset 16
TAG_SIZE = 32  # HMAC-SHA256, at the end of every datagram
ACTUATOR = struct.Struct("<BBHI16s")  # kind control reserved reserved name (HELLO payload, per actuator)
MAX_N = 1024  # actuators per datagram (a DAQ of 87 fits an Ethernet frame)
MAX_REASON = 1024  # bytes of an ERROR's UTF-8 reason on the wire
SHOWN_REASON = 240  # characters of a peer's reason that are ever shown or recorded


class MsgType(enum.IntEnum):
    HELLO = 1  # client -> lab: open a session (dt, client nonce, actuator layout)
    HELLO_ACK = 2  # lab -> client: accepted; session id in the header, lab nonce, initial measurement (2n)
    TRIAL = 3  # client -> lab: commands of step k (n)
    DAQ = 4  # lab -> client: measurements of step k (2n), echoing the TRIAL's seq
    BYE = 5  # client -> lab: bring the actuators to rest, end; lab -> client: done
    ERROR = 6  # either way: a refusal or a fault, UTF-8 reason (n bytes)


class Flag(enum.IntFlag):
    REPLAY = 1  # lab: this DAQ / HELLO_ACK answers a repeated seq; the lab did not step again
    RESENT = 2  # client: a re-send of a TRIAL / HELLO with the same seq


class Code(enum.IntEnum):
    """ERROR codes (header field ``code``)."""

    BAD_VERSION = 1  # the HELLO's protocol version is not the lab's
    BAD_LAYOUT = 2  # dt, actuator count, kind or control differ from the lab's
    NO_SESSION = 3  # the session has ended (BYE, watchdog, refusal, fault, withdrawn offer)
    BAD_MESSAGE = 4  # well-formed but refused: wrong n, non-finite command, step k going back
    LAB_FAULT = 5  # the lab's controller or specimen failed; the session is over
    BUSY = 6  # another session holds the actuators; nothing changed
    ENVELOPE = 7  # a command (or a measurement) outside the lab's own limits: not applied, ramped to rest, ended


KINDS = {"vertical": 1, "horizontal": 2}
CONTROLS = {"disp": 1, "force": 2}
_KIND_NAMES = {v: k for k, v in KINDS.items()}
_CONTROL_NAMES = {v: k for k, v in CONTROLS.items()}


class Header(NamedTuple):
    type: MsgType
    flags: int
    session: int
    seq: int
    n: int
    code: int
    key_id: int


@dataclass(frozen=True)
class Message:
    """One decoded, authenticated datagram. ``values``: TRIAL n commands; DAQ and HELLO_ACK 2n values, the n
    displacements (m) then the n forces (N). ``nonce``: HELLO the client's, HELLO_ACK the lab's; ``dt`` and
    ``actuators``: HELLO only; ``reason``: ERROR only, printable and at most SHOWN_REASON characters."""

    type: MsgType
    session: int
    seq: int
    k: int = 0
    t: float = 0.0
    send_ns: int = 0
    flags: int = 0
    code: int = 0
    n: int = 0
    values: np.ndarray | None = None
    dt: float | None = None
    actuators: tuple = ()
    reason: str = ""
    nonce: bytes = b""

    @property
    def disp(self) -> np.ndarray:
        return self.values[: self.n]

    @property
    def force(self) -> np.ndarray:
        return self.values[self.n :]


_SIZES = {MsgType.HELLO: (8 + NONCE_BYTES, ACTUATOR.size), MsgType.HELLO_ACK: (NONCE_BYTES, 16),
          MsgType.TRIAL: (0, 8), MsgType.DAQ: (0, 16), MsgType.BYE: (0, 0), MsgType.ERROR: (0, 1)}
_TYPES = {int(t): t for t in MsgType}


def payload_size(mtype: int, n: int) -> int:
    """Bytes between the header and the tag for a message of type ``mtype`` and count ``n``."""
    base, per = _SIZES[mtype]
    return base + per * n


def clean_reason(text: str, limit: int = SHOWN_REASON) -> str:
    """A peer's reason made safe to show and record: one line of printable characters, at most ``limit``.

    >>> clean_reason("valve\\x1b[2J stuck\\nat 3 mm")
    'valve?[2J stuck?at 3 mm'
    """
    text = "".join(c if c.isprintable() else "?" for c in text[: limit + 1])
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _frame(mtype, session, seq, k, t, send_ns, n, payload: bytes, key: Key, flags=0, code=0) -> bytes:
    if not 0 <= n <= (MAX_REASON if mtype == MsgType.ERROR else MAX_N):
        raise ProtocolError("length", f"cannot pack {MsgType(mtype).name}: n={n} is out of range")
    if k < 0:
        raise ProtocolError("length", f"cannot pack {MsgType(mtype).name}: step k={k} is negative")
    send_ns = time.monotonic_ns() if send_ns is None else send_ns
    head = HEADER.pack(MAGIC, VERSION, int(mtype), int(flags), session & 0xFFFFFFFF, seq & 0xFFFFFFFF, int(k),
                       float(t), int(send_ns), n, int(code), key.id)
    body = head + payload
    return body + key.tag(body)


def _f8(values, n: int, what: str) -> bytes:
    a = np.ascontiguousarray(values, dtype="<f8").ravel()
    if a.size != n:
        raise ProtocolError("length", f"cannot pack {what}: {a.size} values, expected {n}")
    return a.tobytes()


def pack_hello(seq: int, dt: float, actuators, nonce: bytes, *, key: Key, flags: int = 0,
               send_ns: int | None = None) -> bytes:
    """Client -> lab, under the link's key: open a session for loop step ``dt`` (s) and this actuator
    layout; ``nonce``: 16 fresh random bytes (the same in a re-send). The session field is 0."""
    if len(nonce) != NONCE_BYTES:
        raise ProtocolError("length", f"cannot pack HELLO: the nonce has {len(nonce)} bytes, not {NONCE_BYTES}")
    parts = [struct.pack("<d", dt), bytes(nonce)]
    for a in actuators:
        if a.kind not in KINDS or a.control not in CONTROLS:
            raise ProtocolError("length", f"cannot pack HELLO: actuator {a.name!r} has kind {a.kind!r}, "
                                          f"control {a.control!r}")
        parts.append(ACTUATOR.pack(KINDS[a.kind], CONTROLS[a.control], 0, 0, a.name.encode()[:16]))
    return _frame(MsgType.HELLO, 0, seq, 0, 0.0, send_ns, len(actuators), b"".join(parts), key, flags)


def pack_hello_ack(session: int, seq: int, lab_nonce: bytes, disp, force, *, key: Key, flags: int = 0,
                   send_ns: int | None = None) -> bytes:
    """Lab -> client, under the HELLO's key: session ``session`` (nonzero, the lab's choice) accepted;
    the lab's nonce; the measurement at rest (k = 0, t = 0)."""
    n = len(disp)
    return _frame(MsgType.HELLO_ACK, session, seq, 0, 0.0, send_ns, n,
                  bytes(lab_nonce) + _f8(disp, n, "HELLO_ACK disp") + _f8(force, n, "HELLO_ACK force"), key, flags)


def pack_trial(session: int, seq: int, k: int, t: float, command, *, key: Key, flags: int = 0,
               send_ns: int | None = None) -> bytes:
    """Client -> lab: the commands of step k (time t, s): m for disp control, N for force control."""
    a = np.ascontiguousarray(command, dtype="<f8").ravel()
    return _frame(MsgType.TRIAL, session, seq, k, t, send_ns, a.size, a.tobytes(), key, flags)


def pack_daq(session: int, seq: int, k: int, t: float, disp, force, *, key: Key, flags: int = 0,
             send_ns: int | None = None) -> bytes:
    """Lab -> client: what was measured at the end of step k; ``seq``, ``k``, ``t`` echo the TRIAL."""
    n = len(disp)
    return _frame(MsgType.DAQ, session, seq, k, t, send_ns, n, _f8(disp, n, "DAQ disp") + _f8(force, n, "DAQ force"),
                  key, flags)


def pack_bye(session: int, seq: int, *, key: Key, send_ns: int | None = None) -> bytes:
    return _frame(MsgType.BYE, session, seq, 0, 0.0, send_ns, 0, b"", key)


def pack_error(session: int, seq: int, code: int, reason: str, *, key: Key, k: int = 0, t: float = 0.0,
               send_ns: int | None = None) -> bytes:
    """Either way: refuse the datagram (session, seq) with ``code`` and a one-line reason."""
    text = clean_reason(reason, MAX_REASON).encode("utf-8")[:MAX_REASON]
    return _frame(MsgType.ERROR, session, seq, k, t, send_ns, len(text), text, key, code=code)


def read_header(datagram) -> Header:
    """The header of a datagram, checked for what costs nothing: length, magic, version, type, and the
    length its type and n imply. Not authenticated: use it to choose the key, then :func:`unpack`."""
    b = datagram
    if len(b) < 8:
        raise ProtocolError("short", f"short datagram: {len(b)} bytes, the header and tag alone are "
                                     f"{HEADER_SIZE + TAG_SIZE}")
    if b[:4] != MAGIC:
        raise ProtocolError("magic", f"not a vbcs datagram: magic {bytes(b[:4])!r}, expected {MAGIC!r}")
    if b[4] != VERSION:
        raise ProtocolError("version", f"protocol version {b[4]}, this end speaks version {VERSION}", b[4])
    if len(b) < HEADER_SIZE + TAG_SIZE:
        raise ProtocolError("short", f"short datagram: {len(b)} bytes, the header and tag alone are "
                                     f"{HEADER_SIZE + TAG_SIZE}", VERSION)
    _, _, mtype, flags, session, seq, _, _, _, n, code, key_id = HEADER.unpack_from(b)
    if mtype not in _TYPES:
        raise ProtocolError("type", f"unknown message type {mtype}", VERSION)
    mtype = _TYPES[mtype]
    limit = MAX_REASON if mtype == MsgType.ERROR else MAX_N
    want = HEADER_SIZE + payload_size(mtype, min(n, limit)) + TAG_SIZE
    if n > limit or len(b) != want:
        raise ProtocolError("length", f"bad {mtype.name} datagram: {len(b)} bytes for n={n}, expected {want}"
                                      + (f" (n is at most {limit})" if n > limit else ""), VERSION)
    return Header(mtype, flags, session, seq, n, code, key_id)


def authentic(datagram, key: Key) -> bool:
    """Whether the datagram's tag is the HMAC-SHA256 under ``key`` of everything before it."""
    return hmac.compare_digest(datagram[-TAG_SIZE:], key.tag(datagram[:-TAG_SIZE]))


def unpack(datagram, key: Key, head: Header | None = None) -> Message:
    """Decode one datagram under ``key``; :class:`ProtocolError` if it is malformed (as in :func:`read_header`)
    or does not authenticate ("auth"). ``head``: its :func:`read_header`, if already read."""
    b = datagram if isinstance(datagram, bytes) else bytes(datagram)
    h = head or read_header(b)
    if not authentic(b, key):
        raise ProtocolError("auth", f"{h.type.name} datagram does not authenticate (key id {h.key_id:#010x} in the "
                                    f"header, this end's {key.id:#010x})", VERSION)
    k, t, send_ns = _KTS.unpack_from(b, 16)
    at = HEADER_SIZE
    if h.type == MsgType.TRIAL or h.type == MsgType.DAQ:  # the hot path: positional, no copies but one
        count = h.n if h.type == MsgType.TRIAL else 2 * h.n
        return Message(h.type, h.session, h.seq, k, t, send_ns, h.flags, h.code, h.n,
                       np.frombuffer(b, "<f8", count, at).copy())
    head = dict(type=h.type, session=h.session, seq=h.seq, k=k, t=t, send_ns=send_ns, flags=h.flags, code=h.code,
                n=h.n)
    if h.type == MsgType.HELLO_ACK:
        return Message(**head, nonce=b[at:at + NONCE_BYTES],
                       values=np.frombuffer(b, "<f8", 2 * h.n, at + NONCE_BYTES).astype(float))
    if h.type == MsgType.HELLO:
        (dt,) = struct.unpack_from("<d", b, at)
        nonce, at = b[at + 8:at + 8 + NONCE_BYTES], at + 8 + NONCE_BYTES
        acts = []
        for i in range(h.n):
            kind, control, _, _, name = ACTUATOR.unpack_from(b, at + i * ACTUATOR.size)
            if kind not in _KIND_NAMES or control not in _CONTROL_NAMES:
                raise ProtocolError("length", f"bad HELLO datagram: actuator {i} has kind code {kind}, "
                                              f"control code {control}", VERSION)
            acts.append(ActuatorSpec(clean_reason(name.rstrip(b"\0").decode("utf-8", "replace"), 16),
                                     _KIND_NAMES[kind], _CONTROL_NAMES[control]))
        return Message(**head, dt=dt, nonce=nonce, actuators=tuple(acts))
    if h.type == MsgType.ERROR:
        return Message(**head, reason=clean_reason(b[at:at + h.n].decode("utf-8", "replace")))
    return Message(**head)


# -- version 1, for one purpose: telling an old peer on loopback which version this end speaks -------------------
V1_HEADER = struct.Struct("<4sBBHIIQdQHHI")  # as HEADER, the last field a CRC-32 of the rest


def pack_v1_error(session: int, seq: int, code: int, reason: str) -> bytes:
    """A version-1 ERROR (CRC-32, no tag): what a version-1 client can read."""
    text = reason.encode("ascii", "replace")[:MAX_REASON]
    buf = bytearray(V1_HEADER.pack(MAGIC, 1, MsgType.ERROR, 0, session, seq, 0, 0.0, 0, len(text), code, 0) + text)
    struct.pack_into("<I", buf, 44, zlib.crc32(bytes(buf[48:]), zlib.crc32(bytes(buf[:44]))))
    return bytes(buf)
