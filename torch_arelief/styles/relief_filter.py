"""The relief value at the screen scale: a foreground-normalised Gaussian of ``r = ARM(S)``.

``S`` carries the level of detail of the curvedness ``L`` (a Gaussian of the normal image),
but its direction ``D`` comes from the mesh's curvature, and turns within a pixel or two where
a principal curvature changes sign. ``r = ARM(S)`` then switches between the ARM's values
inside a few pixels. Styles whose picture is continuous in ``r`` (exaggerated shading, the
lines' iso-contours) read ``r`` smoothed at the screen scale instead:

    ``r_s(p) = sum_q w(q - p) [m(q) > 0] r(q) / sum_q w(q - p) [m(q) > 0]``,
    ``w(o) = exp(-|o|^2 / (2 SMOOTHING^2))`` for ``|o_x|, |o_y| <= SMOOTHING_RADIUS``,

with :data:`SMOOTHING` = 1.5 pixels truncated at :data:`SMOOTHING_RADIUS` = 4 (zero outside
the image, as a zero-padded convolution); 0 on the background. A feature narrower than about
three pixels on screen no longer switches ``r`` on its own; a constant ``r`` is unchanged.
The torch function, its ONNX piece and the studio's GLSL (``styles/glsl/relief_smooth.glsl``,
included by the styles' shaders) compute the same sum.

Example:
    >>> r = torch.zeros(1, 1, 9, 9); r[..., 4, 4] = 1.0  # one pixel switched on
    >>> round(float(smooth_relief(r, torch.ones(1, 1, 9, 9))[0, 0, 4, 4]), 3)
    0.071
    >>> bool((smooth_relief(torch.full((1, 1, 9, 9), 0.3), torch.ones(1, 1, 9, 9)) - 0.3).abs().max() < 1e-6)
    True
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from .. import _onnx_graph as og

__all__ = ["SMOOTHING", "SMOOTHING_RADIUS", "smoothing_kernel", "smooth_relief", "smooth_relief_onnx"]

#: The Gaussian (pixels) that smooths ``r`` (the studio's shader has the same numbers:
#: ``styles/glsl/relief_smooth.glsl``).
SMOOTHING = 1.5
#: Its truncation radius in pixels (a square of ``2 R + 1`` taps a side).
SMOOTHING_RADIUS = 4


def smoothing_kernel() -> list[float]:
    """The 1D weights ``exp(-o^2 / (2 SMOOTHING^2))``, ``o = -R .. R`` (not normalised: the smoothing
    divides by the weights of the foreground taps)."""
    return [math.exp(-(o * o) / (2.0 * SMOOTHING * SMOOTHING)) for o in range(-SMOOTHING_RADIUS, SMOOTHING_RADIUS + 1)]


def smooth_relief(r: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``r_s`` of the module docstring for ``r (B, 1, H, W)`` and a coverage ``mask (B, 1, H, W)``
    (foreground where ``mask > 0``); checked inputs, differentiable in ``r``."""
    fg = (mask > 0).to(r.dtype)
    if r.shape[-1] == 0 or r.shape[-2] == 0:
        return r * fg  # an empty image: nothing to smooth (F.conv2d refuses a kernel wider than it)
    k = torch.tensor(smoothing_kernel(), dtype=r.dtype, device=r.device)
    n, rad = k.numel(), SMOOTHING_RADIUS
    both = torch.cat([r * fg, fg], dim=1)
    b = both.shape[0]
    x = both.reshape(b * 2, 1, *both.shape[-2:])
    x = F.conv2d(x, k.view(1, 1, 1, n), padding=(0, rad))
    x = F.conv2d(x, k.view(1, 1, n, 1), padding=(rad, 0))
    x = x.reshape(b, 2, *both.shape[-2:])
    return x[:, :1] / x[:, 1:].clamp_min(1e-12) * fg


def smooth_relief_onnx(g: og.Graph, r: str, mask: str) -> str:
    """:func:`smooth_relief` as ONNX nodes (zero-padded separable ``Conv`` nodes, as ``F.conv2d``'s padding)."""
    fg = g.op("Cast", [g.op("Greater", [mask, g.const(0.0)])], to=1)
    kern = np.asarray(smoothing_kernel(), dtype=np.float32)
    num = og.blur(g, g.op("Mul", [r, fg]), kern, 0)
    den = og.blur(g, fg, kern, 0)
    return g.op("Mul", [g.op("Div", [num, g.clip(den, 1e-12, None)]), fg])
