"""The remote lab: UdpSite <-> LabServer on loopback, keyed, and the fault policy through FaultRelay.

Timing: see tests/labkit.py. Where a spurious late DAQ (a stalled machine) could still change a
count, the assertion is the identity that holds regardless (held = lost + late).
"""

import re
import socket
import struct
import threading
import time
import zlib

import numpy as np
import pytest
from faultrelay import FaultRelay, Faults
from labkit import (ACTS, DT, KEY, LINK, STRICT, T, commands, free_port, lab_address, make_local, reference, run, silent,
                    wait_for)

from vbcs_mb.errors import LabLinkError, VbcsError
from vbcs_mb.hybrid.lab.local import LocalSite
from vbcs_mb.hybrid.link.auth import Key
from vbcs_mb.hybrid.link.labserver import LabServer, run_lab
from vbcs_mb.hybrid.link.protocol import Code, MsgType, pack_trial
from vbcs_mb.hybrid.link.remote import MAX_RESENDS, SiteUrl, UdpSite, open_site, parse_site_url
from vbcs_mb.hybrid.site import ActuatorSpec


@pytest.fixture
def lab():
    with LabServer(make_local, key=KEY) as server:
        yield server


def site(url, **kw):
    kw.setdefault("key", KEY)
    kw.setdefault("step_timeout", STRICT)
    return UdpSite(url, ACTS, DT, **kw)


def test_parse_site_url():
    assert parse_site_url("udp://127.0.0.1:9100") == SiteUrl("udp", "127.0.0.1", 9100)
    assert parse_site_url("udp://lab.example.org:9100/") == SiteUrl("udp", "lab.example.org", 9100)
    assert str(parse_site_url("udp://[::1]:9100")) == "udp://[::1]:9100"
    assert parse_site_url("local").scheme == "local"
    for bad in ("udp://127.0.0.1", "udp://:9100", "udp://h:99999", "http://h:1", "127.0.0.1:9100"):
        with pytest.raises(VbcsError, match=r"^bad site address .*: expected udp://HOST:PORT"):
            parse_site_url(bad)
    with pytest.raises(VbcsError, match="tcp is not supported"):
        parse_site_url("tcp://127.0.0.1:9100")
    assert isinstance(open_site("local", ACTS, DT, make_local), LocalSite)  # one line of the scenario changes
    assert isinstance(open_site("udp://127.0.0.1:9100", ACTS, DT, make_local, max_hold=2), UdpSite)


# -- no faults ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("realtime", [True, False])
def test_remote_lab_gives_the_local_lab_bit_for_bit(lab, realtime):
    n = 300
    s = site(lab.url, realtime=realtime, link_timeout=LINK)
    got = run(s, commands(n))
    stats = s.stats()
    s.close()
    assert np.array_equal(got, reference(n))  # exact: float64 crosses the wire unchanged, same arithmetic
    assert (stats["sent"], stats["received"], stats["held"], stats["lost"], stats["unauthenticated"]) == (n, n, 0, 0, 0)
    assert stats["rtt_p50_us"] > 0
    assert lab.stats()["steps"] == n and lab.stats()["sessions"] == 1 and lab.stats()["ramps"] == 1
    s.connect()  # the measurement at rest before the first step is the local site's
    local = make_local()
    local.connect()
    d0, l0 = s.get_daq(), local.get_daq()
    s.close()
    assert (d0.k, d0.t) == (0, 0.0) and np.array_equal(d0.disp, l0.disp) and np.array_equal(d0.force, l0.force)


def test_a_lab_without_key_serves_a_client_without_key_on_loopback():
    with LabServer(make_local) as server:
        s = site(server.url, key=None)
        assert np.array_equal(run(s, commands(20)), reference(20))
        s.close()


