"""The ``prtUsd`` schema plugin: where it is installed, its registration with USD, its regeneration.

The plugin (``plugInfo.json`` and ``generatedSchema.usda``, generated from
``schema.usda`` by ``usdGenSchema``) is the data package ``prtusd.schemas``:
the repository's top-level ``schemas/``, which pyproject.toml maps into the
package for a wheel and an editable install alike. :func:`plugin_dir` finds
it through :mod:`importlib.resources`; ``prtusd plugin-path`` prints it, for
``PXR_PLUGINPATH_NAME``.

Conventions
-----------
- :func:`register` runs on ``import prtusd``. It must run before the first
  stage is opened: USD builds its schema registry once, and a schema that
  registers later is unknown to ``ApplyAPI``/``HasAPI``.
- A failed registration is remembered, never only warned about:
  :func:`registration_error` says in one line why USD does not know the
  schema (the plugin missing from the install, the registry built before
  :func:`register`, another copy of the plugin loaded), or None. Without the
  schema a baked prim reads as unbaked and a stale bake as fine, so the CLI
  refuses every command then (exit 2; :class:`prtusd.tools.terminal.PrtCommand`)
  and authoring raises :class:`~prtusd.core.errors.PrtError`
  (:func:`require_schema`).
- Library readers need the schema too: :func:`require_schema` (called by
  the readers of :mod:`prtusd.usd.schema`, ``has_transfer`` and
  ``read_uv``, and by :func:`prtusd.tools.check.validate`) raises the
  reason, and costs one flag test once USD is known to have the schema.
- :func:`generate` (``python schemas/generate.py`` in a checkout) rewrites
  the generated files; tests/test_schema.py compares them with what the
  running usd-core generates. It also gives the schema's ``TfType`` a name
  of its own (:data:`TYPE_NAME`) and the alias ``UsdSchemaBase`` →
  ``PrtTransferAPI``, the way USD's own schemas declare theirs: USD before
  25.x finds a schema's identifier only through that alias (26.x reads
  ``schemaIdentifier``), and an alias may not repeat its type's name.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from importlib import resources
from pathlib import Path

from pxr import Plug, Usd

from prtusd.core.errors import PrtError

SCHEMA_NAME = "PrtTransferAPI"
"""The schema identifier: ``prim.HasAPI(SCHEMA_NAME)``, ``apiSchemas = ["PrtTransferAPI"]``."""

PLUGIN_NAME = "prtUsd"
"""The plugin's name in ``plugInfo.json``."""

TYPE_NAME = "PrtPrtTransferAPI"
"""The schema's ``TfType`` in plugInfo.json: library prefix + identifier, as ``UsdLuxDomeLight`` is
``DomeLight``'s. Stages and ``HasAPI`` use :data:`SCHEMA_NAME`; only what takes type names (a
UsdValidation validator's ``schemaTypes``) uses this."""

PLUGIN_PACKAGE = "prtusd.schemas"
"""The data package holding schema.usda, generatedSchema.usda and plugInfo.json (``schemas/``)."""

PLUGIN_FILES = ("plugInfo.json", "generatedSchema.usda")
"""What USD reads from the plugin folder."""

_PLACEHOLDERS = {
    # A codeless ("resource") plugin has no library; its generatedSchema.usda
    # sits beside plugInfo.json.
    "@PLUG_INFO_LIBRARY_PATH@": "",
    "@PLUG_INFO_RESOURCE_PATH@": ".",
    "@PLUG_INFO_ROOT@": ".",
}

_registered = False
_registration_failure: str | None = None   # why register() could not register, remembered
_known = False                              # USD's schema registry knows PrtTransferAPI
_usable = False                             # registration_error() said None: nothing left to ask


def plugin_dir() -> Path:
    """The installed plugin folder: ``plugInfo.json`` and ``generatedSchema.usda``.

    What ``prtusd plugin-path`` prints: put it on ``PXR_PLUGINPATH_NAME`` and
    any USD process (usdview, a DCC, a plain ``pxr`` script) knows
    ``PrtTransferAPI`` and its documentation.

    Raises
    ------
    PrtError
        The installed package lacks the folder or one of :data:`PLUGIN_FILES`
        (a wheel built without ``schemas/``), or it is not a folder on disk.
    """
    try:
        folder = Path(str(resources.files(PLUGIN_PACKAGE)))
    except ModuleNotFoundError:
        raise PrtError(f"prtusd's schema plugin is missing: this install has no {PLUGIN_PACKAGE} package "
                       "(reinstall prtusd from a wheel or checkout that carries schemas/)") from None
    missing = [name for name in PLUGIN_FILES if not (folder / name).is_file()]
    if missing:
        raise PrtError(f"prtusd's schema plugin is missing: no {', '.join(missing)} in {folder} "
                       "(reinstall prtusd, or run schemas/generate.py in a checkout)")
    return folder


