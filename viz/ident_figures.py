"""The identification's figures for docs/actuator-csi.md, from the code (matplotlib, Agg).

    python viz/ident_figures.py --out docs/img        # Case 2, servo-hydraulic: both figures

- :func:`bode`: the identified plant against the virtual lab's exact model (and the measured
  lines), actuator 1's displacement and force channels (``ident-bode-case2.png``);
- :func:`nyquist`: the eigenloci of the return ratio L = -H R P_F of the compensated loop
  with the vehicle frozen at its worst position, for Eq. 15's inverse at 6 Hz (the loop that
  stops) and the design (``loop-nyquist-case2.png``).

:func:`case2_figures` makes both and returns the figures: what a docs-image script calls.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def bode(plant, model, f, out=None, title=""):
    """|G| and phase of actuator 1's displacement and force channels: identified, model, measured."""
    fig, ax = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    n = plant.n
    for col, (row, unit, name) in enumerate(((0, "m/m", "displacement"), (n, "N/m", "force"))):
        Gi, Gm = plant.response(f)[:, row, 0], model.response(f)[:, row, 0]
        ax[0, col].loglog(f, np.abs(Gm), "k-", lw=2.5, alpha=0.4, label="model (the virtual lab, exact)")
        ax[0, col].loglog(f, np.abs(Gi), "C0-", lw=1, label=f"identified (order {plant.order})")
        meas = plant.measured
        if meas and meas.get("G") is not None:
            ax[0, col].loglog(meas["f_hz"], np.abs(meas["G"][:, row, 0]), "C1.", ms=3, label="measured lines")
        ax[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(Gm))), "k-", lw=2.5, alpha=0.4)
        ax[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(Gi))), "C0-", lw=1)
        ax[0, col].set_title(f"act1 {name} / act1 command ({unit})")
        ax[1, col].set_xlabel("f (Hz)")
    ax[0, 0].legend(fontsize=8)
    ax[1, 0].set_ylabel("phase (deg)")
    fig.suptitle(title)
    fig.tight_layout()
    if out:
        fig.savefig(out, dpi=110)
    return fig


def nyquist(curves, out=None, title=""):
    """Eigenloci of L(f) (``curves``: {label: (f, eig (lines, n))}) around the critical point -1."""
    fig, ax = plt.subplots(1, 2, figsize=(11, 5))
    for i, (label, (f, eig)) in enumerate(curves.items()):
        for a, lim in zip(ax, (None, 3.0)):
            for j in range(eig.shape[1]):
                a.plot(eig[:, j].real, eig[:, j].imag, f"C{i}-", lw=0.8, label=label if j == 0 else None)
            if lim:
                a.set_xlim(-lim, lim)
                a.set_ylim(-lim, lim)
    for a in ax:
        a.plot([-1], [0], "rx", ms=10, mew=2)
        a.add_patch(plt.Circle((-1, 0), 0.5, fill=False, color="r", ls=":"))
        a.set_aspect("equal", adjustable="datalim")
        a.set_xlabel("Re L")
        a.grid(alpha=0.3)
    ax[0].set_ylabel("Im L")
    ax[0].legend(fontsize=8)
    ax[1].set_title("near the critical point -1")
    fig.suptitle(title)
    fig.tight_layout()
    if out:
        fig.savefig(out, dpi=110)
    return fig


def case2_figures(out="docs/img", identify_period=1.0):
    """Identify Case 2's servo-hydraulic virtual lab, design on it, and draw both figures into ``out``."""
    from vbcs_mb.hybrid.bandlimit import BandLimited
    from vbcs_mb.hybrid.compensators import Inverse
    from vbcs_mb.hybrid.config import HybridConfig
    from vbcs_mb.hybrid.control import LoopController
    from vbcs_mb.hybrid.experiment import experimental_setup, limits, virtual_lab
    from vbcs_mb.hybrid.ident.model import servo_model
    from vbcs_mb.hybrid.ident.session import IdentifyOptions, identify
    from vbcs_mb.hybrid.loopcheck import frequencies, return_ratio
    from vbcs_mb.hybrid.prepare import prepare
    from vbcs_mb.hybrid.substructure import FrozenSubstructure
    from vbcs_mb.scenario.loader import load

    root = Path(__file__).resolve().parents[1]
    sc = load(root / "scenarios/case2.toml", ['hybrid.actuator="servo_hydraulic"', 'hybrid.loop_check="nominal"',
                                               f"hybrid.identify_period={identify_period}"])
    setup, cfg = sc.to_setup(), HybridConfig.from_scenario(sc)
    xs = experimental_setup(setup, cfg, sc.path)
    site = virtual_lab(setup, cfg, xs)
    model = servo_model(virtual_lab(setup, cfg, xs).plant)
    plant = identify(site, limits(cfg), setup.dt, IdentifyOptions.from_hybrid(cfg))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    f = np.geomspace(0.5, 300.0, 1500)
    figs = [bode(plant, model, f, out / "ident-bode-case2.png",
                 "Case 2, servo-hydraulic: identified plant (multisine 1-100 Hz) against the lab's model")]
    n = len(xs.actuators)
    prep = prepare(sc, setup, cfg, xs, lambda: virtual_lab(setup, cfg, xs),
                   lambda d: LoopController(n, cfg, setup.dt, 14.29e-3, d), limits(cfg))
    comp = LoopController(n, cfg, setup.dt, 14.29e-3, prep.design).ctl.compensator
    sub = FrozenSubstructure(setup, xs)
    t = prep.check["worst"]["t"]
    fr = frequencies(100.0, setup.dt)
    R, PF = sub.receptance(t, fr), plant.force(fr)
    old = BandLimited(Inverse(*cfg.eq15, setup.dt).response, setup.dt, 6.0)
    curves = {"Eq. 15's inverse, 6 Hz, no notch (stops)": (fr, np.linalg.eigvals(return_ratio(old.response(fr), R, PF))),
              f"designed: {prep.design.band:g} Hz, notches at {', '.join(f'{n0:g}' for n0, _ in prep.design.notches)} Hz":
                  (fr, np.linalg.eigvals(return_ratio(comp.response(fr), R, PF)))}
    figs.append(nyquist(curves, out / "loop-nyquist-case2.png",
                        f"Case 2, servo-hydraulic: eigenloci of L = -H R P_F, vehicle frozen at t = {t:.2f} s"))
    return figs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img")
    args = ap.parse_args(argv)
    case2_figures(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
