"""xatlas in its own process (prtusd.geometry.xatlas_client): no hang, same UVs, clear failures.

The stress test packs over 200 atlases (small meshes, callers in several
threads, children retired on a small thread budget) in a subprocess under a
time-out, so a deadlock fails the test instead of wedging pytest; it also
checks that the results equal in-process xatlas bit for bit. The other tests
drive the pytest process's own xatlas child: a stopped child times out, a
killed one raises (with its last stderr line), xatlas's own errors come
back, and the next job always gets a working process. A Python without
xatlas (``PRTUSD_PYTHON``, a wrapper running ``-I -S``) is one PrtError line
(``prtusd uv``: exit 2), and a Python with no site-packages of its own finds
xatlas through the ``PYTHONPATH`` the client builds from ``sys.path``.
"""

from __future__ import annotations

import json
import operator
import os
import signal
import subprocess
import sys
import sysconfig
import textwrap
import threading

import numpy as np
import pytest
from click.testing import CliRunner

from prtusd.cli import main
from prtusd.core.errors import PrtError
from prtusd.geometry import xatlas_client
from prtusd.testing import meshes
from prtusd.testing.stages import StageBuilder

STRESS = textwrap.dedent(r"""
    import json, os, sys
    from concurrent.futures import ThreadPoolExecutor
    import numpy as np
    from prtusd.geometry import uv_atlas, xatlas_client
    from prtusd.testing import scenes

    workers = max(1, (os.cpu_count() or 2) - 1)
    xatlas_client.THREAD_BUDGET = 40 * workers          # a fresh child every 40 atlases
    jobs, pids = [], set()
    real = xatlas_client.generate

    def counted(meshes, *args, **kw):
        got = real(meshes, *args, **kw)
        jobs.append(1)
        pids.add(xatlas_client.worker_pid())
        return got

    xatlas_client.generate = counted

    meshes = [scenes.sphere((0, 0, 0), 1.0, n_theta=t, n_phi=2 * t) for t in (3, 5, 8, 11)]
    meshes.append(scenes.plane(1.0))
    rng = np.random.default_rng(7)
    soups = [rng.random((3 * n, 3)).astype(np.float32) for n in (1, 4, 16, 64)]

    def uvs(k):
        mesh = meshes[k % len(meshes)]
        return k % len(meshes), uv_atlas.generate_uvs(mesh, 64).uv.tobytes()

    def soup(k):
        pts = soups[k % len(soups)]
        tris = np.arange(len(pts), dtype=np.uint32).reshape(-1, 3)
        got = xatlas_client.generate([("mesh", pts, tris)], pack={"texels_per_unit": 8.0, "padding": 1})
        ind, uv, chart, n = got.meshes[0]
        return k % len(soups), ind.tobytes() + uv.tobytes() + chart.tobytes()

    with ThreadPoolExecutor(3) as pool:
        results = list(pool.map(uvs, range(25))) + list(pool.map(soup, range(60)))
    by_mesh = {}
    for key, blob in results[:25]:
        by_mesh.setdefault(("uv", key), set()).add(blob)
    for key, blob in results[25:]:
        by_mesh.setdefault(("soup", key), set()).add(blob)
    loaded = "xatlas" in sys.modules

    # the same soups in this process's own xatlas (kept alive; os._exit below joins nothing)
    import xatlas
    kept, same = [], True
    for k, pts in enumerate(soups):
        tris = np.arange(len(pts), dtype=np.uint32).reshape(-1, 3)
        a = xatlas.Atlas()
        kept.append(a)
        a.add_mesh(pts, tris)
        p = xatlas.PackOptions()
        p.texels_per_unit, p.padding = 8.0, 1
        a.generate(xatlas.ChartOptions(), p)
        _, ind, uv = a[0]
        _, chart = a.get_mesh_vertex_assignment(0)
        same &= by_mesh[("soup", k)] == {ind.tobytes() + uv.tobytes() + chart.tobytes()}
    print(json.dumps({"jobs": len(jobs), "children": len(pids), "variants": max(len(v) for v in by_mesh.values()),
                      "keys": len(by_mesh), "parent_loaded_xatlas": loaded, "same_as_in_process": bool(same)}))
    sys.stdout.flush()
    os._exit(0)
""")


