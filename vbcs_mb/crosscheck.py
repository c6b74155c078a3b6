"""Engines compared channel by channel on one scenario (``vbcs crosscheck``, ``vbcs_mb.api.crosscheck``).

Writes ``report.md`` (the tolerances, a table of PVE / RMSD / CC per channel, the
verdict), overlay plots ``*.png`` and each engine's own results in a sub-folder.
Exits 1 when a channel falls outside its tolerance.

Tolerances on RMSD (the paper's Eq. 17) by channel kind; midspan velocities and
accelerations are compared after the 30 Hz low-pass of EN 1990 A2: at dt = 1 ms both
engines are 2-4 % off an accurate solution in the 30-100 Hz band (wheel-passing
harmonics, a load moving over 0.5 m elements), and their high-frequency content
differs by design (the hand-coded engine keeps the FE modes its step resolves, the
multibody one damps high modes numerically); after the filter both agree with an
accurate solution to 0.2 %. The filtered signals are compared where no filter edge touches
them (:func:`~vbcs_mb.analysis.lowpass_from_rest`: the record starts at rest, its last
0.1 s is left out). Contact forces are compared on their dynamic part
(force minus the static load, which would otherwise dominate the norm). When contact
forces disagree, the report says which contact bounces fastest on its springs and the
step that resolves it (:func:`step_hint`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .analysis import lowpass_from_rest
from .metrics import compare
from .vehicle.matrices import suggested_dt, vehicle_system

TOLERANCES = [  # (pattern, RMSD tolerance, what is compared)
    (r"span\d+\.mid\.disp", 0.01, "midspan displacement"),
    (r"span\d+\.mid\.vel", 0.03, "midspan velocity, 30 Hz low-pass"),
    (r"span\d+\.mid\.acc", 0.10, "midspan acceleration, 30 Hz low-pass"),
    (r"car\d+\.body\.disp", 0.01, "car body displacement"),
    (r"car\d+\.body\.pitch", 0.03, "car body pitch"),
    (r".*bogie\d+\.disp", 0.03, "bogie displacement"),
    (r".*bogie\d+\.pitch", 0.10, "bogie pitch"),
    (r"contact\d+\.disp", 0.02, "contact displacement (bridge + roughness)"),
    (r"contact\d+\.force", 0.10, "contact force, dynamic part"),
]


def tolerance(channel):
    for pattern, tol, what in TOLERANCES:
        if re.fullmatch(pattern, channel):
            return tol, what
    return None, None


def prepared(channel, x, dt, static):
    if channel.endswith((".acc", ".vel")):
        return lowpass_from_rest(x, dt)
    if channel.endswith(".force"):
        return x - static.get(channel, 0.0)
    return x


@dataclass
class Crosscheck:
    """The comparison of engines on one scenario: ``rows`` (one per channel: pve, rmsd, cc,
    tolerance, ok) of ``test`` against ``reference``, and each engine's Result."""

    test: str
    reference: str
    rows: list
    results: dict
    dt: float
    static: dict  # contact channel -> static load (N), removed before comparing forces
    path: Path | None = None
    hint: str | None = None  # what to try when contact forces disagree (step_hint)

    @property
    def failed(self) -> list:
        return [r for r in self.rows if not r["ok"]]

    @property
    def ok(self) -> bool:
        return not self.failed

    def summary(self) -> dict:
        """What ``summary.json`` of a cross-check holds: the verdict, every row, each engine's status."""
        return {"status": "complete", "verdict": "PASS" if self.ok else "FAIL", "test": self.test,
                "reference": self.reference, "channels": len(self.rows), "failed": [r["channel"] for r in self.failed],
                "rows": self.rows, "engines": {n: {"status": r.status, "summary": f"{n}/summary.json"}
                                               for n, r in self.results.items()}}


def static_forces(setup) -> dict:
    P = vehicle_system(setup.vehicle).static_loads
    return {f"{c.name}.force": P[i] for i, c in enumerate(setup.vehicle.contacts)}


