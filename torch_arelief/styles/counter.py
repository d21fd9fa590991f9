"""Counter-shading driven by the relief value (the paper's Fig. 2b).

With the diffuse term ``d = clamp(n . l, 0, 1)`` and the relief value ``r`` in
``[0, 1]`` (clamped), the intensity is

    ``I = (1 - r) d + r (1 - d)``

so ``r = 0`` keeps the ordinary diffuse shading, ``r = 1`` inverts it (light
and shadow swap, which makes the marked shape features pop out against their
surroundings), and values in between blend. The displayed image is
thresholded at 0.5:

- ``temperature=None``: the hard threshold ``v = [I > 0.5]`` (black / white
  as in Fig. 2b). Its gradient is 0 almost everywhere: use it to display.
- ``temperature=t > 0``: the soft threshold ``v = sigmoid((I - 0.5) / t)``,
  differentiable for training; it tends to the hard one as ``t -> 0``
  (except exactly at ``I = 0.5``, where it stays 0.5).

The output is ``dark + (light - dark) * v`` with the two colours of
``colors=(dark, light)`` (default black and white).
"""
from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import nn

from .._checks import check_positive
from ..compose import Background, check_background, composite
from ..errors import ShapeError
from ..relief import DEFAULT_SCALE, DEFAULT_SIGMA
from .lambert import (
    DEFAULT_LIGHT, ARMLike, LightLike, _check_inputs, _colour, _light_buffer, as_arm, light_tensor, n_dot_l,
    relief_from_tensors, _unpack,
)

__all__ = ["counter_shading", "CounterShading", "counter_intensity"]

Colour = float | Sequence[float] | torch.Tensor


def counter_intensity(nl: torch.Tensor, relief: torch.Tensor) -> torch.Tensor:
    """``I = (1 - r) d + r (1 - d)`` with ``d = clamp(n . l, 0, 1)`` and ``r`` clamped to [0, 1]."""
    d = nl.clamp(0.0, 1.0)
    r = relief.clamp(0.0, 1.0)
    return (1.0 - r) * d + r * (1.0 - d)


def _colours(colors: tuple[Colour, Colour] | None, ref: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    if colors is None:
        return ref.new_zeros(1, 1, 1, 1), ref.new_ones(1, 1, 1, 1)
    if not isinstance(colors, (tuple, list)) or len(colors) != 2:
        raise ShapeError(f"colors: expected two colours (dark, light), got {colors!r}")
    dark, light = _colour(colors[0], "colors[0]", ref), _colour(colors[1], "colors[1]", ref)
    if dark.shape[1] != light.shape[1] and 1 not in (dark.shape[1], light.shape[1]):
        raise ShapeError(
            f"colors: expected the same number of channels, got {dark.shape[1]} and {light.shape[1]}"
        )
    return dark, light


def counter_shading(
    normal: torch.Tensor,
    mask: torch.Tensor,
    relief: torch.Tensor,
    light: LightLike = DEFAULT_LIGHT,
    *,
    temperature: float | None = None,
    colors: tuple[Colour, Colour] | None = None,
    background: Background = 1.0,
) -> torch.Tensor:
    """Counter-shading ``threshold((1 - r) d + r (1 - d))``, composited over the background.

    Args:
        normal: ``(B, 3, H, W)`` camera-space unit normals, 0 on background.
        mask: ``(B, 1, H, W)`` foreground coverage.
        relief: ``(B, 1, H, W)`` relief value ``r`` (clamped to [0, 1]).
        light: camera-space direction towards the light.
        temperature: ``None`` for the hard threshold at 0.5, or ``t > 0`` for
            ``sigmoid((I - 0.5) / t)``.
        colors: ``(dark, light)``, each a grey level or an RGB(A) colour; default
            ``(0, 1)``.
        background: see :func:`~torch_arelief.composite`.

    Returns:
        ``(B, C, H, W)``: ``C`` = 1 by default, the colours' channel count otherwise
        (one more, the mask, when ``background is None``).

    Example:
        >>> n = torch.zeros(1, 3, 4, 4); n[:, 2] = 1
        >>> out = counter_shading(n, torch.ones(1, 1, 4, 4), torch.ones(1, 1, 4, 4), (0, 0, 1))
        >>> out.shape, float(out.max())
        (torch.Size([1, 1, 4, 4]), 0.0)
    """
    normal, mask, relief = _check_inputs(normal, mask, relief)
    if relief is None:
        raise ShapeError("relief: expected a (B, 1, H, W) tensor, got None")
    l = light_tensor(light, normal.device, normal.dtype, batch=normal.shape[0])
    intensity = counter_intensity(n_dot_l(normal, l), relief)
    if temperature is None:
        v = (intensity > 0.5).to(normal.dtype)
    else:
        t = check_positive(temperature, "temperature")
        v = torch.sigmoid((intensity - 0.5) / t)
    dark, lit = _colours(colors, normal)
    return composite(dark + (lit - dark) * v, mask, background)


class CounterShading(nn.Module):
    """The full counter-shading pipeline on a G-buffer: descriptor -> ARM -> :func:`counter_shading`.

    Args:
        arm: an :class:`~torch_arelief.ARM` or a preset name (1 channel).
        sigma, scale: the descriptor's curvedness scale (pixels) and ``L0``.
        light: default light (overridable per call).
        temperature: ``None`` (hard threshold, display) or ``t > 0`` (soft, training).
        colors: ``(dark, light)`` colours.
        background: see :func:`~torch_arelief.composite`.

    Shape:
        - Input: a :class:`~torch_arelief.GBuffer`, or ``normal (B, 3, H, W)``,
          ``convexity (B, 2, H, W)``, ``mask (B, 1, H, W)``; optionally ``light=`` and
          ``arm=`` (a ``(1, h, w)`` texture replacing the module's ARM for this call).
        - Output: ``(B, C, H, W)``, ``C`` = 1 or the colours' channel count (+1 with ``background=None``).

    Example:
        >>> from torch_arelief import GBuffer
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> CounterShading(temperature=0.05)(GBuffer.from_tensors(n)).shape
        torch.Size([1, 1, 8, 8])
    """

    light: torch.Tensor
    #: The G-buffer fields :meth:`forward` reads, in order (used by the ONNX export).
    gbuffer_inputs = ("normal", "convexity", "mask")
    style_name = "counter"

    def __init__(
        self,
        arm: ARMLike = "relief",
        sigma: float = DEFAULT_SIGMA,
        scale: float = DEFAULT_SCALE,
        light: LightLike = DEFAULT_LIGHT,
        temperature: float | None = None,
        colors: tuple[Colour, Colour] | None = None,
        background: Background = 1.0,
    ) -> None:
        super().__init__()
        self.arm = as_arm(arm)
        self.sigma = check_positive(sigma, "sigma")
        self.scale = check_positive(scale, "scale")
        self.register_buffer("light", _light_buffer(light))
        self.temperature = None if temperature is None else check_positive(temperature, "temperature")
        _colours(colors, torch.zeros(1))
        self.colors = colors
        self.background = check_background(background)

    def forward(self, *inputs: Any, light: LightLike | None = None, arm: torch.Tensor | None = None) -> torch.Tensor:
        normal, convexity, mask = _unpack(inputs, self.gbuffer_inputs)
        r = relief_from_tensors(normal, convexity, mask, self.arm if arm is None else arm, self.sigma, self.scale)
        return counter_shading(
            normal, mask, r, self.light if light is None else light,
            temperature=self.temperature, colors=self.colors, background=self.background,
        )

    def extra_repr(self) -> str:
        return f"sigma={self.sigma}, scale={self.scale}, temperature={self.temperature}"
