"""Image metrics on the foreground only.

Whole-image scores are inflated by the background, which every method gets
right for free (a constant grey scores 0.89 SSIM on a typical view), so the
project reports PSNR and SSIM averaged over foreground pixels.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ..checks import check_shape
from .fit import foreground_psnr

__all__ = ["ssim_map", "foreground_ssim", "foreground_psnr"]

_C1, _C2 = 0.01**2, 0.03**2


def _gauss(window: int, sigma: float, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    x = torch.arange(window, dtype=torch.float64) - (window - 1) / 2
    g = torch.exp(-0.5 * (x / sigma) ** 2)
    return (g / g.sum()).to(device=device, dtype=dtype)


def ssim_map(x: torch.Tensor, y: torch.Tensor, *, window: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """Per-pixel SSIM (Wang et al. 2004) of two pictures in ``[0, 1]``, channels averaged.

    Gaussian window (11 taps, sigma 1.5), ``C1 = 0.01^2``, ``C2 = 0.03^2``;
    borders use replicate padding so the map has the input's size.

    Args:
        x, y: ``(B, C, H, W)``.

    Returns:
        ``(B, 1, H, W)``.
    """
    b = check_shape(x, ["B", "C", "H", "W"], "x")
    check_shape(y, [str(b["B"]), str(b["C"]), str(b["H"]), str(b["W"])], "y")
    x, y = x.float(), y.float()
    g = _gauss(window, sigma, x.dtype, x.device)
    c = x.shape[1]
    kx = g.view(1, 1, 1, -1).expand(5 * c, 1, 1, window)
    ky = g.view(1, 1, -1, 1).expand(5 * c, 1, window, 1)
    stack = torch.cat([x, y, x * x, y * y, x * y], dim=1)
    p = window // 2
    stack = F.pad(stack, (p, p, p, p), mode="replicate")
    blur = F.conv2d(F.conv2d(stack, kx, groups=5 * c), ky, groups=5 * c)
    mx, my, xx, yy, xy = blur.split(c, dim=1)
    vx, vy, cov = xx - mx * mx, yy - my * my, xy - mx * my
    s = ((2 * mx * my + _C1) * (2 * cov + _C2)) / ((mx * mx + my * my + _C1) * (vx + vy + _C2))
    return s.mean(dim=1, keepdim=True)


def foreground_ssim(x: torch.Tensor, y: torch.Tensor, mask: torch.Tensor, **kw: float) -> torch.Tensor:
    """``(B,)`` SSIM averaged over each picture's foreground (mask-weighted).

    Example:
        >>> a = torch.rand(2, 1, 32, 32); m = torch.ones(2, 1, 32, 32)
        >>> [round(v, 4) for v in foreground_ssim(a, a, m).tolist()]
        [1.0, 1.0]
    """
    s = ssim_map(x, y, **kw)  # type: ignore[arg-type]
    m = mask.to(s.dtype)
    return (s * m).sum(dim=(1, 2, 3)) / m.sum(dim=(1, 2, 3)).clamp_min(1e-12)


def psnr_db(mse: float) -> float:
    """PSNR in dB of a mean squared error (peak 1)."""
    return 120.0 if mse <= 1e-12 else 10.0 * math.log10(1.0 / mse)
