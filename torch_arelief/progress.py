"""Progress lines for the command line: each step that runs longer than a second says so.

The first render of a large mesh spends most of its time in the curvature; a
command that sits silent for tens of seconds looks hung. :class:`Progress`
prints ``arelief: curvature (48,000 vertices) ...`` on stderr once a step has run
for :data:`torch_arelief.defaults.PROGRESS_AFTER` seconds, and completes the
line with the step's time when it ends. It writes only to a terminal (a pipe, a
log file or a test's captured stderr sees nothing) and never for quick steps.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Iterator
from typing import IO, Any

from . import defaults

__all__ = ["Progress"]


class Progress:
    """Announce slow steps on a terminal.

    Args:
        stream: where lines go (default ``sys.stderr``).
        after: seconds a step runs before its line is printed.
        enabled: ``None``: only when ``stream`` is a terminal; ``True`` / ``False`` force it.
        prefix: the start of each line.

    Example:
        >>> import io
        >>> out = io.StringIO()
        >>> p = Progress(out, after=0.0, enabled=True)
        >>> with p.step("loading"):
        ...     pass
        >>> out.getvalue().startswith("arelief: loading ...")
        True
    """

    def __init__(
        self,
        stream: IO[str] | None = None,
        *,
        after: float = defaults.PROGRESS_AFTER,
        enabled: bool | None = None,
        prefix: str = "arelief",
    ) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.after = float(after)
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty()) if callable(isatty) else False
        self.enabled = enabled
        self.prefix = prefix

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed terminal must not fail the render
            pass

    @contextlib.contextmanager
    def step(self, what: str) -> Iterator[None]:
        """Time the block; print ``PREFIX: WHAT ...`` once it has run ``after`` seconds, then its time."""
        if not self.enabled:
            yield
            return
        lock = threading.Lock()
        state = {"shown": False, "done": False}
        t0 = time.perf_counter()

        def announce() -> None:
            with lock:
                if not state["done"]:
                    state["shown"] = True
                    self._write(f"{self.prefix}: {what} ...")

        timer: Any = None
        if self.after <= 0:
            announce()
        else:
            timer = threading.Timer(self.after, announce)
            timer.daemon = True
            timer.start()
        try:
            yield
        finally:
            if timer is not None:
                timer.cancel()
            with lock:
                state["done"] = True
                if state["shown"]:
                    self._write(f" {time.perf_counter() - t0:.1f} s\n")
