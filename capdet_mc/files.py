"""The one atomic-write helper: every file capdet-mc writes appears whole or not at all.

A file is written to a hidden temporary name in the same folder (``.<name>.<pid>.tmp``), flushed and
fsync'ed, then renamed over the final name (atomic on POSIX), and the folder is fsync'ed. A writer
killed at any moment leaves the previous file intact and, at worst, a hidden temporary that every
reader ignores (the campaign runner also removes those of dead writers).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def fsync_dir(path: Path) -> None:
    """fsync a folder so a rename inside it is durable (best effort where the OS refuses)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Write ``path`` atomically: ``write(fh)`` fills a hidden temporary file that then replaces ``path``."""
    final = Path(path)
    tmp = final.parent / f".{final.name}.{os.getpid()}.tmp"
    try:
        with open(tmp, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(final.parent)
    return final


def atomic_write_bytes(path: str | Path, payload: bytes) -> Path:
    """Write ``payload`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda fh: fh.write(payload))
