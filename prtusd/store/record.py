"""TODO: prtusd.store.record (from prtusd.bake, prtusd.bake.plan)."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# ----------------------------------------------------------------- stage level

def texture_folder(layer_path: Path) -> Path:
    return layer_path.with_name(layer_path.stem + ".textures")


def texture_name(prim_path: str, kind: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9_]+", "_", prim_path.strip("/")) or "root"
    return f"{stem}.{kind}.exr"

#: The bake record's file name inside OUT's texture folder.
RECORD_NAME = "bake.json"
#: Its format identifier.
RECORD_FORMAT = "prtusd.bake-record/1"
#: Texture kinds, in phase order.
KINDS = ("transfer", "interreflection")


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

    def to_json(self) -> str:
        doc = {"format": RECORD_FORMAT, "settings": self.settings, "bounces": self.bounces,
               "epsilon": self.epsilon, "light": self.light, "materials": self.materials,
               "prims": {p: r.to_json() for p, r in self.prims.items()}}
        if self.pending:
            doc["pending"] = self.pending
        return json.dumps(doc, indent=1, sort_keys=True) + "\n"


def record_path(out: Path) -> Path:
    """``OUT.textures/bake.json``."""
    return texture_folder(Path(out)) / RECORD_NAME


def read_record(out: Path) -> BakeRecord | None:
    """The bake record of OUT, or None when OUT or its record is missing or unreadable."""
    path = record_path(out)
    if not Path(out).is_file() or not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
        if doc.get("format") != RECORD_FORMAT:
            return None
        return BakeRecord(settings=doc["settings"], bounces=int(doc["bounces"]), epsilon=float(doc["epsilon"]),
                          light=doc.get("light"), materials=doc.get("materials"), pending=doc.get("pending"),
                          prims={p: PrimRecord.from_json(p, d) for p, d in doc["prims"].items()})
    except (ValueError, KeyError, TypeError):
        return None
