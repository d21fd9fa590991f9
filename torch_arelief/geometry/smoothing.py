"""Multi-scale smoothed normals for exaggerated shading (Rusinkiewicz, Burns, DeCarlo 2006).

Scale ``i = 0 .. b`` is the normal field smoothed by a Gaussian of standard
deviation ``sigma_i = sigma_0 * sqrt(2)^i``: ``n_0`` is the finest (the
smallest smoothing, not the raw normals, so every scale has a well-defined
``sigma_i`` for the weights ``k_i ∝ sigma_i^lambda``) and ``n_b`` the base
coat. Two variants:

- :func:`smoothed_normals` works in **object space**, once per mesh: a
  Gaussian-weighted (optionally vertex-area-weighted) average of the vertex
  normals within ``truncate * sigma`` (Euclidean distance), renormalised.
  ``sigma_0 = sigma0_rel * mesh.mean_edge_length`` is in mesh units, so the
  smoothing follows the surface and is stable under zoom and camera motion;
  the result is rasterised as a vertex attribute (``(B, 3 (b + 1), H, W)``
  after interpolation).
- :func:`image_space_smoothed_normals` works on the **normal image** and needs
  no mesh: a mask-normalised Gaussian blur at ``sigma_i`` *pixels*,
  renormalised. Its scales are in pixels, so the same surface gets coarser
  smoothing when it is smaller on screen (automatic level of detail, like the
  curvedness), it changes as the camera zooms, and it blurs across depth
  discontinuities inside the silhouette (only the background is masked out).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from ..checks import (
    MAX_NUM_SCALES,
    check_float,
    check_int,
    check_not_meta,
    check_positive,
    check_same_device,
    check_shape,
    check_sigma_for_image,
    clean_pixels,
)
from ..errors import DTypeError, MeshError, ParameterError
from ..relief import DEFAULT_TRUNCATE, gaussian_kernels1d
from .mesh import Mesh

__all__ = [
    "smoothed_normals",
    "smoothing_sigmas",
    "gaussian_smoothing_operator",
    "image_space_smoothed_normals",
    "DEFAULT_NUM_SCALES",
    "DEFAULT_SIGMA0_REL",
    "DEFAULT_IMAGE_SIGMA0",
]

#: Default number of smoothed scales beyond ``n_0`` (``b``): ``3 (b + 1)`` channels.
DEFAULT_NUM_SCALES = 4
#: Default ``sigma_0`` in units of the mesh's mean edge length: 2 edges, so the coarsest of the
#: default 4 scales is 8 edges. Chosen by looking at the shared meshes (armadillo, lucy, bunny,
#: spot, fandisk at 512²): at 1 edge the finer scales differ by less than the scan noise on the
#: smooth models and the detail terms stay small (bunny: foreground spread 0.69 exaggerated
#: everywhere, against 0.79 at 2 edges); beyond 2 edges the picture no longer gains contrast.
DEFAULT_SIGMA0_REL = 2.0
#: Default finest image-space scale ``sigma_0`` in pixels (at 512²; measured as above: 1 px left
#: the smooth models grey, spread 0.23-0.40, 3 px gives 0.60-0.85).
DEFAULT_IMAGE_SIGMA0 = 3.0

_METHODS = ("incremental", "direct")
# Safe normalisation; below it a vector counts as zero.
_EPS = 1e-12


def smoothing_sigmas(num_scales: int, sigma0: float) -> np.ndarray:
    """``(b + 1,)`` float64: ``sigma_i = sigma0 * sqrt(2)^i``, ``i = 0 .. b``."""
    b = check_int(num_scales, "num_scales", 0, MAX_NUM_SCALES)
    s0 = check_positive(sigma0, "sigma0")
    return s0 * np.sqrt(2.0) ** np.arange(b + 1, dtype=np.float64)


def _vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    va = np.bincount(faces.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(vertices))
    # Vertices on no (or only degenerate) faces still need a weight, or their row sums to 0.
    return va + 1e-9 * max(float(va.mean()), 1e-300)


def gaussian_smoothing_operator(
    vertices: np.ndarray, sigma: float, weights: np.ndarray | None = None, truncate: float = DEFAULT_TRUNCATE
) -> Any:
    """The row-stochastic sparse matrix ``W`` of one Gaussian-weighted average.

    ``W_ij ∝ w_j exp(-|v_i - v_j|^2 / (2 sigma^2))`` for ``|v_i - v_j| <= truncate * sigma``
    (the point itself included), rows summing to 1. Neighbours come from a
    ``scipy.spatial.cKDTree`` pair query.

    Returns:
        a ``(V, V)`` ``scipy.sparse.csr_matrix`` (float64).
    """
    from scipy import sparse
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, dtype=np.float64)
    n = len(v)
    sigma = check_positive(sigma, "sigma")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    pairs = cKDTree(v).query_pairs(truncate * sigma, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    g = np.exp(-((v[i] - v[j]) ** 2).sum(axis=1) / (2.0 * sigma * sigma))
    diag = np.arange(n)
    rows = np.concatenate([i, j, diag])
    cols = np.concatenate([j, i, diag])
    vals = np.concatenate([g * w[j], g * w[i], w])
    # Row-normalise before building the matrix: one construction, no diagonal product.
    vals /= np.bincount(rows, weights=vals, minlength=n)[rows]
    # Sorting by row lets the CSR arrays be written directly (no COO -> CSR pass).
    order = np.argsort(rows.astype(np.int32))
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
    return sparse.csr_matrix((vals[order], cols[order], indptr), shape=(n, n))


def _normalise_rows(x: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    ln = np.linalg.norm(x, axis=1, keepdims=True)
    out = np.divide(x, ln, out=np.zeros_like(x), where=ln > _EPS)
    # Normals that cancel out (thin sheets at coarse scales) keep the unsmoothed direction.
    bad = ln[:, 0] <= _EPS
    out[bad] = fallback[bad]
    return out


def smoothed_normals(
    mesh: Any,
    num_scales: int = DEFAULT_NUM_SCALES,
    sigma0_rel: float = DEFAULT_SIGMA0_REL,
    *,
    area_weighted: bool = True,
    truncate: float = DEFAULT_TRUNCATE,
    method: str = "incremental",
    dtype: Any = np.float32,
    return_sigmas: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Object-space multi-scale normals ``(V, 3 (b + 1))``, finest first, unit length.

    Scale ``i`` is the Gaussian-weighted average of the vertex normals at
    ``sigma_i = sigma0_rel * mesh.mean_edge_length * sqrt(2)^i`` (mesh units),
    weighted by vertex area when ``area_weighted`` (so dense regions do not
    count more), renormalised. Computed once per parameter set and cached in
    ``mesh.cache``.

    Methods:
        - ``"incremental"`` (default): Gaussians compose by adding variances, so
          scale ``i + 1`` is scale ``i`` smoothed by ``sigma_i`` (``sigma_{i+1}^2 -
          sigma_i^2 = sigma_i^2``), which is ``2^i`` more applications of the one
          small ``sigma_0`` operator. Only one neighbour query at radius
          ``truncate * sigma_0`` (a few rings) is needed, and every step is a
          sparse matrix product; the result approximates the direct Gaussian
          (exact in the continuum for uniform sampling). It needs a kernel
          that the mesh samples well: with ``sigma0_rel >= 1`` it stays within
          half a degree of ``"direct"`` on average (measured on a bumpy grid);
          at ``sigma0_rel = 0.5`` it under-smooths the coarse scales (about 1 degree).
        - ``"direct"``: one operator per scale at ``sigma_i``, applied to the raw
          normals: the definition, ``O(V sigma_i^2)`` memory per scale. The reference.

    Args:
        mesh: a :class:`~torch_arelief.Mesh`.
        num_scales: ``b >= 0``, the number of scales beyond ``n_0``.
        sigma0_rel: ``sigma_0`` in mean edge lengths (> 0).
        area_weighted: weight neighbours by their vertex area.
        truncate: neighbourhood radius in units of sigma.
        method: ``"incremental"`` or ``"direct"``.
        dtype: ``np.float32`` (default, what the rasterizer uploads) or ``np.float64``.
        return_sigmas: also return the ``(b + 1,)`` sigmas in mesh units.

    Returns:
        ``(V, 3 (b + 1))`` array (channels ``3i .. 3i + 2`` are ``n_i``), and the
        sigmas when ``return_sigmas``.

    Raises:
        DTypeError: ``mesh`` is not a Mesh. ParameterError: bad ``num_scales``,
        ``sigma0_rel``, ``truncate``, ``method`` or ``dtype``.

    Example:
        >>> import trimesh
        >>> from torch_arelief import Mesh
        >>> s = trimesh.creation.icosphere(2)
        >>> smoothed_normals(Mesh(s.vertices, s.faces), num_scales=2).shape
        (162, 9)
    """

    if not isinstance(mesh, Mesh):
        raise DTypeError(f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__}")
    b = check_int(num_scales, "num_scales", 0, MAX_NUM_SCALES)
    rel = check_positive(sigma0_rel, "sigma0_rel")
    truncate = check_positive(truncate, "truncate")
    if method not in _METHODS:
        raise ParameterError(f"method: expected one of {', '.join(_METHODS)}, got {method!r}")
    dt = np.dtype(dtype)
    if dt not in (np.float32, np.float64):
        raise ParameterError(f"dtype: expected float32 or float64, got {dt}")
    # a string key: Mesh.__getstate__ filters the cache by key prefix (a tuple key broke pickling)
    key = f"smoothed_normals:{b}:{rel!r}:{bool(area_weighted)}:{truncate!r}:{method}"
    cached = mesh.cache.get(key)
    if cached is None:
        cached = _compute(mesh, b, rel, bool(area_weighted), truncate, method)
        mesh.cache[key] = cached
    normals, sigmas = cached
    out = normals.astype(dt, copy=True)
    return (out, sigmas.copy()) if return_sigmas else out


