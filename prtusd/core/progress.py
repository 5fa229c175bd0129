"""Progress and warnings from the library, through a callback.

The library never prints. Long-running functions take ``report``, a
:class:`Reporter` (or ``None`` for silence), and call

- ``report.begin(task, total, unit)`` once per phase,
- ``report.advance(n, **figures)`` as work finishes (``figures`` such as
  ``rays=...`` let a front end show rays per second),
- ``report.end()`` when the phase is done,
- ``report.warn(message)`` for anything the user should know (skipped faces,
  unsupported lights, a default environment),
- ``report.plan(phases)``, optionally, to announce the phases still to come
  so that a front end can show one overall figure: ``phases`` is a list of
  ``(task, weight)`` in the order they will begin, weights the relative
  cost (any positive unit; only ratios count). A task may appear more than
  once (once per ``begin``, e.g. one G-buffer per mesh); a phase begun with
  a task of the plan completes every entry before it; a nested phase
  (``begin`` inside another) or a task that is not planned only adds detail.
  A new plan shares out what is left of the figure, so it never goes back;
  ``plan([])`` says the work is done. Without a plan each phase is its own
  0 → 100 %.

The CLI implements the terminal display (:class:`prtusd.tools.display.TerminalReporter`:
one bar on a terminal, a plain line at a steady interval otherwise); tests
implement a recorder.
"""

from __future__ import annotations


class Reporter:
    """Silent reporter; subclass and override what you need."""

    def begin(self, task: str, total: int, unit: str = "") -> None:
        pass

    def advance(self, n: int = 1, **figures: float) -> None:
        pass

    def end(self) -> None:
        pass

    def warn(self, message: str) -> None:
        pass

    def plan(self, phases) -> None:
        pass


class RecordingReporter(Reporter):
    """Keeps every call; used by tests and by ``--json`` summaries."""

    def __init__(self) -> None:
        self.tasks: list[tuple[str, int]] = []
        self.done: dict[str, int] = {}
        self.figures: dict[str, float] = {}
        self.warnings: list[str] = []
        self.plans: list[list[tuple[str, float]]] = []
        self._task: str | None = None

    def begin(self, task: str, total: int, unit: str = "") -> None:
        self.tasks.append((task, total))
        self.done[task] = 0
        self._task = task

    def advance(self, n: int = 1, **figures: float) -> None:
        if self._task is not None:
            self.done[self._task] += n
        for k, v in figures.items():
            self.figures[k] = self.figures.get(k, 0.0) + v

    def warn(self, message: str) -> None:
        self.warnings.append(message)

    def plan(self, phases) -> None:
        self.plans.append([(str(task), float(weight)) for task, weight in phases])


SILENT = Reporter()


def ensure(report: Reporter | None) -> Reporter:
    """``report`` or the silent reporter."""
    return SILENT if report is None else report
