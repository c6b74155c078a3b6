"""The README's accuracy table over the input space: ``python tests/accuracy_table.py -n 120``.

Draws ``-n`` independent set-ups, every input uniform over its range
(:func:`input_space.uniform_draws`, seed ``--seed``), runs each verified (``run.verify = "on"``)
on every integrator of the hand-coded engine and, every ``--exudyn-every`` draw, on Exudyn,
checks each accepted run against the truth (every verified channel against a run at a quarter
of its step, the midspan displacement against the independent modal solution) and prints a
markdown table per engine and integrator: set-ups, accepted, accepted outside tolerance (must be
0), refused, unnecessary refusals (the would-be result was within tolerance), defects, the
largest true error, how often the estimate was at least the true error, and the verification's
cost (wall time of all the runs over that of the first, median and largest).
Every draw's rows go to ``--out`` (JSON lines) as they come, so a long run can be followed,
resumed (the same command skips the draws already there) and its table remade with ``--table FILE``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import input_space as space  # noqa: E402


def collect(n: int, seed: int, out: Path, folder: Path, exudyn_every: int = 4) -> None:
    t_start, skip = time.perf_counter(), _done(out)
    with open(out, "a") as f:
        for i, d in enumerate(space.uniform_draws(n, seed)):
            if i < skip:  # resumable: the draws already in the file are skipped
                continue
            print(f"[{time.perf_counter() - t_start:7.0f} s] start {d}", file=sys.stderr, flush=True)
            engines = space.ENGINES if exudyn_every and i % exudyn_every == 0 else space.ENGINES[:3]
            rows = space.outcome(d, folder, engines)
            f.write(json.dumps(space.record(d, rows)) + "\n")
            f.flush()
            bad = [r for r in rows if r.status == "defect" or space.outside(r, d.tolerance)]
            cells = ", ".join(f"{r.integrator or r.engine}="
                              + ("R" if r.status == "refused" else "X" if r.status == "defect" else
                                 f"{r.true:.2g}/{r.estimate:.2g}%") for r in rows)
            print(f"[{time.perf_counter() - t_start:7.0f} s] {i + 1}/{n} {d.label()}: {cells}"
                  + ("  <-- " + "; ".join(r.message or "tolerance" for r in bad) if bad else ""), flush=True)


def _done(path: Path) -> int:
    return sum(1 for _ in open(path)) if path.exists() else 0


def table(path: Path) -> str:
    records = [json.loads(line) for line in open(path)]
    lines = ["| engine | integrator | set-ups | accepted | accepted outside tolerance | refused | unnecessary "
             "refusals | defects | max true error | max midspan vs reference | estimate >= true | cost (median / max) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for engine, integrator in space.ENGINES:
        rows = [(r, rec["draw"]["tolerance"]) for rec in records for r in rec["rows"]
                if r["engine"] == engine and r["integrator"] == integrator]
        if not rows:
            continue
        done = [(r, tol) for r, tol in rows if r["status"] == "complete"]
        refused = [r for r, _ in rows if r["status"] == "refused"]
        out = sum(r["true"] > tol or r["rmsd"] > tol for r, tol in done)
        true = [r["true"] for r, _ in done]
        honest = sum(r["estimate_there"] is not None and r["estimate_there"] >= r["true"] for r, _ in done)
        cost = [r["cost"] for r, _ in done if r["cost"] is not None]
        lines.append(f"| {engine} | {integrator or 'generalized-alpha'} | {len(rows)} | {len(done)} | {out} | "
                     f"{len(refused)} | {sum(bool(r['unnecessary']) for r in refused)} | "
                     f"{sum(r['status'] == 'defect' for r, _ in rows)} | "
                     + (f"{max(true):.3g} % | {max(r['rmsd'] for r, _ in done):.3g} % | {honest}/{len(done)} | "
                        f"{np.median(cost):.1f}x / {max(cost):.0f}x |" if done else "- | - | - | - |"))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=120, help="set-ups to draw (default 120)")
    ap.add_argument("--exudyn-every", type=int, default=4, help="run Exudyn on every N-th draw (0: never)")
    ap.add_argument("--seed", type=int, default=10, help="seed of the draws (default 10)")
    ap.add_argument("--out", type=Path, default=Path("results/accuracy.jsonl"), help="JSON lines, one per draw")
    ap.add_argument("--table", type=Path, default=None, help="only print the table of an earlier --out file")
    args = ap.parse_args(argv)
    if args.table is None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as folder:
            collect(args.n, args.seed, args.out, Path(folder), args.exudyn_every)
    print(table(args.table or args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