def test_unreachable_lab_is_reported_at_connect():
    url = f"udp://127.0.0.1:{free_port()}"  # nobody listens: the kernel answers "port unreachable"
    t0 = time.monotonic()
    with pytest.raises(LabLinkError) as e:
        site(url, connect_timeout=0.4).connect()
    assert time.monotonic() - t0 < 1.0  # bounded by connect_timeout (0.4 s), + 0.6 s for a loaded machine
    assert str(e.value) == f"{url}: lab unreachable: connection refused (no lab listening on that port?)"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as hole:  # a port that swallows everything
        hole.bind(("127.0.0.1", 0))
        url = f"udp://127.0.0.1:{hole.getsockname()[1]}"
        t0 = time.monotonic()
        with pytest.raises(LabLinkError, match=re.escape(f"{url}: lab unreachable: no answer to HELLO in 0.4 s "
                                                         f"(4 attempts); a lab answers only a HELLO under its own "
                                                         f"key: check --key / hybrid.key_file at both ends")):
            site(url, connect_timeout=0.4, connect_attempts=4).connect()
        assert 0.4 <= time.monotonic() - t0 < 1.0
        assert len([hole.recv(4096) for _ in range(4)]) == 4  # the four HELLOs
    with pytest.raises(LabLinkError, match="cannot resolve host 'no-such-lab.invalid'"):
        site("udp://no-such-lab.invalid:9100").connect()


def test_a_client_with_another_key_or_none_gets_no_answer(lab):
    for key in (Key.from_secret(bytes(32)), None):
        with pytest.raises(LabLinkError, match="no answer to HELLO in 0.3 s .*check --key"):
            site(lab.url, key=key, connect_timeout=0.3).connect()
    s = lab.stats()
    assert s["unauthenticated"] >= 2 and s["offers"] == 0 and s["errors"] == 0  # dropped, never answered


def test_a_lab_off_loopback_needs_a_key_at_the_client():
    with pytest.raises(LabLinkError, match=r"^udp://192.0.2.7:9100: a lab off loopback needs the link's key \(--key "
                                           r"FILE or hybrid.key_file\)"):
        site("udp://192.0.2.7:9100", key=None).connect()  # TEST-NET-1: nothing is sent before the refusal


def test_lab_refuses_another_layout_or_dt(lab):
    with pytest.raises(LabLinkError, match=re.escape(f"{lab.url}: the lab refused the session: dt 2 ms in HELLO, "
                                                     f"1 ms at the lab [BAD_LAYOUT]")):
        UdpSite(lab.url, ACTS, 2e-3, key=KEY).connect()
    acts = ACTS[:2] + (ActuatorSpec("act3", "vertical", "disp", (4,)),)
    with pytest.raises(LabLinkError, match=re.escape("actuator 2 (act3): vertical/disp in HELLO, horizontal/force "
                                                     "at the lab (act3) [BAD_LAYOUT]")):
        UdpSite(lab.url, acts, DT, key=KEY).connect()
    with pytest.raises(LabLinkError, match=re.escape("2 actuators in HELLO, 3 at the lab")):
        UdpSite(lab.url, ACTS[:2], DT, key=KEY).connect()


def _v1_hello(session, n=3):
    """A version-1 HELLO as version 1 built it (CRC-32, no tag)."""
    b = bytearray(struct.pack("<4sBBHIIQdQHHI", b"VBHT", 1, 1, 0, session, 1, 0, 0.0, 0, n, 0, 0)
                  + struct.pack("<d", DT) + bytes(24 * n))
    struct.pack_into("<I", b, 44, zlib.crc32(bytes(b[48:]), zlib.crc32(bytes(b[:44]))))
    return bytes(b)


