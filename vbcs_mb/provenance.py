"""Where a result comes from: the scenario file, its digest and seed, the package versions.

:func:`vbcs_mb.run.simulate` writes a :class:`Provenance` into every summary (``scenario``,
``scenario_sha256``, ``seed``, ``versions``); a sweep finds a finished run by its digest.

>>> p = Provenance("scenarios/case1.toml", "ab12", 7)
>>> p.source, p.seed, sorted(p.versions)[:2]
('scenarios/case1.toml', 7, ['exudyn', 'numba'])
"""

from __future__ import annotations

import platform
from dataclasses import dataclass, field

from . import __version__


def versions() -> dict:
    """Versions of the packages a result depends on: a loaded package's own ``__version__``, else its
    installed metadata (nothing is imported; importlib.metadata, ~20 ms of a run, only for those)."""
    import sys

    out = {"vbcs_mb": __version__, "python": platform.python_version()}
    for pkg in ("numpy", "scipy", "numba", "exudyn"):
        v = getattr(sys.modules.get(pkg), "__version__", None)
        out[pkg] = v if isinstance(v, str) else _installed_version(pkg)
    return out


def _installed_version(pkg: str):
    """The version of an installed, not imported package: from its ``NAME-VERSION.dist-info`` folder beside it
    (one directory listing), else importlib.metadata; None if it is not installed."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.find_spec(pkg)
    if spec is None:
        return None
    where = Path(spec.origin or next(iter(spec.submodule_search_locations or []), "")).parent
    found = sorted(where.parent.glob(f"{pkg}-*.dist-info")) if where.name == pkg else []
    if len(found) == 1:
        return found[0].name[len(pkg) + 1:-len(".dist-info")]
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(pkg)
    except PackageNotFoundError:
        return None


@dataclass(frozen=True)
class Provenance:
    """``source``: the scenario file (or a setup's own name); ``scenario_sha256``: the digest of its
    resolved values (:meth:`~vbcs_mb.scenario.loader.Scenario.digest`), ``seed`` its roughness seed
    (None for a setup made in code); ``versions``: of the packages a result depends on, read when
    the provenance is made."""

    source: str
    scenario_sha256: str | None = None
    seed: int | None = None
    versions: dict = field(default_factory=versions, hash=False)

    @classmethod
    def of(cls, scenario) -> Provenance:
        """A loaded scenario's provenance."""
        return cls(str(scenario.path), scenario.digest(), scenario["roughness.seed"])
