"""A compact U-Net from mesh-free G-buffer channels to a stylised picture.

In the spirit of Deep Shading (Nalbach, Arabadzhiyska, Mehta, Seidel,
Ritschel 2017: CNNs from screen-space G-buffers to shading): an encoder of
``depth`` levels (two 3x3 convolutions, GroupNorm, SiLU, then 2x2 max pooling),
a decoder with bilinear upsampling and skip connections, and a **linear**
1x1 head. GroupNorm rather than BatchNorm, so that a data-parallel run and a
single process with the same global batch compute the same thing (batch
statistics would be per process). The head is linear and the output is clamped
to ``[0, 1]`` only at evaluation (:meth:`UNet.predict`): a sigmoid head
trained with an L1 loss collapsed to a constant in the issue's experiments.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..checks import check_int

__all__ = ["UNet"]


def _block(cin: int, cout: int) -> nn.Sequential:
    groups = 8 if cout % 8 == 0 else 1
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1),
        nn.GroupNorm(groups, cout),
        nn.SiLU(),
        nn.Conv2d(cout, cout, 3, padding=1),
        nn.GroupNorm(groups, cout),
        nn.SiLU(),
    )


class UNet(nn.Module):
    """``(B, in_channels, H, W) -> (B, out_channels, H, W)``, H and W multiples of ``2**depth``.

    Args:
        in_channels: input channels (the example: normal 3 + depth 1 + mask 1).
        out_channels: output channels.
        width: channels of the first level (doubled per level).
        depth: number of downsampling levels.

    Example:
        >>> UNet(5, 1, width=8, depth=2)(torch.zeros(1, 5, 16, 16)).shape
        torch.Size([1, 1, 16, 16])
    """

    def __init__(self, in_channels: int = 5, out_channels: int = 1, width: int = 16, depth: int = 3) -> None:
        super().__init__()
        self.in_channels = check_int(in_channels, "in_channels", 1)
        self.out_channels = check_int(out_channels, "out_channels", 1)
        width = check_int(width, "width", 1)
        self.depth = check_int(depth, "depth", 1)
        chans = [width * 2**i for i in range(depth + 1)]
        self.down = nn.ModuleList(
            [_block(in_channels, chans[0])] + [_block(chans[i], chans[i + 1]) for i in range(depth)]
        )
        self.up = nn.ModuleList([_block(chans[i + 1] + chans[i], chans[i]) for i in reversed(range(depth))])
        self.head = nn.Conv2d(chans[0], out_channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        h = x
        for i, blk in enumerate(self.down):
            h = blk(h if i == 0 else F.max_pool2d(h, 2))
            skips.append(h)
        for blk, skip in zip(self.up, reversed(skips[:-1])):
            h = F.interpolate(h, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            h = blk(torch.cat([h, skip], dim=1))
        return self.head(h)

    @torch.no_grad()
    def predict(self, x: torch.Tensor) -> torch.Tensor:
        """The evaluation output: the forward pass clamped to ``[0, 1]``."""
        return self(x).clamp(0.0, 1.0)
