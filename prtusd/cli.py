"""The ``prtusd`` command line: click commands over library calls.

Each command parses its flags, calls one library function and maps the
result to an exit code: 0 success, 1 a check or comparison failed, 2 bad input
or usage (one line on stderr, a traceback only with ``--debug``), 3 an
internal error (a bug), 130 Ctrl-C (:mod:`prtusd.core.errors`). ``--json``
prints one strict JSON document on stdout whose ``format`` names it
(:func:`prtusd.tools.terminal.emit_json`).

A command imports the library it runs when it runs (the one place in the
package that imports inside functions, and only for startup: ``prtusd
--version`` and ``--help`` need neither Embree nor OpenImageIO nor OpenGL).
"""

from __future__ import annotations

import functools
import os
import sys
import time

import click

from prtusd import PXR_UNUSABLE

if PXR_UNUSABLE is not None:  # the imports below need pxr: one line and exit 2, not a traceback
    click.echo(f"prtusd: {PXR_UNUSABLE}", err=True)
    sys.exit(2)

from prtusd.core.errors import PrtError
from prtusd.render.methods import LOBES, METHOD_NAMES, SHADINGS
from prtusd.tools.terminal import PrtGroup, emit_json
from prtusd.usd import schema


def common_options(func):
    """``--quiet`` and ``--debug`` for every command; passes ``report``."""

    @click.option("--quiet", is_flag=True, help="No progress bar and no warnings.")
    @click.option("--debug", is_flag=True, help="Show a traceback on errors.")
    @functools.wraps(func)
    def wrapper(*args, quiet: bool, debug: bool, **kwargs):
        from prtusd.tools.display import TerminalReporter

        report = TerminalReporter(quiet=quiet, command=click.get_current_context().info_name or "prtusd")
        try:
            return func(*args, report=report, **kwargs)
        finally:
            report.close()

    return wrapper


@click.group(cls=PrtGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="prtusd")
def main() -> None:
    """Precomputed Radiance Transfer with transfer textures for USD stages."""


@main.command("plugin-path", cls=click.Command)
def plugin_path_command() -> None:
    """Print the folder of prtusd's USD schema plugin, for PXR_PLUGINPATH_NAME.

    With `export PXR_PLUGINPATH_NAME=$(prtusd plugin-path)`, usdview, DCCs and
    plain pxr scripts know PrtTransferAPI and its documentation. Works where
    the other commands refuse for want of a registered schema (not without
    pxr itself); exit 2 when the install lacks the plugin.
    """
    from prtusd.usd import plugin

    click.echo(str(plugin.plugin_dir()))


# ----------------------------------------------------------------- commands

stage_argument = click.argument("stage", type=click.Path(dir_okay=False, path_type=str))
output_option = click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False, path_type=str),
                             help="The overlay layer to write: a new .usda (or binary .usdc) that sublayers STAGE.")
time_option = click.option("--time", "time_code", type=float, default=None,
                           help="Time code to read the stage at. Default: the stage's default time.")


@main.command("uv")
@stage_argument
@output_option
@click.option("--resolution", type=click.IntRange(16, 16384), default=None,
              help="Pack every mesh's charts for this many texels per side (a bake reuses them at this size or "
                   "larger). Default: per mesh, the size a default `prtusd bake` chooses.")
@time_option
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@common_options
def uv_command(stage, output, resolution, time_code, as_json, report) -> None:
    """Give the meshes of STAGE lightmap UVs (xatlas) in a new layer, without baking.

    Writes the UVs a bake would generate; meshes that already have prtusd
    UVs packed well enough keep them. `prtusd bake OUT` (with the same
    --resolution) then reuses these UVs instead of generating new ones.
    """
    from prtusd.bake.uvlayer import uv_layer

    result = uv_layer(stage, output, resolution=resolution, time=time_code, report=report)
    if as_json:
        emit_json(result.summary())
    elif not report.quiet:
        click.echo(result.describe(), err=True)


