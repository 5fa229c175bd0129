"""Every ``--json`` document is strict JSON, names its ``format`` and spells its keys in camelCase.

The commands run in process (click's runner) on one tiny stage: bake, two
shards and their merge, inspect, check, diff of an image with itself (PSNR
is infinite there), render, reference, uv and package. Each document is parsed with a
parser that refuses ``Infinity`` and ``NaN``, and every key that is not data
(prim paths are) must match ``[a-z][a-zA-Z0-9]*``.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from click.testing import CliRunner

from prtusd.cli import main
from prtusd.store.images import read_image
from prtusd.testing import stages as stagegen
from prtusd.tools.terminal import finite, strict_json

CAMEL = re.compile(r"[a-z][a-zA-Z0-9]*")

#: Objects whose keys are data, by their path in a document (prim paths: the decisions of bake and merge,
#: the resolutions of uv).
DATA_KEYS = {("decisions",), ("resolutions",)}

BAKE = ["--resolution", "32", "--samples", "4", "--bands", "2", "--quiet", "--json"]


def refuse(constant):
    raise ValueError(f"not strict JSON: {constant}")


def strict_loads(text: str):
    return json.loads(text, parse_constant=refuse)


def key_problems(doc, path=()) -> list[str]:
    """Keys that are neither camelCase nor data, as ``path.key``."""
    bad = []
    if isinstance(doc, dict):
        data = tuple(p for p in path if p != "[]") in DATA_KEYS
        for key, value in doc.items():
            if not data and not CAMEL.fullmatch(key):
                bad.append(".".join((*path, key)))
            bad += key_problems(value, (*path, "<data>" if data else key))
    elif isinstance(doc, list):
        for value in doc:
            bad += key_problems(value, (*path, "[]"))
    return bad


def invoke(*args) -> dict:
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.stderr
    return strict_loads(result.stdout)


@pytest.fixture(scope="module")
def documents(tmp_path_factory):
    """The --json document of every command that has one, on one tiny stage."""
    root = tmp_path_factory.mktemp("json")
    src = stagegen.sphere_over_plane(root / "scene.usda", segments=8, rings=4)
    out = root / "out" / "baked.usda"
    docs = {"bake": invoke("bake", src, "-o", out, *BAKE)}
    farm = root / "farm" / "baked.usda"
    shards = [invoke("bake", src, "-o", farm, *BAKE, "--shard", f"{i}/2") for i in (1, 2)]
    docs["bake --shard"] = shards[0]
    docs["merge"] = invoke("merge", farm, *(s["shard"]["folder"] for s in shards), "--json", "--quiet")
    docs["inspect"] = invoke("inspect", out, "--json")
    docs["check"] = invoke("check", out, "--json")
    docs["render"] = invoke("render", out, "-o", root / "r.png", "--width", "16", "--msaa", "1", "--json")
    docs["reference"] = invoke("reference", out, "-o", root / "ref.exr", "--width", "8", "--spp", "1", "--json")
    docs["diff"] = invoke("diff", root / "ref.exr", root / "ref.exr", "--json")
    docs["uv"] = invoke("uv", src, "-o", root / "uv" / "uv.usda", "--resolution", "32", "--json", "--quiet")
    docs["package"] = invoke("package", out, "-o", root / "baked.usdz", "--json", "--quiet")
    return docs


def test_every_document_is_strict_camel_case_json_with_its_format(documents):
    formats = {name: doc["format"] for name, doc in documents.items()}
    assert all(formats.pop(name).startswith("prtusd.") for name in ("uv", "package"))
    assert formats == {"bake": "prtusd.bake/1", "bake --shard": "prtusd.bake/1", "merge": "prtusd.merge/1",
                       "inspect": "prtusd.inspect/1", "check": "prtusd.check/1", "render": "prtusd.render/1",
                       "reference": "prtusd.reference/1", "diff": "prtusd.diff/1"}
    for name, doc in documents.items():
        assert key_problems(doc) == [], name


def test_renamed_keys_carry_the_figures(documents):
    bake = documents["bake"]
    assert bake["raysPerSecond"] == pytest.approx(bake["rays"] / bake["seconds"])
    assert {m["path"] for m in bake["meshes"]} == {"/World/Floor", "/World/Sphere"}
    assert all(len(m["inputHash"]) == 64 and m["uvGenerated"] for m in bake["meshes"])
    assert set(bake["decisions"]) == {"/World/Floor", "/World/Sphere"}      # prim paths stay keys
    assert documents["merge"]["shard"]["rays"] == bake["rays"]


def test_diff_of_identical_images_has_null_psnr_flagged_infinite(documents):
    doc = documents["diff"]
    assert doc["passed"] is True and doc["rmsError"] == 0.0
    assert doc["psnr"] is None and doc["nonFinite"] == {"psnr": "Infinity"}
    assert float(doc["nonFinite"]["psnr"]) == math.inf


def test_render_and_reference_say_what_they_wrote(documents):
    render, ref = documents["render"], documents["reference"]
    assert render["files"][0].endswith("r.png") and render["frames"] == [None]
    for doc, width in ((render, 16), (ref, 8)):
        height, w, _ = read_image(doc["files"][0]).shape
        assert (doc["width"], doc["height"]) == (width, height) == (w, height)
        stale = {"stale": []} if doc is render else {}      # render: the meshes stale at each frame
        assert doc["images"] == [{"file": doc["files"][0], "time": None, "width": width, "height": height, **stale}]
    assert render["camera"] == "/World/Camera" and render["method"] == "diffuse"
    assert ref["files"][0].endswith("ref.exr")
    assert ref["camera"] == "/World/Camera" and ref["spp"] == 1 and ref["rays"] > 0
    assert ref["seconds"] >= ref["traceSeconds"] > 0


def test_strict_json_flags_every_non_finite_number():
    doc = {"a": math.inf, "b": [1.0, math.nan, -math.inf], "c": {"d": np.float32(-np.inf), "e": np.int64(3)},
           "f": np.array([0.5, np.inf]), "g": [{"h": math.nan}], "i": 2.5}
    text = strict_json(doc)
    back = strict_loads(text)
    assert back == {"a": None, "b": [1.0, None, None], "c": {"d": None, "e": 3, "nonFinite": {"d": "-Infinity"}},
                    "f": [0.5, None], "g": [{"h": None, "nonFinite": {"h": "NaN"}}], "i": 2.5,
                    "nonFinite": {"a": "Infinity", "b": [None, "NaN", "-Infinity"], "f": [None, "Infinity"]}}
    assert finite({"x": 1.0}) == {"x": 1.0}                     # nothing added where all is finite
    with pytest.raises(ValueError):                             # what json.dumps alone writes is refused
        strict_loads(json.dumps({"psnr": math.inf}))
