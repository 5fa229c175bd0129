"""Farm shards: a bake cut into N deterministic pieces, each run anywhere, merged into OUT.

``prtusd bake STAGE -o OUT --shard I/N`` builds the same plan as a whole bake
(:mod:`prtusd.bake.plan`: decisions against OUT, tiles), takes the phase that is
due — ``transfer`` while any T0 is, then ``interreflection`` — cuts its tiles
into N contiguous pieces of near-equal cost (:func:`prtusd.bake.plan.partition`:
texels × samples, across mesh boundaries) and traces piece I. It writes the
raw, undilated tiles to a *part* folder; ``prtusd merge OUT PARTS...``
checks the parts, assembles, dilates and writes exactly what the whole bake
writes (the same :class:`prtusd.bake.executor.Assembler` and
:func:`prtusd.bake.pipeline.commit`), bit for bit for the same seed.

A part folder, ``OUT.shard-I-of-N/`` beside OUT (:func:`shard_folder`):

- ``<stem>.<kind>.npy`` — per mesh (:func:`prtusd.store.record.texture_stem`:
  one name per prim path, case-insensitively), its texels of this piece, in tile order:
  ``(n, k)`` float32 for T0, ``(n, k, 3)`` for T1;
- ``manifest.json`` — the piece (:data:`PART_FORMAT`): shard and count, the
  phase and its plan hash (every input hash of the work, the settings, the
  decisions), STAGE, OUT, the flags that shaped the plan, and per data file
  its mesh, first texel offset, texel count and SHA-256;
- ``COMPLETE`` — written last (:data:`MARKER`), holding the SHA-256 of
  ``manifest.json``. A shard removes it first when it starts, so a killed
  shard leaves a folder that merge refuses.

With ``bounces=1`` a bake takes two rounds: T0 shards, merge (OUT then has
every T0 and its record says T1 is ``pending``), T1 shards (which read the
merged T0 from OUT), merge. ``--force`` forces each round once: a round that
finds T1 pending after a T0 merge forces only T1.

Merge refuses (PrtError, nothing written) parts without their marker, parts
whose files do not match their digests, parts of different plans, a missing
or repeated shard, and a plan that no longer matches STAGE and OUT (the
stage or OUT changed between the shards and the merge).
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from prtusd.bake.executor import (
    Assembler,
    LocalExecutor,
    TileContext,
    back_files,
    make_job,
    t0_files,
)
from prtusd.bake.pipeline import commit, new_result, run_phase
from prtusd.bake.plan import build_plan, partition
from prtusd.bake.settings import BakeResult, BakeSettings
from prtusd.bake.work import Tile
from prtusd.core.errors import PrtError
from prtusd.core.output import OutputSet, atomic_output
from prtusd.core.progress import Reporter, ensure
from prtusd.geometry.raytrace import Tracer
from prtusd.store import provenance, record

#: The part manifest's format identifier.
PART_FORMAT = "prtusd.shard/1"
MANIFEST = "manifest.json"
MARKER = "COMPLETE"


def shard_folder(out: str | os.PathLike, index: int, count: int) -> Path:
    """``OUT.shard-I-of-N/`` beside OUT."""
    out = Path(os.path.abspath(out))
    return out.with_name(f"{out.stem}.shard-{index}-of-{count}")


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` → ``(I, N)`` with 1 ≤ I ≤ N; PrtError otherwise."""
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise PrtError(f"--shard takes I/N (e.g. 2/8), got {text!r}") from None
    if not 1 <= i <= n:
        raise PrtError(f"--shard {text}: need 1 <= I <= N")
    return i, n


class _PieceWriter:
    """Keeps a shard's tiles per mesh (they arrive in tile order) and writes them as .npy."""

    def __init__(self, plan, kind: str) -> None:
        self.plan, self.kind = plan, kind
        self._parts: dict[int, list] = {}

    def add(self, tile: Tile, data: np.ndarray) -> None:
        self._parts.setdefault(tile.mesh, []).append((tile, data))

    def write(self, folder: Path) -> list[dict]:
        pieces = []
        for g, items in sorted(self._parts.items()):
            path = self.plan.work[g].path
            first = items[0][0]
            name = f"{record.texture_stem(path)}.{self.kind}.npy"
            data = np.concatenate([d for _, d in items]).astype(np.float32)
            np.save(folder / name, data, allow_pickle=False)
            pieces.append({"mesh": path, "index": g, "start": first.start, "count": int(len(data)), "file": name,
                           "sha256": provenance.file_digest(folder / name)})
        return pieces


