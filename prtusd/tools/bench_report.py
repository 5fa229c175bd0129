"""The figures and the report of ``prtusd bench``: frame errors, Pareto fronts, ``results.md``, ``pareto.png``.

:func:`frame_errors` measures a PRT frame against the reference frame over
the pixels geometry covers fully in both (alpha 1): ``rmse``,
``rmse_debiased`` (the reference's noise removed), ``rel_rmse``, ``psnr``
(peak 1, linear radiance), ``flip`` (HDR-FLIP, :func:`prtusd.tools.metrics.flip`,
the images made equal outside those pixels) and ``ref_noise``;
:func:`masked_rmse` compares two PRT frames (the ``rmse_converged`` column).
:mod:`prtusd.tools.bench` documents each column. From the rows of
``results.csv`` (:mod:`prtusd.tools.bench_plan`): :func:`pareto_front` (no
other point is as cheap and as accurate, one of them strictly),
:func:`sample_slopes` (log error against log samples, −0.5 being 1/√N),
:func:`precision_differences` (half against float twins);
:func:`write_markdown` writes ``results.md`` (:func:`markdown_table` with
the fronts marked, :func:`markdown_trends`) and :func:`write_plot`
``pareto.png`` (RMSE against bake time and texture bytes per method), or
nothing when matplotlib, an optional dependency, is missing.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.version import __version__
from prtusd.store.images import read_image
from prtusd.tools import metrics
from prtusd.tools.bench_plan import FACTORS, reference_key, unique

# ----------------------------------------------------------------- error figures

def frame_errors(test: np.ndarray, reference: np.ndarray, alpha_ref: np.ndarray,
                 stderr: np.ndarray | None = None) -> dict:
    """Error figures of a PRT frame against a reference (module docs).

    Parameters
    ----------
    test : (H, W, 4) float
        PRT frame, linear RGB and coverage alpha.
    reference : (H, W, 3) float
        Reference radiance.
    alpha_ref : (H, W) float
        Reference coverage.
    stderr : (H, W, 3) float, optional
        Reference standard error per pixel (0 when omitted).

    Returns
    -------
    dict
        ``rmse, rmse_debiased, rel_rmse, psnr, flip, ref_noise, pixels``.
    """
    test = np.asarray(test, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)[..., :3]
    mask = (np.asarray(alpha_ref) == 1.0) & (test[..., 3] == 1.0)
    if not mask.any():
        raise PrtError("no pixel is covered by geometry in both the PRT frame and the reference: "
                       "check --camera")
    d = test[..., :3][mask] - ref[mask]
    mse = float(np.mean(d * d))
    noise2 = float(np.mean(np.asarray(stderr, np.float64)[mask] ** 2)) if stderr is not None else 0.0
    ref_ms = float(np.mean(ref[mask] ** 2))
    fmap = flip_map(test, ref, alpha_ref)
    return {
        "rmse": math.sqrt(mse),
        "rmse_debiased": math.sqrt(max(mse - noise2, 0.0)),
        "rel_rmse": math.sqrt(mse / ref_ms) if ref_ms > 0 else math.inf,
        "psnr": math.inf if mse == 0 else -10.0 * math.log10(mse),
        "flip": float(np.mean(fmap[mask])),
        "ref_noise": math.sqrt(noise2),
        "pixels": int(mask.sum()),
    }


def flip_map(test: np.ndarray, reference: np.ndarray, alpha_ref: np.ndarray) -> np.ndarray:
    """(H, W) HDR-FLIP map of ``frame_errors``: the frames made equal outside the pixels both cover fully."""
    test = np.asarray(test, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)[..., :3]
    mask = (np.asarray(alpha_ref) == 1.0) & (test[..., 3] == 1.0)
    inside = np.where(mask[..., None], test[..., :3], ref)
    return metrics.flip(inside.astype(np.float32), ref.astype(np.float32), hdr=True)[1]


def masked_rmse(a: np.ndarray, b: np.ndarray, alpha_ref: np.ndarray) -> float:
    """RMSE of two PRT frames over the pixels both cover fully and the reference covers."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    mask = (np.asarray(alpha_ref) == 1.0) & (a[..., 3] == 1.0) & (b[..., 3] == 1.0)
    d = a[..., :3][mask] - b[..., :3][mask]
    return math.sqrt(float(np.mean(d * d))) if d.size else math.nan