@main.command()
@stage_argument
@output_option
@click.option("--resolution", type=click.IntRange(16, 16384), default=None,
              help="Force one transfer texture size (texels per side) for every prim. Default: per prim, from "
                   "its world-space area and --texel-density under --budget-mb.")
@click.option("--texel-density", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Texels per scene unit along the surface. Default: 1024 texels across the scene's "
                   "bounding-box diagonal.")
@click.option("--budget-mb", type=click.FloatRange(min=0, min_open=True), default=64.0, show_default=True,
              help="Texture memory budget (MB, 10^6 bytes) for the prims baked; the density shrinks to fit.")
@click.option("--samples", type=click.IntRange(1, 1 << 20), default=256, show_default=True,
              help="Rays per texel: the cap of adaptive sampling (every texel with --tolerance 0).")
@click.option("--tolerance", type=click.FloatRange(min=0), default=0.0, show_default=True,
              help="Adaptive sampling: a texel stops once every SH coefficient's standard error is below this, "
                   "--samples being the cap (0: every texel gets --samples rays); also the largest deviation "
                   "from the unshadowed cosine an analytic prim may have (0: 0.005).")
@click.option("--bands", type=click.IntRange(schema.MIN_BANDS, schema.MAX_BANDS), default=None,
              help="Force SH bands B for every prim (B² coefficients; 5 gives the paper's 25). Default: per "
                   "prim, the fewest whose truncation error is under --band-error.")
@click.option("--max-bands", type=click.IntRange(schema.MIN_BANDS, schema.MAX_BANDS), default=5, show_default=True,
              help="Cap of the per-prim band choice (the bands rays are projected on).")
@click.option("--band-error", type=click.FloatRange(min=0, min_open=True), default=0.01, show_default=True,
              help="Error target of the per-prim decisions, relative to the unshadowed radiance: band "
                   "truncation, and the inter-reflection light below which T1 is dropped.")
@click.option("--analytic/--no-analytic", default=True, show_default=True,
              help="Store no texture that changes nothing: a prim nothing occludes goes analytic "
                   "(prt:transfer:mode), a T1 under --band-error is dropped. --no-analytic stores them all.")
@click.option("--bounces", type=click.IntRange(0, 1), default=0, show_default=True,
              help="0: transfer only; 1: also the one-bounce inter-reflection texture where it changes the "
                   "result.")
@click.option("--precision", type=click.Choice(["auto", "half", "float"]), default="auto", show_default=True,
              help="EXR channel precision; auto stores half unless the values need float.")
@click.option("--seed", type=int, default=0, show_default=True, help="Sampling seed.")
@click.option("--jobs", type=click.IntRange(0, 1024), default=0, show_default=True,
              help="Worker threads (0: every core); with --scheduler local, workers (0: 2). "
                   "Results do not depend on it.")
@time_option
@click.option("--force", is_flag=True, help="Re-bake every selected texture, even those OUT holds fresh.")
@click.option("--prim", "prims", multiple=True, metavar="PATH",
              help="Bake only this mesh (repeatable); the others keep what OUT holds. Default: every mesh.")
@click.option("--shard", default=None, metavar="I/N",
              help="Trace piece I of N of the phase due and write OUT.shard-I-of-N/; combine the N parts "
                   "with `prtusd merge`.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run the tiles on this Dask scheduler, or 'local' for a LocalCluster "
                   "(needs prtusd[distributed]). Default: threads of this process.")
@click.option("--retries", type=click.IntRange(0, 100), default=2, show_default=True,
              help="With --scheduler: retries of a failed task before the bake fails.")
@click.option("--scope", type=click.Choice(["stage", "asset"]), default="stage", show_default=True,
              help="stage: every mesh occluded by the whole stage. asset: each component asset baked once "
                   "per (asset file, variant selections), self-occlusion only, into a prt layer its "
                   "instances share (instancing kept); the other meshes in stage scope.")