def _clear(folder: Path) -> None:
    """Empty a part folder of what a shard writes, the marker first."""
    if not folder.exists():
        folder.mkdir(parents=True)
        return
    if not folder.is_dir():
        raise PrtError(f"{folder} exists and is not a folder")
    marker = folder / MARKER
    if marker.exists():
        marker.unlink()
    for item in folder.iterdir():
        if item.is_file() and (item.suffix == ".npy" or item.name == MANIFEST):
            item.unlink()


def bake_shard(stage_path: str, output: str, settings: BakeSettings, index: int, count: int, *,
               force: bool = False, prims: list[str] | None = None,
               report: Reporter | None = None) -> BakeResult:
    """``prtusd bake ... --shard I/N``: trace piece ``index`` of ``count`` of the phase due (module docs).

    Returns
    -------
    BakeResult
        ``backend="shard"``; ``shard`` holds the index, count, phase (None when
        nothing is due), tiles and the part folder.
    """
    report = ensure(report)
    t_start = time.perf_counter()
    if not 1 <= index <= count:
        raise PrtError(f"--shard {index}/{count}: need 1 <= I <= N")
    plan = build_plan(stage_path, output, settings, force=force, prims=prims, resume=True, report=report)
    kind = plan.first_phase()
    result = new_result(plan, "shard")
    result.rebaked = [r for r in result.rebaked if r["texture"] == kind]
    folder = shard_folder(plan.out, index, count)
    _clear(folder)
    pieces, mine = [], []
    if kind is not None:
        t = time.perf_counter()
        tiles = plan.tiles(kind)
        mine = partition(tiles, count)[index - 1]
        result.timings["gbuffer"] = time.perf_counter() - t
        t = time.perf_counter()
        job = make_job(plan, kind, *((t0_files(plan, {}), back_files(plan, {})) if kind == "interreflection"
                                     else (None, None)))
        job.context = TileContext(plan.scene, job, Tracer(plan.scene), plan.gbuffers, report)
        sink = _PieceWriter(plan, kind)
        with LocalExecutor(settings.workers()) as executor:
            run_phase(plan, kind, mine, executor, job, sink, result, report)
        pieces = sink.write(folder)
        result.timings[kind] = time.perf_counter() - t
    manifest = {
        "format": PART_FORMAT, "shard": index, "count": count, "phase": kind, "plan": plan.plan_hash(kind),
        "stage": plan.stage_path, "out": str(plan.out), "settings": asdict(settings), "force": force,
        "prims": plan.prims, "tiles": len(mine), "texels": sum(t.count for t in mine),
        "rays": int(result.rays), "pieces": pieces}
    text = json.dumps(manifest, indent=1, sort_keys=True) + "\n"
    with atomic_output(folder / MANIFEST) as tmp:
        tmp.write_text(text)
    with atomic_output(folder / MARKER) as tmp:     # last: the part is complete
        tmp.write_text(provenance.bytes_digest(text.encode()) + "\n")
    result.seconds = time.perf_counter() - t_start
    result.timings["total"] = result.seconds
    result.shard = {"index": index, "count": count, "phase": kind, "tiles": len(mine), "folder": str(folder),
                    "next": f"prtusd merge {output} <the {count} part folders>"}
    return result


def read_part(folder: str | os.PathLike) -> dict:
    """The manifest of a complete part folder; PrtError when it is incomplete or damaged."""
    folder = Path(folder)
    manifest, marker = folder / MANIFEST, folder / MARKER
    if not folder.is_dir():
        raise PrtError(f"shard part {folder} does not exist")
    if not marker.is_file() or not manifest.is_file():
        raise PrtError(f"shard part {folder} is incomplete (no {MARKER} marker): its shard did not finish; "
                       "run it again")
    text = manifest.read_bytes()
    if marker.read_text().strip() != provenance.bytes_digest(text):
        raise PrtError(f"shard part {folder}: {MANIFEST} does not match its {MARKER} marker; run the shard again")
    doc = json.loads(text)
    if doc.get("format") != PART_FORMAT:
        raise PrtError(f"shard part {folder} has format {doc.get('format')!r}, expected {PART_FORMAT}")
    for piece in doc["pieces"]:
        path = folder / piece["file"]
        if not path.is_file() or provenance.file_digest(path) != piece["sha256"]:
            raise PrtError(f"shard part {folder}: {piece['file']} is missing or damaged; run the shard again")
    doc["folder"] = str(folder)
    return doc


