"""Atomic outputs: write to a temporary name beside the target, then rename.

A failed run leaves nothing half-written: :func:`atomic_output` removes the
temporary file when the body raises, and :class:`OutputSet` commits several
files together (textures and the layer that references them) only when all
of them were written.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from prtusd.core.errors import PrtError


def _temp_name(final: Path) -> Path:
    # Keep the extension last: OpenImageIO and USD pick the format from it.
    return final.with_name(f".{final.stem}.tmp{os.getpid()}{final.suffix}")


def ensure_writable_dir(folder: Path) -> None:
    """Create ``folder`` if needed; PrtError when it cannot be written."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PrtError(f"cannot create output folder {folder}: {exc.strerror}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PrtError(f"output folder {folder} is not writable")


@contextlib.contextmanager
def atomic_output(final: str | os.PathLike):
    """Yield a temporary path; rename it to ``final`` when the body succeeds."""
    final = Path(final)
    ensure_writable_dir(final.parent)
    tmp = _temp_name(final)
    try:
        yield tmp
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            tmp.unlink()


class OutputSet:
    """Several outputs that appear together or not at all.

    ``path = outputs.temp(final)`` gives a temporary path to write; ``commit()``
    renames them all (the layer last, so a reader never sees a layer whose
    textures are missing); ``discard()`` removes the temporaries. Use as a
    context manager: it discards on an exception.
    """

    def __init__(self) -> None:
        self._pending: list[tuple[Path, Path]] = []
        self._made: list[Path] = []

    def temp(self, final: str | os.PathLike) -> Path:
        final = Path(final)
        missing = [p for p in [final.parent, *final.parent.parents] if not p.exists()]
        ensure_writable_dir(final.parent)
        self._made.extend(reversed(missing))
        tmp = _temp_name(final)
        self._pending.append((tmp, final))
        return tmp

    def commit(self) -> None:
        for tmp, final in self._pending:
            os.replace(tmp, final)
        self._pending.clear()
        self._made.clear()

    def discard(self) -> None:
        for tmp, _ in self._pending:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        self._pending.clear()
        # Folders this set created and that stayed empty go too.
        for folder in reversed(self._made):
            with contextlib.suppress(OSError):
                folder.rmdir()
        self._made.clear()

    def __enter__(self) -> "OutputSet":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.discard()