def test_versions_that_differ_are_named():
    lines = []
    with LabServer(make_local, log=lines.append) as unkeyed, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as old:
        old.settimeout(2.0)  # a version-1 client asks a lab on loopback: it is told, in version 1
        old.sendto(_v1_hello(0x55), lab_address(unkeyed.url))
        b = old.recv(4096)
    assert b[:6] == b"VBHT\x01\x06" and struct.unpack_from("<I", b, 44)[0] == zlib.crc32(b[48:], zlib.crc32(b[:44]))
    assert struct.unpack_from("<II", b, 8) == (0x55, 1) and struct.unpack_from("<H", b, 42)[0] == Code.BAD_VERSION
    assert b[48:].decode() == "this lab speaks protocol version 3, the HELLO version 1"
    assert "lab: dropped a protocol version 1 datagram from 127.0.0.1:" in "\n".join(lines)
    with LabServer(make_local, key=KEY, log=lines.append) as keyed, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as old:  # a keyed lab answers nothing unauthenticated
        old.sendto(_v1_hello(0x55), lab_address(keyed.url))
        assert silent(old) and keyed.stats()["old_version"] == 1
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as fake:  # a version-1 lab answers this client
        fake.bind(("127.0.0.1", 0))
        fake.settimeout(2.0)

        def answer():
            data, addr = fake.recvfrom(4096)
            reply = bytearray(struct.pack("<4sBBHIIQdQHHI", b"VBHT", 1, 6, 0, 0, 1, 0, 0.0, 0, 7, Code.BAD_VERSION, 0)
                              + b"v1 only")
            struct.pack_into("<I", reply, 44, zlib.crc32(bytes(reply[48:]), zlib.crc32(bytes(reply[:44]))))
            fake.sendto(bytes(reply), addr)

        th = threading.Thread(target=answer)
        th.start()
        url = f"udp://127.0.0.1:{fake.getsockname()[1]}"
        with pytest.raises(LabLinkError, match=re.escape(f"{url}: the lab speaks protocol version 1, this client "
                                                         f"version 3: run the same vbcs version at both ends")):
            site(url, connect_timeout=1.0).connect()
        th.join(2.0)


def test_lab_fault_and_bad_commands_stop_the_test():
    with LabServer(lambda: make_local(fail_at=5), key=KEY) as server:
        s = site(server.url)
        with pytest.raises(LabLinkError, match=re.escape(f"{server.url}: the lab stopped the test at step k=5: the "
                                                         f"lab failed at step k=5: hydraulic pressure lost "
                                                         f"[LAB_FAULT]")):
            run(s, commands(10))
        with pytest.raises(VbcsError, match=r"command of step 1 is not finite"):
            s.connect()
            s.set_trial(1, DT, [0.0, np.nan, 0.0])
        s.close()
        assert server.stats()["errors"] == 1


# -- sessions and the watchdog --------------------------------------------------------------------------------
def test_a_crashed_clients_session_holds_until_the_watchdog_then_the_next_is_served():
    with LabServer(make_local, key=KEY, hold_timeout=3.0) as lab:  # 3 s: above any stall of a loaded machine
        a = site(lab.url)
        run(a, commands(10))
        port, skey, sid = a._sock.getsockname()[1], a._skey, a.session
        a._sock.close()  # the client process dies: no BYE
        with pytest.raises(LabLinkError, match=rf"the lab is busy: session {sid:#010x} from 127.0.0.1:{port} holds "
                                               r"the actuators \(last datagram \d+\.\d s ago\); this lab ends a session "
                                               r"after 3 s without a datagram \[BUSY\]"):
            site(lab.url, connect_timeout=0.1, connect_attempts=1).connect()
        b = site(lab.url, connect_timeout=LINK, connect_attempts=300)  # asks every 0.1 s until the watchdog ends a
        got = run(b, commands(200))  # a fresh specimen: the same results as a fresh local lab
        assert np.array_equal(got, reference(200))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ghost:  # the dead client's own address and key
            ghost.bind(("127.0.0.1", port))
            ghost.settimeout(2.0)
            ghost.sendto(pack_trial(sid, 99, 11, 11 * DT, [0.0, 0.0, 0.0], key=skey), lab_address(lab.url))
            from vbcs_mb.hybrid.link.protocol import unpack

            m = unpack(ghost.recv(4096), skey)
        assert (m.type, m.code, m.session) == (MsgType.ERROR, Code.NO_SESSION, sid)
        assert m.reason == f"session {sid:#010x} has ended: no datagram for 3 s (the lab's watchdog); connect again"
        run(b, commands(5), connect=False, k0=201)  # b is undisturbed
        b.close()
        s = lab.stats()
    assert (s["sessions"], s["expired"], s["steps"], s["ramps"]) == (2, 1, 215, 2)
    assert b.stats()["received"] == 205 and lab.session is None  # BYE ended it