def pareto_front(cost, error) -> np.ndarray:
    """Points no other point beats on both axes.

    Parameters
    ----------
    cost, error : (n,) array_like
        Lower is better on both (NaN points are never on the front).

    Returns
    -------
    (n,) bool
        True where no point has ``cost ≤`` and ``error ≤`` with one of them
        strict.
    """
    c = np.asarray(cost, dtype=np.float64)
    e = np.asarray(error, dtype=np.float64)
    ok = np.isfinite(c) & np.isfinite(e)
    front = np.zeros(len(c), dtype=bool)
    for i in np.flatnonzero(ok):
        others = ok & (c <= c[i]) & (e <= e[i]) & ((c < c[i]) | (e < e[i]))
        front[i] = not others.any()
    return front


# ----------------------------------------------------------------- reports

def sample_slopes(rows: list[dict], column: str = "rmse_converged") -> dict:
    """Least-squares slope of log(``column``) against log(samples), per method.

    Only rows of the samples sweep (the most common bands, resolution and
    precision among rows that vary samples) with a finite, positive figure.
    """
    out = {}
    for method in unique(r["method"] for r in rows):
        groups: dict[tuple, list] = {}
        for r in rows:
            if r["method"] == method and math.isfinite(r[column]) and r[column] > 0:
                groups.setdefault((r["bands"], r["resolution"], r["precision"]), []).append(r)
        groups = {k: v for k, v in groups.items() if len({r["samples"] for r in v}) > 1}
        if not groups:
            continue
        best = max(groups.values(), key=len)
        x = np.log([r["samples"] for r in best])
        y = np.log([r[column] for r in best])
        out[method] = float(np.polyfit(x, y, 1)[0])
    return out


def precision_differences(rows: list[dict], frames_dir: Path | None) -> list[dict]:
    """For each half row with a float twin: RMSE between the two frames and both errors."""
    out = []
    by_key = {(r["samples"], r["bands"], r["resolution"], r["precision"], r["method"]): r for r in rows}
    for r in rows:
        if r["precision"] != "half":
            continue
        twin = by_key.get((r["samples"], r["bands"], r["resolution"], "float", r["method"]))
        if twin is None:
            continue
        diff = math.nan
        if frames_dir is not None:
            a, b = (Path(frames_dir) / f"{x['key']}.{x['method']}.exr" for x in (r, twin))
            if a.is_file() and b.is_file():
                fa, fb = read_image(a), read_image(b)
                both = (fa[..., 3] == 1.0) & (fb[..., 3] == 1.0)
                d = fa[..., :3][both].astype(np.float64) - fb[..., :3][both]
                diff = math.sqrt(float(np.mean(d * d))) if d.size else math.nan
        out.append({"half": r, "float": twin, "frame_rmse": diff})
    return out


def _fmt(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float):
        if math.isinf(value):
            return "∞"
        return f"{value:.{digits}g}"
    return str(value)


def markdown_table(rows: list[dict]) -> str:
    """The results as a Markdown table, Pareto fronts (per method) marked."""
    fronts = {}
    for method in unique(r["method"] for r in rows):
        idx = [i for i, r in enumerate(rows) if r["method"] == method]
        for axis in ("bake_s", "texture_bytes"):
            f = pareto_front([rows[i][axis] for i in idx], [rows[i]["rmse"] for i in idx])
            for i, on in zip(idx, f):
                fronts.setdefault(i, []).append(on)
    head = ("| samples | bands | res | precision | method | bake s | Mrays/s | texture MB | FPS | RMSE | "
            "RMSE − noise | rel. RMSE | PSNR dB | FLIP | RMSE vs converged | Pareto |")
    lines = [head, "|" + "---:|" * 4 + ":---|" + "---:|" * 10 + ":---:|"]
    for i, r in enumerate(rows):
        marks = fronts.get(i, [False, False])
        pareto = " ".join(m for m, on in zip(("t", "b"), marks) if on)
        lines.append("| " + " | ".join([
            str(r["samples"]), str(r["bands"]), str(r["resolution"]), r["precision"], r["method"],
            _fmt(r["bake_s"], 3), _fmt(r["rays_per_s"] / 1e6, 3), _fmt(r["texture_bytes"] / 2 ** 20, 3),
            _fmt(r["render_fps"], 3), _fmt(r["rmse"], 5), _fmt(r["rmse_debiased"]), _fmt(r["rel_rmse"], 3),
            _fmt(r["psnr"], 3), _fmt(r["flip"], 3), _fmt(r["rmse_converged"]), pareto]) + " |")
    return "\n".join(lines)


