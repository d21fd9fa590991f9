"""Atomic file writes: a reader (or a resumed run) sees the old file or the new one, never half of one.

Long jobs (batch rendering, training checkpoints, on-disk caches) write through
:func:`atomic_write`: the data goes to a temporary file in the destination's
folder, is flushed to disk, and is then renamed over the destination
(``os.replace`` is atomic on POSIX and Windows within one file system). A
process killed at any moment, SIGKILL included, leaves at most a stray
``.*.tmp-*`` file, which :func:`clean_temporaries` removes.
"""
from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_write", "clean_temporaries"]

_TMP_MARK = ".tmp-"


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path`` atomically.

    The temporary file keeps ``path``'s suffix (so writers that dispatch on it,
    PIL or ``numpy.savez``, behave), lives in the same folder (so the rename
    never crosses file systems), and is removed if the block raises.

    Example:
        >>> import tempfile, pathlib
        >>> out = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
        >>> with atomic_write(out) as tmp:
        ...     _ = tmp.write_text("done")
        >>> out.read_text()
        'done'
    """
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.stem}{_TMP_MARK}{os.getpid()}-{secrets.token_hex(4)}{dest.suffix}")
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"{tmp}: the block wrote nothing to the temporary path")
        with open(tmp, "rb+") as fh:  # the data must be on disk before the rename is
            os.fsync(fh.fileno())
        os.replace(tmp, dest)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def clean_temporaries(folder: str | os.PathLike[str]) -> int:
    """Remove the temporaries that killed writers left under ``folder``; returns how many."""
    n = 0
    for p in Path(folder).rglob(f".*{_TMP_MARK}*"):
        if p.is_file():
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
                n += 1
    return n
