"""Contact sheets: a frame, its reference and their error map side by side, labelled with the figures.

``prtusd diff A B --contact-sheet SHEET.png`` writes one: three panels of the
same size, ``A`` (test) and ``B`` (reference) as displayed (linear radiance
clipped to [0, 1] and sRGB-encoded, :func:`display`; a PNG is shown as
stored) and the FLIP error map (magma, :func:`prtusd.tools.metrics.magma`),
each titled, with the comparison's figures (relative RMSE, PSNR, mean FLIP,
failing pixels) under them. ``prtusd bench --contact-sheet SHEET.png``
writes one row of the same three panels per row of its table
(:func:`prtusd.tools.bench.bench_sheet_rows`), both through
:func:`write_sheet`. Drawn with matplotlib (``pip install prtusd[plot]``);
without it the sheet is refused in one line (:func:`require_matplotlib`,
before anything runs).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.output import atomic_output
from prtusd.shmath.color import srgb_encode
from prtusd.store.images import read_image
from prtusd.tools.metrics import Comparison, magma


def display(rgb: np.ndarray) -> np.ndarray:
    """(H, W, C) linear radiance → (H, W, 3) display values: clipped to [0, 1], sRGB-encoded."""
    rgb = np.asarray(rgb, np.float64)
    rgb = rgb[..., :3] if rgb.shape[-1] >= 3 else np.repeat(rgb[..., :1], 3, axis=-1)
    return srgb_encode(np.clip(rgb, 0.0, 1.0))


def _display(path: str) -> np.ndarray:
    image = np.asarray(read_image(path), np.float64)
    if path.lower().endswith(".png"):
        rgb = image[..., :3] if image.shape[-1] >= 3 else np.repeat(image[..., :1], 3, axis=-1)
        return np.clip(rgb, 0.0, 1.0)
    return display(image)


@dataclass
class SheetRow:
    """One row of a sheet: (title, display image) panels of one size, and the figures line under them."""

    panels: list
    figures: str


def require_matplotlib():
    """``matplotlib.pyplot`` on the Agg backend, or PrtError saying how to get it."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise PrtError("--contact-sheet draws with matplotlib: pip install prtusd[plot]") from None
    return plt


def write_sheet(path: str, rows: list[SheetRow]) -> str:
    """Write the rows' panels side by side, each titled, the figures under each row (atomically); ``path``."""
    plt = require_matplotlib()
    if not rows:
        raise PrtError(f"no frames to put on the contact sheet {path}")
    h, w = rows[0].panels[0][1].shape[:2]
    cols = max(len(r.panels) for r in rows)
    scale = max(1.0, 320.0 / w)
    row_in = h * scale / 100 + 0.9
    fig, axes = plt.subplots(len(rows), cols, figsize=(cols * w * scale / 100 + 0.4, len(rows) * row_in), dpi=100,
                             squeeze=False)
    for r, row in enumerate(rows):
        for c, ax in enumerate(axes[r]):
            ax.set_axis_off()
            if c < len(row.panels):
                title, image = row.panels[c]
                ax.imshow(np.clip(image, 0.0, 1.0), interpolation="nearest")
                ax.set_title(title, fontsize=9)
        axes[r][cols // 2].text(0.5, -0.04, row.figures, transform=axes[r][cols // 2].transAxes, ha="center",
                                va="top", fontsize=8)
    fig.subplots_adjust(left=0.01, right=0.99, top=1.0 - 0.3 / (len(rows) * row_in),
                        bottom=0.6 / (len(rows) * row_in), wspace=0.03, hspace=0.9 / row_in * 1.2)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def figures(comparison: Comparison) -> str:
    """The figures line under the panels."""
    psnr = "∞" if not math.isfinite(comparison.psnr) else f"{comparison.psnr:.2f} dB"
    return (f"relative RMSE {comparison.relative_rmse:.3%}   PSNR {psnr}   FLIP {comparison.flip:.4f}   "
            f"{comparison.n_fail} pixels ({comparison.fail_share:.3g}%) over {comparison.fail:g}   "
            f"{'PASS' if comparison.passed() else 'FAIL'}")


def write_contact_sheet(path: str, test: str, reference: str, comparison: Comparison) -> str:
    """Write ``diff``'s sheet (module docs) atomically; returns ``path``."""
    require_matplotlib()
    panels = [(os.path.basename(test) + " (test)", _display(test)),
              (os.path.basename(reference) + " (reference)", _display(reference)),
              ("FLIP error", magma(comparison.flip_map))]
    return write_sheet(path, [SheetRow(panels, figures(comparison))])
