"""The command line's plumbing: the terminal reporter, one-line errors, JSON output.

- :class:`TerminalReporter` implements :class:`prtusd.core.progress.Reporter`
  for a terminal: a progress bar on stderr (phase, bar, count, rays per
  second from the ``rays`` figure, ETA) when stderr is a terminal, warnings
  as ``prtusd: warning: …`` always, nothing with ``--quiet``.
- :class:`PrtGroup` is the click group of :mod:`prtusd.cli`: a
  :class:`~prtusd.core.errors.PrtError` becomes ``prtusd: <message>`` on
  stderr and its exit code (2), an unexpected exception one ``internal
  error`` line and exit 2, Ctrl-C exit 130; ``--debug`` re-raises with the
  traceback.
- :func:`emit_json` prints a document as sorted, indented JSON (numpy
  scalars and arrays as numbers and lists).
"""

from __future__ import annotations

import json
import sys
import time

import click
import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter

# ----------------------------------------------------------------- reporting

class TerminalReporter(Reporter):
    """A progress bar on stderr when it is a terminal; warnings always.

    Shows the phase, a bar, the count, rays per second (from the ``rays``
    figure) and an ETA. Quiet (``--quiet``) hides the bar and warnings.
    """

    def __init__(self, quiet: bool = False, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.bar = (not quiet) and self.stream.isatty()
        self._task = ""
        self._total = 0
        self._done = 0
        self._rays = 0.0
        self._t0 = 0.0
        self._last = 0.0

    def begin(self, task: str, total: int, unit: str = "") -> None:
        self._task, self._total, self._done, self._rays = task, max(int(total), 0), 0, 0.0
        self._unit = unit
        self._t0 = self._last = time.perf_counter()
        self._draw(force=True)

    def advance(self, n: int = 1, **figures: float) -> None:
        self._done += n
        self._rays += figures.get("rays", 0.0)
        self._draw()

    def end(self) -> None:
        if self.bar and self._task:
            self._draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
        self._task = ""

    def warn(self, message: str) -> None:
        if self.quiet:
            return
        if self.bar and self._task:
            self.stream.write("\r\033[K")
        self.stream.write(f"prtusd: warning: {message}\n")
        self.stream.flush()

    def _draw(self, force: bool = False) -> None:
        if not self.bar:
            return
        now = time.perf_counter()
        if not force and now - self._last < 0.1:
            return
        self._last = now
        elapsed = max(now - self._t0, 1e-9)
        frac = self._done / self._total if self._total else 1.0
        width = 28
        filled = int(round(width * min(frac, 1.0)))
        text = f"\r\033[K{self._task:<10} [{'#' * filled}{'-' * (width - filled)}] {self._done}/{self._total}"
        if self._rays:
            text += f"  {self._rays / elapsed / 1e6:6.2f} Mrays/s"
        if 0 < frac < 1:
            text += f"  ETA {elapsed * (1 - frac) / frac:5.0f} s"
        self.stream.write(text)
        self.stream.flush()


# ----------------------------------------------------------------- plumbing

class PrtGroup(click.Group):
    """Turns PrtError (and any unexpected error) into one line and exit 2."""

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
            sys.exit(130)
        except Exception as exc:  # noqa: BLE001 - the one place that catches all
            if _debug_requested():
                raise
            click.echo(f"prtusd: internal error: {type(exc).__name__}: {exc} (rerun with --debug)", err=True)
            sys.exit(2)


def _debug_requested() -> bool:
    return "--debug" in sys.argv[1:]


def emit_json(doc) -> None:
    click.echo(json.dumps(doc, indent=2, sort_keys=True, default=_json_default))


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)