def table(test, ref, dt, static) -> list:
    """One row per channel with a tolerance: PVE / RMSD / CC of ``test`` against ``ref``."""
    rows = []
    for ch in test:
        tol, what = tolerance(ch)
        if tol is None or ch not in ref:
            continue
        a, b = prepared(ch, test[ch], dt, static), prepared(ch, ref[ch], dt, static)
        n = min(len(a), len(b))
        if not np.any(b[:n]):
            continue
        m = compare(a[:n], b[:n])
        rows.append({"channel": ch, **m, "tolerance": tol, "what": what, "ok": m["rmsd"] <= tol})
    return rows


def compare_engines(setup, results: dict) -> Crosscheck:
    """Compare the first engine's result with the last's (the reference)."""
    names = list(results)
    test, ref = results[names[0]], results[names[-1]]
    static = static_forces(setup)
    rows = table(test.channels, ref.channels, setup.dt, static)
    forces = any(r["channel"].endswith(".force") and not r["ok"] for r in rows)
    return Crosscheck(names[0], names[-1], rows, results, setup.dt, static,
                      hint=step_hint(setup, "handcoded" in names) if forces else None)


def step_hint(setup, handcoded: bool = True) -> str | None:
    """The step that resolves the stiffest contact (:func:`~vbcs_mb.vehicle.matrices.suggested_dt`),
    when it is smaller than ``setup.dt``; with central differences on the hand-coded engine, and a
    step they would refuse, the other integrators too. None when the step is already fine."""
    hint = suggested_dt(setup.vehicle, setup.t_end)
    if not hint or not hint[0] < setup.dt:
        return None
    dt, name, f = hint
    text = f"`{name}` bounces at {f:.0f} Hz on its springs; run.dt <= {dt:.2g} s resolves it; try --set run.dt={dt:.2g}"
    cd = setup.options.get("handcoded", {}).get("integrator", "central_difference") == "central_difference"
    if handcoded and cd and _refused(replace(setup, dt=float(f"{dt:.2g}"))):
        text += ('; central differences would refuse that step here: also --set handcoded.integrator="cr" '
                 '(or "newmark")')
    return text


def _refused(setup) -> bool:
    """Whether the hand-coded engine refuses this step (its stability check, done when it is built)."""
    from .engines import make_engine
    from .errors import VbcsError

    try:
        make_engine("handcoded", setup).close()
    except VbcsError as e:  # only its step check names run.dt; anything else is no reason to suggest another
        return getattr(e, "key", None) == "run.dt"
    return False


PLOT_UNITS = {"disp": ("mm", 1e3), "vel": ("mm/s", 1e3), "acc": ("m/s²", 1.0), "pitch": ("mrad", 1e3),
              "force": ("kN", 1e-3)}


def panel_title(channel) -> str:
    """What a panel compares, as :func:`prepared` does: 'span1.mid.acc, 30 Hz low-pass'."""
    if channel.endswith((".acc", ".vel")):
        return f"{channel}, 30 Hz low-pass (as compared)"
    if channel.endswith(".force"):
        return f"{channel}, dynamic part (force - static load)"
    return channel