def test_lab_watchdog_ends_an_idle_session():
    with LabServer(make_local, key=KEY, hold_timeout=1.0) as server:  # 1 s: above a loaded machine's stalls
        s = site(server.url)
        run(s, commands(3))
        assert wait_for(lambda: server.stats()["expired"] == 1)  # the lab checks at least every poll = 50 ms
        with pytest.raises(LabLinkError, match=r"has ended: no datagram for 1 s \(the lab's watchdog\); connect "
                                               r"again \[NO_SESSION\]"):
            run(s, commands(1), connect=False)
        s.close()
        assert server.stats()["expired"] == 1


def test_an_offer_not_taken_up_is_withdrawn():
    with LabServer(make_local, key=KEY, hold_timeout=1.0) as server:
        s = site(server.url)
        s.connect()  # HELLO_ACK, then no TRIAL
        assert wait_for(lambda: server.stats()["withdrawn"] == 1)
        assert server.offer is None and server.stats()["sessions"] == 0
        with pytest.raises(LabLinkError, match=r"has ended: no datagram for 1 s"):
            run(s, commands(1), connect=False)
        s.close()


def test_run_lab_serves_until_stopped():
    stop = threading.Event()
    port = free_port()
    lines = []
    th = threading.Thread(target=run_lab, args=(f"udp://127.0.0.1:{port}", make_local, stop),
                          kwargs={"log": lines.append, "key": KEY})
    th.start()
    try:
        s = site(f"udp://127.0.0.1:{port}", connect_timeout=2.0)
        assert np.array_equal(run(s, commands(20)), reference(20))
        s.close()
    finally:
        stop.set()
        th.join(2.0)
    assert not th.is_alive()
    assert lines[0] == (f"lab: listening on udp://127.0.0.1:{port} (protocol version 3, key id {KEY.id:#010x}; "
                        f"envelope: none; hold 10 s)")
    with pytest.raises(LabLinkError, match=r"cannot listen on udp://127.0.0.1:\d+: Address already in use"):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            run_lab(f"udp://127.0.0.1:{s.getsockname()[1]}", make_local, stop)


# -- real time, through the fault relay -----------------------------------------------------------------------
def relayed(lab, **faults):
    return FaultRelay(lab.url, **faults).start()


def test_lost_daqs_are_held_then_the_link_is_declared_lost(lab):
    # to_client datagram 0 is the HELLO_ACK, datagram i the DAQ of step i: lose every DAQ from step 11 on
    with relayed(lab, to_client=Faults(loss=1.0, after=11)) as relay:
        s = site(relay.url, max_hold=5)
        ref = reference(20)
        got = run(s, commands(10))
        s.step_timeout = T
        for k in range(11, 16):  # held: the measurement of step 10, five times
            s.set_trial(k, k * DT, commands(20)[k - 1])
            d = s.get_daq()
            assert s.held and d.k == k and np.array_equal(np.concatenate([d.disp, d.force]), ref[9])
        s.set_trial(16, 16 * DT, commands(20)[15])
        with pytest.raises(LabLinkError) as e:
            s.get_daq()
        stats = s.stats()
        s.close()
    assert np.array_equal(got, ref[:10])
    assert str(e.value) == (f"{relay.url}: no measurement from the lab for 6 consecutive steps (k=11..16, 250 ms "
                            f"each): link lost (max_hold=5); real time is strict: relax hybrid.step_timeout or "
                            f"hybrid.max_hold, or run without --realtime")
    assert (stats["received"], stats["held"], stats["lost"], stats["max_consecutive_held"]) == (10, 5, 6, 5)


def test_random_loss_both_ways_is_held_and_counted(lab):
    n = 150
    # to_lab datagram i >= 1 is the TRIAL of step i; neither the HELLO, the HELLO_ACK nor BYE are lost
    with relayed(lab, to_lab=Faults(loss=0.04, after=1, until=n), to_client=Faults(loss=0.04, after=1, until=n),
                 seed=3) as relay:
        s = site(relay.url, max_hold=5)
        run(s, commands(n), slow=True)  # which steps lose is not known here: all wait T
        r, ls = relay.stats(), lab.stats()
        s.close()  # a DAQ late by a stall would be counted here, before the lab's BYE
        stats = s.stats()
    lost = r["to_lab"]["lost"] + r["to_client"]["lost"]  # a lost TRIAL or a lost DAQ: one step without DAQ
    assert r["to_lab"]["lost"] >= 2 and r["to_client"]["lost"] >= 2  # (seed 3) the test does test something
    # late: 0 unless the machine stalled for T
    assert (stats["lost"], stats["held"], stats["received"]) == (lost, lost + stats["late"], n - lost - stats["late"])
    # the lab stepped every lost TRIAL's step holding the previous command (k jumped), and only those
    assert (ls["filled"], ls["steps"]) == (r["to_lab"]["lost"], n - r["to_lab"]["lost"])


