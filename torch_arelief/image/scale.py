"""The pre-smoothing that matches a mesh's curvature scale on screen.

The mesh path measures curvature with libigl's quadric fit over each vertex's
``rings``-ring (5 by default), i.e. over a patch about ``rings`` mean edge
lengths across, and interpolates it per pixel; the image path measures it from
differences of the normal image after a Gaussian of ``sigma`` pixels. For the
two to describe the same surface detail, ``sigma`` should follow the mesh's
edge length as the camera sees it: an edge ``e`` (mesh units) at depth ``d``
spans ``e * fy / d`` pixels with a perspective camera (``e / pixel_size``
orthographic). :func:`footprint_sigma` returns ``factor`` times that span at
the median foreground depth (one sigma for the image; a rasterised mesh's depth
range is usually small against its distance).

``factor = 1`` (:data:`DEFAULT_FOOTPRINT_FACTOR`, one edge per sigma, so the
Gaussian's +-2.5 sigma support spans the 5-ring) is what the real-mesh
agreement table in the README measured best on average; it is an option for a
user who rasterises a mesh and wants the image D to match the mesh D, not a
default of :func:`~torch_arelief.image.image_convexity` (a network's or an
engine's normal map has no mesh to take the scale from).
"""

from __future__ import annotations

from typing import Any

import torch

from ..checks import check_int, check_positive, check_shape, check_tensor
from ..errors import ParameterError
from .intrinsics import CameraLike, as_intrinsics

__all__ = [
    "footprint_sigma",
    "mean_edge_length",
    "ring_radius",
    "DEFAULT_FOOTPRINT_FACTOR",
    "DEFAULT_RINGS",
    "MIN_FOOTPRINT_SIGMA",
]

#: Sigma per projected mean edge length.
DEFAULT_FOOTPRINT_FACTOR = 1.0
#: The mesh path's k-ring (libigl's ``principal_curvature`` default, what the rasterizer's D uses).
DEFAULT_RINGS = 5
#: Below half a pixel the Gaussian no longer smooths anything that the differences see.
MIN_FOOTPRINT_SIGMA = 0.5


def mean_edge_length(mesh: Any) -> float:
    """Mean edge length (mesh units) of a :class:`~torch_arelief.Mesh` (or anything with
    ``vertices (V, 3)`` and ``faces (F, 3)``), each face contributing its three edges."""
    import numpy as np

    try:
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64)
    except (AttributeError, TypeError, ValueError) as exc:
        raise ParameterError(
            f"mesh: expected vertices (V, 3) and faces (F, 3), got {type(mesh).__name__} ({exc})"
        ) from None
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ParameterError(f"mesh: expected vertices (V, 3) and faces (F, 3), got {v.shape} and {f.shape}")
    e = np.concatenate([v[f[:, 0]] - v[f[:, 1]], v[f[:, 1]] - v[f[:, 2]], v[f[:, 2]] - v[f[:, 0]]])
    return float(np.linalg.norm(e, axis=1).mean())


def ring_radius(mesh: Any, rings: int = DEFAULT_RINGS) -> float:
    """The radius (mesh units) of ``method="quadric"``'s ball that stands for the mesh path's
    ``rings``-ring: ``rings`` mean edge lengths, libigl's own sphere-search equivalent of its
    k-ring (``principal_curvature(V, F, rings, use_k_ring=False)`` searches that ball).

    Example:
        >>> import trimesh
        >>> from torch_arelief import Mesh
        >>> s = trimesh.creation.icosphere(subdivisions=3)
        >>> round(ring_radius(Mesh(s.vertices, s.faces)) / mean_edge_length(Mesh(s.vertices, s.faces)), 6)
        5.0
    """

    return check_int(rings, "rings", 1) * mean_edge_length(mesh)


def footprint_sigma(
    edge_length: float,
    mask: torch.Tensor,
    depth: torch.Tensor | None = None,
    camera: CameraLike = None,
    *,
    factor: float = DEFAULT_FOOTPRINT_FACTOR,
) -> float:
    """Pre-smoothing (pixels) matching a mesh of mean edge ``edge_length`` on screen.

    Args:
        edge_length: mean edge length in mesh units (:func:`mean_edge_length`).
        mask: ``(B, 1, H, W)`` coverage (``> 0.5`` foreground).
        depth: ``(B, 1, H, W)`` distance along the view axis in mesh units (needed with a
            perspective camera).
        camera: a perspective :class:`~torch_arelief.image.Intrinsics` / ``Camera``, or an
            orthographic one with a pixel size.
        factor: sigma per projected edge length.

    Returns:
        ``max(factor * edge_length * fy / median_depth, MIN_FOOTPRINT_SIGMA)`` (perspective)
        or ``max(factor * edge_length / pixel_size, MIN_FOOTPRINT_SIGMA)`` (orthographic).

    Raises:
        ParameterError: no scale (perspective without depth, orthographic without a pixel
            size), no foreground pixel with a positive depth, non-positive inputs.

    Example:
        >>> from torch_arelief.image import Intrinsics
        >>> m = torch.ones(1, 1, 64, 64)
        >>> round(footprint_sigma(0.1, m, camera=Intrinsics.orthographic(0.05)), 3)
        2.0
    """
    e = check_positive(edge_length, "edge_length")
    f = check_positive(factor, "factor")
    check_tensor(mask, "mask")
    b = check_shape(mask, ["B", "1", "H", "W"], "mask")
    intr = as_intrinsics(camera)
    H, W = int(b["H"]), int(b["W"])
    p = intr.resolve(H, W)
    if intr.is_orthographic:
        if not intr.has_scale:
            raise ParameterError("footprint_sigma: an orthographic camera needs pixel_size or ortho_height")
        px = e / float(p["sy"])
    else:
        if depth is None:
            raise ParameterError("footprint_sigma: a perspective camera needs the depth map")
        check_shape(depth, [str(b["B"]), "1", str(H), str(W)], "depth")
        fg = (mask > 0.5) & (depth > 0) & torch.isfinite(depth)
        if not bool(fg.any()):
            raise ParameterError("footprint_sigma: expected foreground pixels with a positive depth, got none")
        px = e * float(p["fy"]) / float(depth[fg].double().median())
    return max(f * px, MIN_FOOTPRINT_SIGMA)
