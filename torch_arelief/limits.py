"""The library's resource bounds, defined once; :mod:`torch_arelief.checks` enforces them.

Each bound is checked before any work starts, so a hostile or mistyped number is a typed error
in microseconds instead of minutes of work or an allocator crash. The docs' reliability page
states them and the memory they allow. Nothing here imports torch: the command line checks
its arguments against these before anything heavy loads.
"""

from __future__ import annotations

__all__ = [
    "MAX_IMAGE_PIXELS",
    "MAX_IMAGE_SIDE",
    "MAX_ARM_SIZE",
    "MAX_NUM_SCALES",
    "MAX_SIGMA",
    "SIGMA_FLOOR",
    "MAX_OUTLINE_WIDTH",
]

#: Most pixels of one image (H * W), and of one render target including supersampling.
MAX_IMAGE_PIXELS = 4096 * 4096
#: Longest side of an image, in pixels.
MAX_IMAGE_SIDE = 16384
#: Largest ARM (and toon texture) side a preset builds, in texels.
MAX_ARM_SIZE = 2048
#: Most smoothed scales ``b`` for exaggerated shading (the incremental object-space
#: smoothing costs ``2^b`` sparse products, and the coarsest scale is ``2^(b/2)`` times the finest).
MAX_NUM_SCALES = 8
#: Largest Gaussian scale of the curvedness and of the image-space smoothing, in pixels.
MAX_SIGMA = 256.0
#: A sigma is also at most the image's longer side, or this many pixels on smaller images:
#: a Gaussian much wider than the image smooths it to a constant (L = 0 everywhere).
SIGMA_FLOOR = 32.0
#: The widest outline (and ``lines`` style line) in pixels: the disc's texel reads grow with its square.
MAX_OUTLINE_WIDTH = 16.0
