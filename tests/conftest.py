import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
# the suite compiles its kernels (as before): on a cold cache a small run would otherwise step in plain
# Python while a background process compiles (vbcs_mb.engines.handcoded.first_run_in_python), and the
# paced tests measure the compiled loop; tests/test_startup.py checks the plain-Python mode itself
os.environ.setdefault("VBCS_KERNELS", "compiled")


def defaults(name):
    from vbcs_mb.vehicle.presets import PRESETS

    table, build = PRESETS[name]
    return {k: p.default for k, p in table.items()}, build


@pytest.fixture
def case1_bridge():
    from vbcs_mb.bridge.spec import BridgeSpec

    return BridgeSpec(1, 25.0, 2303.0, 8.323e9)


class Smooth:
    """A smooth track for tests: r = 0, r' = 0 (deliberately not vbcs_mb.roughness.Smooth, so the
    engines are also exercised with a profile object that is not the package's own)."""

    def __call__(self, x):
        return np.zeros_like(np.asarray(x, dtype=float))

    def slope(self, x):
        return np.zeros_like(np.asarray(x, dtype=float))


def partial_of(dest) -> Path:
    """Where a run writes ``dest`` until its summary is there (vbcs_mb/resultfolder.py: DEST.vbcs-partial-XXXX),
    or a path that does not exist yet."""
    dest = Path(dest)
    found = sorted(dest.parent.glob(dest.name + ".vbcs-partial-*"))
    return found[-1] if found else dest.with_name(dest.name + ".vbcs-partial-(none yet)")


def hybrid(path, sets, engine, out, site_url=None, **kw) -> dict:
    """The summary of a hybrid test of ``path`` with ``--set`` strings ``sets``, written to ``out``.

    Without a ``hybrid.plant_file`` in ``sets`` the test runs as before identification existed
    (``plant_file = ""``: the compensators invert Eq. 15, no loop check), which is what the tests
    of the loop, the gate and the sites are about and keeps them fast; the identify-design-check
    default is tested in test_identify.py and test_loopcheck.py."""
    from vbcs_mb import api
    from vbcs_mb.scenario.loader import load

    sets = list(sets)
    if not any("plant_file" in s for s in sets):
        sets = ['hybrid.plant_file=""', *sets]
    return api.hybrid(load(path, sets), engine, site=site_url, out=out, **kw).summary


def run_engine(engine):
    """Step to the end; return {channel: array} with 't'."""
    rows = [np.concatenate([[engine.t], engine.sample()])]
    for _ in range(engine.setup.n_steps):
        engine.step()
        rows.append(np.concatenate([[engine.t], engine.sample()]))
    rows = np.array(rows)
    names = ["t"] + list(engine.channel_names)
    return {n: rows[:, i] for i, n in enumerate(names)}


def viz_script(name: str):
    """A script of viz/ (not a package) loaded as a module, e.g. viz_script("figures")."""
    spec = importlib.util.spec_from_file_location(f"vbcs_{name}", ROOT / "viz" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def pytest_collection_modifyitems(config, items):
    """The tests marked ``heavy`` (tens of seconds each) run first, in their order, then the rest.

    Under pytest-xdist the suite ends when its last worker does: a long test that starts late
    leaves the other workers idle for its length. Started first, the long tests overlap the many
    short ones."""
    items.sort(key=lambda item: item.get_closest_marker("heavy") is None)
