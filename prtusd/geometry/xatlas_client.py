"""xatlas, isolated in a child process: :func:`generate` runs one Atlas job there.

Why a process
-------------
xatlas's ``TaskScheduler`` (created by every ``xatlas.Atlas``; ``cores − 1``
worker threads) has a lost wake-up: a worker tests its ``wakeup`` flag under
its mutex and then sleeps on a condition variable, while the destructor sets
that flag and notifies *without* taking the mutex. A notify that falls
between the test and the sleep is lost, the worker sleeps for good, and the
destructor's ``join`` never returns. The race is open whenever a worker is
on its way to sleep: right after the Atlas is created (the thread is
starting) and right after ``generate`` (the workers finish their last task).
The Python binding destroys the Atlas with the GIL held, so the whole
process hangs. Measured on 2 cores (one worker per Atlas), from *one* Python
thread: creating and destroying 5000 atlases hung in 3 runs of 10, and 2000
``add_mesh`` + ``generate`` + destroy cycles in 1 run of 3; under gdb the
main thread sits in ``TaskScheduler::~TaskScheduler`` →
``std::thread::join`` and the worker in ``condition_variable::wait`` of
``workerThread``. Serializing the calls (one thread owning every Atlas)
therefore does not help; only never running the destructor does. Parking
every Atlas in the bake's own process (the former work-around) holds its
threads and memory for the life of the process, and past a thread budget
(4096 threads: 64 atlases on 65 cores) it had to destroy atlases again.

So every Atlas lives in :mod:`prtusd.geometry.xatlas_worker`, a child
process that never destroys one: it keeps each Atlas (and its parked
threads) until it ends with ``os._exit`` (no destructor, no join), which it
does after a reply once its kept atlases reach a thread or triangle budget;
the next job goes to a fresh process (started at once, so its start-up
overlaps the caller's work). The caller's process never loads xatlas.

The contract
------------
- Same inputs → same outputs as calling xatlas in-process: the arrays travel
  as pickles (bit-exact), the child runs the same calls on a fresh Atlas.
- One child per process (a forked copy starts its own), one job at a time:
  callers from several threads are served in turn (xatlas itself uses every
  core).
- A job that does not finish within ``BASE_TIMEOUT_S + TIMEOUT_PER_TRIANGLE_S
  · triangles`` has its process killed and raises :class:`RuntimeError`;
  a child that dies raises :class:`RuntimeError`; an error xatlas raises is
  raised again here. Nothing is retried: the next job simply gets a fresh
  process. The child's stderr is captured (its last lines, read by a
  daemon thread), so a child that dies has its last stderr line in the
  error.

The interpreter
---------------
The child runs on :func:`interpreter`: ``PRTUSD_PYTHON`` when it is set,
else ``sys.executable`` when that is a Python (its name starts with
``python``), else ``sys._base_executable``, else
``<sys.exec_prefix>/bin/python3``. In an application that embeds Python (a
DCC), ``sys.executable`` is the application itself. The child gets a
``PYTHONPATH`` made of this process's ``sys.path`` (its standard library
left out), placed before any ``PYTHONPATH`` that is already set, so it finds
the xatlas and numpy this process finds, including paths the host added at
run time. It sends a hello message once it has imported xatlas, before it
takes any job. A child that cannot start (no such interpreter, no xatlas)
raises :class:`prtusd.core.errors.PrtError` with one line that ends with its
last stderr line: an environment problem, not a bug.
"""

from __future__ import annotations

import atexit
import collections
import os
import pickle
import struct
import subprocess
import sys
import sysconfig
import threading
from dataclasses import dataclass
from pathlib import Path

from prtusd.core.errors import PrtError

WORKER = Path(__file__).with_name("xatlas_worker.py")
"""The child's script (run by path: it imports numpy and xatlas, not prtusd)."""

BASE_TIMEOUT_S = 120.0
"""Time-out of any job (start-up of a fresh process included)."""

TIMEOUT_PER_TRIANGLE_S = 1e-3
"""Added per input triangle (xatlas takes ≈ 3 s for 100 k triangles in clusters)."""

THREAD_BUDGET = 4096
"""Most parked xatlas threads (``cores − 1`` per kept Atlas) in one child."""

TRIANGLE_BUDGET = 2_000_000
"""Most triangles the kept atlases of one child hold (≈ 130 B each, measured: ≈ 260 MB)."""

PYTHON: str | None = None
"""The child's interpreter when set and ``PRTUSD_PYTHON`` is not (as for
``multiprocessing.set_executable``); None: :func:`interpreter` finds one."""

