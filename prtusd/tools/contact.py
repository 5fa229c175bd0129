"""Contact sheets: a frame, its reference and their error map side by side, labelled with the figures.

``prtusd diff A B --contact-sheet SHEET.png`` writes one: three panels of the
same size, ``A`` (test) and ``B`` (reference) as displayed (linear radiance
clipped to [0, 1] and sRGB-encoded; a PNG is shown as stored) and the FLIP
error map (magma, :func:`prtusd.tools.metrics.magma`), each titled, with the
comparison's figures (relative RMSE, PSNR, mean FLIP, failing pixels) under
them. Drawn with matplotlib (``pip install prtusd[plot]``), the one optional
dependency that draws text; without it the sheet is refused in one line.
"""

from __future__ import annotations

import math
import os

import numpy as np

from prtusd.core.errors import PrtError
from prtusd.core.output import atomic_output
from prtusd.shmath.color import srgb_encode
from prtusd.store.images import read_image
from prtusd.tools.metrics import Comparison, magma


def _display(path: str) -> np.ndarray:
    image = np.asarray(read_image(path), np.float64)
    rgb = image[..., :3] if image.shape[-1] >= 3 else np.repeat(image[..., :1], 3, axis=-1)
    if path.lower().endswith(".png"):
        return np.clip(rgb, 0.0, 1.0)
    return srgb_encode(np.clip(rgb, 0.0, 1.0))


def figures(comparison: Comparison) -> str:
    """The figures line under the panels."""
    psnr = "∞" if not math.isfinite(comparison.psnr) else f"{comparison.psnr:.2f} dB"
    return (f"relative RMSE {comparison.relative_rmse:.3%}   PSNR {psnr}   FLIP {comparison.flip:.4f}   "
            f"{comparison.n_fail} pixels ({comparison.fail_share:.3g}%) over {comparison.fail:g}   "
            f"{'PASS' if comparison.passed() else 'FAIL'}")


def write_contact_sheet(path: str, test: str, reference: str, comparison: Comparison) -> str:
    """Write the sheet (module docs) atomically; returns ``path``."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise PrtError("--contact-sheet draws with matplotlib: pip install prtusd[plot]") from None
    panels = [(os.path.basename(test) + " (test)", _display(test)),
              (os.path.basename(reference) + " (reference)", _display(reference)),
              ("FLIP error", magma(comparison.flip_map))]
    h, w = panels[0][1].shape[:2]
    scale = max(1.0, 320.0 / w)
    fig, axes = plt.subplots(1, 3, figsize=(3 * w * scale / 100 + 0.4, h * scale / 100 + 0.9), dpi=100)
    for ax, (title, image) in zip(axes, panels):
        ax.imshow(np.clip(image, 0.0, 1.0), interpolation="nearest")
        ax.set_title(title, fontsize=9)
        ax.set_axis_off()
    fig.text(0.5, 0.02, figures(comparison), ha="center", fontsize=8)
    fig.subplots_adjust(left=0.01, right=0.99, top=0.88, bottom=0.12, wspace=0.03)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
