"""Cel shading with Apparent Relief (the paper's Fig. 1c/1d): the pixel is the relief value.

``cel_shading`` is the style itself (``r`` composited over a background);
``CelShading`` runs the whole pipeline from a G-buffer: descriptor ``S``
(:class:`~torch_arelief.relief.ApparentRelief`), ARM lookup, cel shading.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from .. import _fast
from .. import _onnx_graph as og
from ..arm import ARM
from ..checks import check_pixels, clean_pixels, clean_values, full_precision
from ..compose import Background, composite
from ..image.option import ConvexityLike
from ..relief import DEFAULT_SCALE, DEFAULT_SIGMA, DEFAULT_TRUNCATE, _check_sigma
from .base import ARMLike, StyleBase

__all__ = ["cel_shading", "CelShading", "cel_onnx"]


@full_precision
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
    check_pixels(relief=relief, mask=mask)
    relief, mask = clean_pixels(relief, mask.to(relief.dtype))
    return _cel(relief, mask, background)


def _cel(relief: torch.Tensor, mask: torch.Tensor, background: Background) -> torch.Tensor:
    """:func:`cel_shading` on checked inputs."""
    relief = clean_values(relief, 0.0, 1.0)
    if relief.shape[1] == 4:
        mask = mask * relief[:, 3:4]
        relief = relief[:, :3]
    return composite(relief, mask, background)


class CelShading(StyleBase):
    """G-buffer -> ``S`` -> ARM -> cel shading.

    Args:
        arm: the ARM (an :class:`~torch_arelief.ARM`, a preset name, a texture ``(C, h, w)``
            or a PNG path); default ``ARM.preset("convexity")`` (Fig. 1d).
        sigma: curvedness scale in pixels.
        scale: curvedness normalisation ``L0``.
        background: see :func:`cel_shading`.
        mode: ARM lookup interpolation.
        convexity: where D comes from (see :class:`~torch_arelief.styles.base.StyleBase`).

    Shape:
        - Input: a :class:`~torch_arelief.GBuffer`, or ``normal (B, 3, H, W)``,
          ``convexity (B, 2, H, W)``, ``mask (B, 1, H, W)``; optionally ``arm=``
          (an ARM or texture replacing the module's for this call).
        - Output: ``(B, C', H, W)`` as :func:`cel_shading`.

    Example:
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> CelShading()(n, torch.zeros(1, 2, 8, 8), torch.ones(1, 1, 8, 8)).shape
        torch.Size([1, 1, 8, 8])
    """

    style_name = "cel"

    def __init__(
        self,
        arm: ARMLike | None = None,
        sigma: float = DEFAULT_SIGMA,
        scale: float = DEFAULT_SCALE,
        background: Background = 1.0,
        *,
        mode: str = "bilinear",
        convexity: ConvexityLike = "auto",
        truncate: float = DEFAULT_TRUNCATE,
        backend: str = "auto",
        outline: float | None = None,
        outline_colour: float | Sequence[float] | None = None,
    ) -> None:
        super().__init__(
            arm="convexity" if arm is None else arm,
            light=None,
            background=background,
            sigma=sigma,
            scale=scale,
            convexity=convexity,
            mode=mode,
            truncate=truncate,
            backend=backend,
            outline=outline,
            outline_colour=outline_colour,
        )

    def shade(self, fields: dict[str, torch.Tensor], light: Any, arm: ARMLike) -> torch.Tensor:
        fused = self._fused(fields["normal"], fields["convexity"], fields["mask"], arm)
        if fused is not None:
            return fused
        return self.shade_relief(fields, self.relief_value(fields, arm), light)

    def shade_relief(self, fields: dict[str, torch.Tensor], relief: torch.Tensor | None, light: Any) -> torch.Tensor:
        assert relief is not None  # a cel module always holds an ARM
        return _cel(relief, fields["mask"], self.background)

    def _fused(
        self, normal: torch.Tensor, convexity: torch.Tensor, mask: torch.Tensor, arm: Any
    ) -> torch.Tensor | None:
        """The one-pass CPU kernel on checked inputs, for inference (nothing needs a gradient), or ``None``.

        Same result as the composed ops up to float rounding (covered by tests/test_fast.py).
        """
        texture = arm.texture if isinstance(arm, ARM) else arm
        if (
            self.mode != "bilinear"
            or self.backend != "auto"
            or self.background is None
            or not isinstance(texture, torch.Tensor)
            or texture.dim() != 3
        ):
            return None
        if torch.is_grad_enabled() and any(t.requires_grad for t in (normal, convexity, mask, texture)):
            return None
        if not (
            _fast.fast_applicable(normal, mask)
            and convexity.device.type == "cpu"
            and texture.device.type == "cpu"
            and texture.is_floating_point()
        ):
            return None
        return _fast.cel_fused(
            normal,
            convexity,
            mask,
            texture,
            _check_sigma(self.sigma, normal),
            self.scale,
            self.truncate,
            self.background,
        )


def cel_onnx(g: og.Graph, m: CelShading, inputs: dict[str, str], light: str | None, arm: str | None) -> str:
    """The runtime-shaped ONNX graph of :class:`CelShading` (:mod:`torch_arelief._onnx_graph`)."""
    if m.mode != "bilinear":
        raise og.Unsupported("mode")
    c = int(m.arm.texture.shape[0])
    bg = og.bg_values(m.background)
    if bg is not None and c in (1, 3) and len(bg) in (1, c):
        # composite folded into the table: out = (r - bg) m + bg, the table holding r - bg
        bg = bg * c if len(bg) == 1 else bg
        chans = og.relief_channels(g, inputs, m.arm, m.sigma, m.scale, m.truncate, arm, offset=bg)
        outs = [g.op("Add", [g.op("Mul", [ch, inputs["mask"]]), g.const(v)]) for ch, v in zip(chans, bg)]
        return outs[0] if len(outs) == 1 else g.op("Concat", outs, axis=1)
    chans = og.relief_channels(g, inputs, m.arm, m.sigma, m.scale, m.truncate, arm)
    mask = inputs["mask"]
    if len(chans) == 4:
        mask = g.op("Mul", [mask, chans[3]])
        chans = chans[:3]
    return og.composite(g, chans, mask, m.background)
