"""The bake record: ``OUT.textures/bake.json``, what a bake knows about its own outputs.

Where the files go
    A bake writing the overlay ``OUT`` puts its textures in the folder
    ``<OUT stem>.textures/`` beside it (:func:`texture_folder`), one file per
    prim and kind, and the record :data:`RECORD_NAME` in the same folder.
How textures are named
    ``<stem>.<kind>.<content>.exr`` (:func:`texture_name`). ``stem``
    (:func:`texture_stem`) spells the prim path in an injective code whose
    every character is a lower-case ASCII letter, a digit, ``-``, ``_`` or
    ``~``: ``a``–``z`` and ``0``–``9`` stand for themselves, ``/`` becomes
    ``-``, an upper-case letter ``X`` becomes ``_x``, and every other byte of
    the path's UTF-8 (``_`` included) becomes ``~`` and two hex digits. The
    code is prefix-free, so two prim paths never share a stem: not
    ``/World/A_B`` and ``/World/A/B`` (``_world-_a~5f_b``, ``_world-_a-_b``),
    not ``/World/Ä`` and ``/World/A``, and, since a stem has no upper-case
    letter, not ``/World/ab`` and ``/World/AB`` on a case-insensitive file
    system either. A stem longer than :data:`STEM_CHARS` keeps its first
    ``STEM_CHARS − 20`` characters and ends in ``~~`` and the 16 hex digits
    of the path's 64-bit SHA-256 key (:func:`prtusd.shmath.sampling.string_key`;
    ``~~`` never occurs in a short stem): file names stay far below 255
    bytes, and only there does distinctness rest on a hash, which the commit
    checks (two names that agree case-insensitively are refused).
    ``content`` is the first :data:`CONTENT_DIGITS` hex digits of the
    SHA-256 of the EXR's bytes. ``/World/Floor``'s T0 is
    ``_world-_floor.transfer.<16 hex>.exr``. A texture whose bytes
    change gets a new name, so a bake never overwrites a file the layer
    on disk still references; an unchanged texture keeps its name and file.
    A bake writes each texture to a temporary beside the *staging* name
    ``<stem>.<kind>.exr`` (:func:`texture_name` without a digest) and gives
    it its content name when it commits (:mod:`prtusd.bake.pipeline`).
    :func:`is_texture_name` recognises content names (what a commit may
    remove once nothing names it).
What the record holds
    Per baked prim (:class:`PrimRecord`) its geometry hash and world box, its
    UV hash (and for UVs the bake generated, the hash of xatlas's inputs), the
    ``PrtTransferAPI`` fields as authored, its covered texels and each
    texture file's size; per bake (:class:`BakeRecord`) the hashed settings,
    the ray offset ε, the light and materials hashes (T1), ``pending``
    when a sharded two-phase bake has merged T0 but not T1, and ``occluders``:
    the geometry hash and world box of every other mesh of the scene (one
    whose data comes through a prepended prt layer, or that has no UVs), so
    a reason can tell a mesh that appeared from one that was there, and
    ``previews``: each baked look's texture (``bake --preview``). JSON with sorted
    keys and no timings: the same bake gives the same bytes. The hashes are
    :mod:`prtusd.store.provenance`'s; this module only reads and writes them.
Readers
    :func:`read_record` (by the overlay's path) and :func:`read_record_in` (by
    the texture folder, for a reader that starts from a texture) return None
    for a missing, unreadable or foreign record: a bake then re-bakes in
    full, and freshness explains less, never decides differently.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from prtusd.shmath.sampling import string_key
from prtusd.usd.schema import TransferRecord

#: The bake record's file name inside OUT's texture folder.
RECORD_NAME = "bake.json"
#: Its format identifier.
RECORD_FORMAT = "prtusd.bake-record/1"
#: Texture kinds, in phase order.
KINDS = ("transfer", "interreflection")


def texture_folder(layer_path: Path) -> Path:
    """``<OUT stem>.textures/`` beside the overlay ``OUT``."""
    layer_path = Path(layer_path)
    return layer_path.with_name(layer_path.stem + ".textures")


#: Longest texture stem (file names stay far below 255 bytes); longer ones end in a hash.
STEM_CHARS = 120
#: Hex digits of the EXR bytes' SHA-256 in a texture name.
CONTENT_DIGITS = 16
#: The kind of a baked look's texture (``bake --preview``: :mod:`prtusd.bake.preview`), named like the others.
PREVIEW_KIND = "preview"
#: The kind of a two-sided mesh's back-face T0 (written in the transfer phase, named like the others).
BACK_KIND = "back"
#: The kind of T1's emitted term (written in the interreflection phase, named like the others).
EMISSION_KIND = "emission"
_CONTENT_NAME = re.compile(rf"^[a-z0-9_~-]+\.({'|'.join((*KINDS, BACK_KIND, EMISSION_KIND, PREVIEW_KIND))})\.[0-9a-f]{{{CONTENT_DIGITS}}}\.exr$")


def _code(ch: str) -> str:
    if ch.isascii() and (ch.islower() or ch.isdigit()):
        return ch
    if ch == "/":
        return "-"
    if ch.isascii() and ch.isupper():
        return "_" + ch.lower()
    return "".join(f"~{b:02x}" for b in ch.encode("utf-8"))


def texture_stem(prim_path: str) -> str:
    """The prim path in the injective, case-free code of the module docs ("How textures are named")."""
    stem = "".join(_code(ch) for ch in prim_path.lstrip("/")) or "~"
    if len(stem) <= STEM_CHARS:
        return stem
    return f"{stem[:STEM_CHARS - 20]}~~{string_key(prim_path):016x}"


def texture_name(prim_path: str, kind: str, content: str | None = None) -> str:
    """The file name of a prim's texture of ``kind`` (``transfer``, ``interreflection``).

    ``content`` is the hex SHA-256 of the EXR's bytes (its first
    :data:`CONTENT_DIGITS` digits are used); without it, the staging name a
    bake writes its temporary beside (module docs).
    """
    if content is None:
        return f"{texture_stem(prim_path)}.{kind}.exr"
    return f"{texture_stem(prim_path)}.{kind}.{content[:CONTENT_DIGITS]}.exr"


def is_texture_name(name: str) -> bool:
    """Whether ``name`` is a content name :func:`texture_name` gives."""
    return _CONTENT_NAME.match(name) is not None


# ----------------------------------------------------------------- the bake record

@dataclass
class PrimRecord:
    """What the bake record says about one prim (see module docs)."""

    path: str
    geometry: str
    bounds: np.ndarray                      # (2, 3) float64
    uv_hash: str
    uv_generated: bool
    uv_inputs: str | None
    uv_resolution: int
    uv_padding: int
    record: dict                            # TransferRecord fields as authored
    texels: int
    files: dict                             # kind -> {"path": relative to OUT's folder, "bytes": int}

    def to_json(self) -> dict:
        return {"geometry": self.geometry, "bounds": self.bounds.tolist(),
                "uv": {"hash": self.uv_hash, "generated": self.uv_generated, "inputs": self.uv_inputs,
                       "resolution": self.uv_resolution, "padding": self.uv_padding},
                "record": self.record, "texels": self.texels, "files": self.files}

    def transfer_record(self, base: Path) -> TransferRecord:
        """The record as a :class:`~prtusd.usd.schema.TransferRecord`, files resolved against ``base`` (OUT's folder)."""
        rec = dict(self.record)
        for key, asset in (("file", "file_asset"), ("interreflection_file", "interreflection_asset"),
                           ("back_file", "back_asset"), ("emission_file", "emission_asset")):
            rec[asset] = rec.get(key, "")
            rec[key] = str(Path(base) / rec[key]) if rec.get(key) else ""
        return TransferRecord(**rec)

    def file_bytes(self, kind: str) -> int | None:
        """The size the record holds for its texture of ``kind``, None when it has none."""
        info = self.files.get(kind)
        return int(info["bytes"]) if info else None

    @classmethod
    def from_json(cls, path: str, doc: dict) -> "PrimRecord":
        uv = doc["uv"]
        return cls(path=path, geometry=doc["geometry"], bounds=np.asarray(doc["bounds"], np.float64),
                   uv_hash=uv["hash"], uv_generated=bool(uv["generated"]), uv_inputs=uv.get("inputs"),
                   uv_resolution=int(uv["resolution"]), uv_padding=int(uv["padding"]),
                   record=dict(doc["record"]), texels=int(doc["texels"]), files=dict(doc["files"]))


@dataclass
class BakeRecord:
    """The whole bake record of an OUT."""

    settings: dict
    bounces: int
    epsilon: float
    light: str | None
    materials: str | None
    prims: dict[str, PrimRecord] = field(default_factory=dict)
    pending: str | None = None
    #: path -> {"geometry": hash, "bounds": (2, 3) world box} of the scene's meshes without a PrimRecord
    occluders: dict[str, dict] = field(default_factory=dict)
    #: prim path -> {"path": its look's texture, relative to OUT's folder, "bytes"} (``bake --preview``)
    previews: dict[str, dict] = field(default_factory=dict)

    def geometry_of(self, path: str) -> str | None:
        """The geometry hash the bake saw at ``path`` (a baked prim or another mesh), None if none was there."""
        if path in self.prims:
            return self.prims[path].geometry
        return self.occluders.get(path, {}).get("geometry")

    def bounds_of(self, path: str) -> np.ndarray | None:
        """The world box the bake saw at ``path``, None if no mesh was there."""
        if path in self.prims:
            return self.prims[path].bounds
        got = self.occluders.get(path)
        return np.asarray(got["bounds"], np.float64) if got else None

    def to_json(self) -> str:
        doc = {"format": RECORD_FORMAT, "settings": self.settings, "bounces": self.bounces,
               "epsilon": self.epsilon, "light": self.light, "materials": self.materials,
               "prims": {p: r.to_json() for p, r in self.prims.items()}}
        if self.pending:
            doc["pending"] = self.pending
        if self.previews:
            doc["previews"] = {p: dict(v) for p, v in sorted(self.previews.items())}
        if self.occluders:
            doc["occluders"] = {p: {"geometry": o["geometry"], "bounds": np.asarray(o["bounds"]).tolist()}
                                for p, o in sorted(self.occluders.items())}
        return json.dumps(doc, indent=1, sort_keys=True) + "\n"


def record_path(out: Path) -> Path:
    """``OUT.textures/bake.json``."""
    return texture_folder(Path(out)) / RECORD_NAME


def read_record(out: Path) -> BakeRecord | None:
    """The bake record of OUT, or None when OUT or its record is missing or unreadable."""
    if not Path(out).is_file():
        return None
    return read_record_in(texture_folder(Path(out)))


def read_record_in(folder: Path) -> BakeRecord | None:
    """The bake record in a texture folder, or None when it is missing or unreadable."""
    path = Path(folder) / RECORD_NAME
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
        if doc.get("format") != RECORD_FORMAT:
            return None
        return BakeRecord(settings=doc["settings"], bounces=int(doc["bounces"]), epsilon=float(doc["epsilon"]),
                          light=doc.get("light"), materials=doc.get("materials"), pending=doc.get("pending"),
                          prims={p: PrimRecord.from_json(p, d) for p, d in doc["prims"].items()},
                          occluders={p: dict(d) for p, d in (doc.get("occluders") or {}).items()},
                          previews={p: dict(d) for p, d in (doc.get("previews") or {}).items()})
    except (ValueError, KeyError, TypeError):
        return None


def texture_files(out: Path) -> dict[tuple[str, str], Path]:
    """``(prim path, kind)`` → the texture file OUT's bake record names (empty without a record)."""
    record = read_record(out)
    if record is None:
        return {}
    base = Path(out).parent
    return {(path, kind): base / info["path"] for path, prim in record.prims.items()
            for kind, info in prim.files.items() if info}