@click.option("--preview", is_flag=True,
              help="Also author each baked prim's look (diffuse, under the bake-time lights) as an unlit "
                   "preview-purpose material (material:binding:preview) that USD viewers show.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@common_options
def bake_command(stage, output, resolution, texel_density, budget_mb, samples, tolerance, bands, max_bands,
                 band_error, analytic, bounces, precision, seed, jobs, time_code, force, prims, shard, scheduler,
                 retries, scope, preview, as_json, report) -> None:
    """Bake transfer textures for the meshes of STAGE into a new layer.

    STAGE is a .usda, .usdc, .usd or .usdz (read through USD's asset
    resolver, textures inside the package included); OUT a .usda or .usdc
    (`prtusd package` makes a .usdz of it).

    Where OUT exists, only textures whose inputs changed are re-baked; the
    summary says which and why.
    """
    from prtusd.bake import assetscope
    from prtusd.bake import shard as sharding
    from prtusd.bake.settings import BakeSettings

    if bands is not None and bands > max_bands:
        max_bands = bands
    settings = BakeSettings(resolution=resolution, samples=samples, bands=bands, precision=precision,
                            seed=seed, jobs=jobs, time=time_code, bounces=bounces, max_bands=max_bands,
                            texel_density=texel_density, budget_mb=budget_mb, tolerance=tolerance,
                            band_error=band_error, analytic=analytic, preview=preview)
    if scope == "asset":
        if shard is not None or prims:
            raise PrtError("--scope asset takes no --shard or --prim")
        result, _ = assetscope.bake_assets(stage, output, settings, report=report, force=force,
                                           scheduler=scheduler, retries=retries)
    elif shard is not None:
        if scheduler is not None:
            raise PrtError("--shard and --scheduler exclude each other")
        index, count = sharding.parse_shard(shard)
        result = sharding.bake_shard(stage, output, settings, index, count, force=force, prims=list(prims),
                                     report=report)
    else:
        result = assetscope.bake_stage_scope(stage, output, settings, report=report, force=force,
                                             prims=list(prims), scheduler=scheduler, retries=retries)
    if as_json:
        emit_json(result.summary())
    elif not report.quiet:
        click.echo(result.describe(), err=True)


@main.command("merge")
@click.argument("output", type=click.Path(dir_okay=False, path_type=str))
@click.argument("parts", nargs=-1, required=True, type=click.Path(path_type=str))
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@common_options
def merge_command(output, parts, as_json, report) -> None:
    """Combine the part folders of `prtusd bake --shard I/N` into OUTPUT.

    Writes exactly the layer and textures of a one-machine bake. With
    --bounces 1, merge the T0 round, run the shards again for T1, merge again.
    """
    from prtusd.bake import shard as sharding

    result = sharding.merge_shards(output, list(parts), report=report)
    if as_json:
        emit_json(result.summary())
    elif not report.quiet:
        click.echo(result.describe(), err=True)
        if result.shard and result.shard.get("pending"):
            click.echo("next: run the shards again (interreflection), then merge", err=True)


@main.command("package")
@click.argument("baked", type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False, path_type=str),
              help="The .usdz package to write.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
@common_options
def package_command(baked, output, as_json, report) -> None:
    """Write the baked layer BAKED, its layers and every texture it uses into one .usdz.

    The layer structure is kept (BAKED first, its sublayers as their own
    files) and the transfer textures go in as they are: multichannel EXRs,
    which the usdz format allows by file type and a generic viewer ignores.
    A dependency the format does not allow (a .hdr dome: convert it to .exr)
    or that does not resolve is refused. The bake record is not packaged.
    The package passes USD's usdz validators before it appears; render,
    inspect and check read it directly.
    """
    from prtusd.tools.package import package_stage

    result = package_stage(baked, output, report=report)
    if as_json:
        emit_json(result.summary())
    elif not report.quiet:
        click.echo(result.describe(), err=True)


# ----------------------------------------------------------------- render, diff

def camera_options(func):
    """``--camera``, ``--width``, ``--height`` (shared by ``render`` and ``reference``)."""
    func = click.option("--height", type=click.IntRange(1, 16384), default=None,
                        help="Image height in pixels. Default: from the width and the camera's aspect; without "
                             "--width too, the render settings' resolution.")(func)
    func = click.option("--width", type=click.IntRange(1, 16384), default=None,
                        help="Image width in pixels. Default: from the height and the camera's aspect; without "
                             "--height too, the resolution of the stage's UsdRender.Settings, else 960.")(func)
    func = click.option("--camera", "camera", default=None,
                        help="Camera prim path. Default: the camera of the stage's UsdRender.Settings "
                             "(renderSettingsPrimPath, else the only one under /Render), else the primary "
                             "camera, else the first camera, else a 50 mm camera framing every mesh.")(func)
    return func


BACKGROUND_CHOICES = ["dome", "black", "transparent"]
BACKGROUND_HELP = ("What shows behind the geometry: the dome or opaque black (alpha 1 in the file), or nothing "
                   "(transparent: alpha is the geometry's coverage).")


def frames_options(func):
    """``--frames A:B[xS]`` and ``--time T`` (shared by every command that renders)."""
    func = click.option("--time", "time_code", type=float, default=None,
                        help="Time code of a single frame. Default: the stage's default time.")(func)
    func = click.option("--frames", default=None,
                        help="Frame range A:B or A:BxS (inclusive; step S, default 1); put #### in the "
                             "output name. Overrides --time.")(func)
    return func


@main.command("render")
@stage_argument
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False, path_type=str),
              help="Image to write: .exr (linear float) or .png (8-bit sRGB); #### is the frame number.")
