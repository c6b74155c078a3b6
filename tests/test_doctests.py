"""Every example in the package's docstrings runs and prints what it says (doctest), module by module."""

import doctest
import importlib
import pkgutil

import pytest

import vbcs_mb

MODULES = sorted(m.name for m in pkgutil.walk_packages(vbcs_mb.__path__, "vbcs_mb.")
                 if not m.name.endswith("__main__"))


@pytest.mark.parametrize("name", MODULES)
def test_the_docstring_examples_run(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed (printed above)"


def test_the_package_has_examples_to_run():
    finder = doctest.DocTestFinder()
    total = sum(len(t.examples) for n in MODULES for t in finder.find(importlib.import_module(n)))
    assert total >= 200  # 235 when this test was written: a drop means examples were lost or stopped being found
