"""Lambert shading: the plain reference every stylised shading is compared with."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from .. import _onnx_graph as og
from ..checks import DIRECTION_EPS, check_range, full_precision
from ..compose import Background, composite
from ..image.option import ConvexityLike
from .base import DEFAULT_LIGHT, LightLike, StyleBase, check_style_pixels, colour, light_tensor, n_dot_l

__all__ = ["lambert_shading", "LambertShading", "lambert_onnx", "DEFAULT_LIGHT"]


@full_precision
def lambert_shading(
    normal: torch.Tensor,
    mask: torch.Tensor,
    light: LightLike = DEFAULT_LIGHT,
    ambient: float = 0.1,
    albedo: float | Sequence[float] | torch.Tensor = 1.0,
    background: Background = 1.0,
) -> torch.Tensor:
    """Diffuse shading ``albedo * (ambient + (1 - ambient) * max(n . l, 0))``.

    Args:
        normal: ``(B, 3, H, W)`` camera-space normals (renormalised here), 0 on background;
            NaN/inf pixels are background.
        mask: ``(B, 1, H, W)`` foreground coverage (clamped to ``[0, 1]``).
        light: camera-space direction towards the light (see :func:`light_tensor`).
        ambient: the light level of pixels facing away from the light, in ``[0, 1]``.
        albedo: a grey level, or an RGB(A) colour (the output then has that many channels);
            values in ``[0, 1]``.
        background: see :func:`~torch_arelief.composite` (``None``: RGBA-style output
            with the mask as the last channel).

    Returns:
        ``(B, C, H, W)``, ``C`` = 1 for a grey albedo, 3/4 for a colour; plus one alpha
        channel when ``background is None``.

    Example:
        >>> n = torch.zeros(1, 3, 4, 4); n[:, 2] = 1
        >>> lambert_shading(n, torch.ones(1, 1, 4, 4), light=(0, 0, 1)).shape
        torch.Size([1, 1, 4, 4])
    """
    normal, mask, _ = check_style_pixels(normal, mask)
    ambient = check_range(ambient, "ambient", 0.0, 1.0)
    return _lambert(
        normal,
        mask,
        light_tensor(light, normal.device, normal.dtype, batch=normal.shape[0]),
        ambient,
        albedo,
        background,
    )


def _lambert(
    normal: torch.Tensor,
    mask: torch.Tensor,
    l: torch.Tensor,
    ambient: float,
    albedo: float | Sequence[float] | torch.Tensor,
    background: Background,
) -> torch.Tensor:
    """:func:`lambert_shading` on checked inputs and a unit ``(B | 1, 3, 1, 1)`` light."""  # Renormalised, so a normal of the wrong length (unnormalised data, 100 n) still
    # shades as its direction and the output stays in [0, albedo].
    normal = normal * torch.rsqrt((normal * normal).sum(dim=1, keepdim=True).clamp_min(DIRECTION_EPS**2))
    diffuse = n_dot_l(normal, l).clamp(0.0, 1.0)
    image = (ambient + (1.0 - ambient) * diffuse) * colour(albedo, "albedo", normal)
    return composite(image, mask, background)


class LambertShading(StyleBase):
    """Module twin of :func:`lambert_shading`.

    Args:
        light, ambient, albedo, background: see :func:`lambert_shading`.
        convexity: accepted like every style's (Lambert reads no D).

    Shape:
        - Input: a :class:`~torch_arelief.GBuffer`, or ``normal (B, 3, H, W)`` and
          ``mask (B, 1, H, W)``; optionally ``light=`` to override the module's light.
        - Output: ``(B, C, H, W)`` (``C`` = 1, or 3/4 for a colour albedo; one more
          with ``background=None``).

    Example:
        >>> n = torch.zeros(2, 3, 8, 8); n[:, 2] = 1
        >>> LambertShading(light=(0, 0, 1))(n, torch.ones(2, 1, 8, 8)).shape
        torch.Size([2, 1, 8, 8])
    """

    light: torch.Tensor
    gbuffer_inputs = ("normal", "mask")
    style_name = "lambert"

    def __init__(
        self,
        light: LightLike = DEFAULT_LIGHT,
        ambient: float = 0.1,
        albedo: float | Sequence[float] = 1.0,
        background: Background = 1.0,
        *,
        convexity: ConvexityLike = "auto",
        outline: float | None = None,
        outline_colour: float | Sequence[float] | None = None,
    ) -> None:
        super().__init__(
            arm=None,
            light=light,
            background=background,
            convexity=convexity,
            outline=outline,
            outline_colour=outline_colour,
        )
        self.ambient = check_range(ambient, "ambient", 0.0, 1.0)
        colour(albedo, "albedo", torch.zeros(1))  # fail at construction, not at the first frame
        self.albedo = albedo

    def shade_relief(
        self, fields: dict[str, torch.Tensor], relief: torch.Tensor | None, light: LightLike
    ) -> torch.Tensor:
        normal = fields["normal"]
        return _lambert(
            normal, fields["mask"], self.light_for(light, normal), self.ambient, self.albedo, self.background
        )

    def extra_repr(self) -> str:
        return f"ambient={self.ambient}, albedo={self.albedo}, background={self.background}"


def lambert_onnx(g: og.Graph, m: LambertShading, inputs: dict[str, str], light: str | None, arm: str | None) -> str:
    """The runtime-shaped ONNX graph of :class:`LambertShading`."""
    nl = og.n_dot_l(g, inputs["normal"], og.light_scalars(g, m, light))
    a = float(m.ambient)
    alb = colour(m.albedo, "albedo", torch.zeros(1, dtype=torch.float64)).flatten().tolist()
    # albedo (relu(n.l) (1 - a) + a), folded into the composite's multiply-add
    shade = g.op("Relu", [nl])
    return og.composite(g, [shade] * len(alb), inputs["mask"], m.background, [((1.0 - a) * v, a * v) for v in alb])
