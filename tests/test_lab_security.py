"""Each attack on the lab link fails against a keyed lab, while the real test
runs on, bit-identical to the local lab, and the lab applies exactly the real client's commands.

The relay between client and lab is the attacker on the path: it captures every datagram (a sniffer)
and can send as if from the client's address, or from the lab's (spoofed sources). A "stranger" is
any other socket on the host. A stranger's datagram is never answered: "silent" waits 0.3 s.
"""

import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from faultrelay import FaultRelay
from labkit import ACTS, DT, KEY, LINK, Lag, Recording, Spring, commands, lab_address, reference, run, silent, wait_for

from vbcs_mb.hybrid.link.auth import Key
from vbcs_mb.hybrid.link.labserver import LabServer
from vbcs_mb.hybrid.link.protocol import (Code, MsgType, pack_bye, pack_error, pack_hello, pack_trial, read_header)
from vbcs_mb.hybrid.link.remote import UdpSite

N = 200
ATTACK_AT = 50  # the step before which the attack is made
WRONG = Key.from_secret(b"\x5a" * 32)  # a key the attacker made up


class Attacked:
    """A keyed lab (recording what it applies), a sniffing relay, the real client off real time, a stranger."""

    def __init__(self, lab_options=None):
        self.sites = []

        def factory():
            self.sites.append(Recording(ACTS, Lag(), Spring()))
            return self.sites[-1]

        self.lab = LabServer(factory, key=KEY, **(lab_options or {})).start()
        self.relay = FaultRelay(self.lab.url, capture=4096).start()
        self.client = UdpSite(self.relay.url, ACTS, DT, key=KEY, realtime=False, link_timeout=LINK)
        self.stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.stranger.bind(("127.0.0.1", 0))
        self.to_lab = lab_address(self.lab.url)

    def run(self, attack, n=N):
        """The real test, ``attack(self)`` made before step ATTACK_AT; returns the client's counters."""
        got = run(self.client, commands(ATTACK_AT - 1))
        attack(self)
        got = np.vstack([got, run(self.client, commands(n)[ATTACK_AT - 1:], connect=False, k0=ATTACK_AT)])
        stats = self.client.stats()
        self.client.close()
        assert np.array_equal(got, reference(n)), "the real test was disturbed"
        applied = self.sites[0].applied[:n]  # then the lab's ramp to rest
        assert [k for k, _ in applied] == list(range(1, n + 1))
        assert np.array_equal(np.array([c for _, c in applied]), commands(n)), "the lab applied other commands"
        assert self.lab.stats()["sessions"] == 1 and len(self.sites) == 1
        return stats

    def captured(self, direction, mtype):
        return [b for b in self.relay.captured[direction] if len(b) > 5 and b[5] == mtype]

    def close(self):
        self.stranger.close()
        self.relay.stop()
        self.lab.stop()


@pytest.fixture
def t():
    test = Attacked()
    yield test
    test.close()


def v1_hello():
    import struct
    import zlib

    b = bytearray(struct.pack("<4sBBHIIQdQHHI", b"VBHT", 1, 1, 0, 0xBAD, 1, 0, 0.0, 0, 3, 0, 0) + struct.pack("<d", DT)
                  + bytes(72))
    struct.pack_into("<I", b, 44, zlib.crc32(bytes(b[48:]), zlib.crc32(bytes(b[:44]))))
    return bytes(b)


def test_a_stranger_cannot_read_the_layout_from_error_replies(t):
    def probe(t):
        for dt in (DT, 2e-3):  # wrong dt, wrong layout: v1 answered these with the lab's own values
            for acts in (ACTS, ACTS[:1]):
                t.stranger.sendto(pack_hello(1, dt, acts, os.urandom(16), key=WRONG), t.to_lab)
                t.stranger.sendto(pack_hello(1, dt, acts, os.urandom(16), key=Key.from_secret(None)), t.to_lab)
        t.stranger.sendto(v1_hello(), t.to_lab)
        t.stranger.sendto(b"VBHT\x03\x01" + os.urandom(90), t.to_lab)
        assert silent(t.stranger)

    t.run(probe)
    s = t.lab.stats()
    assert (s["unauthenticated"], s["old_version"], s["errors"], s["offers"]) == (8, 1, 0, 1)