PYTHON_ENV = "PRTUSD_PYTHON"
"""Environment variable naming the child's interpreter (module docs)."""

HELLO = "xatlas ready"
"""The child's first message, once it has imported xatlas."""

STDERR_LINES = 20
"""Last lines of the child's stderr kept for error messages."""

_HEADER = struct.Struct("<Q")                  # the framing of xatlas_worker: length, pickle


def _is_python(path: str | None) -> bool:
    return bool(path) and os.path.basename(path).lower().startswith("python")


def interpreter() -> str:
    """The child's interpreter: ``PRTUSD_PYTHON``, :data:`PYTHON`, a Python ``sys.executable``, the base one."""
    chosen = os.environ.get(PYTHON_ENV, "").strip() or PYTHON
    if chosen:
        return chosen
    for candidate in (sys.executable, getattr(sys, "_base_executable", None)):
        if _is_python(candidate):
            return candidate
    name = "python.exe" if os.name == "nt" else os.path.join("bin", "python3")
    return os.path.join(sys.exec_prefix, name)


def search_path() -> str:
    """The child's ``PYTHONPATH``: this process's ``sys.path`` (no standard library), then any set already."""
    stdlib = {os.path.realpath(p) for p in (sysconfig.get_path("stdlib"), sysconfig.get_path("platstdlib")) if p}
    parents = {os.path.dirname(p) for p in stdlib}
    keep = []
    for entry in sys.path:
        if not isinstance(entry, str) or not entry:
            continue
        real = os.path.realpath(entry)
        up, name = os.path.split(real)
        standard = (real in stdlib or (up in stdlib and name not in ("site-packages", "dist-packages"))
                    or (up in parents and name.endswith(".zip")))       # lib-dynload, python3XY.zip
        if not standard and entry not in keep:
            keep.append(entry)
    before = os.environ.get("PYTHONPATH", "")
    return os.pathsep.join(keep + ([before] if before else []))


@dataclass
class Generated:
    """What one ``Atlas.generate`` gave.

    ``meshes`` holds per input mesh ``(indices, uvs, chart_of_vertex,
    mesh_chart_count)``, or is None when ``fit`` was asked and missed.
    """

    atlas_count: int
    width: int
    height: int
    chart_count: int
    meshes: list | None


class _Child:
    """One xatlas process and its pipes."""

    def __init__(self) -> None:
        self.python = interpreter()
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=search_path())   # it does no BLAS
        args = [self.python, str(WORKER), str(int(THREAD_BUDGET)), str(int(TRIANGLE_BUDGET))]
        self.owner = os.getpid()
        self.expired = False
        self.ready = False                     # the hello came
        self.tail: collections.deque[str] = collections.deque(maxlen=STDERR_LINES)
        self.reader: threading.Thread | None = None
        try:
            self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=subprocess.PIPE, env=env)
        except OSError as exc:                 # no such interpreter: said by the first job
            self.proc, self.failure = None, f"{type(exc).__name__}: {exc.strerror or exc}"
            return
        self.failure = None
        self.reader = threading.Thread(target=self._drain, name="xatlas-stderr", daemon=True)
        self.reader.start()

    def _drain(self) -> None:
        """Read the child's stderr to its end, keeping the last lines."""
        stream = self.proc.stderr
        try:
            for raw in iter(stream.readline, b""):
                self.tail.append(raw.decode("utf-8", "replace").rstrip())
        except (OSError, ValueError):
            pass
        finally:
            stream.close()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def last_line(self) -> str:
        """The child's last non-empty stderr line (after it ended), or ``""``."""
        if self.reader is not None:
            self.reader.join(timeout=2.0)
        return next((line.strip() for line in reversed(self.tail) if line.strip()), "")

    def kill(self) -> None:
        """SIGKILL (never joins anything) and reap."""
        if self.proc is None:
            return
        self._sigkill()
        self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            try:
                pipe.close()
            except OSError:
                pass

    def ask(self, job: dict, limit: float):
        """Send ``job``, wait for the reply; None if the process ends first (or is stopped at ``limit``).

        Raises :class:`PrtError` when the process never said hello (it could not start).
        """
        if self.proc is None:
            raise PrtError(self.start_failure(self.failure))
        timer = threading.Timer(limit, self.stop)
        timer.daemon = True
        timer.start()
        try:
            if not self.ready:
                try:
                    self.ready = self._read() == HELLO
                except Exception:                  # not the worker talking: no hello
                    pass
                if not self.ready:
                    raise PrtError(self.start_failure())
            body = pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL)
            self.proc.stdin.write(_HEADER.pack(len(body)) + body)
            self.proc.stdin.flush()
            return self._read()
        except (BrokenPipeError, ConnectionResetError):
            return None
        finally:
            timer.cancel()

    def _read(self):
        head = self.proc.stdout.read(_HEADER.size)
        if len(head) < _HEADER.size:
            return None
        size = _HEADER.unpack(head)[0]
        body = self.proc.stdout.read(size)
        return pickle.loads(body) if len(body) == size else None

    def start_failure(self, reason: str | None = None) -> str:
        """The one line for a child that never said hello."""
        if reason is None:
            if self.expired:
                reason = "it did not start in time"
            else:
                rc = self.status()
                reason = self.last_line() or f"it ended with exit status {rc} before it was ready"
        return (f"cannot start the xatlas process with {self.python}: {reason} "
                f"(set {PYTHON_ENV} to a Python that has xatlas)")

    def stop(self) -> None:
        """The time-out: kill the process (the waiting read then ends)."""
        self.expired = True
        self._sigkill()

    def _sigkill(self) -> None:
        try:
            self.proc.kill()
        except OSError:
            pass

    def status(self) -> int:
        """Exit status of a process whose pipe ended (killed if it lingers)."""
        try:
            return self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.kill()
            return self.proc.returncode