def _compute(
    mesh: Any, b: int, rel: float, area_weighted: bool, truncate: float, method: str
) -> tuple[np.ndarray, np.ndarray]:
    edge = mesh.mean_edge_length
    if not edge > 0:
        raise MeshError(f"{mesh.name}: mean edge length is {edge}; cannot set a smoothing scale")
    sigmas = smoothing_sigmas(b, rel * edge)
    base = np.asarray(mesh.vertex_normals, dtype=np.float64)
    weights = _vertex_areas(mesh.vertices, mesh.faces) if area_weighted else None
    scales = []
    if method == "direct":
        for s in sigmas:
            op = gaussian_smoothing_operator(mesh.vertices, float(s), weights, truncate)
            scales.append(_normalise_rows(op @ base, base))
    else:
        op = gaussian_smoothing_operator(mesh.vertices, float(sigmas[0]), weights, truncate)
        # The running average stays unnormalised: normalising between steps would
        # make it a different (non-linear) filter than the Gaussian it stands for.
        cur = op @ base
        scales.append(_normalise_rows(cur, base))
        for i in range(b):
            for _ in range(2**i):
                cur = op @ cur
            scales.append(_normalise_rows(cur, base))
    return np.concatenate(scales, axis=1), sigmas


def _blur(x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """Separable correlation of every channel with ``g``, zero padding."""
    bsz, c, h, w = x.shape
    r = (g.shape[0] - 1) // 2
    y = x.reshape(-1, 1, h, w)
    y = torch.nn.functional.conv2d(y, g.view(1, 1, 1, -1), padding=(0, r))
    y = torch.nn.functional.conv2d(y, g.view(1, 1, -1, 1), padding=(r, 0))
    return y.reshape(bsz, c, h, w)


def image_space_smoothed_normals(
    normal: torch.Tensor,
    mask: torch.Tensor,
    num_scales: int = DEFAULT_NUM_SCALES,
    sigma0: float = DEFAULT_IMAGE_SIGMA0,
    *,
    truncate: float = DEFAULT_TRUNCATE,
) -> torch.Tensor:
    """Image-space multi-scale normals: mask-normalised Gaussian blurs of the normal image.

    ``n_i = normalize(G_i * (m n) / G_i * m)`` on foreground pixels, 0 on the
    background, with ``G_i`` the Gaussian of ``sigma_i = sigma0 * sqrt(2)^i``
    pixels (``i = 0 .. b``). Dividing by ``G_i * m`` (normalised convolution)
    keeps the background's zeros from pulling silhouettes' normals; it does
    not stop blurring across depth discontinuities inside the silhouette. See
    the module docstring for how this differs from the object-space
    :func:`smoothed_normals`.

    Args:
        normal: ``(B, 3, H, W)`` camera-space unit normals, 0 on background.
        mask: ``(B, 1, H, W)`` foreground coverage.
        num_scales: ``b >= 0``.
        sigma0: the finest scale in pixels (> 0).
        truncate: kernel radius in units of sigma.

    Returns:
        ``(B, 3 (b + 1), H, W)``, finest first, unit on foreground and 0 on background.

    Example:
        >>> n = torch.zeros(1, 3, 16, 16); n[:, 2] = 1
        >>> image_space_smoothed_normals(n, torch.ones(1, 1, 16, 16), 2).shape
        torch.Size([1, 9, 16, 16])
    """
    bnd = check_shape(normal, ["B", "3", "H", "W"], "normal")
    check_float(normal, "normal")
    check_shape(mask, [str(bnd["B"]), "1", str(bnd["H"]), str(bnd["W"])], "mask")
    check_same_device(normal=normal, mask=mask)
    check_not_meta(normal=normal, mask=mask)
    b = check_int(num_scales, "num_scales", 0, MAX_NUM_SCALES)
    sigma0 = check_positive(sigma0, "sigma0")
    truncate = check_positive(truncate, "truncate")
    check_sigma_for_image(
        sigma0 * math.sqrt(2.0) ** b,
        normal.shape[2],
        normal.shape[3],
        f"sigma0 * sqrt(2)^num_scales (the coarsest scale, num_scales={b})",
    )
    # The non-finite policy: NaN/inf pixels are background and must not blur into their neighbours.
    normal, mask = clean_pixels(normal, mask.to(normal.dtype))
    if normal.numel() == 0:
        return normal.new_zeros(normal.shape[0], 3 * (b + 1), normal.shape[2], normal.shape[3])
    fg = (mask > 0).to(normal.dtype)
    x = torch.cat([normal * mask, mask], dim=1)
    out = []
    for i in range(b + 1):
        g, _ = gaussian_kernels1d(sigma0 * math.sqrt(2.0) ** i, truncate, device=normal.device, dtype=normal.dtype)
        y = _blur(x, g)
        f = y[:, :3] / y[:, 3:].clamp_min(1e-6)
        # Vectors too short for the dtype (0 / tiny mass on background pixels, half precision)
        # become 0, never 0 * inf = NaN; the clamp survives ONNX folding.
        sq = (f * f).sum(dim=1, keepdim=True)
        tiny = max(_EPS * _EPS, float(torch.finfo(f.dtype).tiny))
        f = torch.where(sq > tiny, f * torch.rsqrt(sq.clamp_min(tiny)), torch.zeros_like(f))
        out.append(f * fg)
    return torch.cat(out, dim=1)