def test_a_hello_cannot_end_or_take_over_the_session(t):
    def takeover(t):
        sid = t.lab.session.id
        t.stranger.sendto(pack_hello(1, DT, ACTS, os.urandom(16), key=WRONG), t.to_lab)  # a stranger's HELLO
        hello = t.captured("to_lab", MsgType.HELLO)[0]  # the real client's, sniffed
        t.stranger.sendto(hello, t.to_lab)  # replayed from elsewhere
        t.relay.inject("to_lab", hello)  # and from the client's own address
        assert silent(t.stranger) and t.lab.session.id == sid and t.lab.offer is None

    t.run(takeover)
    s = t.lab.stats()
    assert (s["unauthenticated"], s["replayed_hello"], s["offers"], s["withdrawn"], s["errors"]) == (1, 2, 1, 0, 0)
    hello = t.captured("to_lab", MsgType.HELLO)[0]  # after the session: still a replay, no offer
    t.stranger.sendto(hello, t.to_lab)
    assert wait_for(lambda: t.lab.stats()["replayed_hello"] == 3)
    assert silent(t.stranger) and t.lab.offer is None and t.lab.stats()["offers"] == 1


def test_a_replayed_hello_opens_nothing_even_at_a_restarted_lab(t):
    t.run(lambda t: None)
    hello = t.captured("to_lab", MsgType.HELLO)[0]
    trials = t.captured("to_lab", MsgType.TRIAL)
    with LabServer(lambda: Recording(ACTS, Lag(), Spring()), key=KEY) as fresh:  # forgot every nonce
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
            attacker.sendto(hello, lab_address(fresh.url))
            attacker.settimeout(2.0)
            ack = attacker.recv(4096)  # an offer, under a key only the real client's nonce and the key give
            assert read_header(ack).type == MsgType.HELLO_ACK
            for b in trials[:20]:  # the old session's TRIALs: another session id, another session key
                attacker.sendto(b, lab_address(fresh.url))
            assert silent(attacker)
        s = fresh.stats()
    assert (s["offers"], s["sessions"], s["steps"], s["unknown_session"]) == (1, 0, 0, 20)


def test_arbitrary_commands_are_never_applied(t):
    def drive(t):
        sid = t.lab.session.id
        for x in (0.08, 0.5, 5.0, 1e6, -1e300):  # each was applied by version 1
            for key in (WRONG, Key.from_secret(None), KEY):  # made-up keys; even the link's key is not the session's
                for seq, k in ((ATTACK_AT + 1, ATTACK_AT), (2**32 - 1, 2**40)):
                    b = pack_trial(sid, seq, k, k * DT, [x, x, x], key=key)
                    t.stranger.sendto(b, t.to_lab)
                    t.relay.inject("to_lab", b)
        time.sleep(0.2)  # let the lab read them all before the real step
        assert silent(t.stranger)

    t.run(drive)
    s = t.lab.stats()
    assert (s["wrong_source"], s["unauthenticated"], s["errors"]) == (30, 30, 0)


def test_a_sniffed_session_id_with_seq_2_32_minus_1_hijacks_nothing(t):
    def hijack(t):
        real = bytearray(t.captured("to_lab", MsgType.TRIAL)[-1])  # the last real TRIAL: its session id and tag
        real[12:16] = (2**32 - 1).to_bytes(4, "little")  # seq 2^32 - 1: v1 then dropped every real TRIAL as stale
        t.relay.inject("to_lab", bytes(real))
        for b in t.captured("to_lab", MsgType.TRIAL)[-5:]:  # genuine TRIALs replayed: never applied twice
            t.relay.inject("to_lab", b)
        time.sleep(0.2)

    stats = t.run(hijack)
    s = t.lab.stats()
    assert s["unauthenticated"] == 1 and s["replays"] + s["stale"] >= 5 and s["steps"] == N
    assert stats["duplicates"] >= 1  # the replayed last TRIAL got its DAQ again, which the client discarded


def test_a_forged_error_does_not_stop_the_test(t):
    def forge(t):
        sid = t.lab.session.id
        for key in (WRONG, KEY):  # the link's key is not the session's either
            for seq in range(ATTACK_AT, ATTACK_AT + 3):  # the seq the client will use next
                t.relay.inject("to_client", pack_error(sid, seq, Code.LAB_FAULT, "\x1b[2Jstop now", key=key, k=seq))
        t.relay.inject("to_client", t.captured("to_client", MsgType.DAQ)[-1])  # a genuine DAQ replayed

    stats = t.run(forge)
    assert stats["unauthenticated"] == 6 and stats["duplicates"] >= 1


