"""Apparent Relief without a mesh: curvatures and D from normal and depth images.

Pure torch (batched, differentiable, any device, ONNX-exportable through plain
ops; ``method="quadric"``, the depth-buffer analogue of the mesh path's quadric
fit, is not exportable): :func:`image_curvatures`, :func:`image_convexity`, :func:`normals_from_depth`
and their modules; :class:`Intrinsics` says what the camera is.
"""

from __future__ import annotations

from .._lazy import lazy_attributes
from .curvature import (
    DEFAULT_DEPTH_JUMP,
    DEFAULT_GRAZING,
    DEFAULT_PLANAR_THRESHOLD,
    DEFAULT_UNIT_TOLERANCE,
    curvature_validity,
    image_convexity,
    image_curvatures,
    normals_from_depth,
)
from .intrinsics import Intrinsics, as_intrinsics
from .scale import footprint_sigma, mean_edge_length, ring_radius

# The modules take G-buffers, and GBuffer.from_images builds on this package's functions: they
# load on first use (as the top-level package's names do), so importing the functions needs no GBuffer.
_LAZY = {"ImageCurvatures": "modules", "ImageConvexity": "modules", "NormalsFromDepth": "modules"}


__all__ = [
    "image_curvatures",
    "image_convexity",
    "curvature_validity",
    "normals_from_depth",
    "ImageCurvatures",
    "ImageConvexity",
    "NormalsFromDepth",
    "Intrinsics",
    "as_intrinsics",
    "footprint_sigma",
    "mean_edge_length",
    "ring_radius",
    "DEFAULT_DEPTH_JUMP",
    "DEFAULT_GRAZING",
    "DEFAULT_PLANAR_THRESHOLD",
    "DEFAULT_UNIT_TOLERANCE",
]

__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