@camera_options
@frames_options
@click.option("--method", type=click.Choice(METHOD_NAMES), default="diffuse", show_default=True,
              help="diffuse: albedo/π·Σ L_i T_i (every material Lambertian); tp: Fresnel-weighted diffuse plus the "
                   "glossy triple product over the sparse tripling list; tpfl: the same with the light "
                   "folded into a k×k matrix per channel (faster, same image); tpfl-texture: TPFL with u = Mᵀ T "
                   "per texel once per light change, u·ρ per fragment (faster still, same image).")
@click.option("--shading", type=click.Choice(SHADINGS), default="fragment", show_default=True,
              help="Fetch transfer per fragment (transfer textures) or per vertex (classic PRT baseline).")
@click.option("--bounces", type=click.IntRange(0, 1), default=0, show_default=True,
              help="1 adds one bounce of inter-reflected light from each mesh's inter-reflection texture "
                   "(prtusd bake --bounces 1), scaled by the dome's current intensity, exposure and colour; "
                   "meshes without one are reported and get none. 0 ignores those textures.")
@click.option("--lobe", type=click.Choice(LOBES), default="ggx", show_default=True,
              help="Glossy lobe of tp/tpfl: ggx is UsdPreviewSurface's GGX from its SH table (what prtusd "
                   "reference renders by default); phong the normalized cosⁿ lobe about r, for comparison.")
@click.option("--msaa", type=click.IntRange(1, 64), default=4, show_default=True,
              help="Samples per pixel, box-filtered; 1 turns multisampling off.")
@click.option("--aov", type=click.Choice(["color", "depth", "normal", "primId", "ao", "bands", "stale", "charts",
                                        "density", "error"]),
              default="color", show_default=True,
              help="What the image holds; ao, bands, stale, charts and density are debug views of the bake (T00 "
                   "against the open sky, bands per prim, 0 fresh / 1 stale / 2 unbaked per prim, the UV chart "
                   "under each pixel, texels per world unit: docs/conventions.md); error: the difference to "
                   "--reference.")