def test_two_hundred_atlases_from_threads_finish_deterministic_and_exact():
    run = subprocess.run([sys.executable, "-c", STRESS], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got["jobs"] >= 200
    assert got["children"] >= 3, "the thread budget should have retired children"
    assert got["keys"] == 9 and got["variants"] == 1, "the same mesh must give the same UVs every time"
    assert got["same_as_in_process"]
    assert not got["parent_loaded_xatlas"], "xatlas must run only in the child process"


def soup_job(n=8, offset=0):
    pts = np.random.default_rng(n).random((3 * n, 3)).astype(np.float32)
    tris = np.arange(3 * n, dtype=np.uint32).reshape(-1, 3) + np.uint32(offset)
    return [("mesh", pts, tris)]


PACK = {"texels_per_unit": 8.0}


def first_uvs(job):
    return xatlas_client.generate(job, pack=PACK).meshes[0][1]


needs_sigstop = pytest.mark.skipif(not hasattr(signal, "SIGSTOP"), reason="POSIX signals")


@needs_sigstop
def test_a_stuck_child_times_out_and_the_next_job_gets_a_fresh_one():
    before = first_uvs(soup_job())
    pid = xatlas_client.worker_pid()
    os.kill(pid, signal.SIGSTOP)                   # a child that never answers
    with pytest.raises(RuntimeError, match="did not finish .* in 1 s"):
        xatlas_client.generate(soup_job(), pack=PACK, timeout=1.0)
    assert first_uvs(soup_job()).tobytes() == before.tobytes()
    assert xatlas_client.worker_pid() != pid


@needs_sigstop
def test_a_child_that_dies_mid_job_raises_without_retrying():
    first_uvs(soup_job())
    pid = xatlas_client.worker_pid()
    os.kill(pid, signal.SIGSTOP)
    threading.Timer(0.5, os.kill, (pid, signal.SIGKILL)).start()
    with pytest.raises(RuntimeError, match="ended during a job"):
        xatlas_client.generate(soup_job(), pack=PACK, timeout=60.0)
    assert xatlas_client.worker_pid() is None, "a failed job is not run again"
    assert first_uvs(soup_job()).shape == (24, 2)


def test_xatlas_errors_are_raised_and_the_child_lives_on():
    first_uvs(soup_job())
    pid = xatlas_client.worker_pid()
    with pytest.raises(RuntimeError, match="Index out of range"):
        xatlas_client.generate(soup_job(offset=1000), pack=PACK)
    assert xatlas_client.worker_pid() == pid
    got = xatlas_client.generate(soup_job(), pack=PACK, fit=4)     # 8 texels per unit: needs more than 4
    assert got.meshes is None and (got.width, got.height) != (4, 4)


# ------------------------------------------------------------------ the interpreter and a failed start

@pytest.fixture
def fresh_child():
    """A child started after the test's settings, and a normal one again after the test."""
    xatlas_client._discard(False)
    yield
    xatlas_client._discard(False)


def python_script(folder, flags):
    """An interpreter wrapper: this Python with ``flags`` (``-S``: no site-packages of its own)."""
    script = folder / "python-wrapper"
    script.write_text(f'#!/bin/sh\nexec "{sys.executable}" {flags} "$@"\n')
    script.chmod(0o755)
    return script


needs_sh = pytest.mark.skipif(os.name != "posix", reason="a /bin/sh wrapper script")


@needs_sh
def test_a_python_without_xatlas_is_one_line_and_an_environment_error(tmp_path, monkeypatch, fresh_child):
    wrapper = python_script(tmp_path, "-I -S")          # no site, no PYTHONPATH: no xatlas
    monkeypatch.setenv(xatlas_client.PYTHON_ENV, str(wrapper))
    with pytest.raises(PrtError) as caught:
        first_uvs(soup_job())
    assert str(caught.value) == (f"cannot start the xatlas process with {wrapper}: ModuleNotFoundError: "
                                 f"No module named 'xatlas' (set PRTUSD_PYTHON to a Python that has xatlas)")
    monkeypatch.setenv(xatlas_client.PYTHON_ENV, str(tmp_path / "no-such-python"))
    with pytest.raises(PrtError, match="no-such-python: FileNotFoundError"):
        first_uvs(soup_job())


@needs_sh
def test_prtusd_uv_with_a_python_without_xatlas_exits_2_with_one_line(tmp_path, fresh_child):
    b = StageBuilder(tmp_path / "scene.usda")
    b.mesh("Floor", meshes.plane(1.0))
    b.dome()
    src = b.save()
    wrapper = python_script(tmp_path, "-I -S")
    res = CliRunner().invoke(main, ["uv", str(src), "-o", str(tmp_path / "uv.usda"), "--resolution", "32"],
                             env={xatlas_client.PYTHON_ENV: str(wrapper)})
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("prtusd: cannot start the xatlas process with "), lines
    assert "No module named 'xatlas'" in lines[0] and not (tmp_path / "uv.usda").exists()


@needs_sh
def test_the_child_finds_xatlas_through_the_parents_sys_path(tmp_path, monkeypatch, fresh_child):
    expected = first_uvs(soup_job())
    xatlas_client._discard(False)
    monkeypatch.setenv(xatlas_client.PYTHON_ENV, str(python_script(tmp_path, "-S")))   # finds only PYTHONPATH
    assert first_uvs(soup_job()).tobytes() == expected.tobytes()


def test_the_search_path_is_sys_path_without_the_standard_library_then_pythonpath(tmp_path, monkeypatch):
    added = str(tmp_path / "host-added")
    monkeypatch.syspath_prepend(added)
    monkeypatch.setenv("PYTHONPATH", "/already/set")
    parts = xatlas_client.search_path().split(os.pathsep)
    assert parts[0] == added and parts[-1] == "/already/set"
    assert sysconfig.get_path("stdlib") not in parts
    assert [p for p in sys.path if p.endswith("site-packages")][0] in parts


def test_the_interpreter_is_a_python(monkeypatch):
    monkeypatch.delenv(xatlas_client.PYTHON_ENV, raising=False)
    monkeypatch.setattr(sys, "executable", "/opt/dcc/bin/python3.11")
    assert xatlas_client.interpreter() == "/opt/dcc/bin/python3.11"
    monkeypatch.setattr(sys, "executable", "/opt/dcc/bin/dcc")              # an embedding application
    monkeypatch.setattr(sys, "_base_executable", "/opt/dcc/bin/python3", raising=False)
    assert xatlas_client.interpreter() == "/opt/dcc/bin/python3"
    monkeypatch.setattr(sys, "_base_executable", "/opt/dcc/bin/dcc")
    assert xatlas_client.interpreter() == os.path.join(sys.exec_prefix, "bin", "python3")
    monkeypatch.setenv(xatlas_client.PYTHON_ENV, "/somewhere/mypython")
    assert xatlas_client.interpreter() == "/somewhere/mypython"


class Bomb:
    """Unpickled in the child as ``1 / 0``: its process dies mid-job with a traceback."""

    def __reduce__(self):
        return operator.truediv, (1, 0)


def test_a_child_that_dies_mid_job_says_its_last_stderr_line():
    first_uvs(soup_job())
    with pytest.raises(RuntimeError, match=r"ended during a job \(exit status 1\): "
                                           r"ZeroDivisionError: division by zero$"):
        xatlas_client.generate([("mesh", Bomb(), np.zeros((1, 3), np.uint32))])
    assert first_uvs(soup_job()).shape == (24, 2)
