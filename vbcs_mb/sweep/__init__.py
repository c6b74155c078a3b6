"""Parameter sweeps: ``vbcs sweep SCENARIO --param KEY --values LIST ... --out DIR``.

A grid of runs (``--param``/``--values`` axes times ``--seeds`` roughness
realisations), executed on a local process pool or a Dask distributed cluster,
resumable, tabulated in ``DIR/sweep.csv`` with plots of DAF and deck acceleration
against speed. See docs/sweeps.md.

Modules: :mod:`.grid` (LIST parsing, grid, run ids), :mod:`.core` (plan, sweep.csv,
resume), :mod:`.executors` (this process, the local pool, Dask; stopping), :mod:`.worker`
(one run; a pool process), :mod:`.modal` and :mod:`.fast` (moving-force crossings as exact
modal oscillators, ``--fast``), :mod:`.envelope` (``vbcs envelope``, the EN 1991-2 HSLM
check), :mod:`.plots`, :mod:`.speedup` (the pool's speed-up benchmark). The command line,
``vbcs sweep`` and ``python -m vbcs_mb.sweep``, is :mod:`vbcs_mb.cli.sweep`.
This package's import is light (no numpy): pool processes import it first.
"""

from .grid import SweepError, expand, parse_values

__all__ = ["SweepError", "bench", "expand", "parse_values", "plan", "plot", "run_sweep"]


def __getattr__(name):
    if name in ("plan", "run_sweep"):
        from . import core

        return getattr(core, name)
    if name == "plot":
        from .plots import plot

        return plot
    if name == "bench":
        from .speedup import bench

        return bench
    raise AttributeError(name)
