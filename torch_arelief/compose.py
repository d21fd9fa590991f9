"""Compositing a shaded image over a background with the coverage mask."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from .checks import (
    check_float,
    check_not_meta,
    check_same_device,
    check_shape,
    check_unit_values,
    clean_pixels,
    tracing,
)
from .errors import DTypeError, ShapeError

__all__ = ["composite", "check_background", "Background"]

#: A background: a grey level, an RGB(A) triple, or ``None`` for RGBA output.
Background = float | Sequence[float] | torch.Tensor | None


def check_background(background: Background) -> Background:
    """Validate a background's values (finite, in ``[0, 1]``) without an image; returns it unchanged.

    The modules call it at construction, so a bad ``background=`` fails there and
    not at the first frame (nor slips past a fused kernel that never composites in torch).
    """
    if background is None:
        return None
    if isinstance(background, str):
        raise DTypeError(f"background: expected a number, a sequence of numbers or None, got str {background!r}")
    try:
        bg = torch.as_tensor(
            background.detach().cpu() if isinstance(background, torch.Tensor) else background, dtype=torch.float64
        ).flatten()
    except (TypeError, ValueError, RuntimeError):
        raise DTypeError(f"background: expected a number, a sequence of numbers or None, got {background!r}") from None
    if bg.numel() not in (1, 3, 4):
        raise ShapeError(f"background: expected 1 value (a grey level) or 3 or 4 (a colour), got {bg.numel()} values")
    check_unit_values(bg, "background")
    return background


def composite(image: torch.Tensor, mask: torch.Tensor, background: Background = 1.0) -> torch.Tensor:
    """``image * mask + background * (1 - mask)``, or RGBA when ``background is None``.

    Args:
        image: ``(B, C, H, W)`` shaded foreground, ``C`` = 1 or 3.
        mask: ``(B, 1, H, W)`` coverage in ``[0, 1]`` (clamped; NaN/inf count as 0).
        background: a grey level; a colour of ``C`` values (a 1-channel image
            is expanded to RGB for an RGB background); or ``None`` to return
            ``(B, C + 1, H, W)`` with the mask as alpha (premultiplied by nothing:
            colour channels are the raw foreground, 0 on the background).
            Values must be finite and in ``[0, 1]``.

    Pixels of ``image`` with a non-finite channel are background (the library's
    non-finite policy), so the output is finite and lies between the image's
    and the background's values.

    Raises:
        ShapeError, DTypeError, DeviceError: bad shapes, dtypes, devices (meta included).
        ParameterError: a background outside ``[0, 1]`` or not finite.

    Example:
        >>> composite(torch.zeros(1, 1, 4, 4), torch.ones(1, 1, 4, 4), None).shape
        torch.Size([1, 2, 4, 4])
    """
    b = check_shape(image, ["B", "C", "H", "W"], "image")
    check_shape(mask, [str(b["B"]), "1", str(b["H"]), str(b["W"])], "mask")
    check_float(image, "image")
    check_same_device(image=image, mask=mask)
    check_not_meta(image=image, mask=mask)
    image, mask = clean_pixels(image, mask.to(image.dtype))
    if background is None:
        return torch.cat([image * (mask > 0).to(image.dtype), mask], dim=1)
    if isinstance(background, str):
        raise DTypeError(f"background: expected a number, a sequence of numbers or None, got str {background!r}")
    try:
        bg = torch.as_tensor(background, dtype=image.dtype, device=image.device).flatten()
    except (TypeError, ValueError, RuntimeError):
        raise DTypeError(f"background: expected a number, a sequence of numbers or None, got {background!r}") from None
    if bg.numel() == 1:
        bg = bg.expand(image.shape[1])
    elif bg.numel() != image.shape[1]:
        if image.shape[1] == 1 and bg.numel() in (3, 4):
            image = image.expand(-1, bg.numel(), -1, -1)
        else:
            c = image.shape[1]
            want = (
                "1 value (a grey level), or 3 or 4 (a colour)"
                if c == 1
                else f"1 or {c} values (a grey level or a colour)"
            )
            raise ShapeError(f"background: expected {want} for a {c}-channel image, got {bg.numel()} values")
    # A data-dependent branch cannot be exported; the background is a constant there anyway.
    if not tracing():
        check_unit_values(bg, "background")
    return image * mask + bg.view(1, -1, 1, 1) * (1 - mask)