@click.option("--reference", "reference_image", default=None, type=click.Path(exists=True, dir_okay=False),
              help="With --aov error: the frame to compare with (linear EXR, or sRGB PNG), same size.")
@click.option("--exposure", type=float, default=0.0, show_default=True, help="Stops applied to PNG output.")
@click.option("--tone", type=click.Choice(["none", "reinhard"]), default="none", show_default=True,
              help="PNG tone curve: none clamps to [0, 1]; reinhard is x/(1+x).")
@click.option("--background", type=click.Choice(BACKGROUND_CHOICES), default="dome", show_default=True,
              help=BACKGROUND_HELP)
@click.option("--light-window", type=click.Choice(["none", "hann", "lanczos"]), default="none", show_default=True,
              help="Window on the DistantLights' SH caps: rings less, a softer and slightly weaker sun.")
@click.option("--sun", "sun", type=click.Choice(["auto", "prt", "sharp"]), default="auto", show_default=True,
              help="DistantLights' direct term: sharp (shadow map, the sky and the bounce stay PRT), prt (the "
                   "disk in SH), or auto: sharp for angle <= 30 degrees (docs/lights.md: measured).")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary of what was written on stdout.")
@common_options
def render_command(stage, output, camera, width, height, frames, time_code, method, shading, bounces, lobe, msaa,
                   aov, reference_image, exposure, tone, background, light_window, sun, as_json, report) -> None:
    """Render STAGE offscreen with transfer-texture PRT."""
    from prtusd.render.engine import RenderSettings, parse_frames, render_to_files

    settings = RenderSettings(width=width, height=height, camera=camera, method=method, shading=shading,
                              bounces=bounces, lobe=lobe, frames=parse_frames(frames) if frames else None,
                              time=time_code, msaa=msaa, aov=aov, exposure=exposure, tone=tone, background=background,
                              light_window=light_window, sun=sun, reference=reference_image)
    started = time.perf_counter()
    written = render_to_files(stage, output, settings, report=report)
    if as_json:
        from prtusd.tools.summaries import render_summary

        emit_json(render_summary(stage, settings, written, time.perf_counter() - started, report.warnings))
    elif not report.quiet:
        for path in written.files:
            click.echo(f"wrote {path}", err=True)


@main.command("view")
@stage_argument
@camera_options
@time_option
@click.option("--method", type=click.Choice(METHOD_NAMES), default="diffuse", show_default=True,
              help="Shading method at start (keys 1 to 4 switch it in the window).")
@click.option("--shading", type=click.Choice(SHADINGS), default="fragment", show_default=True,
              help="Per fragment or per vertex at start (key V switches).")
@click.option("--bounces", type=click.IntRange(0, 1), default=0, show_default=True,
              help="One bounce from the inter-reflection textures at start (key B switches).")
@click.option("--headless", "frames", type=click.IntRange(1, 100000), default=None, metavar="N",
              help="No window: render N frames offscreen (EGL), frame i after the i-th line of --script.")
@click.option("--script", type=click.Path(exists=True, dir_okay=False, path_type=str), default=None,
              help="View commands, one per frame (orbit YAW PITCH, pan DX DY, dolly F, camera PATH|next, "
                   "dome DEG, method M, shading S, bounces B, aov color|ao|bands|stale|charts|density, reset; "
                   "# comments).")
