"""``vbcs tables`` (registered in :mod:`vbcs_mb.cli.hybrid`): the paper's Tables 5 and 6 for our hybrid tests, beside the paper's values.

Each case is run in the virtual lab uncompensated and with each compensator; every
row compares the hybrid result with the fully numerical reference (PVE, RMSD, CC of
paper Eqs. 16-18). Table 6's "body" and "bogie" are the specimen carriage's (car 3),
"first contact" the displacement under the specimen's first contact (contact 33): the
train's own first contact runs two spans ahead of the specimen and does not feel it.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import VbcsError
from ..hybrid.names import COMPENSATIONS

PAPER = {  # channel: (PVE %, RMSD %, CC) of the paper, uncompensated
    "case1": {"span1.mid.disp": (0.77, 1.67, 0.9999), "span1.mid.vel": (1.82, 7.36, 0.9975),
              "span1.mid.acc": (0.32, 8.01, 0.9970), "act1.meas": (0.00, 1.05, 1.0000)},
    "case2": {"span1.mid.disp": (24.2, 23.5, 0.9721), "contact33.disp": (7.69, 7.77, 0.9987),
              "car3.body.disp": (18.21, 18.78, 0.9980), "car3.bogie1.disp": (16.04, 30.31, 0.9566)},
}
LABELS = {"span1.mid.disp": "midspan displacement", "span1.mid.vel": "midspan velocity",
          "span1.mid.acc": "midspan acceleration", "act1.meas": "actuator displacement",
          "contact33.disp": "first contact of the specimen (contact 33)", "car3.body.disp": "body displacement (car 3)",
          "car3.bogie1.disp": "bogie displacement (car 3, bogie 1)"}


def written_table(out, name: str, make) -> str:
    """``make()``'s markdown, written as ``out``/``name``. ``out`` is checked and locked first as a folder of vbcs
    runs (:func:`~vbcs_mb.resultfolder.sweep_folder`): a folder of the user's (no vbcs marker in it) is refused in
    one line before anything runs, and a second writer too."""
    from ..resultfolder import sweep_folder, write_into

    lock = sweep_folder(out, "tables")
    try:
        text = make()
        write_into(out, name, text, "tables")
    finally:
        lock.release()
    return text


def run_tables(scenarios: Path, out: Path, cases=("case1", "case2"), engine="handcoded", log=None) -> str:
    """The paper's Tables 5 and 6 for our hybrid tests (every compensator, each against its numerical reference)
    as markdown; each test's files in ``out``/<case>/<compensation>/; ``log(line)``: a line as each test starts."""
    from ..compose import hybrid_scenario
    from ..scenario.loader import load
    from ..threads import pin

    pin()
    lines = []
    for number, case in zip((5, 6), cases):
        results = {}
        for comp in COMPENSATIONS:
            if log:
                log(f"tables: {case} with {comp} compensation ({len(results) + 1} of {len(COMPENSATIONS)})")
            try:
                r, _ = hybrid_scenario(load(scenarios / f"{case}.toml"), engine, compensation=comp, out=out / case / comp)
                results[comp] = r.summary["metrics"]
            except VbcsError as e:
                results[comp] = str(e)
        lines += [f"\n**Table {number} ({case}): hybrid against the fully numerical reference, PVE / RMSD (%) / CC**\n",
                  "| channel | paper (none) | " + " | ".join(COMPENSATIONS) + " |",
                  "| --- | --- | " + " | ".join("---" for _ in COMPENSATIONS) + " |"]
        for ch, (pve, rmsd, cc) in PAPER[case].items():
            cells = []
            for comp in COMPENSATIONS:
                m = results[comp]
                ok = isinstance(m, dict) and ch in m and m[ch].get("rmsd") is not None
                cells.append(f"{100 * m[ch]['pve']:.2f} / {100 * m[ch]['rmsd']:.2f} / {m[ch]['cc']:.4f}"
                             if ok else "stopped" if not isinstance(m, dict) else "undefined")
            lines.append(f"| {LABELS[ch]} | {pve:.2f} / {rmsd:.2f} / {cc:.4f} | " + " | ".join(cells) + " |")
        for comp in COMPENSATIONS:
            if isinstance(results[comp], str):
                lines.append(f"\n{comp}: {results[comp]}")
    return "\n".join(lines) + "\n"