def test_no_reflection_to_a_spoofed_source(t):
    def reflect(t):
        sid = t.lab.session.id
        hello = t.captured("to_lab", MsgType.HELLO)[0]
        for b in (pack_bye(sid, 10**6, key=WRONG), pack_bye(0xBAD, 1, key=WRONG), pack_bye(0xBAD, 1, key=KEY),
                  pack_trial(0xBAD, 9, 9, 9 * DT, [0.0] * 3, key=KEY), pack_trial(sid, 9, 9, 9 * DT, [0.0] * 3, key=KEY),
                  pack_hello(1, DT, ACTS, os.urandom(16), key=WRONG), v1_hello(), hello, b"x" * 100,
                  t.captured("to_lab", MsgType.TRIAL)[-1]):  # v1 answered BYE and NO_SESSION to anyone
            t.stranger.sendto(b, t.to_lab)
        assert silent(t.stranger)

    t.run(reflect)
    assert t.lab.stats()["errors"] == 0


FLOOD = r"""
import os, socket, struct, sys, time
host, port, sid, kid, seconds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
head = struct.Struct("<4sBBHIIQdQHHI")
junk = [os.urandom(120), b"VBHT\x03\x03" + os.urandom(98),
        head.pack(b"VBHT", 2, 3, 0, sid, 2**32 - 1, 1, 0.0, 0, 3, 0, kid) + bytes(24) + os.urandom(32),
        head.pack(b"VBHT", 2, 1, 0, 0, 1, 0, 0.0, 0, 3, 0, kid) + bytes(96) + os.urandom(32)]
n, t_end = 0, time.monotonic() + seconds
while time.monotonic() < t_end:
    for b in junk:
        s.sendto(b, (host, port))
    n += 4
print(n)
"""


def test_a_flood_does_not_stop_the_test(t):
    flood = {}

    def start(t):
        sid = t.lab.session.id
        flood["p"] = subprocess.Popen([sys.executable, "-c", FLOOD, "127.0.0.1", str(t.to_lab[1]), str(sid),
                                       str(KEY.id), "3.0"], stdout=subprocess.PIPE, text=True)
        bad = [pack_trial(sid, 2**32 - 1, 10**6, 0.0, [1.0] * 3, key=WRONG)] * 2000

        def spoofed():  # forged TRIALs from the client's own address: they reach the HMAC
            for b in bad:
                t.relay.inject("to_lab", b)

        flood["th"] = threading.Thread(target=spoofed)
        flood["th"].start()
        time.sleep(0.5)  # the flood is on before the real test goes on

    t.run(start, n=400)
    flood["th"].join(10)
    out, _ = flood["p"].communicate(timeout=30)
    s = t.lab.stats()
    dropped = s["malformed"] + s["unknown_session"] + s["wrong_source"] + s["unauthenticated"] + s["rate_limited"]
    assert int(out) >= 10_000 and dropped >= 10_000  # a flood, and the lab read (and dropped) much of it
    assert s["errors"] == 0


def test_the_lab_limits_how_many_hellos_it_verifies():
    hello = pack_hello(1, DT, ACTS, bytes(16), key=KEY)
    forged = hello[:-32] + bytes(32)  # the link's key id, a made-up tag: each costs an HMAC to refuse
    with LabServer(lambda: Recording(ACTS, Lag(), Spring()), key=KEY, hello_rate=20.0) as lab, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
        def seen():
            return lab.stats()["unauthenticated"] + lab.stats()["rate_limited"]

        t0 = time.monotonic()
        for burst in range(1, 31):  # bursts of 100 a receive buffer of any size holds, as fast as the lab reads
            for _ in range(100):
                attacker.sendto(forged, lab_address(lab.url))
            assert wait_for(lambda: seen() == 100 * burst)
        elapsed = time.monotonic() - t0
        s = lab.stats()
        assert silent(attacker)
        time.sleep(0.2)  # the bucket refills: a real client is served after the flood
        site = UdpSite(lab.url, ACTS, DT, key=KEY, realtime=False, link_timeout=LINK)
        assert np.array_equal(run(site, commands(20)), reference(20))
        site.close()
    assert s["unauthenticated"] + s["rate_limited"] == 3000
    assert s["unauthenticated"] <= 20 + 20 * elapsed  # at most burst + rate x time were verified