@click.option("-o", "--output", "output", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="With --headless: write the last frame (.exr linear, .png sRGB).")
@click.option("--json", "as_json", is_flag=True, help="With --headless: frame times and the final camera as JSON.")
@common_options
def view_command(stage, camera, width, height, time_code, method, shading, bounces, frames, script, output,
                 as_json, report) -> None:
    """Look at STAGE in a window: orbit (left drag), pan (right drag), dolly (wheel), stage cameras (C),
    the dome turned live (arrow keys), method/shading/bounces by key; the frame time in the title.

    Without a display, --headless N drives the same loop offscreen, for tests and scripts.
    """
    from prtusd.render.engine import RenderSettings
    from prtusd.render.viewer import Viewer, run_headless
    from prtusd.store.images import file_color, write_image

    settings = RenderSettings(width=width, height=height, camera=camera, method=method, shading=shading,
                              bounces=bounces, time=time_code)
    if frames is None:
        if script or output or as_json:
            raise PrtError("--script, -o and --json go with --headless N (the window takes keys and the mouse)")
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise PrtError("no display to open a window on (DISPLAY is not set); use --headless N to drive "
                           "the viewer offscreen")
        from prtusd.render.window import run_window

        run_window(stage, settings, report)
        return
    lines = open(script).read().splitlines() if script else []
    with Viewer(stage, settings, report) as viewer:
        last = run_headless(viewer, frames, lines)
        if output is not None:
            aov = viewer.settings.aov
            write_image(output, file_color(last.color, "dome") if aov == "color" else last.aovs[aov], aov)
        if as_json:
            emit_json({"format": "prtusd.view/1", "frames": frames, "frameMs": viewer.frame_ms,
                       "eye": viewer.orbit.eye.tolist(), "target": viewer.orbit.target.tolist(),
                       "method": viewer.settings.method, "domeTurn": viewer.turn,
                       "output": os.path.abspath(output) if output else None, "warnings": report.warnings})


# ----------------------------------------------------------------- reference

@main.command("reference")
@stage_argument
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False, path_type=str),
              help="Image to write: .exr (linear float) or .png (8-bit sRGB).")
@camera_options
@time_option
@click.option("--spp", type=click.IntRange(1, 1 << 20), default=64, show_default=True,
              help="Paths per pixel (stratified over the pixel, box-filtered).")
@click.option("--bounces", type=click.IntRange(0, 1), default=0, show_default=True,
              help="0: direct lighting; 1: plus exactly one bounce (what the T1 texture models).")
@click.option("--seed", type=int, default=0, show_default=True, help="Sampling seed.")
@click.option("--jobs", type=click.IntRange(0, 1024), default=0, show_default=True,
              help="Worker threads; 0 uses every core. The image does not depend on it.")
@click.option("--exposure", type=float, default=0.0, show_default=True, help="Stops applied to PNG output.")
@click.option("--background", type=click.Choice(BACKGROUND_CHOICES), default="dome", show_default=True,
              help=BACKGROUND_HELP)
@click.option("--model", type=click.Choice(["full", "diffuse"]), default="full", show_default=True,
              help="full: the shading of render --method tp/tpfl (Fresnel, glossy lobe); diffuse: every "
                   "material as Lambertian albedo/π, the reference of render --method diffuse.")
@click.option("--lobe", type=click.Choice(["ggx", "phong"]), default="ggx", show_default=True,
              help="Glossy lobe of --model full: ggx is UsdPreviewSurface's GGX microfacet specular (exact, "
                   "visible-normal sampling); phong the normalized cosⁿ lobe about r, for comparison.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary of what was written on stdout.")
@common_options
def reference_command(stage, output, camera, width, height, time_code, spp, bounces, seed, jobs, exposure,
                      background, model, lobe, as_json, report) -> None:
    """Render STAGE by Monte Carlo with Embree: the ground truth PRT is compared with."""
    from prtusd.reference import ReferenceSettings, render
    from prtusd.store.images import check_output, write_image

    check_output(output, 1)
    settings = ReferenceSettings(width=width, height=height, camera=camera, spp=spp, bounces=bounces, seed=seed,
                                 jobs=jobs, time=time_code, background=background, model=model, lobe=lobe)
    started = time.perf_counter()
    result = render(stage, settings, report=report)
    path = write_image(output, result.file_image(), "color", exposure)
    if as_json:
        from prtusd.tools.summaries import reference_summary

        emit_json(reference_summary(stage, settings, path, result, time.perf_counter() - started, exposure,
                                    report.warnings))
    elif not report.quiet:
        click.echo(f"wrote {path} ({result.color.shape[1]}x{result.color.shape[0]}, {spp} spp, "
                   f"{result.samples_per_second / 1e3:.0f} k samples/s)", err=True)