def test_duplicates_both_ways_are_discarded_results_unchanged(lab):
    n = 200
    # to_lab datagram i is the TRIAL of step i: duplicate TRIALs 1..n-1 and any DAQ (original or replay)
    with relayed(lab, to_lab=Faults(duplicate=0.3, after=1, until=n), to_client=Faults(duplicate=0.3, after=1),
                 seed=1) as relay:
        s = site(relay.url)
        got = run(s, commands(n))
        # the DAQ of step n came after every earlier DAQ and replay: these counts are complete
        r, ls = relay.stats(), lab.stats()
        s.close()  # reads the copies still queued, up to the lab's BYE
        stats = s.stats()
    assert np.array_equal(got, reference(n))
    assert ls["steps"] == n and ls["replays"] == r["to_lab"]["duplicated"] >= 30  # replayed, never stepped twice
    daq_copies = r["to_client"]["forwarded"] - 1  # all but the HELLO_ACK
    assert r["to_client"]["duplicated"] >= 30 and stats["duplicates"] == daq_copies - n
    assert (stats["received"], stats["held"], stats["late"], stats["lost"]) == (n, 0, 0, 0)


def test_reordered_copies_are_discarded_results_unchanged(lab):
    n = 150
    # every DAQ of steps 1..140 is duplicated; half of the copies are held back until after the next DAQ
    with relayed(lab, to_client=Faults(duplicate=1.0, reorder=0.5, reorder_s=1.0, after=1, until=141),
                 seed=2) as relay:
        s = site(relay.url)
        got = run(s, commands(n))
        s.close()
        stats, r = s.stats(), relay.stats()["to_client"]
    assert np.array_equal(got, reference(n))
    assert r["reordered"] >= 40 and stats["reordered"] == r["reordered"]  # every held copy came after a newer DAQ
    assert (stats["duplicates"], stats["received"], stats["held"]) == (140, n, 0)


def test_a_reordered_trial_and_its_resend_step_the_lab_once(lab):
    n = 60
    # to_lab datagram 0 is the HELLO, i the TRIAL of step i: hold TRIAL 30 back until the next datagram (its
    # re-send at T/2) has passed; the lab sees the re-send, steps, then the original: a replay, not a step
    with relayed(lab, to_lab=Faults(reorder=1.0, reorder_s=5.0, after=30, until=31)) as relay:
        s = site(relay.url, resend=1)
        got = run(s, commands(n), slow={30})
        s.close()
        stats, ls = s.stats(), lab.stats()
    assert np.array_equal(got, reference(n))
    assert (ls["steps"], ls["replays"]) == (n, 1)
    assert (stats["resent"], stats["received"], stats["held"], stats["duplicates"]) == (1, n, 0, 1)


def test_delay_beyond_the_step_timeout_is_late(lab):
    n = 40
    # the DAQ of step 20 arrives 1.5 T after its TRIAL: step 20 holds step 19's measurement
    with relayed(lab, to_client=Faults(delay=1.0, delay_s=1.5 * T, after=20, until=21)) as relay:
        s = site(relay.url)
        got = run(s, commands(n), slow={20})
        t_end = time.monotonic() + 2 * T
        while relay.stats()["to_client"]["forwarded"] < n + 1 and time.monotonic() < t_end:
            time.sleep(0.01)  # the late DAQ reaches the client's socket before the BYE's answer
        s.close()
        stats = s.stats()
    ref = reference(n)
    assert np.array_equal(got[19], ref[18]) and np.array_equal(np.delete(got, 19, 0), np.delete(ref, 19, 0))
    assert (stats["late"], stats["held"], stats["lost"], stats["reordered"], stats["received"]) == (1, 1, 0, 1, n - 1)