def plot(test, ref, channels, path, dt, static, labels=("handcoded", "exudyn"), rows=(), title="") -> None:
    """overlay.png: one panel per channel (two columns), in mm / m/s² / kN, each with what is compared (the
    30 Hz low-pass, the dynamic part of a force) and its RMSD / PVE / CC in the legend; ``title`` on top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = {r["channel"]: r for r in rows}
    cols = 1 if len(channels) <= 3 else 2
    nrow = -(-len(channels) // cols)
    fig, axes = plt.subplots(nrow, cols, figsize=(6.2 * cols, 2.2 * nrow + 0.9), sharex=True, squeeze=False,
                             constrained_layout=True)
    for ax, ch in zip(axes.flat, channels):
        unit, scale = PLOT_UNITS.get(ch.rsplit(".", 1)[-1], ("", 1.0))
        r, x = prepared(ch, ref[ch], dt, static), prepared(ch, test[ch], dt, static)
        m = metrics.get(ch)
        score = f"\n{labels[0]}: RMSD {m['rmsd']:.2%}, PVE {m['pve']:.2%}, CC {m['cc']:.4f}" if m else ""
        ax.plot(ref["t"][: len(r)], scale * r, "k-", lw=1.4, label=f"{labels[1]} (reference)")
        ax.plot(test["t"][: len(x)], scale * x, "C1--", lw=1.0, label=labels[0])
        ax.set_title(panel_title(ch) + score, fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    for ax in list(axes.flat)[len(channels):]:
        ax.remove()
    fig.legend(*axes.flat[0].get_legend_handles_labels(), loc="outside lower center", fontsize=8, ncol=2)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def overrides(scenario) -> list:
    """``section.key=value`` of every key a Scenario holds differently from its file (what ``--set`` changed,
    :meth:`~vbcs_mb.scenario.loader.Scenario.changes`); [] for a path."""
    return scenario.changes() if hasattr(scenario, "changes") else []


def write_report(folder, scenario, check: Crosscheck) -> None:
    """``report.md``, ``overlay.png`` and ``summary.json`` (:meth:`Crosscheck.summary`) in ``folder``;
    ``scenario``: the Scenario (its ``--set`` overrides go into the overlay's title) or its path."""
    from .output import write_summary

    folder = Path(folder)
    test, ref = check.results[check.test], check.results[check.reference]
    spans = [c for c in test.names if re.fullmatch(r"span\d+\.mid\.disp", c)]
    first_contact = next((c for c in test.names if c.endswith(".force")), None)
    key = spans + ["span1.mid.acc"] + [c for c in ("car1.body.disp", "car1.bogie1.disp") if c in test]
    key += [first_contact] if first_contact else []
    sets = overrides(scenario)
    scenario = getattr(scenario, "path", scenario)
    head = f"{Path(str(scenario)).name}: {check.test} against {check.reference} (the reference), dt {check.dt * 1e3:g} ms"
    plot(test.channels, ref.channels, key, folder / "overlay.png", check.dt, check.static,
         (check.test, check.reference), check.rows, head + ("\n" + " ".join(f"--set {o}" for o in sets) if sets else ""))
    failed = check.failed
    rows = check.rows
    lines = [f"# Cross-check: {check.test} against {check.reference} (the reference)\n", f"Scenario: `{scenario}`\n",
             f"**Verdict: {'PASS' if not failed else 'FAIL'}** ({len(rows) - len(failed)}/{len(rows)} channels within "
             "tolerance)\n", "## Tolerances (RMSD, paper Eq. 17)\n", "| channels | compared | RMSD tolerance |",
             "| --- | --- | --- |"]
    lines += [f"| `{p}` | {what} | {tol:.0%} |" for p, tol, what in TOLERANCES]
    lines += ["\n## Speed\n", "| engine | steps | wall (s) | real-time factor |", "| --- | --- | --- | --- |"]
    for name, r in check.results.items():
        t = r.summary["timing"]
        lines.append(f"| {name} | {r.summary['steps']} | {t['wall_time']:.2f} | {t['real_time_factor']:.1f}x |")
    lines += ["\n## Overlays\n", "![overlay](overlay.png)\n", f"## Per channel ({check.test} against the reference)\n",
              "| channel | PVE | RMSD | CC | tolerance | ok |", "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['channel']} | {r['pve']:.3%} | {r['rmsd']:.3%} | {r['cc']:.6f} | {r['tolerance']:.0%} | "
                     f"{'yes' if r['ok'] else '**NO**'} |")
    if check.hint:
        lines += ["\n## Contact forces\n", check.hint + "."]
    (folder / "report.md").write_text("\n".join(lines) + "\n")
    write_summary(folder / "summary.json", check.summary())
