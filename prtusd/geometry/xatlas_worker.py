"""The xatlas process: runs xatlas jobs for :mod:`prtusd.geometry.xatlas_client`.

Started by the client as a script (``python xatlas_worker.py THREADS
TRIANGLES``, the budgets below; it imports only numpy and xatlas, not
prtusd; the client's ``PYTHONPATH`` says where they are). Once xatlas is
imported it sends the hello ``"xatlas ready"``; then it reads jobs from
stdin and writes replies to its own copy of stdout (fd 1 itself goes to
stderr, which the client captures, so nothing xatlas prints can corrupt a
reply); each message is an 8-byte little-endian length and a pickle. If it
cannot import xatlas it says so on stderr and ends before the hello.

A job is ``{"meshes": [("mesh", points, indices) | ("uv", uvs, indices,
materials), ...], "chart": {...}, "pack": {...}, "fit": R or None}``: one
``xatlas.Atlas`` gets the meshes (``add_mesh`` / ``add_uv_mesh``), the
ChartOptions and PackOptions attributes named, and ``generate``. The reply is
``(("ok", (info, meshes)) | ("error", exception), retire)``: ``info`` holds
``atlas_count``, ``width``, ``height``, ``chart_count``; ``meshes`` holds per
mesh ``(indices, uvs, chart_of_vertex, mesh_chart_count)`` (``atlas[m]`` and
``get_mesh_vertex_assignment``), or is None when ``fit`` is given and the
result is not one ``fit`` × ``fit`` atlas.

No Atlas is ever destroyed: xatlas's destructor can deadlock joining its
worker threads (:mod:`prtusd.geometry.xatlas_client` explains the race).
Every Atlas is kept with its threads until this process ends with
``os._exit`` (no destructor, no join): on stdin's end, on any failure, or
right after a reply that says ``retire``, sent once the next Atlas would
pass the budget of parked threads (``cores − 1`` per Atlas) or the kept
atlases hold the budget of triangles (the client then starts a fresh
process). SIGINT is ignored: Ctrl-C is the
client's to handle, and it kills this process.
"""

from __future__ import annotations

import os
import pickle
import signal
import struct
import sys
import traceback

import xatlas

HEADER = struct.Struct("<Q")
HELLO = "xatlas ready"                         # the first message: the client's HELLO


def read_message(stream):
    """One length-prefixed pickle from ``stream``; None at its end."""
    head = stream.read(HEADER.size)
    if len(head) < HEADER.size:
        return None
    size = HEADER.unpack(head)[0]
    body = stream.read(size)
    if len(body) < size:
        return None
    return pickle.loads(body)


def write_message(stream, obj) -> None:
    """Write ``obj`` to ``stream`` as one length-prefixed pickle and flush."""
    body = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(HEADER.pack(len(body)) + body)
    stream.flush()


def execute(atlas, job: dict):
    """Run one job on a fresh ``atlas`` → ``(info, meshes)`` (module docs)."""
    for kind, *arrays in job["meshes"]:
        if kind == "mesh":
            atlas.add_mesh(*arrays)
        else:
            atlas.add_uv_mesh(*arrays)
    copts = xatlas.ChartOptions()
    for name, value in job.get("chart", {}).items():
        setattr(copts, name, value)
    popts = xatlas.PackOptions()
    for name, value in job.get("pack", {}).items():
        setattr(popts, name, value)
    atlas.generate(copts, popts)
    info = {"atlas_count": int(atlas.atlas_count), "width": int(atlas.width),
            "height": int(atlas.height), "chart_count": int(atlas.chart_count)}
    fit = job.get("fit")
    if fit is not None and (info["atlas_count"] != 1 or info["width"] != fit or info["height"] != fit):
        return info, None
    meshes = []
    for m in range(len(job["meshes"])):
        _, indices, uvs = atlas[m]
        _, chart = atlas.get_mesh_vertex_assignment(m)
        meshes.append((indices, uvs, chart, int(atlas.get_mesh_chart_count(m))))
    return info, meshes


def _picklable(exc: BaseException) -> BaseException:
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def serve(inp, out, thread_budget: int, triangle_budget: int) -> None:
    """Answer jobs from ``inp`` on ``out`` until the end of ``inp`` or retirement."""
    kept = []                                  # never destroyed (module docs)
    threads = triangles = 0
    workers = max(1, (os.cpu_count() or 2) - 1)
    while True:
        job = read_message(inp)
        if job is None:
            return
        try:
            atlas = xatlas.Atlas()
            kept.append(atlas)
            threads += workers
            triangles += sum(len(m[2]) for m in job["meshes"])
            reply = ("ok", execute(atlas, job))
        except Exception as exc:               # reported to the client, which raises it
            reply = ("error", _picklable(exc))
        retire = threads + workers > thread_budget or triangles >= triangle_budget
        write_message(out, (reply, retire))
        if retire:
            return


def main() -> None:
    """Serve stdin → a private copy of stdout, then leave without destroying anything."""
    code = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        out = os.fdopen(os.dup(1), "wb")
        os.dup2(2, 1)
        write_message(out, HELLO)              # xatlas imported: ready for jobs
        serve(sys.stdin.buffer, out, int(sys.argv[1]), int(sys.argv[2]))
    except BaseException:                      # a broken pipe, a bad message: say so, then leave
        traceback.print_exc()
        code = 1
    finally:
        sys.stderr.flush()
        os._exit(code)                         # no Atlas destructor, no thread join


if __name__ == "__main__":
    main()
