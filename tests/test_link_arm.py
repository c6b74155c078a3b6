"""ARM / READY (protocol version 3): the lab's first use of its site is over before the first TRIAL, so a paced
test's first steps are answered in time; arming is authenticated, idempotent, opens the session and changes no
result. A fresh ``vbcs lab`` process and ``vbcs hybrid --realtime`` against it: tests/test_lab_cli.py.

Timing: see tests/labkit.py. The slow first step is provoked (a plant whose first step after it is built
takes 0.4 s), so what is asserted does not depend on the machine's speed.
"""

import socket
import time

import numpy as np
import pytest
from labkit import ACTS, DT, KEY, STRICT, Lag, Spring, commands, lab_address, make_local, reference, run, silent

from vbcs_mb.errors import LabLinkError
from vbcs_mb.hybrid.lab.local import LocalSite
from vbcs_mb.hybrid.link.auth import Key, hello_key, nonce
from vbcs_mb.hybrid.link.labserver import LabServer
from vbcs_mb.hybrid.link.protocol import Code, Flag, MsgType, pack_arm, pack_hello, read_header, unpack
from vbcs_mb.hybrid.link.remote import UdpSite

FIRST_USE = 0.4  # s: the first step of a freshly built SlowFirst plant


class SlowFirst(Lag):
    """Lag actuators whose first step after they are built takes FIRST_USE s (a fresh process loading its
    compiled kernels, building its integrator)."""

    def __init__(self):
        super().__init__()
        self.cold = True

    def step(self, command):
        if self.cold:
            time.sleep(FIRST_USE)
            self.cold = False
        return super().step(command)


def slow_local():
    return LocalSite(ACTS, SlowFirst(), Spring())


def site(url, **kw):
    kw.setdefault("key", KEY)
    kw.setdefault("step_timeout", STRICT)
    return UdpSite(url, ACTS, DT, **kw)


def first_step_rtt(armed):
    """The round trip (s) of the first TRIAL against a lab whose site is fresh, armed or not."""
    with LabServer(slow_local, key=KEY) as lab:
        s = site(lab.url, realtime=True)
        s.connect()
        if armed:
            s.arm(pings=5)
        run(s, commands(3), connect=False)
        stats = s.stats()
        s.close()
    return stats["rtt_first_us"][0] / 1e6, stats


def test_arming_moves_the_first_use_before_the_test():
    cold, _ = first_step_rtt(armed=False)
    warm, stats = first_step_rtt(armed=True)
    assert cold >= FIRST_USE  # unarmed: the first TRIAL waits for the plant's first use
    assert warm < FIRST_USE / 2  # armed: it is over before the test (a loaded machine stalls for 0.15 s at worst)
    arm = stats["arm"]
    assert arm["ready_s"] >= FIRST_USE and arm["arms_sent"] >= 2  # re-sent every 0.25 s while the lab got ready
    assert arm["pings"] == 5 and arm["pings_answered"] == 5 and arm["ping_rtt_us"]["max"] < 1e6 * FIRST_USE


@pytest.mark.parametrize("realtime", [True, False])
def test_an_armed_session_gives_the_local_result_bit_for_bit(realtime):
    with LabServer(make_local, key=KEY) as lab:
        s = site(lab.url, realtime=realtime)
        s.connect()
        s.arm()
        d0 = s.get_daq()
        got = run(s, commands(200), connect=False)
        stats, ls = s.stats(), lab.stats()
        s.close()
    local = make_local()
    local.connect()
    assert np.array_equal(d0.disp, local.get_daq().disp) and np.array_equal(d0.force, local.get_daq().force)
    assert np.array_equal(got, reference(200))  # the rehearsal at rest left no trace in the specimen
    assert (stats["received"], stats["held"], stats["foreign"], stats["unauthenticated"]) == (200, 0, 0, 0)
    assert (ls["sessions"], ls["arms"], ls["steps"]) == (1, 21, 200)  # one ARM and 20 pings, one session


def test_a_local_site_armed_gives_the_same_results():
    armed = make_local()
    armed.connect()
    armed.arm()
    assert np.array_equal(run(armed, commands(100), connect=False), reference(100))


def test_arm_opens_the_session_nothing_moves_and_others_are_busy():
    with LabServer(make_local, key=KEY, hold_timeout=1.0) as lab:
        s = site(lab.url)
        s.connect()
        s.arm(pings=0)
        assert lab.session is not None and lab.offer is None
        with pytest.raises(LabLinkError, match=r"the lab is busy: session .* holds the actuators"):
            site(lab.url, connect_timeout=0.1, connect_attempts=1).connect()
        t0 = time.monotonic()
        while lab.session is not None and time.monotonic() - t0 < 20:  # the watchdog ends the idle armed session
            time.sleep(0.02)
        ls = lab.stats()
        s.close()
    assert lab.session is None and (ls["expired"], ls["ramps"], ls["steps"]) == (1, 0, 0)  # nothing had moved


