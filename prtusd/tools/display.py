"""The progress display of a command: one overall figure, a bar or farm-log lines, warnings once.

:class:`TerminalReporter` implements :class:`prtusd.core.progress.Reporter`
for the command line: **one** figure across the command's phases
(:class:`OverallProgress`, from the plan the library announces with
``report.plan``; without one each phase is its own 0 → 100 %), with the
running phase's count, rays per second (the ``rays`` figure) and an ETA.

- On a terminal: one tqdm bar on stderr, redrawn at most every
  :data:`REDRAW_INTERVAL` seconds, closed at 100 % when the work is done.
- Otherwise (farm logs, CI): a plain line every :data:`PROGRESS_INTERVAL`
  seconds (``PRTUSD_PROGRESS_INTERVAL`` overrides; 0 writes one at every
  step), ``prtusd: bake 42% (bake 1200/5000 texels, 12.3 Mrays/s, elapsed
  25 s, ETA 35 s)``, and a last ``prtusd: bake 100% (done in …)`` when it
  wrote any. A daemon timer thread, running from the first ``plan`` or
  ``begin`` to the display's end (or :meth:`TerminalReporter.close`), writes
  the line at that interval even when no progress event comes (one long
  step: a big xatlas pack, Dask starting); a lock keeps its lines, the
  event-driven ones and the warnings whole.
- Warnings: ``prtusd: warning: …`` on stderr, each distinct message once.
- ``--quiet`` hides progress and warnings; every warning is still kept in
  :attr:`TerminalReporter.warnings` for the ``--json`` documents.

:mod:`prtusd.cli` imports this module when a command runs (tqdm is not
needed for ``prtusd --version``).
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from dataclasses import dataclass

from tqdm import tqdm

from prtusd.core.progress import Reporter

#: Seconds between two progress lines when stderr is not a terminal.
PROGRESS_INTERVAL = 10.0
#: Environment variable that overrides :data:`PROGRESS_INTERVAL` (seconds; 0: a line at every step).
INTERVAL_ENV = "PRTUSD_PROGRESS_INTERVAL"
#: Seconds between two redraws of the bar on a terminal.
REDRAW_INTERVAL = 0.1
#: Characters the text beside the bar is padded to, so that the bar keeps its length.
BAR_TEXT = 56

def progress_interval() -> float:
    """Seconds between two progress lines off a terminal: ``PRTUSD_PROGRESS_INTERVAL``, else 10."""
    text = os.environ.get(INTERVAL_ENV, "").strip()
    try:
        value = float(text) if text else PROGRESS_INTERVAL
    except ValueError:
        return PROGRESS_INTERVAL
    return value if math.isfinite(value) and value >= 0 else PROGRESS_INTERVAL


@dataclass
class _Phase:
    """One open phase (``begin`` without its ``end`` yet)."""

    task: str
    total: int
    unit: str
    entry: int | None          # its entry in the plan; None: detail only
    began: float
    done: int = 0
    rays: float = 0.0

    def fraction(self) -> float:
        return min(self.done / self.total, 1.0) if self.total > 0 else 0.0

    def text(self) -> str:
        return f"{self.task} {self.done}/{self.total}" + (f" {self.unit}" if self.unit else "")


class OverallProgress:
    """One figure in [0, 1] for a whole command, from its phases and its plan.

    The rules are :mod:`prtusd.core.progress`'s: with a plan the figure is
    the planned entries done plus the running one's share times its own
    fraction, and never goes back; without one it is the running top-level
    phase's fraction. Nested phases only add detail.
    """

    def __init__(self, clock=time.perf_counter) -> None:
        self.clock = clock
        self.shares: list[tuple[str, float]] = []   # the plan: task, share of the whole figure
        self.cursor = 0                             # entries before it are done
        self.base = 0.0                             # the figure when the plan came
        self.planned = False
        self.started: float | None = None           # the first plan, or the running phase
        self.stack: list[_Phase] = []
        self.last = 0.0

    def plan(self, phases) -> bool:
        """Take the phases still to come; True when ``phases`` is empty (the work is done)."""
        now = self.clock()
        phases = [(str(task), max(float(weight), 0.0)) for task, weight in phases]
        weight = sum(w for _, w in phases)
        if not phases or weight <= 0:
            self.planned, self.shares, self.cursor, self.last = False, [], 0, 1.0
            return True
        base = self.fraction() if self.planned else 0.0
        if not self.planned:
            self.started = now
        for phase in self.stack:       # what runs now is counted in the base
            phase.entry = None
        self.shares = [(task, (1.0 - base) * w / weight) for task, w in phases]
        self.cursor, self.base, self.planned, self.last = 0, base, True, base
        return False

    def begin(self, task: str, total: int, unit: str = "") -> None:
        now = self.clock()
        entry = None
        if not self.stack:
            if self.planned:
                entry = next((i for i in range(self.cursor, len(self.shares)) if self.shares[i][0] == task), None)
                if entry is not None:
                    self.cursor = entry
            else:
                self.started, self.last = now, 0.0
        self.stack.append(_Phase(task, max(int(total), 0), unit, entry, now))

    def advance(self, n: int = 1, rays: float = 0.0) -> None:
        if self.stack:
            self.stack[-1].done += n
        for phase in self.stack:
            phase.rays += rays

    def end(self) -> bool:
        """Close the innermost phase; True when it was a top-level phase outside a plan (its display ends)."""
        if not self.stack:
            return False
        phase = self.stack.pop()
        if phase.entry is not None:
            self.cursor = phase.entry + 1
        if not self.stack and not self.planned:
            self.last = 1.0
            return True
        return False

    def fraction(self) -> float:
        top = self.stack[0] if self.stack else None
        if self.planned:
            f = self.base + sum(share for _, share in self.shares[:self.cursor])
            if top is not None and top.entry is not None:
                f += self.shares[top.entry][1] * top.fraction()
            f = max(min(f, 1.0), self.last)
        else:
            f = top.fraction() if top is not None else self.last
        self.last = f
        return f

    def eta(self) -> float | None:
        """Seconds left, from the pace so far; None before any progress."""
        f = self.fraction()
        if self.started is None or not 0.0 < f < 1.0:
            return None
        return (self.clock() - self.started) * (1.0 - f) / f

    def elapsed(self) -> float:
        return self.clock() - self.started if self.started is not None else 0.0

    def detail(self) -> str:
        """``bake 1200/5000 texels · uv packing 3/6 packings, 12.3 Mrays/s``: what runs now."""
        if not self.stack:
            return ""
        top, inner = self.stack[0], self.stack[-1]
        text = top.text() + (f" · {inner.text()}" if inner is not top else "")
        seconds = self.clock() - top.began
        if top.rays and seconds > 0:
            text += f", {top.rays / seconds / 1e6:.1f} Mrays/s"
        return text


class TerminalReporter(Reporter):
    """The progress display and the warnings of one command on stderr (module docs).

    Parameters
    ----------
    quiet : bool
        ``--quiet``: no progress, no warnings (still kept in :attr:`warnings`).
    stream : file, optional
        Default ``sys.stderr``; a bar when it is a terminal, lines otherwise.
    command : str
        The name the display carries (``bake``, ``render``...).
    interval : float, optional
        Seconds between two lines off a terminal; default :func:`progress_interval`.
    """

    def __init__(self, quiet: bool = False, stream=None, command: str = "prtusd",
                 interval: float | None = None) -> None:
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.command = command
        isatty = getattr(self.stream, "isatty", None)
        self.bar = (not quiet) and bool(isatty and isatty())
        self.interval = progress_interval() if interval is None else float(interval)
        self.progress = OverallProgress()
        #: Every distinct warning, in order (``--quiet`` included): the ``--json`` documents list them.
        self.warnings: list[str] = []
        self._tqdm = None
        self._drawn = -math.inf
        self._line_at: float | None = None
        self._lines = 0
        self._lock = threading.RLock()          # the timer's lines, the events' and the warnings stay whole
        self._ticking: threading.Event | None = None     # set: the timer thread stops

    # -- Reporter
    def plan(self, phases) -> None:
        with self._lock:
            if self.progress.plan(phases):
                self._done()
            else:
                self._start_timer()
                self._show()

    def begin(self, task: str, total: int, unit: str = "") -> None:
        with self._lock:
            self.progress.begin(task, total, unit)
            self._start_timer()
            self._show(force=True)

    def advance(self, n: int = 1, **figures: float) -> None:
        with self._lock:
            self.progress.advance(n, figures.get("rays", 0.0))
            self._show()

    def end(self) -> None:
        with self._lock:
            if self.progress.end():
                self._done()
            else:
                self._show()

    def warn(self, message: str) -> None:
        with self._lock:
            if message in self.warnings:
                return
            self.warnings.append(message)
            if self.quiet:
                return
            line = f"prtusd: warning: {message}"
            if self._tqdm is not None:
                self._tqdm.write(line, file=self.stream)
            else:
                self.stream.write(line + "\n")
                self.stream.flush()

    def close(self) -> None:
        """End the display where it stands (the command is over, or failed); the timer stops."""
        with self._lock:
            if self._ticking is not None:
                self._ticking.set()
                self._ticking = None
            if self._tqdm is not None:
                self._tqdm.close()
                self._tqdm = None
            self._line_at, self._lines = None, 0

    # -- the timer (plain lines only)
    def _start_timer(self) -> None:
        if self.quiet or self.bar or self.interval <= 0 or self._ticking is not None:
            return
        self._ticking = threading.Event()
        threading.Thread(target=self._tick, args=(self._ticking,), name="prtusd-progress", daemon=True).start()

    def _tick(self, stop: threading.Event) -> None:
        """Write the line whenever :attr:`interval` passed since the last one, until ``stop`` is set."""
        while True:
            with self._lock:
                if stop.is_set():
                    return
                now = time.perf_counter()
                if self._line_at is None:
                    self._line_at = now
                wait = self._line_at + self.interval - now
                if wait <= 0:
                    self._line(*self._status(elapsed=True))
                    self._line_at, wait = now, self.interval
            if stop.wait(wait):
                return

    # -- drawing
    def _status(self, elapsed: bool = False) -> tuple[float, str]:
        f = self.progress.fraction()
        parts = [p for p in (self.progress.detail(),) if p]
        if elapsed and self.progress.started is not None:
            parts.append(f"elapsed {_interval(self.progress.elapsed())}")
        eta = self.progress.eta()
        if eta is not None:
            parts.append(f"ETA {_interval(eta)}")
        return f, ", ".join(parts)

    def _show(self, force: bool = False) -> None:
        if self.quiet:
            return
        now = time.perf_counter()
        if self.bar:
            if not force and now - self._drawn < REDRAW_INTERVAL:
                return
            self._drawn = now
            f, text = self._status()
            bar = self._open_bar()
            bar.n = round(100.0 * f, 1)
            bar.set_description_str(text.ljust(BAR_TEXT), refresh=False)
            bar.refresh()
            return
        if self._line_at is None:
            self._line_at = now
        if now - self._line_at >= self.interval:
            f, text = self._status(elapsed=True)
            self._line(f, text)
            self._line_at = now

    def _done(self) -> None:
        """The display reached its end: the bar at 100 % and closed; a last line if lines were written."""
        if self.quiet:
            return
        if self._tqdm is not None:
            self._tqdm.n = 100.0
            self._tqdm.set_description_str(f"done in {_interval(self.progress.elapsed())}".ljust(BAR_TEXT),
                                           refresh=False)
            self._tqdm.refresh()
        elif not self.bar and self._lines:
            self._line(1.0, f"done in {_interval(self.progress.elapsed())}")
        self.close()

    def _line(self, f: float, text: str) -> None:
        self.stream.write(f"prtusd: {self.command} {100.0 * f:.0f}%" + (f" ({text})" if text else "") + "\n")
        self.stream.flush()
        self._lines += 1

    def _open_bar(self):
        if self._tqdm is None:
            label = self.command.replace("{", "{{").replace("}", "}}")
            self._tqdm = tqdm(total=100, file=self.stream, dynamic_ncols=True, leave=True,
                              bar_format=label + " {percentage:3.0f}%|{bar}| {desc}")
        return self._tqdm


def _interval(seconds: float) -> str:
    """``35 s``, ``4:05``, ``1:02:03``."""
    seconds = max(float(seconds), 0.0)
    if seconds < 60:
        return f"{seconds:.0f} s" if seconds >= 10 else f"{seconds:.1f} s"
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"
