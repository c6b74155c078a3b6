"""The wire protocol, version 3: layout, authentication, the keys and the key file."""

import doctest
import os
import re
import struct

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given, settings, strategies as st
from labkit import ACTS, KEY

from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid.link import auth, limits, protocol
from vbcs_mb.hybrid.link.auth import Key, KeyFileError, hello_key, make_key_file, read_key_file, session_key
from vbcs_mb.hybrid.link.protocol import (Code, Flag, MsgType, ProtocolError, clean_reason, pack_arm, pack_bye,
                                          pack_daq, pack_error, pack_hello, pack_hello_ack, pack_ready, pack_trial,
                                          pack_v1_error, read_header, unpack, v1_error_reason)

EXAMPLES = int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", "200"))
NC, NL = bytes(range(16)), bytes(range(16, 32))
SK = session_key(KEY, NC, NL, 7)  # a session's key
HK = hello_key(KEY, NC)


def test_doctests_pass():
    for module in (protocol, auth, limits):
        result = doctest.testmod(module)
        assert result.failed == 0 and result.attempted > 0, module.__name__


def test_round_trip_every_message_type():
    vals = np.array([0.0, -0.0, 5e-324, 1.2345678901234567e-3, -1e300, np.pi])  # bits, sign of zero, subnormal
    m = unpack(pack_trial(0xDEADBEEF, 2**32 - 1, 2**40, 12.345, vals, key=SK, flags=Flag.RESENT, send_ns=987654321),
               SK)
    assert (m.type, m.session, m.seq, m.k, m.t, m.send_ns, m.flags, m.n) == \
           (MsgType.TRIAL, 0xDEADBEEF, 2**32 - 1, 2**40, 12.345, 987654321, Flag.RESENT, 6)
    assert m.values.tobytes() == vals.tobytes()
    m = unpack(pack_daq(7, 9, 3, 0.003, vals[:3], vals[3:], key=SK, flags=Flag.REPLAY), SK)
    assert (m.type, m.seq, m.k, m.t, m.flags) == (MsgType.DAQ, 9, 3, 0.003, Flag.REPLAY)
    assert m.disp.tobytes() == vals[:3].tobytes() and m.force.tobytes() == vals[3:].tobytes()
    m = unpack(pack_hello(1, 1e-3, ACTS, NC, key=KEY), KEY)
    assert (m.type, m.session, m.dt, m.n, m.nonce) == (MsgType.HELLO, 0, 1e-3, 3, NC)
    assert [(a.name, a.kind, a.control) for a in m.actuators] == [(a.name, a.kind, a.control) for a in ACTS]
    m = unpack(pack_hello_ack(7, 1, NL, [1.0, 2.0], [3.0, 4.0], key=HK), HK)
    assert (m.type, m.session, m.n, m.nonce, m.disp.tolist(), m.force.tolist()) == \
           (MsgType.HELLO_ACK, 7, 2, NL, [1.0, 2.0], [3.0, 4.0])
    m = unpack(pack_error(7, 4, Code.ENVELOPE, "pression perdue, vérin 2", key=SK, k=4, t=0.004), SK)
    assert (m.type, m.code, m.k, m.reason) == (MsgType.ERROR, Code.ENVELOPE, 4, "pression perdue, vérin 2")
    m = unpack(pack_bye(7, 5, key=SK), SK)
    assert (m.type, m.session, m.seq, m.n) == (MsgType.BYE, 7, 5, 0)
    b = pack_arm(7, 2, key=SK, flags=Flag.PACED | Flag.RESENT)
    m = unpack(b, SK)
    assert len(b) == 80 and (m.type, m.session, m.seq, m.n, m.flags) == (MsgType.ARM, 7, 2, 0, Flag.PACED | Flag.RESENT)
    b = pack_ready(7, 2, vals[:3], vals[3:], key=SK, flags=Flag.REPLAY)
    m = unpack(b, SK)
    assert len(b) == 48 + 16 * 3 + 32 and (m.type, m.seq, m.k, m.t, m.n, m.flags) == (MsgType.READY, 2, 0, 0.0, 3,
                                                                                        Flag.REPLAY)
    assert m.disp.tobytes() == vals[:3].tobytes() and m.force.tobytes() == vals[3:].tobytes()


def test_an_older_version_laid_out_alike_is_read_only_when_asked():
    old = pack_error(0, 1, Code.BAD_VERSION, "this lab speaks protocol version 3, the HELLO version 2", key=HK,
                     version=2)
    assert old[4] == 2
    with pytest.raises(ProtocolError, match="^protocol version 2, this end speaks version 3$"):
        read_header(old)
    h = read_header(old, versions=(2, 3))
    m = unpack(old, HK, h)
    assert (h.version, m.type, m.code, m.reason) == (2, MsgType.ERROR, Code.BAD_VERSION,
                                                     "this lab speaks protocol version 3, the HELLO version 2")
    assert v1_error_reason(old) is None
    assert v1_error_reason(pack_v1_error(0, 1, Code.BAD_VERSION, "this lab speaks protocol version 2")) == \
        "this lab speaks protocol version 2"


