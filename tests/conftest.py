"""Fixtures shared by every test module: folders of generated stages.

- ``stage_dir``: a fresh folder (under pytest's ``tmp_path``) for stages.
- ``sphere_over_plane(name="sphere_over_plane.usda", **kw)``: writes
  :func:`prtusd.testing.stages.sphere_over_plane` into ``stage_dir`` and returns
  its path (keywords: radius, height, half_size, up_axis, radiance,
  environment, colours, roughness, metallic, segments, rings, camera...).
- ``stage_builder(name="stage.usda", **kw)``: a
  :class:`prtusd.testing.stages.StageBuilder` writing into ``stage_dir``
  (call ``.save()``).
- ``sky_exr``: a small (16×32) procedural latlong sky EXR, session-wide.
- ``demo_stage``: the bundled ``stages/demo.usda`` (read-only: never write it).
- ``recorder``: a :class:`prtusd.core.progress.RecordingReporter`.
- ``gl``: a headless :class:`prtusd.render.context.GLContext`, one per test
  module (scope ``module``); ``no_gl_error`` asserts the context has no GL
  error before and after a test (modules opt in with
  ``pytestmark = pytest.mark.usefixtures("no_gl_error")``).
- ``prtusd_imports`` (session, autouse): imports every prtusd module and
  fails every test if one does not import (never a skip).
"""

from __future__ import annotations

from pathlib import Path

import pytest

import prtusd  # noqa: F401  (registers the schema before any stage is opened)
from prtusd.core.progress import RecordingReporter
from prtusd.testing import meshes
from prtusd.testing import stages as stagegen
from prtusd.testing.modules import import_failures

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def prtusd_imports():
    """Every prtusd module imports (:func:`prtusd.testing.modules.import_failures`), or every test errors.

    A test must never skip because prtusd's own code does not import: this
    turns such a failure into an error of every test, with the tracebacks."""
    failures = import_failures()
    if failures:
        pytest.fail("prtusd modules that do not import:\n" + "\n".join(f"{name}:\n{tb}" for name, tb in failures.items()),
                    pytrace=False)


@pytest.fixture
def stage_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "stages"
    folder.mkdir()
    return folder


@pytest.fixture
def sphere_over_plane(stage_dir: Path):
    def make(name: str = "sphere_over_plane.usda", **kw) -> Path:
        return stagegen.sphere_over_plane(stage_dir / name, **kw)
    return make


@pytest.fixture
def stage_builder(stage_dir: Path):
    def make(name: str = "stage.usda", **kw) -> stagegen.StageBuilder:
        return stagegen.StageBuilder(stage_dir / name, **kw)
    return make


@pytest.fixture(scope="session")
def sky_exr(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("env")
    return meshes.write_latlong_exr(folder / "sky.exr", meshes.sky_image(16, 32))


@pytest.fixture(scope="session")
def demo_stage() -> Path:
    return REPO / "stages" / "demo.usda"


@pytest.fixture
def recorder() -> RecordingReporter:
    return RecordingReporter()


@pytest.fixture(scope="module")
def gl():
    from prtusd.render.context import GLContext

    with GLContext() as context:
        yield context


@pytest.fixture
def no_gl_error(gl):
    assert gl.ctx.error == "GL_NO_ERROR"
    yield
    assert gl.ctx.error == "GL_NO_ERROR"
