"""The program's exit (vbcs_mb.cli.leave): Python's exit less the interpreter's teardown.

What the teardown did that matters is still done: the threads that are not daemons are joined, the
atexit handlers run, stdout and stderr are flushed (a failed flush is exit code 120, as in Python),
and a result folder written by the program is the one ``main()`` writes in a process."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASE1 = ROOT / "scenarios" / "case1.toml"
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # block-buffered stdout: leave must flush


def _child(code: str, tmp_path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60,
                          env=ENV)


def test_leave_joins_threads_runs_atexit_flushes_and_keeps_the_code(tmp_path):
    r = _child("import atexit, sys, threading, time\n"
               "from vbcs_mb.cli import leave\n"
               "def late():\n    time.sleep(0.3)\n    open('thread', 'w').write('joined')\n"
               "threading.Thread(target=late).start()\n"  # not a daemon: Python's exit waits for it
               "atexit.register(lambda: open('atexit', 'w').write(open('thread').read()))\n"
               "print('to stdout', end='')\nprint('to stderr', end='', file=sys.stderr)\n"
               "leave(3)\nprint('never')\n", tmp_path)
    assert (r.returncode, r.stdout, r.stderr) == (3, "to stdout", "to stderr")
    assert (tmp_path / "atexit").read_text() == "joined"  # the thread ended before the atexit handlers ran


def test_leave_says_120_when_stdout_cannot_be_flushed(tmp_path):
    r = _child("import os\nfrom vbcs_mb.cli import leave\n"
               "rd, wr = os.pipe()\nos.close(rd)\nos.dup2(wr, 1)\n"  # stdout: a pipe nobody reads
               "print('lost')\nleave(0)\n", tmp_path)
    assert r.returncode == 120


def test_the_program_writes_what_main_writes(tmp_path):
    """`python -m vbcs_mb.cli run` (leave) and main() in this process (the interpreter goes on): the same exit
    code, lines and files, byte for byte but the summary's timings and the marker's pid, time and command."""
    from vbcs_mb.cli import main

    args = ["run", str(CASE1), "--set", 'run.verify="off"', "--quiet"]
    r = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", *args, "--out", str(tmp_path / "program")],
                       capture_output=True, text=True, timeout=300, env=ENV)
    assert r.returncode == 0 and r.stderr == "" and r.stdout.endswith(f"results in {tmp_path / 'program'}/ "
                                                                      "(timeseries.csv, summary.json)\n")
    assert main([*args, "--out", str(tmp_path / "main")]) == 0
    a, b = tmp_path / "program", tmp_path / "main"
    assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir()) == [
        ".vbcs-result", "summary.json", "timeseries.csv"]
    assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa.pop("timing").keys() == sb.pop("timing").keys() and sa == sb and sa["status"] == "complete"
    ma, mb = (json.loads((d / ".vbcs-result").read_text()) for d in (a, b))
    for m in (ma, mb):
        del m["pid"], m["written"], m["command"]
    assert ma == mb


def test_a_ctrl_c_while_leaving_ends_the_wait_in_one_line(tmp_path):
    """A tired user's second Ctrl-C while a thread that is not a daemon still runs: exit 130, one line, no traceback."""
    r = _child("import os, signal, threading, time\n"
               "from vbcs_mb.cli import leave\n"
               "threading.Thread(target=time.sleep, args=(30,)).start()\n"
               "threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT)).start()\n"
               "leave(0)\n", tmp_path)
    assert (r.returncode, r.stdout) == (130, "")
    assert r.stderr == "vbcs: interrupted while finishing (threads and exit handlers left unfinished)\n"


def test_a_run_imports_with_the_collector_off_then_leaves_it_as_it_was(tmp_path):
    import gc

    from vbcs_mb.cli import main
    from vbcs_mb.cli.common import GC_THRESHOLDS, fewer_collections

    before = gc.get_threshold()
    with fewer_collections(("json", "csv")):  # imported with the collector off, what is alive then frozen
        inside = (gc.isenabled(), gc.get_freeze_count() > 0, gc.get_threshold())
        a = []
        a.append(a)
        del a
        assert gc.collect() >= 1  # the collector is on for what the command allocates after its imports
    assert inside == (True, True, GC_THRESHOLDS)
    assert gc.isenabled() and gc.get_freeze_count() == 0 and gc.get_threshold() == before
    gc.disable()  # a caller's own policy (the collector off) is left alone: nothing frozen, nothing enabled
    try:
        with fewer_collections(("json",)):
            assert not gc.isenabled() and gc.get_freeze_count() == 0
    finally:
        gc.enable()
    assert main(["run", str(ROOT / "scenarios" / "case1.toml"), "--out", str(tmp_path / "o"), "--quiet",
                 "--set", 'run.verify="off"']) == 0
    assert gc.isenabled() and gc.get_freeze_count() == 0 and gc.get_threshold() == before
