"""The paper's figures from result directories, as PNG (matplotlib, Agg backend: no display needed).

    python viz/figures.py actuator --out figures/            # Fig. 7: actuator square-wave response
    python viz/figures.py roughness --class A --seed 1       # Fig. 9: roughness profile and its PSD
    python viz/figures.py compare results/case2-hybrid results/case2 --out figures/
                                                             # Figs. 10-19: channel-by-channel overlays

Each function returns its figure(s) (so tests can count axes and read titles) and writes
PNGs into ``out``. ``compare`` writes one PNG per channel group (``compare-<group>.png``):
midspan displacement, velocity and acceleration of every span; car-body bounce and
pitch; the bogies and the contact forces of one car (the specimen car of a hybrid run,
else car 1); and, for a hybrid run, each actuator's measured displacement against its
target. Every legend carries PVE, RMSD and CC (``vbcs_mb.metrics.compare``, in %).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vbcs_mb.plotting import UNITS, overlay as overlay_figure  # noqa: E402,F401  (viz/docs_images.py uses both)



def _save(fig, out, name) -> Path | None:
    if out is None:
        return None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    fig.savefig(path, dpi=120)
    return path


# --- Fig. 7 -----------------------------------------------------------------------------------
def actuator_figure(xi=1.5, w=210.0, tau=0.5e-3, dt=1e-3, period=0.2, amplitude=1e-3, duration=0.4, out=None):
    """Square-wave command through the actuator model (paper Eq. 15, Fig. 7): two panels,
    the whole response and a zoom on the first rising edge with the continuous step response.

    xi (-), w (rad/s), tau (s) and dt (s) as in ``vbcs_mb.hybrid.lab.actuator.ActuatorModel``;
    period (s), amplitude (m) and duration (s) of the square wave.
    """
    from vbcs_mb.hybrid.lab.actuator import ActuatorModel, square_wave, step_response

    n = int(round(duration / dt))
    t = np.arange(n + 1) * dt
    u = square_wave(t, period, amplitude)
    act = ActuatorModel(xi, w, tau, dt, 1)
    act.reset(np.array([u[0]]))
    x = np.empty(n + 1)
    x[0] = u[0]
    for k in range(n):  # command u[k] held over [t_k, t_k+1); x[k+1] at its end
        x[k + 1] = act.step(np.array([u[k]]))[0]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    mm = 1e3
    a1.step(t, u * mm, where="post", color="0.3", label="command (zero-order hold)")
    a1.plot(t, x * mm, color="C3", label=f"actuator (xi = {xi:g}, w = {w:g} rad/s, tau = {tau * 1e3:g} ms)")
    a1.set(title="Square-wave response", xlabel="t (s)", ylabel="displacement (mm)")
    a1.set_ylim(-1.5 * amplitude * mm, 2.2 * amplitude * mm)
    a1.legend(loc="upper left", fontsize=8)
    edge = period  # the first -A -> +A edge (the wave starts at +A)
    k0 = int(round(edge / dt))
    span = slice(max(k0 - 5, 0), min(k0 + int(round(0.06 / dt)), n + 1))
    ts = np.linspace(t[span][0], t[span][-1], 400)
    cont = -amplitude + 2 * amplitude * step_response(ts - edge, xi, w, tau)
    a2.step(t[span] * 1e3, u[span] * mm, where="post", color="0.3", label="command")
    a2.plot(ts * 1e3, cont * mm, color="C0", lw=1, label="continuous Eq. (15)")
    a2.plot(t[span] * 1e3, x[span] * mm, "o", color="C3", ms=3, label=f"discrete, dt = {dt * 1e3:g} ms")
    a2.axvline((edge + 2 * xi / w + tau) * 1e3, color="0.6", ls="--", lw=0.8,
               label=f"edge + 2 xi / w + tau ({(2 * xi / w + tau) * 1e3:.2f} ms)")
    a2.set(title="First rising edge", xlabel="t (ms)", ylabel="displacement (mm)")
    a2.legend(loc="lower right", fontsize=8)
    _save(fig, out, "actuator-square-wave.png")
    return fig


# --- Fig. 9 ---------------------------------------------------------------------------------------
def roughness_figure(kind="A", seed=1, length=6000.0, dx=0.05, show=200.0, classes="ABCDE", out=None):
    """A roughness profile (paper Fig. 9): r(x) over the first ``show`` m, and the PSD of
    ``length`` m sampled every ``dx`` m against the target G(n) and the ISO 8608 class lines
    ``classes``. The PSD is Welch's (:func:`vbcs_mb.roughness.periodogram_psd`) with segments
    of 1 / dn m (dn: the generator's band width, 0.00275 cycles/m by default: 363 m), so each
    frequency bin holds one harmonic and the estimate follows G(n) instead of showing the lines."""
    from vbcs_mb.roughness import ISO_CLASSES, band_frequencies, make_profile, periodogram_psd, psd

    profile = make_profile(kind, seed)
    x = np.arange(0.0, length, dx)
    r = np.asarray(profile(x), dtype=float)
    _, dn = band_frequencies(0.01, 2.83, 1024)
    n, G = periodogram_psd(r, dx, segment=1.0 / dn)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    keep = x <= show
    a1.plot(x[keep], r[keep] * 1e3, color="C0", lw=0.8)
    a1.set(title=f"Roughness profile (class {kind}, seed {seed})", xlabel="x (m)", ylabel="r (mm)")
    band = (n >= 0.01) & (n <= 2.83)
    a2.loglog(n[band], G[band], color="C0", lw=0.8, label=f"generated: Welch, {length:g} m in {1 / dn:.0f} m segments")
    name = str(kind).upper() if str(kind).lower() != "paper" else "paper"
    nn = np.logspace(-2, np.log10(2.83), 50)
    for c in classes:
        a2.loglog(nn, psd(nn, ISO_CLASSES[c]), color="0.6", lw=0.8, ls="--")
        a2.annotate(c, (nn[0], psd(nn[0], ISO_CLASSES[c])), fontsize=8, color="0.4", xytext=(-10, 0),
                    textcoords="offset points", va="center")
    if name in ISO_CLASSES:
        a2.loglog(nn, psd(nn, ISO_CLASSES[name]), color="C3", lw=1.5, label=f"target G(n), class {name}")
    a2.set(title="Displacement PSD vs ISO 8608 classes", xlabel="n (cycles/m)", ylabel="G(n) (m$^3$)")
    a2.legend(loc="lower left", fontsize=8)
    _save(fig, out, f"roughness-{name}-seed{seed}.png")
    return fig


# --- Figs. 10-19 -----------------------------------------------------------------------------------
def read_result(path) -> tuple[dict, dict]:
    """(timeseries {name: array}, summary dict) of a result directory."""
    from vbcs_mb.output import read_timeseries

    path = Path(path)
    summary = json.loads((path / "summary.json").read_text()) if (path / "summary.json").exists() else {}
    return read_timeseries(path / "timeseries.csv"), summary


def _about(summary) -> str:
    """'\nscenarios/case1.toml, handcoded, inverse compensation' from a result's summary.json."""
    where = Path(str(summary.get("scenario", "")))
    try:
        where = where.resolve().relative_to(Path.cwd().resolve())
    except ValueError:
        where = Path(where.parent.name) / where.name
    parts = [str(where) if summary.get("scenario") else "", str(summary.get("engine", ""))]
    comp = (summary.get("hybrid") or {}).get("compensation")
    if comp:
        parts.append(f"{comp} compensation")
    sets = summary.get("overrides") or []
    parts += [f"--set {o}" for o in sets]
    text = ", ".join(p for p in parts if p)
    return f"\n{text}" if text else ""


def _car(name):
    m = re.match(r"car(\d+)\.", name)
    return int(m.group(1)) if m else None


def channel_groups(names, car=1) -> dict:
    """{group: [channels]} in figure order (see the module docstring)."""
    names = [n for n in names if n != "t"]
    groups = {}
    for q in ("disp", "vel", "acc"):
        groups[f"midspan-{q}"] = [n for n in names if re.fullmatch(rf"span\d+\.mid\.{q}", n)]
    for q in ("disp", "pitch"):
        groups[f"body-{q}"] = [n for n in names if re.fullmatch(rf"car\d+\.body\.{q}", n)]
        groups[f"car{car}-bogie-{q}"] = [n for n in names if re.fullmatch(rf"car{car}\.bogie\d+\.{q}", n)]
    return {g: c for g, c in groups.items() if c}


def contacts_of_car(names, car) -> list:
    """``contact{c}.force`` channels of one car: the contacts are numbered front to back, so with
    N contacts and C cars (``car{k}.body.disp`` channels) car k has contacts (k-1) N/C + 1 .. k N/C
    (the presets' numbering); if N is not a multiple of C, all of them."""
    forces = sorted((n for n in names if re.fullmatch(r"contact\d+\.force", n)), key=lambda n: int(n[7:-6]))
    cars = {_car(n) for n in names if re.fullmatch(r"car\d+\.body\.disp", n)}
    n_cars = max(cars) if cars else 1
    if not forces or len(forces) % n_cars:
        return forces
    per = len(forces) // n_cars
    return forces[(car - 1) * per: car * per]


def compare_figures(test_dir, ref_dir, out=None, channels=None, labels=None, car=None) -> dict:
    """Overlay two result directories channel by channel; returns {group: figure}.

    ``channels``: glob patterns (e.g. ``["span*.mid.disp", "contact1*.force"]``) to keep;
    ``labels``: legend names (default: the directory names); ``car``: the car whose bogies and
    contacts are drawn (default: the hybrid specimen car from test's summary.json, else 1).
    A hybrid test directory also gets ``actuators``: measured vs target of each actuator.
    """
    test, ts = read_result(test_dir)
    ref, rs = read_result(ref_dir)
    labels = tuple(labels) if labels else (Path(test_dir).name, Path(ref_dir).name)
    about = _about(ts)
    car = car or (ts.get("hybrid") or {}).get("specimen_car") or 1
    common = [n for n in ref if n in test and n != "t"]
    if channels:
        common = [n for n in common if any(fnmatch.fnmatch(n, p) for p in channels)]
    groups = channel_groups(common, car)
    mine = contacts_of_car(common, car)
    if mine:
        groups[f"car{car}-contact-force"] = mine[:16]
    figs = {}
    for g, chans in groups.items():
        figs[g] = overlay_figure(chans, test, ref, labels, title=f"{labels[0]} vs {labels[1]}: {g}{about}")
        _save(figs[g], out, f"compare-{g}.png")
    acts = sorted({m.group(1) for n in test if (m := re.fullmatch(r"(act\d+)\.meas", n))}, key=lambda s: int(s[3:]))
    if acts:
        pairs = [(f"{a}.meas", f"{a}.target" if f"{a}.target" in test else f"{a}.cmd") for a in acts]
        figs["actuators"] = overlay_figure([m for m, _ in pairs], test, test, ("measured", "target"),
                                           title=f"{labels[0]}: actuator tracking{about}",
                                           ref_channels=[r for _, r in pairs])
        _save(figs["actuators"], out, "compare-actuators.png")
    return figs


# --- CLI -----------------------------------------------------------------------------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("actuator", help="Fig. 7: actuator square-wave response")
    p.add_argument("--xi", type=float, default=1.5)
    p.add_argument("--w", type=float, default=210.0, help="rad/s")
    p.add_argument("--tau", type=float, default=0.5e-3, help="s")
    p.add_argument("--dt", type=float, default=1e-3, help="s")
    p.add_argument("--period", type=float, default=0.2, help="s")
    p.add_argument("--amplitude", type=float, default=1e-3, help="m")
    p.add_argument("--duration", type=float, default=0.4, help="s")
    p = sub.add_parser("roughness", help="Fig. 9: roughness profile and PSD")
    p.add_argument("--class", dest="kind", default="A", help="ISO class A..H or 'paper'")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--length", type=float, default=6000.0, help="m of profile for the PSD")
    p = sub.add_parser("compare", help="Figs. 10-19: overlay two result directories")
    p.add_argument("test")
    p.add_argument("ref")
    p.add_argument("--channels", nargs="*", default=None, help="glob patterns of channels to keep")
    p.add_argument("--labels", default=None, help="legend names 'test,ref'")
    p.add_argument("--car", type=int, default=None, help="car whose bogies and contacts are drawn")
    for p in sub.choices.values():
        p.add_argument("--out", default="figures", help="folder for the PNGs (default: figures/)")
    a = ap.parse_args(argv)
    if a.what == "actuator":
        actuator_figure(a.xi, a.w, a.tau, a.dt, a.period, a.amplitude, a.duration, out=a.out)
    elif a.what == "roughness":
        roughness_figure(a.kind, a.seed, a.length, out=a.out)
    else:
        figs = compare_figures(a.test, a.ref, a.out, a.channels, a.labels.split(",") if a.labels else None, a.car)
        if not figs:
            print("no common channels to compare", file=sys.stderr)
            return 1
    print(f"figures in {a.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