def test_disconnection_stops_safely_then_a_new_session_runs(lab):
    with relayed(lab) as relay:
        s = site(relay.url, max_hold=3)
        run(s, commands(10))
        relay.disconnect()
        with pytest.raises(LabLinkError, match=r"no measurement from the lab for 4 consecutive steps \(k=11..14"):
            run(s, commands(20)[10:], connect=False, k0=11, slow=True)
        with pytest.raises(LabLinkError, match="lab unreachable: no answer to HELLO"):
            site(relay.url, connect_timeout=0.3).connect()
        relay.reconnect()
        got = run(s, commands(30))  # connect() again: BYE ends the old session, a new one with a fresh specimen
        s.close()
    assert np.array_equal(got, reference(30))
    assert lab.stats()["sessions"] == 2  # the disconnected HELLO never arrived


def test_a_daq_already_queued_is_used_even_when_read_late(lab):
    s = site(lab.url, step_timeout=0.01)
    s.connect()
    s.set_trial(1, DT, commands(1)[0])
    time.sleep(0.1)  # the loop was busy for 10 step timeouts; the DAQ has long arrived
    d = s.get_daq()
    s.close()
    assert not s.held and np.array_equal(np.concatenate([d.disp, d.force]), reference(1)[0])


# -- off real time: wait and re-send --------------------------------------------------------------------------
def test_off_real_time_the_link_waits_and_resends_bit_identical(lab):
    n = 200
    # 10 % of TRIALs and DAQs lost, 10 % of DAQs 30 ms late: 60 times the 0.5 ms default step timeout
    faults = dict(to_lab=Faults(loss=0.1, after=1, until=n + 40),
                  to_client=Faults(loss=0.1, delay=0.1, delay_s=0.03, after=1, until=n + 40))
    with relayed(lab, seed=5, **faults) as relay:
        s = UdpSite(relay.url, ACTS, DT, key=KEY, realtime=False, link_timeout=LINK)  # step_timeout = 0.5 ms
        got = run(s, commands(n))
        s.close()
        stats, ls, r = s.stats(), lab.stats(), relay.stats()
    assert np.array_equal(got, reference(n))  # nothing held: the same as the local lab, bit for bit
    assert (stats["received"], stats["held"], ls["steps"], ls["filled"]) == (n, 0, n, 0)  # the lab never skipped
    assert r["to_lab"]["lost"] >= 10 and r["to_client"]["lost"] >= 10 and r["to_client"]["delayed"] >= 10  # seed 5
    assert stats["resent"] >= r["to_lab"]["lost"] + r["to_client"]["lost"]  # each loss cost at least one re-send
    assert ls["replays"] >= r["to_client"]["lost"]  # a re-sent TRIAL whose DAQ was lost: the same DAQ, no new step


def test_off_real_time_the_link_is_lost_after_link_timeout_bounded(lab):
    with relayed(lab) as relay:
        s = UdpSite(relay.url, ACTS, DT, key=KEY, realtime=False, link_timeout=1.0)
        run(s, commands(5))
        early = s.stats()["resent"]  # a loaded machine's late replies (0.5 ms step timeout) re-send in these steps too
        relay.disconnect()
        t0 = time.monotonic()
        with pytest.raises(LabLinkError) as e:
            run(s, commands(6)[5:], connect=False, k0=6)
        waited = time.monotonic() - t0
        resent = s.stats()["resent"] - early
        s.close()
    # 1 s, + 2 s for a loaded machine; re-sends of the lost step's TRIAL after 0.5, 1, 2, ... 256 ms, then every
    # 250 ms: 11 in 1 s (fewer if the machine stalls), never more than MAX_RESENDS; the message counts the same
    assert 1.0 <= waited < 3.0 and 1 <= resent <= min(16, MAX_RESENDS)
    assert f"({resent} re-sends of its TRIAL)" in str(e.value)
    assert re.fullmatch(re.escape(f"{relay.url}: no measurement from the lab for step k=6 in 1 s (") + r"\d+" +
                        re.escape(" re-sends of its TRIAL): link lost (hybrid.link_timeout = 1 s)"), str(e.value))
