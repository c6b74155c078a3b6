"""The package's import graph, read from its source with ``ast``: no cycle, and nothing below the
command line imports it.

What counts as an import of module B by module A (every ``import`` and ``from ... import`` in A,
at module level or inside a function, a method or a ``TYPE_CHECKING`` block):

* ``import a.b.c`` and ``from a.b.c import name``: A imports ``a.b.c``; ``from a.b import c``
  where ``c`` is a submodule: A imports ``a.b.c`` (and ``a.b`` itself, when ``a.b/__init__.py``
  has other names A may take from it); relative imports are resolved against A's package;
* a package's ``__init__`` is a module like any other: its own imports are its edges. Python runs
  ``a/__init__.py`` and ``a/b/__init__.py`` before ``a.b.c``, so an import of ``a.b.c`` from
  outside package ``a.b`` is also an import of ``a.b`` (and of ``a``, from outside ``a``). A
  module inside a package does not import its own package that way: Python has started the
  package before it. So an eager re-export in an ``__init__`` (``from .cli import register``)
  is an edge like any other, and a package whose ``__init__`` re-exports a module that needs
  the package from outside is a cycle; a lazy re-export (a module ``__getattr__`` that imports
  on first use) is an import inside a function, counted the same way.
* ``importlib.import_module(name)`` with a computed name (the engine registry, the CLI's
  command table, ``vbcs_mb.record``'s lazy exports) cannot be read from the source and is not
  counted; nor are doctest examples (text, not code).

Rules: the graph has no cycle (the test prints each strongly connected component and one
cycle through it), and no module outside ``vbcs_mb/cli/`` imports ``vbcs_mb.cli`` (the command
line sits on top: it may import the library, never the other way round). A ``__main__`` module
is an entry point, run and never imported: it sits above the command line and may call it.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

from conftest import ROOT

PACKAGE = ROOT / "vbcs_mb"


def modules(root: Path = PACKAGE) -> dict:
    """{dotted name: (path, is_package)} of every module of the package."""
    out = {}
    for p in sorted(root.rglob("*.py")):
        parts = list(p.relative_to(root.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    return out


def targets(name: str, is_pkg: bool, node, known) -> list:
    """The package modules an import statement ``node`` in module ``name`` names (unresolved ones dropped)."""
    if isinstance(node, ast.Import):
        found = [a.name for a in node.names]
    else:
        if node.level:
            base = name.split(".") if is_pkg else name.split(".")[:-1]
            base = base[: len(base) - (node.level - 1)]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in known]
        found = subs + ([mod] if len(subs) < len(node.names) else [])
    return [m for m in found if m in known]


def with_packages(importer: str, target: str) -> list:
    """``target`` and every package above it that does not hold ``importer`` (Python starts those first)."""
    parts = target.split(".")
    ups = [".".join(parts[:i]) for i in range(1, len(parts))]
    return [p for p in ups if not (importer + ".").startswith(p + ".")] + [target]


def import_graph(root: Path = PACKAGE) -> dict:
    """{module: set of the package's modules it imports}."""
    known = modules(root)
    graph = {}
    for name, (path, is_pkg) in known.items():
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for t in targets(name, is_pkg, node, known):
                    edges.update(m for m in with_packages(name, t) if m != name)
        graph[name] = edges
    return graph


def components(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def a_cycle(graph: dict, comp: list) -> list:
    """One cycle through the component's first module (breadth-first: a shortest one)."""
    inside, start = set(comp), comp[0]
    paths, seen = [[start]], {start}
    while paths:
        nxt = []
        for path in paths:
            for w in sorted(graph[path[-1]] & inside):
                if w == start:
                    return path + [start]
                if w not in seen:
                    seen.add(w)
                    nxt.append(path + [w])
        paths = nxt
    return comp


def test_no_import_cycle():
    graph = import_graph()
    cycles = components(graph)
    report = "\n".join(f"{len(c)} modules: {', '.join(c)}\n  e.g. {' -> '.join(a_cycle(graph, c))}" for c in cycles)
    assert not cycles, f"import cycles (imports inside functions included):\n{report}"


def test_only_the_cli_imports_the_cli():
    graph = import_graph()
    up = sorted(f"{m} -> {t}" for m, ts in graph.items() for t in ts
                if (t == "vbcs_mb.cli" or t.startswith("vbcs_mb.cli."))
                and not (m == "vbcs_mb.cli" or m.startswith("vbcs_mb.cli.")) and not m.endswith(".__main__"))
    assert not up, "modules below the command line that import it:\n" + "\n".join(up)


def test_the_graph_reader_sees_every_kind_of_import(tmp_path):
    """The reader on a small package: function-level and relative imports, a submodule by name,
    a package's __init__ reached from outside, and a cycle only a function-level import closes."""
    pkg = tmp_path / "vbcs_mb"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "a.py": "from .sub import b\n",  # a submodule by name: a imports sub (from outside it) and sub.b
        "sub/__init__.py": "from .c import X\n",  # an eager re-export
        "sub/b.py": "def f():\n    from .. import a\n",  # a function-level, two-dot relative import
        "sub/c.py": "import vbcs_mb.sub.b\nX = 1\n",  # absolute, from inside its own package
        "cli/__init__.py": "",
        "low.py": "def g():\n    from vbcs_mb.cli import main\n",
    }
    for rel, text in files.items():
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(text)
    g = import_graph(pkg)
    assert g["vbcs_mb.a"] == {"vbcs_mb.sub", "vbcs_mb.sub.b"}
    assert g["vbcs_mb.sub.b"] == {"vbcs_mb.a"}
    assert g["vbcs_mb.sub.c"] == {"vbcs_mb.sub.b"}  # not vbcs_mb.sub: its own package
    assert g["vbcs_mb.sub"] == {"vbcs_mb.sub.c"}
    assert g["vbcs_mb.low"] == {"vbcs_mb.cli"}
    cycles = components(g)
    assert cycles == [["vbcs_mb.a", "vbcs_mb.sub", "vbcs_mb.sub.b", "vbcs_mb.sub.c"]]
    assert a_cycle(g, cycles[0]) == ["vbcs_mb.a", "vbcs_mb.sub.b", "vbcs_mb.a"]
