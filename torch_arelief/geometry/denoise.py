"""Curvature under the mesh's own noise: smoothing and a planar threshold scaled to it (issue #25, item 4).

``D = K / |K|`` is scale-free, so it is as sensitive to noise where ``|K|`` is
small as where it is large: on a scan, every vertex whose curvature is of the
order of the scanner's noise gets a D pointing anywhere, and cel shading or
X-Toon draws each such vertex as a speck of another tone. Where a convex
region meets a concave one, ``K`` passes through 0 and D turns over within a
vertex or two: the hard seams of ARM-controlled exaggerated shading (item 3).

The fix measures the noise and acts at its scale:

1. **Noise of K.** ``delta_i = K_i - (W K)_i``, with ``W`` the area-weighted
   Gaussian average of :func:`~torch_arelief.geometry.smoothing.gaussian_smoothing_operator`
   at ``sigma_0`` = :data:`NOISE_SIGMA_REL` mean edge lengths: what the
   curvature field does at the scale of a few vertices, which a smooth surface
   sampled by the mesh barely does and noise does entirely. The noise level is
   a robust standard deviation of ``|delta|``, ``eta = 1.4826 median |delta|``
   (inverse mesh units).
2. **Smoothing scaled to it.** With ``q = eta / median |K|`` (the noise-to-signal
   ratio: 0.01-0.1 on clean meshes, 0.3-0.7 on scans) K is averaged by ``p``
   applications of ``W``, ``p = ceil(SMOOTH_GAIN * q^2)`` clamped to
   ``[1, MAX_PASSES]`` (``p = 0`` below :data:`CLEAN_RATIO`): ``p`` passes of a Gaussian of ``sigma_0`` are one of
   ``sigma_0 sqrt(p)``, whose average over ``~p`` times more vertices divides
   the noise by about ``sqrt(p)``, so the passes grow with ``q^2``.
3. **A planar threshold at the remaining noise.** Where the smoothed ``|K|`` is
   below the noise still left (``eta_s``, measured the same way on the smoothed
   field), D is unreliable: the threshold of the planar ramp becomes
   ``max(planar_threshold(mesh), THRESHOLD_GAIN * eta_s)``, so D fades to 0
   (the ARM's centre, "flat") instead of turning over; the ramp is C1, so the
   picture stays continuous.
4. **The shading normals at the same scale.** Curvedness ``L`` is measured on the
   normal image, so the vertex normals' noise makes ``L`` (and cel shading's tone)
   speckle even where ``D`` is clean: the vertex normals are averaged by the same
   ``p`` passes (:func:`denoised_normals`). A clean mesh (``p = 0``) keeps its own.

:func:`denoised_mesh` does all of it for an entry point (``pipeline.rasterize`` by default).

Averaging ``k1`` and ``k2`` separately keeps ``k1 >= k2`` (the average of ordered
pairs is ordered) and leaves spheres, planes and cylinders exact; on a clean
mesh one pass changes ``D`` by a fraction of a degree.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ..checks import check_int, check_positive
from ..errors import DTypeError, MeshError
from .curvature import PrincipalCurvatures, planar_threshold, principal_curvatures
from .mesh import Mesh

__all__ = [
    "CurvatureNoise",
    "curvature_noise",
    "denoised_curvatures",
    "denoised_normals",
    "denoised_mesh",
    "CLEAN_RATIO",
    "DENOISE",
    "NOISE_SIGMA_REL",
    "SMOOTH_GAIN",
    "MAX_PASSES",
    "THRESHOLD_GAIN",
]

#: The scale of the noise measurement and of one smoothing pass, in mean edge lengths.
NOISE_SIGMA_REL = 1.5
#: Smoothing passes per squared noise-to-signal ratio (``p = ceil(SMOOTH_GAIN q^2)``).
SMOOTH_GAIN = 16.0
#: At most this many passes (a Gaussian of ``NOISE_SIGMA_REL sqrt(MAX_PASSES)`` = 6 edges).
MAX_PASSES = 16
#: The planar threshold in units of the remaining noise ``eta_s``.
THRESHOLD_GAIN = 2.0
#: Below this noise-to-signal ratio a mesh counts as clean and is not smoothed (measured: 0.01-0.10
#: on the procedural meshes and an icosphere, 0.18 on busted.stl; 0.33-0.70 on the bunny, armadillo and lucy scans).
CLEAN_RATIO = 0.2
#: Whether :func:`torch_arelief.pipeline.rasterize` denoises a mesh's curvature and normals by default.
DENOISE = True


class CurvatureNoise(NamedTuple):
    """What :func:`curvature_noise` measured (inverse mesh units but for ``ratio`` and ``passes``).

    Attributes:
        noise: ``eta``, the robust standard deviation of ``K - W K``.
        signal: the median ``|K|``.
        ratio: ``q = noise / signal``.
        passes: the smoothing passes ``p`` this noise asks for (0 below :data:`CLEAN_RATIO`).
    """

    noise: float
    signal: float
    ratio: float
    passes: int


def _robust(delta: np.ndarray) -> float:
    return float(1.4826 * np.median(np.linalg.norm(delta, axis=1))) if len(delta) else 0.0


def _operator(mesh: Mesh, sigma_rel: float) -> Any:
    from .smoothing import _vertex_areas, gaussian_smoothing_operator

    key = ("curvature_noise_operator", float(sigma_rel))
    op = mesh.cache.get(key)
    if op is None:
        edge = mesh.mean_edge_length
        if not edge > 0:
            raise MeshError(f"{mesh.name}: mean edge length is {edge}; cannot set a smoothing scale")
        op = gaussian_smoothing_operator(mesh.vertices, sigma_rel * edge, _vertex_areas(mesh.vertices, mesh.faces))
        mesh.cache[key] = op
    return op


def _k(curvature: Any, mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    if not (hasattr(curvature, "k1") and hasattr(curvature, "k2")):
        raise DTypeError(f"curvature: expected PrincipalCurvatures (k1, k2, bad), got {type(curvature).__name__}")
    k = np.stack([np.asarray(curvature.k1, dtype=np.float64), np.asarray(curvature.k2, dtype=np.float64)], axis=1)
    if k.shape != (mesh.num_vertices, 2):
        raise MeshError(f"{mesh.name}: expected curvature for {mesh.num_vertices} vertices, got shape {k.shape}")
    bad = np.asarray(getattr(curvature, "bad", np.zeros(len(k), bool)), dtype=bool)
    return np.where(np.isfinite(k), k, 0.0), bad | ~np.isfinite(k).all(axis=1)


def curvature_noise(mesh: Any, curvature: Any = None, *, sigma_rel: float = NOISE_SIGMA_REL) -> CurvatureNoise:
    """The noise of the curvature field of ``mesh`` (module docstring, step 1).

    Args:
        mesh: a :class:`~torch_arelief.Mesh`.
        curvature: its :class:`~torch_arelief.geometry.curvature.PrincipalCurvatures`
            (default ``principal_curvatures(mesh)``).
        sigma_rel: the measurement's Gaussian in mean edge lengths.

    Raises:
        DTypeError: not a Mesh, or curvature without ``k1``/``k2``. MeshError: curvature of the wrong length.

    Example:
        >>> import trimesh
        >>> s = trimesh.creation.icosphere(4)
        >>> curvature_noise(Mesh(s.vertices, s.faces)).ratio < 0.05  # a clean sphere: almost no noise
        True
    """
    if not isinstance(mesh, Mesh):
        raise DTypeError(f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__}")
    sigma_rel = check_positive(sigma_rel, "sigma_rel")
    k, bad = _k(principal_curvatures(mesh) if curvature is None else curvature, mesh)
    good = ~bad
    delta = k - _operator(mesh, sigma_rel) @ k
    eta = _robust(delta[good])
    signal = float(np.median(np.linalg.norm(k[good], axis=1))) if good.any() else 0.0
    ratio = eta / signal if signal > 0 else 0.0
    passes = 0 if ratio < CLEAN_RATIO else int(min(MAX_PASSES, max(1, math.ceil(SMOOTH_GAIN * ratio * ratio))))
    return CurvatureNoise(eta, signal, ratio, passes)


def denoised_curvatures(
    mesh: Any, curvature: Any = None, *, passes: int | None = None, sigma_rel: float = NOISE_SIGMA_REL,
) -> tuple[PrincipalCurvatures, float]:
    """Curvatures smoothed at the scale of their noise, and the planar threshold for their D.

    Args:
        mesh: a :class:`~torch_arelief.Mesh`.
        curvature: its principal curvatures (default ``principal_curvatures(mesh)``, libigl, cached).
        passes: smoothing passes (``0``: none; default: the noise's, :func:`curvature_noise`).
        sigma_rel: one pass's Gaussian in mean edge lengths.

    Returns:
        ``(PrincipalCurvatures, threshold)``: ``k1 >= k2`` smoothed (bad vertices keep 0 and their
        flag; they take no part in their neighbours' averages), and the planar threshold
        ``max(planar_threshold(mesh), THRESHOLD_GAIN * eta_s)`` to rasterise them with. Both are
        cached in ``mesh.cache`` for the default curvature.

    Raises:
        DTypeError, MeshError: as :func:`curvature_noise`; ParameterError: a bad ``passes``.

    Example:
        >>> import trimesh
        >>> s = trimesh.creation.icosphere(4, radius=2.0)
        >>> pc, t = denoised_curvatures(Mesh(s.vertices, s.faces))
        >>> bool(abs(pc.k1.mean() - 0.5) < 0.03 and (pc.k1 >= pc.k2).all())
        True
    """
    if not isinstance(mesh, Mesh):
        raise DTypeError(f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__}")
    if passes is not None:
        passes = check_int(passes, "passes", 0, 4 * MAX_PASSES)
    sigma_rel = check_positive(sigma_rel, "sigma_rel")
    key = ("denoised_curvatures", passes, float(sigma_rel))
    if curvature is None and key in mesh.cache:
        return mesh.cache[key]  # type: ignore[no-any-return]
    pc = principal_curvatures(mesh) if curvature is None else curvature
    k, bad = _k(pc, mesh)
    good = (~bad).astype(np.float64)
    op = _operator(mesh, sigma_rel)
    if passes is None:
        passes = curvature_noise(mesh, pc, sigma_rel=sigma_rel).passes
    # bad vertices carry no curvature: a mass-normalised average leaves them out of their neighbours'
    num, mass = k * good[:, None], good.copy()
    for _ in range(passes):
        num, mass = op @ num, op @ mass
    ks = np.divide(num, mass[:, None], out=np.zeros_like(num), where=mass[:, None] > 1e-12)
    ks[bad] = 0.0
    ks[:, 1] = np.minimum(ks[:, 1], ks[:, 0])  # rounding only: averages of ordered pairs are ordered
    eta_s = _robust((ks - op @ ks)[~bad])
    threshold = max(planar_threshold(mesh), THRESHOLD_GAIN * eta_s)
    out = (PrincipalCurvatures(ks[:, 0].copy(), ks[:, 1].copy(), bad.copy()), float(threshold))
    if curvature is None:
        mesh.cache[key] = out
    return out


def denoised_normals(mesh: Any, passes: int, *, sigma_rel: float = NOISE_SIGMA_REL) -> np.ndarray:
    """``(V, 3)`` unit vertex normals averaged by ``passes`` applications of the noise operator ``W``
    (area-weighted Gaussian of ``sigma_rel`` mean edge lengths); ``passes = 0`` is the mesh's own.

    Raises:
        DTypeError: not a Mesh. ParameterError: a bad ``passes``.
    """
    if not isinstance(mesh, Mesh):
        raise DTypeError(f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__}")
    passes = check_int(passes, "passes", 0, 4 * MAX_PASSES)
    n = np.asarray(mesh.vertex_normals, dtype=np.float64)
    if passes == 0:
        return n.copy()
    op = _operator(mesh, check_positive(sigma_rel, "sigma_rel"))
    cur = n
    for _ in range(passes):
        cur = op @ cur
    ln = np.linalg.norm(cur, axis=1, keepdims=True)
    return np.where(ln > 1e-12, cur / np.maximum(ln, 1e-300), n)


def denoised_mesh(mesh: Any) -> tuple[Mesh, PrincipalCurvatures, float]:
    """``(mesh', curvature, planar_threshold)`` to rasterise ``mesh`` with, denoised at its own noise.

    ``mesh'`` is ``mesh`` itself when it is clean (:data:`CLEAN_RATIO`), else the same vertices and
    faces with :func:`denoised_normals`; the curvature and threshold are :func:`denoised_curvatures`'.
    Cached in ``mesh.cache`` (the derived mesh keeps its own cache: smoothed normals, GL buffers).

    Raises:
        DTypeError: not a Mesh. MeshError: as :func:`curvature_noise`.
    """
    if not isinstance(mesh, Mesh):
        raise DTypeError(f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__}")
    key = ("denoised_mesh",)
    hit = mesh.cache.get(key)
    if hit is not None:
        return hit  # type: ignore[no-any-return]
    noise = curvature_noise(mesh)
    pc, threshold = denoised_curvatures(mesh, passes=noise.passes)
    out = mesh
    if noise.passes:
        out = Mesh(mesh.vertices, mesh.faces, name=mesh.name, vertex_normals=denoised_normals(mesh, noise.passes))
        out.repairs = getattr(mesh, "repairs", {})
        out.cache[("denoised_mesh",)] = (out, pc, threshold)
    result = (out, pc, threshold)
    mesh.cache[key] = result
    return result