def test_header_bytes_are_those_of_the_spec():
    b = pack_trial(0x01020304, 0x0A0B0C0D, 42, 0.5, [1.5, -2.0], key=SK, flags=Flag.RESENT, send_ns=0x1122334455667788)
    assert len(b) == 48 + 16 + 32
    assert b[0:4] == b"VBHT" and b[4] == 3 and b[5] == 3  # magic, version, TRIAL
    assert struct.unpack_from("<HIIQdQHHI", b, 6) == (2, 0x01020304, 0x0A0B0C0D, 42, 0.5, 0x1122334455667788, 2, 0,
                                                      KEY.id)
    assert struct.unpack_from("<2d", b, 48) == (1.5, -2.0)
    import hmac

    assert b[-32:] == hmac.digest(SK.secret, b[:-32], "sha256")  # the tag: HMAC-SHA256 of all before it
    h = pack_hello(1, 1e-3, ACTS[2:], NC, key=KEY)
    assert struct.unpack_from("<d16sBBHI16s", h, 48) == (1e-3, NC, 2, 2, 0, 0, b"act3" + bytes(12))
    assert len(h) == 48 + 8 + 16 + 24 + 32 and h[8:12] == bytes(4)  # a HELLO's session field is 0
    assert len(pack_hello_ack(7, 1, NL, [0.0], [0.0], key=HK)) == 48 + 16 + 16 + 32


def test_the_docs_test_vector_is_what_the_code_computes():
    doc = (ROOT / "docs/protocol.md").read_text()
    k = Key.from_secret(bytes(range(32)))
    ks = session_key(k, NC, NL, 0x01020304)
    b = pack_trial(0x01020304, 5, 1, 0.001, [0.002, -0.001], key=ks, send_ns=123456789)
    assert f"key id = {k.id:#010x}" in doc
    assert f"K_h = {hello_key(k, NC).secret.hex()}" in doc
    assert f"K_s = {ks.secret.hex()}" in doc
    block = doc.split("<!-- test vector -->")[1].split("```")[1]  # the hex lines of the code block after it
    shown = "".join(re.findall(r"^([0-9a-f ]+)$", block, re.M)).replace(" ", "")
    assert shown == b.hex()


GOOD = pack_trial(7, 3, 1, 1e-3, [0.002, -0.001, 10.0], key=SK)


def _patched(b, offset, fmt, value):
    b = bytearray(b)
    struct.pack_into(fmt, b, offset, value)
    return bytes(b)


MALFORMED = [
    (b"", "short", "short datagram: 0 bytes, the header and tag alone are 80"),
    (GOOD[:7], "short", "short datagram: 7 bytes, the header and tag alone are 80"),
    (GOOD[:79], "short", "short datagram: 79 bytes, the header and tag alone are 80"),
    (b"XXXX" + GOOD[4:], "magic", "not a vbcs datagram: magic b'XXXX', expected b'VBHT'"),
    (GOOD[:4] + b"\x01" + GOOD[5:], "version", "protocol version 1, this end speaks version 3"),
    (GOOD[:4] + b"\x02" + GOOD[5:], "version", "protocol version 2, this end speaks version 3"),
    (_patched(GOOD, 5, "<B", 9), "type", "unknown message type 9"),
    (GOOD[:-8], "length", "bad TRIAL datagram: 96 bytes for n=3, expected 104"),
    (GOOD + bytes(8), "length", "bad TRIAL datagram: 112 bytes for n=3, expected 104"),
    (_patched(GOOD, 40, "<H", 2000), "length", "bad TRIAL datagram: 104 bytes for n=2000, expected 8272 (n is at most "
                                                "1024)"),
    (_patched(GOOD, 5, "<B", MsgType.DAQ), "length", "bad DAQ datagram: 104 bytes for n=3, expected 128"),
]


@pytest.mark.parametrize("datagram, reason, message", MALFORMED, ids=[f"{r}-{i}" for i, (_, r, _) in enumerate(MALFORMED)])
def test_malformed_datagrams_raise_protocol_error(datagram, reason, message):
    with pytest.raises(ProtocolError) as e:
        unpack(datagram, SK)
    assert isinstance(e.value, VbcsError) and e.value.reason == reason and str(e.value) == message


def test_a_datagram_authenticates_only_under_its_own_key():
    other_session = session_key(KEY, NC, NL, 8)
    other_hello = session_key(KEY, bytes(16), NL, 7)
    for key in (KEY, HK, other_session, other_hello, Key.from_secret(bytes(32)), auth.NO_KEY):
        with pytest.raises(ProtocolError, match=r"^TRIAL datagram does not authenticate") as e:
            unpack(GOOD, key)
        assert e.value.reason == "auth"
    ack = pack_hello_ack(7, 1, NL, [0.0], [0.0], key=HK)
    with pytest.raises(ProtocolError, match="does not authenticate"):  # an answer to another HELLO's nonce
        unpack(ack, hello_key(KEY, bytes(16)))


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(kind=st.sampled_from(["trial", "daq", "hello", "ack", "error", "bye"]), where=st.integers(0, 10**6),
       mask=st.integers(1, 255))
