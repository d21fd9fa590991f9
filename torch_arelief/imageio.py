"""PNG in and out: tensors ``(C, H, W)`` / ``(1, C, H, W)`` in ``[0, 1]``, row 0 at the top.

Every image the library reads is opened by :func:`open_image`: the size is
read from the file's header and checked against the library's limits
(:data:`~torch_arelief.checks.MAX_IMAGE_PIXELS`, ``MAX_IMAGE_SIDE``, and
``MAX_ARM_SIZE`` for ARMs) before one pixel is decoded, so a 32 KB PNG that
claims 16000x16000 pixels is refused in a millisecond instead of decoding
1 GB. ``PIL.Image.MAX_IMAGE_PIXELS`` is set from the same limit, and PIL's
``DecompressionBombError`` / ``DecompressionBombWarning`` become the typed
error of the caller.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image, UnidentifiedImageError

from .atomic import atomic_write
from .checks import (
    MAX_IMAGE_PIXELS,
    MAX_IMAGE_SIDE,
    check_input_file,
    check_output_path,
    check_tensor,
)
from .errors import AReliefError, ARMError, ParameterError, ShapeError

__all__ = ["save_image", "load_image", "to_uint8", "open_image", "check_image_size"]

# PIL's own bomb guard (a warning past the limit, an error past twice it) follows
# the library's limit, for the images that other code opens with PIL directly too.
Image.MAX_IMAGE_PIXELS = MAX_IMAGE_PIXELS


def check_image_size(
    width: int,
    height: int,
    name: str,
    *,
    max_side: int = MAX_IMAGE_SIDE,
    max_pixels: int = MAX_IMAGE_PIXELS,
    error: type[AReliefError] = ARMError,
) -> None:
    """Refuse an image whose header claims more than ``max_side`` a side or ``max_pixels`` pixels."""
    if width < 1 or height < 1:
        raise error(f"{name}: expected an image of at least 1x1 pixels, got {width}x{height}")
    if max(width, height) > max_side or width * height > max_pixels:
        raise error(
            f"{name}: expected an image of at most {max_side} pixels a side and {max_pixels} pixels "
            f"({int(math.isqrt(max_pixels))}^2), got {width}x{height} ({width * height} pixels); "
            "it is refused from its header, before decoding"
        )


@contextlib.contextmanager
def open_image(
    path: str | os.PathLike[str],
    *,
    what: str = "image file",
    error: type[AReliefError] = ARMError,
    max_side: int = MAX_IMAGE_SIDE,
    max_pixels: int = MAX_IMAGE_PIXELS,
) -> Iterator[Any]:
    """Open an image with PIL, its size checked from the header before any pixel is decoded.

    Yields the (lazy) ``PIL.Image.Image``; decoding happens when the caller
    reads pixels, inside the block, which turns a corrupt or truncated file into ``error``.

    Raises:
        error: missing file, not an image, more pixels than the limits, corrupt data.
    """
    p = check_input_file(path, what, error)
    with warnings.catch_warnings():
        warnings.simplefilter("error", Image.DecompressionBombWarning)
        try:
            im = Image.open(p)
        except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
            raise error(f"{p}: expected an image of at most {max_pixels} pixels, got more ({exc})") from None
        except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError, struct.error) as exc:
            raise error(f"{p}: not a readable image ({type(exc).__name__}: {exc})") from None
        with im:
            w, h = im.size
            check_image_size(w, h, str(p), max_side=max_side, max_pixels=max_pixels, error=error)
            try:
                yield im
            except AReliefError:
                raise
            except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
                raise error(f"{p}: expected an image of at most {max_pixels} pixels, got more ({exc})") from None
            except (UnidentifiedImageError, OSError, SyntaxError, EOFError, ValueError, struct.error) as exc:
                # a corrupt body: PIL's decoders raise any of these
                raise error(f"{p}: not a readable image ({type(exc).__name__}: {exc})") from None


def to_uint8(image: torch.Tensor) -> np.ndarray:
    """``(C, H, W)`` or ``(1, C, H, W)`` float in [0, 1] -> ``(H, W[, C])`` uint8 (clamped, NaN -> 0)."""
    check_tensor(image, "image")
    if image.dim() == 4:
        if image.shape[0] != 1:
            raise ShapeError(f"image: expected a single image (1, C, H, W), got batch of {image.shape[0]}")
        image = image[0]
    if image.dim() != 3 or image.shape[0] not in (1, 2, 3, 4):
        raise ShapeError(f"image: expected (C, H, W) with C in 1..4, got {tuple(image.shape)}")
    x = torch.nan_to_num(image.detach().float().cpu(), nan=0.0).clamp(0, 1)
    if x.shape[0] == 2:  # grey + alpha
        x = torch.cat([x[:1].expand(3, -1, -1), x[1:]], dim=0)
    a = (x * 255.0 + 0.5).to(torch.uint8).permute(1, 2, 0).numpy()
    return a[..., 0] if a.shape[2] == 1 else a


def save_image(image: torch.Tensor, path: str | Path) -> Path:
    """Write a PNG (grey, RGB or RGBA by channel count); returns the path.

    Raises:
        ParameterError: ``path`` is a folder or does not end in ``.png``.
    """
    path = check_output_path(path, (".png",), "output", ParameterError)
    arr = to_uint8(image)  # shape errors before any folder is made
    # A temporary beside the target, fsynced and renamed: an interrupted or
    # failed write leaves the old file, never a truncated one.
    with atomic_write(path) as tmp:
        Image.fromarray(arr).save(tmp, format="PNG")
    return path


def load_image(
    path: str | Path,
    *,
    max_side: int = MAX_IMAGE_SIDE,
    max_pixels: int = MAX_IMAGE_PIXELS,
    error: type[AReliefError] = ARMError,
) -> torch.Tensor:
    """Read an image file as ``(C, H, W)`` float32 in [0, 1] (C = 1, 3 or 4).

    The size is checked from the header (``max_side``, ``max_pixels``) before decoding.
    """
    with open_image(path, error=error, max_side=max_side, max_pixels=max_pixels) as im:
        mode = im.mode
        if mode in ("L", "I", "I;16", "I;16B", "I;16L", "F", "1"):
            arr = np.asarray(im.convert("F"), dtype=np.float32)
            # The scale follows the file's bit depth, never its content: a dark
            # 16-bit image must not be read as an 8-bit one.
            if mode == "F":
                arr = np.clip(arr, 0.0, 1.0)
            else:
                arr = arr / (65535.0 if mode.startswith("I") else 255.0)
            arr = arr[None]
        elif mode in ("LA", "PA"):
            arr = np.asarray(im.convert("RGBA"), dtype=np.float32).transpose(2, 0, 1) / 255.0
        elif mode == "RGBA" or "transparency" in im.info:
            arr = np.asarray(im.convert("RGBA"), dtype=np.float32).transpose(2, 0, 1) / 255.0
        else:
            arr = np.asarray(im.convert("RGB"), dtype=np.float32).transpose(2, 0, 1) / 255.0
    return torch.from_numpy(np.ascontiguousarray(arr))
