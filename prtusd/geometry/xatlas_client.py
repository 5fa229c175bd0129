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
  process.
"""

from __future__ import annotations

import atexit
import os
import pickle
import struct
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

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

PYTHON = sys.executable
"""The interpreter the child runs on; set it where ``sys.executable`` is not a
Python (an application embedding one), as for ``multiprocessing.set_executable``."""

_HEADER = struct.Struct("<Q")                  # the framing of xatlas_worker: length, pickle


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
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")      # it does no BLAS
        args = [PYTHON, str(WORKER), str(int(THREAD_BUDGET)), str(int(TRIANGLE_BUDGET))]
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        self.owner = os.getpid()
        self.expired = False

    def kill(self) -> None:
        """SIGKILL (never joins anything) and reap."""
        try:
            self.proc.kill()
        except OSError:
            pass
        self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            try:
                pipe.close()
            except OSError:
                pass

    def ask(self, job: dict, limit: float):
        """Send ``job``, wait for the reply; None if the process ends first (or is stopped at ``limit``)."""
        timer = threading.Timer(limit, self.stop)
        timer.daemon = True
        timer.start()
        try:
            body = pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL)
            self.proc.stdin.write(_HEADER.pack(len(body)) + body)
            self.proc.stdin.flush()
            head = self.proc.stdout.read(_HEADER.size)
            if len(head) < _HEADER.size:
                return None
            size = _HEADER.unpack(head)[0]
            body = self.proc.stdout.read(size)
            return pickle.loads(body) if len(body) == size else None
        except (BrokenPipeError, ConnectionResetError):
            return None
        finally:
            timer.cancel()

    def stop(self) -> None:
        """The time-out: kill the process (the waiting read then ends)."""
        self.expired = True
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
    if _child is not None and (_child.owner != os.getpid() or _child.proc.poll() is not None):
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
            raise RuntimeError(f"the xatlas process ended during a job (exit status {rc})")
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