def test_any_changed_byte_is_refused(kind, where, mask):
    b = {"trial": GOOD, "daq": pack_daq(7, 3, 1, 1e-3, [1.0, 2.0], [3.0, 4.0], key=SK),
         "hello": pack_hello(1, 1e-3, ACTS, NC, key=KEY), "ack": pack_hello_ack(7, 1, NL, [1.0], [2.0], key=HK),
         "error": pack_error(7, 3, Code.LAB_FAULT, "hydraulics", key=SK), "bye": pack_bye(7, 9, key=SK)}[kind]
    key = {"hello": KEY, "ack": HK}.get(kind, SK)
    assert unpack(b, key).type  # the original is fine
    bad = bytearray(b)
    bad[where % len(b)] ^= mask
    with pytest.raises(ProtocolError):  # a changed byte anywhere: header, payload or tag
        unpack(bytes(bad), key)


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(st.text(max_size=3000))
def test_a_peers_reason_is_made_printable_and_bounded(text):
    m = unpack(pack_error(7, 3, Code.LAB_FAULT, text, key=SK), SK)
    assert m.reason.isprintable() and len(m.reason) <= protocol.SHOWN_REASON
    assert len(pack_error(7, 3, Code.LAB_FAULT, text, key=SK)) <= 48 + protocol.MAX_REASON + 32


def test_clean_reason_examples():
    assert clean_reason("ok: 3 mm") == "ok: 3 mm"
    assert clean_reason("\x1b]0;pwned\x07line\r\nnext") == "?]0;pwned?line??next"
    assert clean_reason("x" * 500) == "x" * 237 + "..."


def test_v1_error_reads_as_version_1_specified_it():
    import zlib

    b = pack_v1_error(0x55, 1, Code.BAD_VERSION, "this lab speaks protocol version 2")
    assert b[:6] == b"VBHT\x01\x06" and len(b) == 48 + 34
    assert struct.unpack_from("<I", b, 44)[0] == zlib.crc32(b[48:], zlib.crc32(b[:44]))  # v1's CRC
    assert struct.unpack_from("<IIQdQHH", b, 8) == (0x55, 1, 0, 0.0, 0, 34, Code.BAD_VERSION)
    with pytest.raises(ProtocolError, match="^protocol version 1, this end speaks version 3$"):
        read_header(b)


# -- the key file ---------------------------------------------------------------------------------------------
def test_make_key_writes_a_private_random_key_once(tmp_path):
    path = tmp_path / "lab.key"
    k = make_key_file(path)
    text = path.read_text()
    assert re.fullmatch(r"[0-9a-f]{64}\n", text) and (path.stat().st_mode & 0o777) == 0o600
    assert read_key_file(path).secret == k.secret == bytes.fromhex(text) and k.id == read_key_file(path).id
    assert make_key_file(tmp_path / "other.key").secret != k.secret  # random
    with pytest.raises(KeyFileError, match=r"^--make-key .*lab.key: the file exists; a key is never overwritten"):
        make_key_file(path)
    assert path.read_text() == text


@pytest.mark.parametrize("content, mode, message", [
    ("ab" * 32 + "\n", 0o640, "readable by others (mode 0640): expected a file only its owner can read (chmod 600 {p})"),
    ("ab" * 32, 0o604, "readable by others (mode 0604): expected a file only its owner can read (chmod 600 {p})"),
    ("ab" * 31, 0o600, "a 248-bit key is too short: expected at least 64 hex digits (256 bits)"),
    ("", 0o600, "a 0-bit key is too short: expected at least 64 hex digits (256 bits)"),
    ("correct horse battery staple", 0o600, "expected one line of hex digits (at least 64), e.g. from vbcs lab "
                                            "--make-key FILE"),
])
def test_key_files_that_are_refused(tmp_path, content, mode, message):
    p = tmp_path / "k"
    p.write_text(content)
    p.chmod(mode)
    with pytest.raises(KeyFileError) as e:
        read_key_file(p, "--key")
    assert str(e.value) == f"--key {p}: " + message.format(p=p)


def test_missing_key_file_and_directory(tmp_path):
    with pytest.raises(KeyFileError, match=r"^--key .*nope: file not found \(make one with vbcs lab --make-key"):
        read_key_file(tmp_path / "nope")
    with pytest.raises(KeyFileError, match=r": not a regular file$"):
        read_key_file(tmp_path)


def test_key_never_shows_its_secret():
    assert repr(KEY) == f"Key(id={KEY.id:#010x})" and KEY.secret.hex() not in repr(SK) + str(SK)
