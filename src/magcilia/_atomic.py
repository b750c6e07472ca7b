"""Atomic file writing: a crash never leaves a half-written result file."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix); rename it onto ``path`` on success.

    The rename is atomic on POSIX file systems, so readers see either the old file or
    the complete new one. On an exception the temporary file is removed.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=_prefix(target), suffix=target.suffix, dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o644 & ~_umask())
        os.replace(tmp_path, target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _prefix(target: Path) -> str:
    return f".{target.stem}."


def remove_interrupted(path: str | Path) -> list[Path]:
    """Remove the temporary files that interrupted :func:`atomic_path` writes of ``path``
    left beside it (a killed process leaves its temporary file); returns them."""
    target = Path(path)
    stale = sorted(target.parent.glob(f"{_prefix(target)}*{target.suffix}"))
    for leftover in stale:
        leftover.unlink(missing_ok=True)
    return stale


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
