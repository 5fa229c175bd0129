"""Atomic outputs: write to a temporary name beside the target, then rename.

A failed run leaves nothing half-written: :func:`atomic_output` removes the
temporary file when the body raises, and :class:`OutputSet` commits several
files together (textures and the layer that references them) only when all
of them were written, renaming them in the order they were asked for.

A temporary is ``.<name>.tmp<pid><suffix>`` beside its target. A process
that is killed leaves its temporaries behind; :func:`remove_stale_temporaries`
removes those of processes that are no longer running (a bake calls it once
it has committed).
"""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path

from prtusd.core.errors import PrtError


def _temp_name(final: Path) -> Path:
    # Keep the extension last: OpenImageIO and USD pick the format from it.
    return final.with_name(f".{final.stem}.tmp{os.getpid()}{final.suffix}")


_TEMP = re.compile(r"^\.(?P<stem>.+)\.tmp(?P<pid>[0-9]+)(?P<suffix>\.[^.]*)?$")


def _running(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:          # exists, not ours to signal
        return True
    return True


def remove_stale_temporaries(folder: Path, match=None) -> list[Path]:
    """Remove the temporaries in ``folder`` left by processes no longer running; returns them.

    ``match(final_name)`` (the name the temporary was for) limits which are
    removed. This process's own temporaries are kept (it may still commit them).
    """
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    for item in sorted(folder.iterdir()):
        m = _TEMP.match(item.name)
        if m is None or not item.is_file() or _running(int(m.group("pid"))):
            continue
        if match is not None and not match(m.group("stem") + (m.group("suffix") or "")):
            continue
        with contextlib.suppress(FileNotFoundError):
            item.unlink()
        removed.append(item)
    return removed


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

    ``path = outputs.temp(final)`` gives a temporary path to write;
    ``retarget(path, final)`` changes where it goes (a name known only once
    it is written, as a content hash), ``drop(path)`` removes it unrenamed
    (its target already holds those bytes); ``commit()`` renames them all in
    the order they were asked for (the caller asks for the layer after its
    textures, so a reader never sees a layer whose textures are missing);
    ``discard()`` removes the temporaries. Use as a context manager: it
    discards on an exception.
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

    def retarget(self, temp: str | os.PathLike, final: str | os.PathLike) -> None:
        """Rename the pending ``temp`` to ``final`` (same folder) at commit instead."""
        temp, final = Path(temp), Path(final)
        if final.parent != temp.parent:
            raise ValueError(f"{final} is not beside its temporary {temp}")
        self._pending = [(t, final if t == temp else f) for t, f in self._pending]

    def drop(self, temp: str | os.PathLike) -> None:
        """Remove the pending ``temp`` now; it is not renamed at commit."""
        temp = Path(temp)
        self._pending = [(t, f) for t, f in self._pending if t != temp]
        with contextlib.suppress(FileNotFoundError):
            temp.unlink()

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
