"""timeseries.csv's blocks formatted and appended beside the stepping (vbcs_mb.csvqueue): the same bytes as
writing in turn, and a failure in its thread (a full disk, anything the formatting raises) raised in the
caller's, the file ending on its last whole block and no folder that looks complete."""

import errno
import json
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from conftest import ROOT

from vbcs_mb import api, csvqueue
from vbcs_mb.errors import OutputError, RunFailed
from vbcs_mb.output import TimeseriesWriter
from vbcs_mb.scenario.loader import load

CASE1 = ROOT / "scenarios/case1.toml"


def _blocks(seed=0):
    rng = np.random.default_rng(seed)
    sizes = [500, 1, 7, 8, 9, 333, 0, 2, 500]  # fewer rows than chunks, one row, none
    return [rng.standard_normal((n, 5)) * 10.0 ** rng.integers(-15, 25, (n, 5)) for n in sizes]


def test_blocks_written_behind_are_the_bytes_written_in_turn(tmp_path):
    names = ["t", "a", "b", "c", "d"]
    now, behind = TimeseriesWriter(tmp_path / "now.csv", names), TimeseriesWriter(tmp_path / "behind.csv", names,
                                                                                  behind=True)
    for b in _blocks():
        now.write(b)
        behind.write(b)
        assert behind.rows <= now.rows  # a block handed over is not counted before it is in the file
    behind.wait()
    assert behind.rows == now.rows == sum(len(b) for b in _blocks())
    now.close()
    behind.close()
    assert (tmp_path / "behind.csv").read_bytes() == (tmp_path / "now.csv").read_bytes()


def _fail_from(monkeypatch, n, error):
    """os.write of a csv's rows fails from the n-th call on."""
    real, calls = os.write, []

    def write(fd, data):
        calls.append(len(data))
        if len(calls) >= n:
            raise error
        return real(fd, data)

    monkeypatch.setattr(os, "write", write)
    return calls


def test_a_full_disk_behind_is_raised_by_the_next_write_and_the_file_ends_on_its_last_whole_block(tmp_path,
                                                                                                  monkeypatch):
    blocks = [np.full((4, 2), float(i)) for i in range(5)]
    w = TimeseriesWriter(tmp_path / "t.csv", ["t", "x"], behind=True)
    _fail_from(monkeypatch, 3, OSError(errno.ENOSPC, "No space left on device"))  # blocks 0 and 1 land, not 2
    for b in blocks[:3]:
        w.write(b)  # block 2's failure is in its thread until the next call
    with pytest.raises(OutputError, match=r"cannot write .*t.csv: No space left on device \(after 8 rows\)"):
        w.write(blocks[3])
    with pytest.raises(OutputError, match=r"\(after 8 rows\)"):  # refused from then on, and by wait
        w.write(blocks[4])
    with pytest.raises(OutputError):
        w.wait()
    monkeypatch.undo()
    w.close()
    assert (tmp_path / "t.csv").read_text() == "t,x\n" + "0,0\n" * 4 + "1,1\n" * 4 and w.rows == 8


def test_a_formatting_failure_behind_is_raised_in_the_callers_thread():
    appended = []
    fmt_calls = []

    def fmt(block):
        fmt_calls.append(len(block))
        if len(fmt_calls) == 3:
            raise MemoryError("no room for the text")
        return b"x" * len(block)

    q = csvqueue.Behind(appended.append, fmt)
    q.put(np.zeros((16, 1)))  # 8 chunks of 2 rows: the third raises
    with pytest.raises(MemoryError, match="no room"):
        q.wait()
    with pytest.raises(MemoryError):
        q.put(np.zeros((4, 1)))
    q.close()
    assert appended == [] and q.rows == 0  # nothing half of a block


def _one_solve(t_end="1.8"):
    return load(CASE1, ['run.verify="off"', f"run.t_end={t_end}"])


def test_a_run_whose_disk_fills_behind_stops_failed_with_its_rows_and_a_folder_that_says_so(tmp_path, monkeypatch):
    out = tmp_path / "r"
    real, calls = os.write, []

    def write(fd, data):  # the marker's and the header's writes pass, then two blocks of rows, then none
        calls.append(len(data))
        if len(data) > 10_000 and sum(1 for c in calls if c > 10_000) > 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, data)

    monkeypatch.setattr(os, "write", write)
    with pytest.raises(RunFailed, match="No space left on device") as e:
        api.run(_one_solve(), out=out)
    monkeypatch.undo()
    r = e.value.result
    assert r.summary["status"] == "failed" and len(r.channels["t"]) == r.summary["steps"] + 1 > 1000  # every row
    s = json.loads((out / "summary.json").read_text())  # the folder says it failed, and holds the rows it counts
    assert s["status"] == "failed" and "No space left on device (after 1001 rows)" in s["reason"]
    assert (out / "timeseries.csv").read_text().count("\n") - 1 == 1001  # two whole blocks (t = 0 to 1 s)


def test_a_run_whose_formatting_fails_behind_raises_and_leaves_no_complete_looking_folder(tmp_path, monkeypatch):
    from vbcs_mb import csvtext, run

    real, calls = csvtext.rows_bytes, []

    def rows_bytes(block, threads=None):
        calls.append(len(block))
        if len(calls) == 12:
            raise MemoryError("no room for the text")
        return real(block, threads)

    monkeypatch.setattr(csvtext, "rows_bytes", rows_bytes)
    monkeypatch.setattr(run, "_python_mode", lambda: False)
    out = tmp_path / "r"
    with pytest.raises(MemoryError, match="no room"):
        api.run(_one_solve(), out=out)
    assert len(calls) >= 12 and not out.exists()


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.integers(0, 700), st.integers(1, 9), st.integers(1, 300))
def test_the_channels_are_the_rows_transposed(n, m, block):
    # simulate's channels: rows.T as one C-contiguous copy, made a block of rows at a time
    from vbcs_mb.run import by_channel

    rows = np.random.default_rng(n * 10 + m).standard_normal((n, m))
    out = by_channel(rows, block)
    assert out.flags.c_contiguous and out.shape == (m, n)
    assert out.tobytes() == np.ascontiguousarray(rows.T).tobytes()
