"""The command line's plumbing: one-line errors and exit codes, strict JSON.

(The progress display, :class:`prtusd.tools.display.TerminalReporter`, is
imported when a command runs: it brings in tqdm, and ``prtusd --version``
stays fast.)

- :class:`PrtGroup` is the click group of :mod:`prtusd.cli`: a
  :class:`~prtusd.core.errors.PrtError` becomes ``prtusd: <message>`` on
  stderr and its exit code (2), an unexpected exception (a bug) one
  ``prtusd: internal error: …`` line and exit 3, Ctrl-C exit 130, a closed
  stdout pipe exit 141 without a word (:mod:`prtusd.core.errors` lists the
  codes); ``--debug`` re-raises with the traceback.
- Its commands are :class:`PrtCommand` instances: each refuses to run (one line,
  exit 2) while :func:`prtusd.usd.plugin.registration_error` says USD does
  not know ``PrtTransferAPI``, for without it a baked stage reads as unbaked
  and a stale bake could pass ``check``. ``--help``, ``--version`` and a
  command declared with ``cls=click.Command`` (``plugin-path``) still run.
- :func:`emit_json` prints a document as strict JSON (:func:`strict_json`):
  sorted, indented, numpy scalars and arrays as numbers and lists, and no
  ``Infinity`` or ``NaN``: such a number is written ``null`` and the object
  holding it gets ``"nonFinite": {key: "Infinity" | "-Infinity" | "NaN"}``
  (for a list, a list of those strings and ``null`` in the same places).
  Key names are the builders' (camelCase); nothing here renames keys.
"""

from __future__ import annotations

import json
import math
import os
import sys

import click
import numpy as np

from prtusd.core.errors import EXIT_BROKEN_PIPE, EXIT_INTERNAL, EXIT_INTERRUPTED, PrtError
from prtusd.usd import plugin

# ----------------------------------------------------------------- plumbing

class PrtCommand(click.Command):
    """A command that needs the ``PrtTransferAPI`` schema: refuses with a PrtError without it."""

    def invoke(self, ctx: click.Context):
        error = plugin.registration_error()
        if error is not None:
            raise PrtError(error)
        return super().invoke(ctx)


class PrtGroup(click.Group):
    """Turns PrtError into one line and exit 2, an unexpected error (a bug) into one line and exit 3."""

    command_class = PrtCommand

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except PrtError as exc:
            if _debug_requested():
                raise
            click.echo(f"prtusd: {exc}", err=True)
            sys.exit(exc.exit_code)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, SystemExit):
            raise
        except KeyboardInterrupt:
            click.echo("prtusd: interrupted", err=True)
            sys.exit(EXIT_INTERRUPTED)
        except BrokenPipeError:
            _silence_stdout()
            sys.exit(EXIT_BROKEN_PIPE)
        except Exception as exc:  # noqa: BLE001 - the one place that catches all
            if _debug_requested():
                raise
            message = " ".join(str(exc).split())     # one line, whatever the exception holds
            click.echo(f"prtusd: internal error: {type(exc).__name__}: {message} (a bug; rerun with --debug "
                       "for the traceback)", err=True)
            sys.exit(EXIT_INTERNAL)


def _debug_requested() -> bool:
    return "--debug" in sys.argv[1:]


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that Python's last flush of a closed pipe raises nothing."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):       # not a file (click's test runner)
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def emit_json(doc) -> None:
    """Print ``doc`` on stdout as strict JSON (:func:`strict_json`)."""
    click.echo(strict_json(doc))


def strict_json(doc) -> str:
    """``doc`` as strict JSON text (RFC 8259): sorted keys, indented, non-finite numbers as the module says."""
    return json.dumps(finite(doc), indent=2, sort_keys=True, allow_nan=False, default=str)


_SPELLING = {math.inf: "Infinity", -math.inf: "-Infinity"}


def finite(value):
    """``value`` with numpy types as Python's and every non-finite number None, flagged in ``nonFinite``."""
    return _finite(value)[0]


def _finite(value):
    """(clean value, marker): the marker is None unless ``value`` held a non-finite number outside an object."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return (value, None) if math.isfinite(value) else (None, _SPELLING.get(value, "NaN"))
    if isinstance(value, dict):
        out, flags = {}, {}
        for key, item in value.items():
            out[key], marker = _finite(item)
            if marker is not None:
                flags[key] = marker
        if flags:
            out["nonFinite"] = flags
        return out, None
    if isinstance(value, (list, tuple)):
        pairs = [_finite(item) for item in value]
        markers = [m for _, m in pairs]
        return [c for c, _ in pairs], (markers if any(m is not None for m in markers) else None)
    return value, None
