"""Atomic file writes: a reader (or a resumed run) sees the old file or the new one, never half of one.

Every output the library writes (renders, ARMs, G-buffers, ONNX models,
videos, batch outputs, training checkpoints, on-disk caches) goes through
:func:`atomic_write`: the data goes to a temporary file in the destination's
folder, is flushed to disk, and is then renamed over the destination
(``os.replace`` is atomic on POSIX and Windows within one file system). The
temporary is removed when the block raises (a full disk, Ctrl-C) and, while a
block runs in the main thread, on SIGTERM too (the signal becomes
``SystemExit(143)`` so the clean-up runs, then the process exits as it would
have). A process killed at any moment, SIGKILL included, leaves at most a
stray ``.*.tmp-*`` file, which :func:`clean_temporaries` removes.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["atomic_write", "clean_temporaries", "temporary_path", "commit", "terminate_cleanly"]

_TMP_MARK = ".tmp-"


def temporary_path(path: str | os.PathLike[str]) -> Path:
    """A fresh temporary name beside ``path``, keeping its suffix (``.a.tmp-PID-HEX.png``)."""
    dest = Path(path)
    return dest.with_name(f".{dest.stem}{_TMP_MARK}{os.getpid()}-{secrets.token_hex(4)}{dest.suffix}")


def commit(tmp: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """fsync ``tmp`` and rename it over ``path`` (the last step of an atomic write)."""
    tmp = Path(tmp)
    if not tmp.exists():
        raise FileNotFoundError(f"{tmp}: the writer wrote nothing to the temporary path")
    with open(tmp, "rb+") as fh:  # the data must be on disk before the rename is
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return Path(path)


_depth = 0
_depth_lock = threading.Lock()


def _raise_terminated(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


@contextlib.contextmanager
def terminate_cleanly() -> Iterator[None]:
    """While the block runs (main thread only), SIGTERM raises ``SystemExit(143)`` so ``finally`` blocks run.

    Only a default SIGTERM disposition is replaced (a server's or a pool's own
    handler is left alone), and it is restored when the outermost block ends.
    """
    global _depth
    install = False
    previous: Any = None
    if threading.current_thread() is threading.main_thread():
        with _depth_lock:
            if _depth == 0 and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
                previous = signal.signal(signal.SIGTERM, _raise_terminated)
                install = True
            _depth += 1
        try:
            yield
        finally:
            with _depth_lock:
                _depth -= 1
                if install:
                    signal.signal(signal.SIGTERM, previous)
    else:
        yield


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path`` atomically.

    The temporary file keeps ``path``'s suffix (so writers that dispatch on it,
    PIL or ``numpy.savez``, behave), lives in the same folder (so the rename
    never crosses file systems), and is removed if the block raises, is
    interrupted (SIGINT) or terminated (SIGTERM, in the main thread).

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
    tmp = temporary_path(dest)
    with terminate_cleanly():
        try:
            yield tmp
            commit(tmp, dest)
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