@main.command("diff")
@click.argument("image_a", type=click.Path(dir_okay=False, path_type=str))
@click.argument("image_b", type=click.Path(dir_okay=False, path_type=str))
@click.option("--fail", type=float, default=1e-6, show_default=True,
              help="A pixel fails when a channel's absolute error exceeds this.")
@click.option("--fail-percent", type=float, default=0.0, show_default=True,
              help="Percentage of failing pixels tolerated before the comparison fails.")
@click.option("--warn", type=float, default=1e-6, show_default=True,
              help="A pixel warns when a channel's absolute error exceeds this.")
@click.option("-o", "--output", "diff_image", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="Write the FLIP error map here (.png coloured, .exr raw).")
@click.option("--contact-sheet", "sheet", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="Write a PNG with IMAGE_A, IMAGE_B and the error map side by side, labelled with the figures "
                   "(needs matplotlib: prtusd[plot]).")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON on stdout.")
@common_options
def diff_command(image_a, image_b, fail, fail_percent, warn, diff_image, sheet, as_json, report) -> None:
    """Compare IMAGE_A (test) with IMAGE_B (reference); exit 1 above the thresholds."""
    from prtusd.tools import contact, metrics

    result = metrics.compare(image_a, image_b, fail=fail, fail_percent=fail_percent, warn=warn)
    if diff_image:
        metrics.write_diff_image(diff_image, result)
    if sheet:
        contact.write_contact_sheet(sheet, image_a, image_b, result)
    if as_json:
        emit_json({**result.summary(), "contactSheet": os.path.abspath(sheet) if sheet else None})
    else:
        click.echo(result.describe())
    if result.warned() and result.passed():
        report.warn(f"{result.n_warn} pixels differ by more than {warn:g}")
    if not result.passed():
        sys.exit(1)


@main.command("inspect")
@stage_argument
@time_option
@click.option("--json", "as_json", is_flag=True,
              help="Print the whole document as JSON on stdout instead of the table.")
@click.option("--thumbnails", "thumbnails", default=None, metavar="DIR",
              type=click.Path(file_okay=False, dir_okay=True),
              help="Also write per baked prim its AO map and UV chart layout as PNGs into DIR "
                   "(the JSON names them).")
@common_options
def inspect_command(stage, time_code, as_json, thumbnails, report) -> None:
    """Show what STAGE holds and the state of its PRT data.

    Lists every mesh (triangles, materials, UV primvar, transfer texture with
    its size, bands, channels, bytes and state: fresh, stale, missing or
    unbaked), the lights and cameras, and the byte totals. Exit 0 whatever
    the state: use `prtusd check` to fail on stale data.
    """
    from prtusd.tools import inspect_table, inspection
    from prtusd.tools import thumbnails as thumbs

    doc = inspection.inspect_stage(stage, time=time_code, report=report)
    if thumbnails is not None:
        thumbs.write_thumbnails(stage, doc, thumbnails, time=time_code, report=report)
    if as_json:
        emit_json(doc)
    else:
        click.echo(inspect_table.format_table(doc))


@main.command("check")
@stage_argument
@click.option("--json", "as_json", is_flag=True, help="Print the findings as JSON on stdout.")
@common_options
def check_command(stage, as_json, report) -> None:
    """Validate STAGE with USD's validators and prtusd's (and USD's usdz package validators when STAGE
    is or uses a .usdz).

    Prints one line per finding, `ERROR|WARNING <prim path>: <message>
    [<validator>]`, then a summary. Exit 0 when there is no error (warnings
    allowed), 1 when there is one, 2 when STAGE cannot be read.
    """
    from prtusd.tools import check

    result = check.check_stage(stage, report=report)
    if as_json:
        emit_json(result.to_dict())
    else:
        for line in result.lines():
            click.echo(line)
        click.echo(result.summary())
    sys.exit(result.exit_code)


