"""PNG in and out: tensors ``(C, H, W)`` / ``(1, C, H, W)`` in ``[0, 1]``, row 0 at the top."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .checks import check_input_file, check_output_path, check_tensor
from .errors import ParameterError, ShapeError
from .errors import ARMError

__all__ = ["save_image", "load_image", "to_uint8"]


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
    from PIL import Image

    path = check_output_path(path, (".png",), "output", ParameterError)
    arr = to_uint8(image)  # shape errors before any folder is made
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(path, format="PNG")
    return path


def load_image(path: str | Path) -> torch.Tensor:
    """Read an image file as ``(C, H, W)`` float32 in [0, 1] (C = 1, 3 or 4)."""
    from PIL import Image, UnidentifiedImageError


    path = check_input_file(path, "image file", ARMError)
    try:
        with Image.open(path) as im:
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
    except (UnidentifiedImageError, OSError) as exc:
        raise ARMError(f"{path}: not a readable image ({exc})") from None
    return torch.from_numpy(np.ascontiguousarray(arr))
