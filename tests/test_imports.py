"""Every module of prtusd imports: a broken import of prtusd's own code fails the suite, never skips it.

(``tests/conftest.py`` also fails every test of a session where one does not.)
"""

from __future__ import annotations

import importlib

import pytest

from prtusd.testing.modules import import_failures, module_names

NAMES, BROKEN_PACKAGES = module_names()
SUBPACKAGES = ("core", "shmath", "usd", "geometry", "store", "bake", "render", "reference", "tools", "testing")


def test_the_walk_finds_every_subpackage_and_no_broken_one():
    assert BROKEN_PACKAGES == {}
    for sub in SUBPACKAGES:
        assert f"prtusd.{sub}" in NAMES
        assert any(n.startswith(f"prtusd.{sub}.") for n in NAMES), sub
    assert "prtusd.__main__" not in NAMES


@pytest.mark.parametrize("name", NAMES)
def test_module_imports(name):
    importlib.import_module(name)


def test_import_failures_is_empty():
    assert import_failures() == {}