_lock = threading.Lock()
_child: _Child | None = None


def _current() -> _Child:
    """The live child of this process, started if there is none."""
    global _child
    if _child is not None and (_child.owner != os.getpid() or not _child.alive()):
        if _child.owner == os.getpid():
            _child.kill()                      # it ended while idle: reap it
        _child = None                          # a forked copy leaves its parent's child alone
    if _child is None:
        _child = _Child()
    return _child


def _discard(start_next: bool) -> None:
    global _child
    if _child is not None:
        _child.kill()
    _child = _Child() if start_next else None


def _forget_after_fork() -> None:
    """A forked copy starts with no child (its parent's is its parent's) and a free lock."""
    global _lock, _child
    _lock, _child = threading.Lock(), None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_after_fork)


@atexit.register
def _shutdown() -> None:
    with _lock:
        if _child is not None and _child.owner == os.getpid():
            _discard(False)


def generate(meshes: list[tuple], chart: dict | None = None, pack: dict | None = None,
             fit: int | None = None, timeout: float | None = None) -> Generated:
    """One ``xatlas.Atlas``: add ``meshes``, ``generate`` with these options, read back.

    Parameters
    ----------
    meshes : list of tuples
        ``("mesh", points (V, 3) float32, indices (T, 3) uint32)`` for
        ``add_mesh`` or ``("uv", uvs (V, 2) float32, indices (T, 3) uint32,
        materials (T, 1) uint32)`` for ``add_uv_mesh``.
    chart, pack : dict, optional
        Attributes of ``xatlas.ChartOptions`` / ``xatlas.PackOptions`` to set.
    fit : int, optional
        Read the meshes back only if the result is one ``fit`` × ``fit`` atlas.
    timeout : float, optional
        Seconds before the job is stopped; default from its triangle count.

    Raises
    ------
    PrtError
        The xatlas process cannot start (no such interpreter, no xatlas).
    RuntimeError
        The job timed out or the xatlas process died (xatlas's own errors
        are raised as they are).
    """
    triangles = sum(len(m[2]) for m in meshes)
    limit = BASE_TIMEOUT_S + TIMEOUT_PER_TRIANGLE_S * triangles if timeout is None else float(timeout)
    job = {"meshes": meshes, "chart": dict(chart or {}), "pack": dict(pack or {}), "fit": fit}
    with _lock:
        child = _current()
        try:
            reply = child.ask(job, limit)
        except BaseException:                  # Ctrl-C mid-job: the reply would be out of step
            _discard(False)
            raise
        if reply is None:
            rc = child.status()
            _discard(False)
            if child.expired:
                raise RuntimeError(f"xatlas did not finish a job of {triangles} triangles in "
                                   f"{limit:.0f} s; its process was stopped")
            said = child.last_line()
            raise RuntimeError(f"the xatlas process ended during a job (exit status {rc})"
                               + (f": {said}" if said else ""))
        (status, value), retire = reply
        if retire:
            _discard(True)
    if status == "error":
        raise value
    info, got = value
    return Generated(meshes=got, **info)


def worker_pid() -> int | None:
    """Process id of this process's xatlas child (None before the first job); for tests."""
    with _lock:
        return _child.proc.pid if _child is not None and _child.owner == os.getpid() else None