def markdown_trends(rows: list[dict], frames_dir: Path | None = None) -> str:
    """Sampling slopes, half against float, and the reference noise, as Markdown bullets."""
    lines = []
    noise = {}
    for r in rows:
        noise.setdefault(reference_key(r["method"]), r["ref_noise"])
    if noise:
        lines.append("- Reference noise (RMS of the per-pixel standard error): "
                     + ", ".join(f"{m} {_fmt(v, 3)}" for m, v in noise.items()) + ".")
    for column, what in (("rmse_converged", "sampling error (against the converged bake)"),
                         ("rmse_debiased", "error against the reference, noise removed")):
        slopes = sample_slopes(rows, column)
        if slopes:
            lines.append(f"- Slope of log {what} over log samples: "
                         + ", ".join(f"{m} {s:+.2f}" for m, s in slopes.items())
                         + " (−0.5 is 1/√N).")
    for p in precision_differences(rows, frames_dir):
        h, f = p["half"], p["float"]
        lines.append(f"- half vs float at {h['key'].rsplit('-', 1)[0]} {h['method']}: frames differ by RMSE "
                     f"{_fmt(p['frame_rmse'], 3)}; error against the reference {_fmt(h['rmse'])} (half) vs "
                     f"{_fmt(f['rmse'])} (float); texture bytes {h['texture_bytes']} vs {f['texture_bytes']}.")
    return "\n".join(lines)


def write_markdown(path: str | Path, rows: list[dict], meta: dict) -> Path:
    """``results.md``: what was measured, the table, the trends."""
    path = Path(path)
    c = meta.get("centre", {})
    size = f"{rows[0]['width']}×{rows[0]['height']}" if rows else "–"
    text = [f"# prtusd bench: {meta.get('stage', '')}", "",
            f"View `{meta.get('view', '')}`: {meta.get('camera', '')}, {size} px; reference "
            f"{meta.get('ref_spp', '')} spp; "
            + ("full grid" if meta.get("grid") else
               f"one factor at a time around samples {c.get('samples')}, bands {c.get('bands')}, "
               f"resolution {c.get('resolution')}, {c.get('precision')}")
            + f"; converged bakes {meta.get('converged_samples', '')} samples; prtusd {__version__}.", "",
            "Errors over pixels covered fully in both frames, linear radiance. Pareto: on the front of "
            "RMSE against bake time (t) / texture bytes (b), per method.", "",
            markdown_table(rows), "", markdown_trends(rows, meta.get("frames_dir")), ""]
    path.write_text("\n".join(text))
    return path


def _short_labels(rows: list[dict]) -> list[str]:
    """Each row's setting as the factors that differ from the most common value ("centre" if none)."""
    names = {"samples": "s", "bands": "b", "resolution": "r", "precision": ""}
    common = {}
    for f in FACTORS:
        values = [r[f] for r in rows]
        common[f] = max(set(values), key=values.count) if values else None
    out = []
    for r in rows:
        parts = [f"{names[f]}{r[f]}" for f in FACTORS if r[f] != common[f]]
        out.append(" ".join(parts) or "centre")
    return out


def write_plot(path: str | Path, rows: list[dict]) -> bool:
    """``pareto.png``: RMSE against bake time and texture bytes, a curve per method, fronts marked.

    Each method's points are drawn hollow, its Pareto front filled and joined by a step line;
    the front's points are labelled with what differs from the most common setting. Returns
    False (and writes nothing) when matplotlib is not installed.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    noise = [r["ref_noise"] for r in rows if math.isfinite(r["ref_noise"])]
    labels = _short_labels(rows)
    markers = "os^Dv"
    for ax, axis, label in ((axes[0], "bake_s", "bake time (s)"), (axes[1], "texture_bytes", "texture bytes")):
        for n, method in enumerate(unique(r["method"] for r in rows)):
            idx = [i for i, r in enumerate(rows) if r["method"] == method and math.isfinite(r["rmse"])]
            if not idx:
                continue
            x = np.array([float(rows[i][axis]) for i in idx])
            y = np.array([rows[i]["rmse"] for i in idx])
            colour, marker = f"C{n}", markers[n % len(markers)]
            front = pareto_front(x, y)
            ax.scatter(x[~front], y[~front], marker=marker, facecolors="none", edgecolors=colour, s=30)
            order = np.argsort(x[front])
            ax.step(x[front][order], y[front][order], where="post", color=colour, lw=1.2, marker=marker, ms=6,
                    label=f"{method}: Pareto front (filled)")
            for i, on in zip(idx, front):
                if on:
                    ax.annotate(labels[i], (float(rows[i][axis]), rows[i]["rmse"]), fontsize=7, color=colour,
                                xytext=(4, -10 if n % 2 else 4), textcoords="offset points")
        if noise:
            ax.axhline(max(noise), color="grey", ls="--", lw=0.8, label="reference noise")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("RMSE against the reference")
        ax.grid(True, which="both", alpha=0.3)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=8)
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
    return True
