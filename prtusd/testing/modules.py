"""Every importable module of the ``prtusd`` package, for the test suite's import check.

:func:`module_names` walks ``prtusd.__path__`` with :func:`pkgutil.walk_packages`
(``prtusd.__main__`` left out: importing it runs the command line);
:func:`import_failures` imports each one and returns what failed. Used by
``tests/conftest.py`` (a session-wide autouse fixture that fails every test
when one of prtusd's own modules does not import, so such a failure can never
read as a skip) and ``tests/test_imports.py``.

``walk_packages`` swallows an ImportError raised while it imports a
subpackage to recurse into it unless given ``onerror``; here ``onerror``
records the package, so a broken subpackage is reported, not silently pruned.
"""

from __future__ import annotations

import importlib
import pkgutil
import traceback

import prtusd

EXCLUDED = frozenset({"prtusd.__main__"})


def module_names() -> tuple[list[str], dict[str, str]]:
    """(every module and package under prtusd, sorted; {package: traceback} for packages walk could not import)."""
    broken: dict[str, str] = {}

    def onerror(name: str) -> None:
        broken[name] = traceback.format_exc()

    names = [m.name for m in pkgutil.walk_packages(prtusd.__path__, "prtusd.", onerror=onerror)]
    return sorted(n for n in names if n not in EXCLUDED), broken


def import_failures() -> dict[str, str]:
    """{module name: formatted exception} for every prtusd module that does not import; empty when all do."""
    names, failures = module_names()
    for name in names:
        try:
            importlib.import_module(name)
        except BaseException:  # noqa: BLE001 (a SystemExit or a SyntaxError at import is a failure too)
            failures[name] = traceback.format_exc()
    return failures
