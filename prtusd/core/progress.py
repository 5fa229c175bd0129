"""Progress and warnings from the library, through a callback.

The library never prints. Long-running functions take ``report``, a
:class:`Reporter` (or ``None`` for silence), and call

- ``report.begin(task, total, unit)`` once per phase,
- ``report.advance(n, **figures)`` as work finishes (``figures`` such as
  ``rays=...`` let a front end show rays per second),
- ``report.end()`` when the phase is done,
- ``report.warn(message)`` for anything the user should know (skipped faces,
  unsupported lights, a default environment).

The CLI implements a bar on a terminal; tests implement a recorder.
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


class RecordingReporter(Reporter):
    """Keeps every call; used by tests and by ``--json`` summaries."""

    def __init__(self) -> None:
        self.tasks: list[tuple[str, int]] = []
        self.done: dict[str, int] = {}
        self.figures: dict[str, float] = {}
        self.warnings: list[str] = []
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


SILENT = Reporter()


def ensure(report: Reporter | None) -> Reporter:
    """``report`` or the silent reporter."""
    return SILENT if report is None else report
