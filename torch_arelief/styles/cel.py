"""Cel shading with Apparent Relief (the paper's Fig. 1c/1d): the pixel is the relief value.

``cel_shading`` is the style itself (``r`` composited over a background);
``CelShading`` runs the whole pipeline from a G-buffer: descriptor ``S``
(:class:`~torch_arelief.relief.ApparentRelief`), ARM lookup, cel shading.
"""
from __future__ import annotations

from typing import Any

import torch
from torch import nn

from ..checks import check_float, check_not_meta, check_shape, check_same_device, clean_pixels, clean_values
from ..arm import ARM, arm_lookup, _check_mode
from ..compose import Background, check_background, composite
from ..relief import DEFAULT_SCALE, DEFAULT_SIGMA, ApparentRelief, _unpack
from ..image.option import convexity_option

__all__ = ["cel_shading", "CelShading"]


def cel_shading(relief: torch.Tensor, mask: torch.Tensor, background: Background = 1.0) -> torch.Tensor:
    """The relief value as the pixel, over a background.

    Args:
        relief: ``(B, C, H, W)`` relief value or colour from an ARM lookup,
            ``C`` in {1, 3, 4}, clamped to ``[0, 1]``. A 4th channel is the ARM's alpha: it multiplies
            the coverage, so a transparent ARM texel shows the background.
            Pixels with a non-finite channel are background.
        mask: ``(B, 1, H, W)`` coverage in ``[0, 1]`` (clamped; NaN/inf count as 0).
        background: a grey level, a colour, or ``None`` for an RGBA
            (or grey + alpha) output with the coverage as the last channel.

    Returns:
        ``(B, C', H, W)``: ``C' = C`` (``3`` for a 4-channel ARM, or for a grey
        ARM over a colour background), plus one alpha channel when
        ``background is None``.

    Example:
        >>> cel_shading(torch.rand(1, 1, 4, 4), torch.ones(1, 1, 4, 4)).shape
        torch.Size([1, 1, 4, 4])
    """
    b = check_shape(relief, ["B", "C", "H", "W"], "relief")
    check_float(relief, "relief")
    if b["C"] not in (1, 3, 4):
        from ..errors import ShapeError

        raise ShapeError(f"relief: expected C = 1, 3 or 4 channels, got shape {tuple(relief.shape)}")
    check_shape(mask, [str(b["B"]), "1", str(b["H"]), str(b["W"])], "mask")
    check_same_device(relief=relief, mask=mask)
    check_not_meta(relief=relief, mask=mask)
    relief, mask = clean_pixels(relief, mask.to(relief.dtype))
    relief = clean_values(relief, 0.0, 1.0)
    if b["C"] == 4:
        mask = mask * relief[:, 3:4]
        relief = relief[:, :3]
    return composite(relief, mask, background)


@convexity_option
class CelShading(nn.Module):
    """G-buffer -> ``S`` -> ARM -> cel shading.

    Args:
        arm: an :class:`~torch_arelief.ARM` or a texture ``(C, h, w)``;
            default ``ARM.preset("convexity")`` (Fig. 1d).
        sigma: curvedness scale in pixels.
        scale: curvedness normalisation ``L0``.
        background: see :func:`cel_shading`.
        mode: ARM lookup interpolation.

    Shape:
        - Input: a :class:`~torch_arelief.GBuffer`, or ``normal (B, 3, H, W)``,
          ``convexity (B, 2, H, W)``, ``mask (B, 1, H, W)``.
        - Output: ``(B, C', H, W)`` as :func:`cel_shading`.

    Example:
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> CelShading()(n, torch.zeros(1, 2, 8, 8), torch.ones(1, 1, 8, 8)).shape
        torch.Size([1, 1, 8, 8])
    """

    def __init__(
        self,
        arm: ARM | torch.Tensor | None = None,
        sigma: float = DEFAULT_SIGMA,
        scale: float = DEFAULT_SCALE,
        background: Background = 1.0,
        *,
        mode: str = "bilinear",
    ) -> None:
        super().__init__()
        if arm is None:
            arm = ARM.preset("convexity")
        elif not isinstance(arm, ARM):
            arm = ARM(arm)
        self.arm = arm
        self.relief = ApparentRelief(sigma, scale)
        self.background = check_background(background)
        self.mode = _check_mode(mode)

    gbuffer_inputs = ("normal", "convexity", "mask")
    style_name = "cel"

    def forward(self, *inputs: Any, arm: ARM | torch.Tensor | None = None) -> torch.Tensor:
        """Shade a G-buffer; ``arm`` overrides the held ARM for this call (e.g. a painted one)."""
        normal, convexity, mask = _unpack(inputs, self.gbuffer_inputs)
        if isinstance(normal, torch.Tensor) and isinstance(mask, torch.Tensor):
            from ..relief import _check_normal_mask

            # The non-finite policy: a pixel whose normal is NaN/inf is background.
            normal, mask = clean_pixels(*_check_normal_mask(normal, mask), mask_clean=True)
        use = self.arm if arm is None else arm
        fused = self._fused(normal, convexity, mask, use)
        if fused is not None:
            return fused
        s = self.relief(normal, convexity, mask)
        r = arm_lookup(s, use, mode=self.mode)
        return cel_shading(r, mask, self.background)

    def _fused(self, normal: Any, convexity: Any, mask: Any, arm: Any) -> torch.Tensor | None:
        """The one-pass CPU kernel, for inference (nothing needs a gradient), or ``None``.

        Same result as the composed ops up to float rounding (covered by tests/test_fast.py).
        """
        from .. import _fast
        from ..relief import _check_normal_mask

        texture = arm.texture if isinstance(arm, ARM) else arm
        if (
            self.mode != "bilinear"
            or self.relief.backend != "auto"
            or self.background is None
            or not isinstance(normal, torch.Tensor)
            or not isinstance(texture, torch.Tensor)
            or texture.dim() != 3
            or not isinstance(convexity, torch.Tensor)
        ):
            return None
        tensors = (normal, convexity, mask, texture)
        if torch.is_grad_enabled() and any(t.requires_grad for t in tensors if isinstance(t, torch.Tensor)):
            return None
        normal, mask = _check_normal_mask(normal, mask, clean=False)  # forward() cleaned them
        b = check_shape(normal, ["B", "3", "H", "W"], "normal")
        check_shape(convexity, [str(b["B"]), "2", str(b["H"]), str(b["W"])], "convexity")
        if not (_fast.fast_applicable(normal, mask) and convexity.device.type == "cpu"
                and texture.device.type == "cpu" and texture.is_floating_point() and convexity.is_floating_point()):
            return None
        return _fast.cel_fused(normal, convexity, mask, texture, self.relief.sigma, self.relief.scale,
                               self.relief.truncate, self.background)

    def extra_repr(self) -> str:
        return f"background={self.background!r}, mode={self.mode!r}"
