"""The sampled Gaussian and its derivative: the one kernel factory of the library.

The curvedness (torch, fused CPU kernels, ONNX graphs), counter-shading at a scale, the
image-space smoothed normals and the image-space curvatures all filter with these kernels,
so every backend samples the same Gaussian.
"""

from __future__ import annotations

import math

import torch

from . import defaults
from .checks import MAX_SIGMA, check_positive
from .errors import ParameterError

__all__ = ["gaussian_kernels1d", "MAX_RADIUS"]

#: Longest Gaussian kernel radius built (pixels): the default truncation times ``MAX_SIGMA`` with
#: room for a larger truncate; bounds the kernels' memory and work before anything is allocated.
MAX_RADIUS = int(8 * MAX_SIGMA)


def gaussian_kernels1d(
    sigma: float,
    truncate: float = defaults.TRUNCATE,
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The sampled Gaussian and its derivative, as correlation kernels.

    Returns ``(g, d)``, each of shape ``(2r + 1,)`` with ``r = ceil(truncate * sigma)``:
    ``g`` sums to 1, and correlating a unit ramp ``f(x) = x`` with ``d`` gives
    exactly 1 (so ``d`` is the derivative of the Gaussian, flipped for correlation).

    Example:
        >>> g, d = gaussian_kernels1d(1.0)
        >>> g.shape, round(float(g.sum()), 6)
        (torch.Size([7]), 1.0)
    """
    sigma = check_positive(sigma, "sigma")
    truncate = check_positive(truncate, "truncate")
    if truncate * sigma > MAX_RADIUS:
        raise ParameterError(
            f"truncate * sigma: expected a kernel radius of at most {MAX_RADIUS} pixels, "
            f"got {truncate:g} * {sigma:g} = {truncate * sigma:g}"
        )
    r = max(1, int(math.ceil(truncate * sigma)))
    x = torch.arange(-r, r + 1, dtype=torch.float64)
    g = torch.exp(-0.5 * (x / sigma) ** 2)
    g = g / g.sum()
    d = x * g
    d = d / (x * d).sum()
    return g.to(device=device, dtype=dtype), d.to(device=device, dtype=dtype)