def test_arming_is_authenticated_and_idempotent():
    lines = []
    with LabServer(make_local, key=KEY, log=lines.append) as lab, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
        c.settimeout(STRICT)
        nc = nonce()
        c.sendto(pack_hello(1, DT, ACTS, nc, key=KEY), lab_address(lab.url))
        ack = unpack(c.recv(4096), hello_key(KEY, nc))
        from vbcs_mb.hybrid.link.auth import session_key

        sk = session_key(KEY, nc, ack.nonce, ack.session)
        forged = pack_arm(ack.session, 2, key=Key.from_secret(bytes(32)))  # a stranger who guessed the session id
        c.sendto(forged, lab_address(lab.url))
        assert silent(c) and lab.stats()["unauthenticated"] == 1 and lab.offer is not None  # the offer stays
        c.sendto(pack_arm(ack.session, 2, key=sk, flags=Flag.PACED), lab_address(lab.url))
        r1 = unpack(c.recv(4096), sk)
        c.sendto(pack_arm(ack.session, 2, key=sk, flags=Flag.PACED | Flag.RESENT), lab_address(lab.url))
        r2 = unpack(c.recv(4096), sk)  # the same seq again: the same READY, not a second arming
        assert (r1.type, r1.seq, r1.flags, r2.type, r2.seq, r2.flags) == (MsgType.READY, 2, 0, MsgType.READY, 2,
                                                                          Flag.REPLAY)
        assert np.array_equal(r1.values, ack.values)  # the rest, measured again once armed
        c.sendto(pack_arm(ack.session, 1, key=sk), lab_address(lab.url))  # an older seq: dropped
        assert silent(c)
        assert read_header(pack_arm(ack.session, 3, key=sk)).n == 0
        ls = lab.stats()
        assert (ls["arms"], ls["replays"], ls["stale"], ls["sessions"]) == (3, 1, 1, 1)
        assert any("paced: serving it under" in line for line in lines)
        assert lab.realtime.active  # the serving thread in real time while the paced session is open
    assert not lab.realtime.active  # and back when it ended (stop: ramped to rest)


def test_a_lab_that_cannot_get_ready_is_refused_before_the_test():
    class Broken(Lag):
        def step(self, command):
            raise RuntimeError("servo valve not energised")

    with LabServer(lambda: LocalSite(ACTS, Broken(), Spring()), key=KEY) as lab:
        s = site(lab.url)
        s.connect()
        with pytest.raises(LabLinkError, match=r"the lab refused to arm: the lab failed to arm: servo valve not "
                                               r"energised \[LAB_FAULT\]"):
            s.arm()
        s.close()
        assert lab.session is None and lab.stats()["errors"] == 1


def test_a_version_2_hello_gets_a_version_2_answer():
    from vbcs_mb.hybrid.link import protocol

    with LabServer(make_local, key=KEY) as lab, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as old:
        old.settimeout(STRICT)
        nc = nonce()
        hello = bytearray(pack_hello(1, DT, ACTS, nc, key=KEY))  # a version-2 client's HELLO: the same layout
        hello[4] = 2
        hello[-32:] = KEY.tag(bytes(hello[:-32]))
        old.sendto(bytes(hello), lab_address(lab.url))
        b = old.recv(4096)
        h = read_header(b, versions=(2,))
        m = protocol.unpack(b, hello_key(KEY, nc), h)
    assert (b[4], m.type, m.code) == (2, MsgType.ERROR, Code.BAD_VERSION)
    assert m.reason == "this lab speaks protocol version 3, the HELLO version 2"


def test_an_older_lab_on_loopback_is_named_by_its_own_answer():
    import threading

    from vbcs_mb.hybrid.link.protocol import pack_v1_error

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as fake:  # a version-2 lab without a key, as it answered
        fake.bind(("127.0.0.1", 0))
        fake.settimeout(STRICT)

        def answer():
            _, addr = fake.recvfrom(4096)
            fake.sendto(pack_v1_error(0, 1, Code.BAD_VERSION, "this lab speaks protocol version 2, the HELLO "
                                                              "version 3"), addr)

        th = threading.Thread(target=answer)
        th.start()
        url = f"udp://127.0.0.1:{fake.getsockname()[1]}"
        with pytest.raises(LabLinkError, match=f"^{url}: the lab speaks protocol version 2, this client version 3: "
                                               f"run the same vbcs version at both ends$"):
            site(url, connect_timeout=1.0).connect()
        th.join(2.0)
