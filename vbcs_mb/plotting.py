"""Figures of results: channels of a run against a reference, in engineering units, each panel with its PVE,
RMSD and CC (:func:`vbcs_mb.metrics.compare`). :meth:`vbcs_mb.result.Result.plot` draws with it, and the
paper's figure script (viz/figures.py) too. matplotlib is imported only when a figure is drawn."""

from __future__ import annotations

import numpy as np

UNITS = {  # channel suffix -> (unit, factor from SI)
    "disp": ("mm", 1e3), "vel": ("mm/s", 1e3), "acc": ("m/s²", 1.0), "pitch": ("mrad", 1e3),
    "force": ("kN", 1e-3), "x": ("m", 1.0), "cmd": ("mm", 1e3), "meas": ("mm", 1e3), "target": ("mm", 1e3)}


def align(t, x, t_ref):
    if len(t) == len(t_ref) and np.allclose(t, t_ref, atol=1e-9):
        return x
    return np.interp(t_ref, t, x, left=np.nan, right=np.nan)


def metrics_label(x, ref) -> str:
    from .metrics import MetricError, compare

    ok = np.isfinite(x) & np.isfinite(ref)
    try:
        m = compare(x[ok], ref[ok])
    except MetricError:
        return ""
    return f" (PVE {100 * m['pve']:.2f} %, RMSD {100 * m['rmsd']:.2f} %, CC {m['cc']:.4f})"


def lowpassed_label(x, ref, dt) -> str:
    """The metrics after the EN 1990 30 Hz low-pass (what the deck-acceleration check reads)."""
    from .analysis import lowpass_from_rest

    ok = np.isfinite(x) & np.isfinite(ref)
    if not ok.all():
        return ""
    return "\n30 Hz low-pass" + metrics_label(lowpass_from_rest(x, dt), lowpass_from_rest(ref, dt))


def overlay(channels, test, ref, labels=("test", "reference"), title="", ref_channels=None, against=True):
    """One axis per channel: ref (and its name) against test, metrics of test vs ref in the legend; a matplotlib
    Figure (no pyplot state: ``fig.savefig(path)``, and a notebook shows it). ``against=False``: test alone."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ref_channels = ref_channels or channels
    n = len(channels)
    cols = 1 if n <= 3 else 2
    rows = -(-n // cols)
    fig = Figure(figsize=(6.5 * cols, 2.3 * rows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    t = ref["t"]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    for ax, ch, rch in zip(axes.flat, channels, ref_channels):
        y = align(test["t"], test[ch], t)
        unit, scale = UNITS.get(ch.rsplit(".", 1)[-1], ("", 1.0))
        if not against:
            ax.plot(t, scale * y, color="C0", lw=1.0, label=labels[0])
            ax.set_title(ch, fontsize=8.5)
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
            continue
        ax.plot(t, scale * ref[rch], color="0.2", lw=1.0, label=labels[1])
        ax.plot(t, scale * y, color="C3", lw=0.9, ls="--", label=labels[0])
        score = metrics_label(y, ref[rch]).strip(" ()")
        if ch.endswith((".acc", ".vel")) and score:
            score = "raw: " + score + lowpassed_label(y, ref[rch], dt).replace(" (", ": ").rstrip(")")
        name = ch if ch == rch else f"{ch} vs {rch}"
        ax.set_title(name + (f"\n{labels[0]}: {score}" if score else ""), fontsize=8.5)  # metrics: no legend on the data
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    for ax in list(axes.flat)[n:]:
        ax.remove()
    if against:
        fig.legend(*axes.flat[0].get_legend_handles_labels(), loc="outside lower center", fontsize=8, ncol=2)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