def register() -> None:
    """Register the ``prtUsd`` schema plugin with USD (idempotent).

    Called by ``import prtusd``. When :func:`plugin_dir` fails the package
    still imports, and the reason is kept for :func:`registration_error`.
    """
    global _registered, _registration_failure
    if _registered:
        return
    try:
        folder = plugin_dir()
    except PrtError as exc:
        _registration_failure = str(exc)
        return
    Plug.Registry().RegisterPlugins(str(folder))
    _registered, _registration_failure = True, None


def registration_error() -> str | None:
    """Why USD does not know ``PrtTransferAPI``, in one line; None when it does.

    Builds USD's schema registry if nothing has yet (so call it after
    :func:`register`, which ``import prtusd`` runs). The reasons: the plugin
    is missing from the install; USD's schema registry was built before
    :func:`register` ran (a stage opened before ``import prtusd``); or USD
    loaded a ``prtUsd`` plugin from another folder (``PXR_PLUGINPATH_NAME``
    naming another copy), whose schema may differ from this version's.
    """
    global _known, _usable
    if _usable:
        return None
    if _registration_failure is not None:
        return _registration_failure
    if not _registered:
        return "prtusd's schema plugin is not registered: import prtusd before opening any stage"
    plugin = Plug.Registry().GetPluginWithName(PLUGIN_NAME)
    ours = plugin_dir()
    if plugin is not None and Path(plugin.path).resolve() != ours.resolve():
        return (f"USD loaded another copy of prtusd's schema plugin ({plugin.path}), not this version's "
                f"({ours}): point PXR_PLUGINPATH_NAME at `prtusd plugin-path` or drop that entry")
    if not _known:
        _known = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(SCHEMA_NAME) is not None
    if not _known:
        return (f"USD does not know {SCHEMA_NAME}: its schema registry was built before prtusd "
                f"registered {ours}; import prtusd before opening any stage, or set "
                "PXR_PLUGINPATH_NAME=$(prtusd plugin-path)")
    _usable = True          # USD's registries only grow: once known, the schema stays ours
    return None


def require_schema() -> None:
    """Raise :class:`~prtusd.core.errors.PrtError` with :func:`registration_error` unless USD knows the schema.

    Once the schema is known this is one flag test: readers call it for every prim.
    """
    if _usable:
        return
    error = registration_error()
    if error is not None:
        raise PrtError(error)


def generate(outdir: str | os.PathLike, *, schema_usda: str | os.PathLike | None = None) -> list[Path]:
    """Run ``usdGenSchema`` on ``schema.usda`` and write the plugin files to ``outdir``.

    ``usdGenSchema`` runs in a subprocess (a process with no plugin of ours
    registered) into a temporary folder; the placeholders it leaves in
    ``plugInfo.json`` are filled for a codeless plugin, then
    ``generatedSchema.usda`` and ``plugInfo.json`` are copied to ``outdir``.

    Parameters
    ----------
    outdir : path
        Destination folder (created if needed); ``plugin_dir()`` of an
        editable install (the checkout's ``schemas/``) regenerates the
        committed files.
    schema_usda : path, optional
        The schema definition; default ``plugin_dir() / "schema.usda"``.

    Returns
    -------
    list of Path
        The two files written, ``[generatedSchema.usda, plugInfo.json]``.
    """
    source = Path(schema_usda) if schema_usda is not None else plugin_dir() / "schema.usda"
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "PXR_PLUGINPATH_NAME"}
    with tempfile.TemporaryDirectory(prefix="prtusd-genschema-") as tmp:
        proc = subprocess.run(
            [sys.executable, "-m", "pxr.Usd.usdGenSchema", "-q", str(source.resolve()), tmp],
            capture_output=True, text=True, env=env, check=False,
        )
        generated = Path(tmp) / "generatedSchema.usda"
        plug_info = Path(tmp) / "plugInfo.json"
        if proc.returncode != 0 or not generated.is_file() or not plug_info.is_file():
            raise RuntimeError(f"usdGenSchema failed on {source}:\n{proc.stdout}{proc.stderr}")
        text = plug_info.read_text()
        for placeholder, value in _PLACEHOLDERS.items():
            text = text.replace(placeholder, value)
        plug_info.write_text(_with_alias(text))
        written = []
        for path in (generated, plug_info):
            target = outdir / path.name
            shutil.copyfile(path, target)
            written.append(target)
    return written


def _with_alias(text: str) -> str:
    """``plugInfo.json`` text with the schema's type named :data:`TYPE_NAME` and aliased to its identifier.

    usdGenSchema's leading ``#`` comment lines are kept; the JSON below them
    is rewritten (indented by 4, keys sorted as usdGenSchema sorts them).
    """
    lines = text.splitlines()
    header = [line for line in lines if line.lstrip().startswith("#")]
    info = json.loads("\n".join(line for line in lines if not line.lstrip().startswith("#")))
    for entry in info["Plugins"]:
        types = entry.get("Info", {}).get("Types", {})
        if SCHEMA_NAME in types:
            declared = types.pop(SCHEMA_NAME)
            declared.setdefault("schemaIdentifier", SCHEMA_NAME)
            types[TYPE_NAME] = {**declared, "alias": {"UsdSchemaBase": SCHEMA_NAME}}
    return "\n".join(header + [json.dumps(info, indent=4, sort_keys=True)]) + "\n"
