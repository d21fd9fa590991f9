"""The module twins of the image-space functions (:mod:`torch_arelief.image.curvature`).

They hold a camera and the options, and take a :class:`~torch_arelief.GBuffer` or tensors;
the functions themselves know nothing of G-buffers, so ``GBuffer.from_images`` can build on
them without an import cycle.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from ..checks import check_positive, check_range, tracing
from ..errors import DTypeError
from ..gbuffer import GBuffer, unpack
from .curvature import (
    DEFAULT_DEPTH_JUMP,
    DEFAULT_GRAZING,
    DEFAULT_PLANAR_THRESHOLD,
    DEFAULT_UNIT_TOLERANCE,
    _check_method,
    _check_options,
    _check_units,
    _use_fast,
    image_convexity,
    image_curvatures,
    normals_from_depth,
)
from .intrinsics import CameraLike, Intrinsics, as_intrinsics  # noqa: F401 - Intrinsics: the doctests'

__all__ = ["ImageCurvatures", "ImageConvexity", "NormalsFromDepth"]


def _normal_mask_depth(
    inputs: tuple[Any, ...], depth: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """A G-buffer (its depth where it is non-zero), or ``normal, mask`` and an optional ``depth``
    (a third tensor, or the keyword)."""
    if len(inputs) == 1 and isinstance(inputs[0], GBuffer):
        g = inputs[0]
        if depth is None and not tracing() and bool(((g.depth > 0) & (g.mask > 0.5)).any()):
            depth = g.depth
        return g.normal, g.mask, depth
    if len(inputs) == 3 and depth is None:
        normal, mask, depth = unpack(inputs, ("normal", "mask", "depth"))
        return normal, mask, depth
    if len(inputs) != 2:
        raise DTypeError(
            f"expected a GBuffer or the tensors normal, mask (and optionally depth), got {len(inputs)} arguments"
        )
    normal, mask = unpack(inputs, ("normal", "mask"))
    return normal, mask, depth


class _ImageModule(nn.Module):
    def __init__(
        self,
        camera: CameraLike = None,
        sigma: float | None = None,
        *,
        grazing: float = DEFAULT_GRAZING,
        depth_jump: float = DEFAULT_DEPTH_JUMP,
        normalize: bool = False,
        tolerance: float = DEFAULT_UNIT_TOLERANCE,
        backend: str = "auto",
        method: str = "derivative",
        radius: float | None = None,
        max_samples: int = 16,
    ) -> None:
        super().__init__()
        _use_fast(backend)
        self.backend = backend
        # checked once here (True stands in for the depth, which comes with each call)
        _check_method(method, sigma, True, radius, max_samples)
        self.method, self.radius, self.max_samples = method, radius, max_samples
        self.camera = as_intrinsics(camera)
        self.sigma, self.grazing, self.depth_jump = _check_options(sigma, grazing, depth_jump)
        self.normalize = bool(normalize)
        self.tolerance = check_positive(tolerance, "tolerance")

    def _kw(self) -> dict[str, Any]:
        return dict(
            camera=self.camera,
            sigma=self.sigma,
            grazing=self.grazing,
            depth_jump=self.depth_jump,
            normalize=self.normalize,
            tolerance=self.tolerance,
            backend=self.backend,
            method=self.method,
            radius=self.radius,
            max_samples=self.max_samples,
        )

    def extra_repr(self) -> str:
        fit = f", method='quadric', radius={self.radius}" if self.method == "quadric" else ""
        return f"camera={self.camera!r}, sigma={self.sigma}, grazing={self.grazing}, depth_jump={self.depth_jump}{fit}"


class ImageCurvatures(_ImageModule):
    """Module twin of :func:`image_curvatures` (holds the camera and the options).

    Shape:
        - Input: a :class:`~torch_arelief.GBuffer` (its depth is used where it is non-zero), or
          ``normal (B, 3, H, W)``, ``mask (B, 1, H, W)`` and optionally ``depth (B, 1, H, W)``.
        - Output: ``(B, 2, H, W)``.

    Example:
        >>> n = torch.zeros(2, 3, 8, 8); n[:, 2] = 1
        >>> ImageCurvatures()(n, torch.ones(2, 1, 8, 8)).shape
        torch.Size([2, 2, 8, 8])
    """

    def forward(self, *inputs: Any, depth: torch.Tensor | None = None) -> torch.Tensor:
        normal, mask, depth = _normal_mask_depth(inputs, depth)
        return image_curvatures(normal, mask, depth=depth, **self._kw())


class ImageConvexity(_ImageModule):
    """Module twin of :func:`image_convexity`; the ``convexity="image"`` option of every style holds one.

    Args:
        camera, sigma, grazing, depth_jump, normalize, tolerance, backend, method, radius, max_samples: see
            :func:`image_curvatures`.
        planar_threshold, threshold_units: see :func:`image_convexity`.

    Shape:
        - Input: as :class:`ImageCurvatures`.
        - Output: ``D (B, 2, H, W)``.

    Example:
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> ImageConvexity(Intrinsics.perspective(40.0))(n, torch.ones(1, 1, 8, 8)).shape
        torch.Size([1, 2, 8, 8])
    """

    def __init__(
        self,
        camera: CameraLike = None,
        sigma: float | None = None,
        *,
        planar_threshold: float = DEFAULT_PLANAR_THRESHOLD,
        threshold_units: str = "pixel",
        grazing: float = DEFAULT_GRAZING,
        depth_jump: float = DEFAULT_DEPTH_JUMP,
        normalize: bool = False,
        tolerance: float = DEFAULT_UNIT_TOLERANCE,
        backend: str = "auto",
        method: str = "derivative",
        radius: float | None = None,
        max_samples: int = 16,
    ) -> None:
        super().__init__(
            camera,
            sigma,
            grazing=grazing,
            depth_jump=depth_jump,
            normalize=normalize,
            tolerance=tolerance,
            backend=backend,
            method=method,
            radius=radius,
            max_samples=max_samples,
        )
        self.planar_threshold = check_range(planar_threshold, "planar_threshold", 0.0, math.inf)
        self.threshold_units = _check_units(threshold_units)

    def forward(self, *inputs: Any, depth: torch.Tensor | None = None) -> torch.Tensor:
        normal, mask, depth = _normal_mask_depth(inputs, depth)
        return image_convexity(
            normal,
            mask,
            depth=depth,
            planar_threshold=self.planar_threshold,
            threshold_units=self.threshold_units,
            **self._kw(),
        )


class NormalsFromDepth(nn.Module):
    """Module twin of :func:`normals_from_depth`.

    Shape:
        - Input: ``depth (B, 1, H, W)``, ``mask (B, 1, H, W)``.
        - Output: ``(B, 3, H, W)``.

    Example:
        >>> NormalsFromDepth()(torch.full((1, 1, 8, 8), 2.0), torch.ones(1, 1, 8, 8)).shape
        torch.Size([1, 3, 8, 8])
    """

    def __init__(self, camera: CameraLike = None, *, depth_jump: float = DEFAULT_DEPTH_JUMP) -> None:
        super().__init__()
        self.camera = as_intrinsics(camera)
        self.depth_jump = check_positive(depth_jump, "depth_jump")

    def forward(self, depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return normals_from_depth(depth, mask, self.camera, depth_jump=self.depth_jump)
