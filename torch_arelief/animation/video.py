"""Writing animations: MP4 (imageio + imageio-ffmpeg, whose wheel ships ffmpeg), GIF, or PNG frames.

The output is checked before any rendering starts (:func:`check_output`):
unknown extension, missing encoder, unwritable folder are typed errors then,
not after minutes of rendering. Files are written atomically: a video goes to
a temporary file beside the target and is renamed when complete; a frames
folder gets one PNG per frame, each renamed into place, so an interrupted run
leaves only whole frames and can resume.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..atomic import atomic_write, commit, temporary_path
from ..checks import check_positive, require
from ..errors import VideoError

__all__ = ["VIDEO_FORMATS", "check_output", "VideoWriter", "to_uint8"]

#: Output kinds by extension; a path ending in "/" (or an existing folder) is a frames folder.
VIDEO_FORMATS = {".mp4": "mp4", ".gif": "gif"}


def check_output(path: Any) -> tuple[Path, str]:
    """The output path and its kind (``"mp4"``, ``"gif"`` or ``"frames"``), checked for writing.

    Raises:
        VideoError: unknown extension, or the folder cannot be created or written.
        MissingDependencyError: imageio / imageio-ffmpeg missing (extra ``video``).
    """
    text = str(path)
    p = Path(text)
    if text.endswith(("/", os.sep)) or p.is_dir() or p.suffix == "":
        kind = "frames"
        folder = p
    else:
        kind = VIDEO_FORMATS.get(p.suffix.lower(), "")
        if not kind:
            raise VideoError(
                f"{p}: unknown video format {p.suffix!r}: expected one of "
                f"{', '.join(VIDEO_FORMATS)} or a folder ending in '/' for PNG frames"
            )
        folder = p.parent if str(p.parent) else Path(".")
    require("imageio", "video", f"writing {kind} animations")
    if kind == "mp4":
        require("imageio_ffmpeg", "video", "writing MP4 animations")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VideoError(f"{folder}: cannot create the output folder ({exc.strerror or exc})") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise VideoError(f"{folder}: the output folder is not writable")
    if kind != "frames" and p.is_dir():
        raise VideoError(f"{p}: is a folder, expected a {kind} file path")
    return p, kind


def to_uint8(image: torch.Tensor) -> np.ndarray:
    """``(C, H, W)`` float image in [0, 1] (C = 1, 3 or 4) -> ``(H, W, 3|4)`` uint8."""
    x = image.detach().float().clamp(0, 1).cpu()
    if x.shape[0] == 1:
        x = x.expand(3, -1, -1)
    return (x.permute(1, 2, 0).numpy() * 255.0 + 0.5).astype(np.uint8)


class VideoWriter:
    """Append frames to an MP4, a GIF or a folder of PNGs (see :func:`check_output`).

    Args:
        path: ``out.mp4``, ``out.gif`` or ``frames/``.
        fps: frames per second (> 0).

    Example:
        >>> import tempfile, os
        >>> d = tempfile.mkdtemp()
        >>> with VideoWriter(os.path.join(d, "a.gif"), fps=10) as w:
        ...     for i in range(3):
        ...         w.append(torch.full((3, 8, 8), i / 2))
        >>> w.frames_written
        3
    """

    def __init__(self, path: Any, fps: float = 24.0) -> None:
        self.path, self.kind = check_output(path)
        self.fps = check_positive(fps, "fps")
        self.frames_written = 0
        self._writer: Any = None
        self._tmp: Path | None = None
        self._frames: list[np.ndarray] = []

    def frame_path(self, index: int) -> Path:
        """Where frame ``index`` goes in a frames folder."""
        return self.path / f"frame_{index:05d}.png"

    def append(self, image: torch.Tensor, index: int | None = None) -> None:
        """Add one ``(C, H, W)`` float frame in [0, 1]."""
        frame = to_uint8(image)
        i = self.frames_written if index is None else index
        if self.kind == "frames":
            import imageio.v2 as iio

            with atomic_write(self.frame_path(i)) as tmp:
                iio.imwrite(tmp, frame)
        elif self.kind == "gif":
            self._frames.append(frame[..., :3])
        else:
            self._append_mp4(frame[..., :3])
        self.frames_written += 1

    def _append_mp4(self, frame: np.ndarray) -> None:
        # yuv420p needs even sizes: pad by one edge row / column instead of resizing.
        h, w = frame.shape[:2]
        if h % 2 or w % 2:
            frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        if self._writer is None:
            import imageio.v2 as iio

            self._tmp = temporary_path(self.path)
            try:
                self._writer = iio.get_writer(
                    self._tmp,
                    format="FFMPEG",
                    mode="I",
                    fps=self.fps,
                    codec="libx264",
                    pixelformat="yuv420p",
                    macro_block_size=1,
                    quality=8,
                    ffmpeg_log_level="error",
                )
            except Exception as exc:  # noqa: BLE001 - the encoder's failure becomes a typed error
                raise VideoError(f"{self.path}: cannot start the MP4 encoder ({type(exc).__name__}: {exc})") from None
        self._writer.append_data(frame)

    def close(self) -> None:
        """Finish the file (rename it into place)."""
        if self.kind == "gif" and self._frames:
            import imageio.v2 as iio

            with atomic_write(self.path) as tmp:  # Ctrl-C or a full disk while encoding leaves nothing behind
                iio.mimsave(tmp, self._frames, format="GIF", duration=1000.0 / self.fps, loop=0)
            self._frames = []
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            if self._tmp is not None:
                commit(self._tmp, self.path)
                self._tmp = None

    def abort(self) -> None:
        """Drop an unfinished video (its temporary file), keeping any finished target."""
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception:  # noqa: BLE001 - aborting anyway
                pass
            self._writer = None
        if self._tmp is not None and self._tmp.exists():
            self._tmp.unlink()
        self._frames = []

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
