"""The Dask backend: a bake's texel tiles on a ``dask.distributed`` cluster.

``prtusd bake STAGE -o OUT --scheduler ADDRESS`` plans on the client (UVs,
decisions, tiles: :mod:`prtusd.bake.plan`), sends every worker one
:class:`~prtusd.bake.executor.PhaseJob` (the stage path, time, settings, the UVs,
for T1 the T0 files), and maps tile groups over the cluster. Workers open
the stage themselves from shared storage, check that they read the geometry
the client planned (a fingerprint), build their tracer and G-buffers once per
job and keep them for the job's next tasks. The client gathers the tiles as
they finish and writes every output itself (:class:`prtusd.bake.executor.Assembler`),
so the bytes are those of the local bake: a tile's result depends on the tile
alone.

Conventions
-----------
- ``--scheduler local`` starts a ``LocalCluster`` of ``workers`` single-thread
  worker processes (``processes=False``: threads of this process, for tests)
  and closes it at the end; any other value is a scheduler address
  (``tcp://host:8786``), whose workers must have prtusd installed and see
  STAGE (and OUT's folder, for T1) at the same absolute paths.
- A task is :data:`TASK_TILES` consecutive tiles of one mesh. Dask retries a
  failed task ``retries`` times (and reschedules the tasks of a worker that
  died); a task that still fails fails the bake with one line naming the
  mesh and the texels, after cancelling the rest — no output is written
  (the client's ``OutputSet`` discards its temporaries).
- On connecting, every worker imports the tile kernels (:func:`_warm_up`), so a
  worker without prtusd fails the bake at once, and the first tiles do not
  pay for importing pxr and Embree.
- Dask is optional (``pip install 'prtusd[distributed]'``); without it
  ``--scheduler`` is a PrtError and the rest of prtusd does not notice.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from typing import Iterator

import numpy as np

from prtusd.bake import executor
from prtusd.bake.executor import TileContext
from prtusd.bake.work import Tile
from prtusd.core.errors import PrtError
from prtusd.core.progress import Reporter, ensure

#: Tiles per Dask task (consecutive, one mesh): ~1 k texels, amortizes task overhead.
TASK_TILES = 4
#: Contexts a worker process keeps (one per phase job; a bake has at most two).
CONTEXT_CACHE = 2

_contexts: OrderedDict = OrderedDict()
_contexts_lock = threading.Lock()


def _context(job):
    """This process's :class:`~prtusd.bake.executor.TileContext` for ``job`` (opened once per job)."""
    with _contexts_lock:
        ctx = _contexts.get(job.token)
        if ctx is None:
            ctx = TileContext.open(job)
            _contexts[job.token] = ctx
            while len(_contexts) > CONTEXT_CACHE:
                _contexts.popitem(last=False)
        return ctx


def compute_task(job, tiles: list[Tile]) -> tuple[list[np.ndarray], float]:
    """What a worker runs: the coefficients of each tile and the seconds they took."""
    t = time.perf_counter()
    ctx = _context(job)
    return [ctx.compute(tile) for tile in tiles], time.perf_counter() - t


def _task(job, tiles):
    # The function Dask ships by reference; it looks compute_task up at run
    # time, so a test can patch the module attribute in an in-process cluster.
    return compute_task(job, tiles)


def _warm_up() -> bool:
    """Run on every worker when the executor connects: import the tile kernels (pxr, Embree, OIIO)
    before the first task, and fail early where prtusd is missing."""
    return executor.__name__ == "prtusd.bake.executor"


def _groups(tiles: list[Tile]) -> list[list[Tile]]:
    groups: list[list[Tile]] = []
    for tile in tiles:
        if groups and groups[-1][0].mesh == tile.mesh and len(groups[-1]) < TASK_TILES:
            groups[-1].append(tile)
        else:
            groups.append([tile])
    return groups


def _worker_environ() -> dict:
    """Dask's worker environment without ``MALLOC_TRIM_THRESHOLD_``.

    Setting it turns off glibc's dynamic mmap threshold, so every numpy
    temporary above 128 KiB is mapped and unmapped again: a tile ran 2×
    slower in a worker process than here. Workers of a cluster started
    elsewhere should be started without it too (docs/farm.md).
    """
    import dask

    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    return env


class DaskExecutor:
    """Tiles on a Dask cluster (module docs). A context manager: connects, then closes.

    Parameters
    ----------
    scheduler : str
        ``"local"`` or a scheduler address.
    workers : int
        Workers of a local cluster.
    retries : int
        Retries of a failed task.
    processes : bool
        Local cluster: worker processes (True) or threads of this process.
    report : Reporter, optional
    """

    name = "dask"

    def __init__(self, scheduler: str, *, workers: int = 2, retries: int = 2, processes: bool = True,
                 report: Reporter | None = None) -> None:
        self.scheduler = scheduler
        self.workers = max(1, int(workers))
        self.retries = max(0, int(retries))
        self.processes = processes
        self.report = ensure(report)
        self.client = None
        self._cluster = None

    def __enter__(self) -> "DaskExecutor":
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError:
            raise PrtError("--scheduler needs Dask: pip install 'prtusd[distributed]'") from None
        try:
            if self.scheduler == "local":
                with dask.config.set({"distributed.nanny.pre-spawn-environ": _worker_environ()}):
                    self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                                 processes=self.processes, dashboard_address=None,
                                                 silence_logs=logging.ERROR)
                self.client = Client(self._cluster)
            else:
                self.client = Client(self.scheduler, timeout="20s")
        except OSError as exc:
            self._close()
            raise PrtError(f"cannot reach the Dask scheduler {self.scheduler}: {exc}") from None
        try:
            self.client.run(_warm_up)
        except Exception as exc:  # noqa: BLE001 - any worker-side failure is one line
            self._close()
            raise PrtError(f"the Dask workers of {self.scheduler} cannot import prtusd: "
                           f"{type(exc).__name__}: {exc}") from None
        return self

    def __exit__(self, *exc) -> None:
        self._close()

    def _close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def run(self, job, tiles: list[Tile]) -> Iterator[tuple[Tile, np.ndarray, float]]:
        """Yield ``(tile, coefficients, seconds)`` as tasks finish (any order)."""
        from distributed import as_completed

        if not tiles:
            return
        groups = _groups(tiles)
        spec = self.client.scatter(job.spec(), broadcast=True, hash=False)
        keys = [f"prtusd-{job.kind}-{job.key[:16]}-{i}" for i in range(len(groups))]
        futures = self.client.map(_task, [spec] * len(groups), groups, key=keys, retries=self.retries,
                                  pure=False)
        owner = {f.key: g for f, g in zip(futures, groups)}
        try:
            for fut in as_completed(futures):
                if fut.status != "finished":
                    exc = fut.exception()
                    group = owner[fut.key]
                    raise PrtError(
                        f"a {job.kind} task failed on the Dask cluster after {self.retries} retries "
                        f"({job.paths[group[0].mesh]}, texels {group[0].start}-"
                        f"{group[-1].start + group[-1].count - 1}): {type(exc).__name__}: {exc}; "
                        "nothing was written")
                arrays, seconds = fut.result()
                group = owner[fut.key]
                share = seconds / len(group)
                for tile, data in zip(group, arrays):
                    yield tile, data, share
        finally:
            self.client.cancel(futures)
            del spec