def _check_parts(parts: list[dict], out: Path) -> dict:
    first = parts[0]
    same = ("count", "phase", "plan", "stage", "out", "settings", "force", "prims")
    for doc in parts[1:]:
        for key in same:
            if doc[key] != first[key]:
                raise PrtError(f"shard parts {first['folder']} and {doc['folder']} are from different bakes "
                               f"({key} differs)")
    if Path(first["out"]) != out:
        raise PrtError(f"the shard parts were baked for {first['out']}, not {out}")
    seen = sorted(doc["shard"] for doc in parts)
    expected = list(range(1, first["count"] + 1))
    if seen != expected:
        missing = sorted(set(expected) - set(seen))
        repeated = sorted({s for s in seen if seen.count(s) > 1})
        what = (f"missing shard {', '.join(map(str, missing))}" if missing else
                f"shard {', '.join(map(str, repeated))} given twice")
        raise PrtError(f"cannot merge {len(parts)} parts of a {first['count']}-shard bake: {what}")
    return first


def merge_shards(output: str, parts: list[str], report: Reporter | None = None) -> BakeResult:
    """``prtusd merge OUT PARTS...``: the layer and textures of the whole bake from its shards.

    Returns
    -------
    BakeResult
        ``backend="merge"``; ``shard`` holds the phase merged, the rays the
        shards traced, and ``pending`` ("interreflection" when the T1 round
        is still to run).
    """
    report = ensure(report)
    t_start = time.perf_counter()
    if not parts:
        raise PrtError("merge needs the part folders of every shard")
    docs = [read_part(p) for p in parts]
    out = Path(os.path.abspath(output))
    first = _check_parts(docs, out)
    settings = BakeSettings(**first["settings"])
    plan = build_plan(first["stage"], out, settings, force=first["force"], prims=first["prims"], resume=True,
                      report=report)
    kind = plan.first_phase()
    if kind != first["phase"] or plan.plan_hash(kind) != first["plan"]:
        raise PrtError("STAGE or OUT changed since the shards ran (their plan no longer matches); run the shards "
                       "again")
    result = new_result(plan, "merge")
    result.rebaked = [r for r in result.rebaked if r["texture"] == kind]
    written: dict = {}
    with OutputSet() as outputs, ThreadPoolExecutor(1) as writer:
        if kind is not None:
            t = time.perf_counter()
            tiles = plan.tiles(kind)
            by_mesh: dict[int, list[Tile]] = {}
            for tile in tiles:
                by_mesh.setdefault(tile.mesh, []).append(tile)
            sink = Assembler(plan, kind, tiles, outputs, writer, written, report)
            report.begin("merge", sum(t.count for t in tiles), "texels")
            for doc in sorted(docs, key=lambda d: d["shard"]):
                for piece in doc["pieces"]:
                    data = np.load(Path(doc["folder"]) / piece["file"], allow_pickle=False)
                    start, stop = piece["start"], piece["start"] + piece["count"]
                    for tile in by_mesh.get(piece["index"], []):
                        if start <= tile.start < stop:
                            sink.add(tile, data[tile.start - start:tile.start - start + tile.count])
                            report.advance(tile.count)
            report.end()
            sink.close()
            result.timings[kind] = time.perf_counter() - t
        t = time.perf_counter()
        commit(plan, outputs, written, result)
        result.timings["write"] = time.perf_counter() - t
    pending = "interreflection" if any(w.t1 == "bake" for w in plan.work) and kind == "transfer" else None
    result.seconds = time.perf_counter() - t_start
    result.timings["total"] = result.seconds
    result.shard = {"phase": kind, "count": first["count"], "rays": sum(d["rays"] for d in docs),
                    "texels": sum(d["texels"] for d in docs), "pending": pending}
    return result