# ----------------------------------------------------------------- bench

def _list_of(kind):
    """A click callback turning ``"16,64,256"`` into a tuple of ``kind``."""
    def parse(ctx, param, value):
        try:
            items = tuple(kind(v.strip()) for v in value.split(",") if v.strip())
        except ValueError:
            raise click.BadParameter(f"expected a comma-separated list, got {value!r}") from None
        if not items:
            raise click.BadParameter("needs at least one value")
        return items
    return parse


@main.command("bench")
@stage_argument
@click.option("-o", "--output", "output", required=True, type=click.Path(file_okay=False, path_type=str),
              help="Folder for results.csv, results.md, pareto.png, the bakes and the cached reference frames; "
                   "rows already in its results.csv are kept and skipped.")
@click.option("--samples", default="16,64,256", show_default=True, callback=_list_of(int), help="Rays per texel.")
@click.option("--bands", default="2,3,5", show_default=True, callback=_list_of(int), help="SH bands (at most 8).")
@click.option("--resolution", default="128,256,512", show_default=True, callback=_list_of(int), help="Texture sizes.")
@click.option("--precision", default="half,float", show_default=True, callback=_list_of(str), help="Precisions.")
@click.option("--methods", default=",".join((*METHOD_NAMES, "tpfl-phong")), show_default=True, callback=_list_of(str),
              help="Render methods; diffuse is compared with the diffuse reference, tp/tpfl (GGX lobe) with the "
                   "full GGX one, tpfl-phong (tpfl with the Phong lobe) with the full Phong one.")
@click.option("--camera", default=None, help="Camera prim path. Default: the stage's primary camera.")
@click.option("--width", type=click.IntRange(1, 16384), default=None,
              help="Frame width. Default: 320, or from --height and the camera's aspect.")
@click.option("--height", type=click.IntRange(1, 16384), default=None,
              help="Frame height. Default: from the width and the camera's aspect.")
@click.option("--ref-spp", type=click.IntRange(1, 1 << 20), default=256, show_default=True,
              help="Paths per pixel of the reference frames (rendered once per view, cached in the folder).")
@click.option("--converged-samples", type=click.IntRange(1, 1 << 20), default=None,
              help="Rays per texel of the converged bakes the sampling error is measured against. "
                   "Default: 16 × the largest --samples.")
@click.option("--grid", is_flag=True, help="Every combination instead of one factor at a time around "
                                          "samples 64, bands 5, resolution 256, half.")
@click.option("--jobs", type=click.IntRange(0, 1024), default=0, show_default=True, help="Threads; 0: all.")
@click.option("--contact-sheet", "contact_sheet", default=None, type=click.Path(dir_okay=False),
              help="Also write a PNG with, per row of the table, the frame, the reference and the FLIP error map "
                   "side by side, labelled with the row's figures (needs matplotlib: prtusd[plot]).")
@common_options
def bench_command(stage, output, samples, bands, resolution, precision, methods, camera, width, height, ref_spp,
                  converged_samples, grid, jobs, contact_sheet, report) -> None:
    """Measure error against bake time and texture bytes over a sweep of bake settings."""
    from prtusd.tools import bench

    settings = bench.BenchSettings(samples=samples, bands=bands, resolution=resolution, precision=precision,
                                   methods=methods, camera=camera, width=width, height=height, ref_spp=ref_spp,
                                   grid=grid, jobs=jobs, converged_samples=converged_samples)
    result = bench.run_bench(stage, output, settings, report=report, contact_sheet=contact_sheet)
    if not report.quiet:
        click.echo(result.describe(), err=True)
