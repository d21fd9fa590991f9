"""Curvature under the mesh's own noise: smoothing and a planar threshold scaled to it (issue #25, item 4).

``D = K / |K|`` is scale-free, so it is as sensitive to noise where ``|K|`` is
small as where it is large: on a noisy scan every vertex whose curvature is of
the order of the noise gets a D pointing anywhere, and the curvedness ``L``,
measured on the normal image, follows the noise of the vertex normals: cel
shading and X-Toon draw each such vertex as a speck of another tone.

Noise and detail look alike at one vertex; they differ between neighbours.
With ``W`` the area-weighted Gaussian average of
:func:`~torch_arelief.geometry.smoothing.gaussian_smoothing_operator` at
:data:`NOISE_SIGMA_REL` mean edge lengths, the **residual** of a vertex is how
far it sits off the averaged surface, less what the surface's own mean
curvature ``H`` explains (a Gaussian average of a surface moves it by ``H``
times the kernel's variance along the normal)::

    d_i = n_i . (v_i - (W v)_i) - H_i var_i

- **Detail** (a groove, a plate, a fold) spans several vertices: neighbouring
  residuals agree, their correlation over the mesh's edges ``rho`` is 0.4-0.96
  (measured: bunny 0.41, armadillo 0.56, fandisk 0.64, lucy 0.67, spot 0.73, a
  bumpy sphere 0.95, a torus knot 0.96).
- **Noise** (a range scanner's depth jitter) is independent per vertex: ``rho``
  is negative (-0.13 for Gaussian noise along the normals on a sphere and on a capsule).

So a mesh counts as **noisy** when ``rho < NOISY_CORRELATION`` (and its residuals
exceed :data:`NOISE_FLOOR`), and its noise
level is ``nu = 1.4826 median |d| / edge`` (mean edge lengths). A noisy mesh is
smoothed at that level; any other mesh is left exactly as it is, detail and all:

1. **Curvature**: K averaged by ``p = ceil(nu / NOISE_PER_PASS)`` applications
   of ``W`` (at most :data:`MAX_PASSES`); averages of ordered pairs stay ordered,
   so ``k1 >= k2`` holds.
2. **A planar threshold at the remaining noise**: with ``eta_s`` the robust
   size of ``K_s - W K_s`` after smoothing, D fades (the C1 planar ramp) where
   ``|K| < max(planar_threshold(mesh), THRESHOLD_GAIN * eta_s)``, instead of
   turning over.
3. **Shading normals**: the vertex normals averaged by the same ``p`` passes
   (:func:`denoised_normals`), since ``L`` reads them.
4. **Positions**: each vertex moved along its normal by what the same ``p`` passes
   remove, less the mean curvature's share (:func:`denoised_positions`), since the
   depth buffer, and so the outline's depth edges, reads them: without it the
   scan's jitter hid the surface behind it at the rim and the outline drew those
   occlusions as short interior lines (X-Toon's specks on the synthetic scan with
   its outline: 31, then 1).

:func:`denoised_mesh` does all of it for an entry point (``pipeline.rasterize`` by default).
Measured in ``docs/notes/2026-12-22-look-quality.md``.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ..checks import check_int, check_positive
from ..errors import DTypeError, MeshError
from .curvature import PrincipalCurvatures, planar_threshold, principal_curvatures
from .mesh import Mesh
from .smoothing import _vertex_areas, gaussian_smoothing_operator

__all__ = [
    "DENOISE",
    "MAX_PASSES",
    "NOISE_FLOOR",
    "NOISE_PER_PASS",
    "NOISE_SIGMA_REL",
    "NOISY_CORRELATION",
    "THRESHOLD_GAIN",
    "CurvatureNoise",
    "curvature_noise",
    "denoised_curvatures",
    "denoised_mesh",
    "denoised_normals",
    "denoised_positions",
]

#: The scale of the noise measurement and of one smoothing pass, in mean edge lengths.
NOISE_SIGMA_REL = 1.5
#: Below this neighbour correlation of the residuals a mesh is noisy (module docstring).
NOISY_CORRELATION = 0.2
#: Residuals under this many mean edge lengths are no noise whatever their correlation: an
#: icosphere's are the discretisation (0.009 with 162 vertices, 0.033 with 42), against 0.077 and
#: 0.16 for the noisy capsule and the synthetic scan.
NOISE_FLOOR = 0.05
#: Noise (in mean edge lengths) one smoothing pass removes: ``p = ceil(nu / NOISE_PER_PASS)``
#: (measured: 3 passes on the noisy capsule, nu = 0.08, and 7 on the synthetic scan, nu = 0.16,
#: take cel and X-Toon under 20 specks at 512²).
NOISE_PER_PASS = 0.025
#: At most this many passes (a Gaussian of ``NOISE_SIGMA_REL sqrt(MAX_PASSES)`` = 6 edges).
MAX_PASSES = 16
#: The planar threshold in units of the remaining curvature noise ``eta_s``.
THRESHOLD_GAIN = 2.0
#: Whether :func:`torch_arelief.pipeline.rasterize` denoises a noisy mesh by default.
DENOISE = True


class CurvatureNoise(NamedTuple):
    """What :func:`curvature_noise` measured.

    Attributes:
        correlation: ``rho``, the correlation of neighbouring vertices' residuals (over the edges).
        noise: ``nu``, the robust size of the residuals in mean edge lengths.
        noisy: ``rho < NOISY_CORRELATION`` and ``noise > NOISE_FLOOR``.
        passes: the smoothing passes this noise asks for (0 when not noisy).
    """

    correlation: float
    noise: float
    noisy: bool
    passes: int


def _robust(delta: np.ndarray) -> float:
    return float(1.4826 * np.median(np.linalg.norm(delta, axis=1))) if len(delta) else 0.0


def _operator(mesh: Mesh, sigma_rel: float) -> Any:
    key = f"denoise:operator:{float(sigma_rel)!r}"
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
    """Whether ``mesh`` is noisy, and how much (module docstring).

    Args:
        mesh: a :class:`~torch_arelief.Mesh`.
        curvature: its :class:`~torch_arelief.geometry.curvature.PrincipalCurvatures`
            (default ``principal_curvatures(mesh)``), for the mean curvature ``H``.
        sigma_rel: the measurement's Gaussian in mean edge lengths.

    Raises:
        DTypeError: not a Mesh, or curvature without ``k1``/``k2``. MeshError: curvature of the wrong
        length, a mesh without edges. ParameterError: ``sigma_rel <= 0``.

    Example:
        >>> import trimesh
        >>> s = trimesh.creation.icosphere(4)
        >>> curvature_noise(Mesh(s.vertices, s.faces)).noisy  # a clean sphere
        False
    """
    if not isinstance(mesh, Mesh):
        raise DTypeError(f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__}")
    sigma_rel = check_positive(sigma_rel, "sigma_rel")
    key = f"denoise:noise:{float(sigma_rel)!r}"
    if curvature is None and key in mesh.cache:
        return mesh.cache[key]  # type: ignore[no-any-return]
    k, bad = _k(principal_curvatures(mesh) if curvature is None else curvature, mesh)
    op = _operator(mesh, sigma_rel)
    v = mesh.vertices
    coo = op.tocoo()
    # the kernel's variance per vertex (2D: half the weighted mean squared distance)
    var = np.bincount(coo.row, weights=coo.data * ((v[coo.row] - v[coo.col]) ** 2).sum(axis=1), minlength=len(v)) / 2.0
    h = 0.5 * (k[:, 0] + k[:, 1])
    d = ((v - op @ v) * np.asarray(mesh.vertex_normals)).sum(axis=1) - var * h
    good = ~bad
    d = np.where(good, d - np.median(d[good]) if good.any() else d, 0.0)
    f = mesh.faces
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges = edges[good[edges[:, 0]] & good[edges[:, 1]]]
    denom = float((d[edges] ** 2).mean()) if len(edges) else 0.0
    rho = float((d[edges[:, 0]] * d[edges[:, 1]]).mean()) / denom if denom > 0 else 1.0
    nu = float(1.4826 * np.median(np.abs(d[good]))) / mesh.mean_edge_length if good.any() else 0.0
    noisy = rho < NOISY_CORRELATION and nu > NOISE_FLOOR
    passes = int(min(MAX_PASSES, max(1, math.ceil(nu / NOISE_PER_PASS)))) if noisy else 0
    out = CurvatureNoise(rho, nu, noisy, passes)
    if curvature is None:
        mesh.cache[key] = out
    return out


def denoised_curvatures(
    mesh: Any,
    curvature: Any = None,
    *,
    passes: int | None = None,
    sigma_rel: float = NOISE_SIGMA_REL,
) -> tuple[PrincipalCurvatures, float]:
    """Curvatures smoothed at the scale of their noise, and the planar threshold for their D.

    Args:
        mesh: a :class:`~torch_arelief.Mesh`.
        curvature: its principal curvatures (default ``principal_curvatures(mesh)``, libigl, cached).
        passes: smoothing passes (``0``: none, only the threshold; default: the noise's,
            :func:`curvature_noise`, 0 for a mesh that is not noisy).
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
    key = f"denoise:curvatures:{passes}:{float(sigma_rel)!r}"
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


def denoised_positions(
    mesh: Any, passes: int, curvature: PrincipalCurvatures, *, sigma_rel: float = NOISE_SIGMA_REL
) -> np.ndarray:
    """``(V, 3)`` vertices moved along their normals by what ``passes`` applications of ``W`` remove,
    less what the (denoised) mean curvature explains: ``v' = v + n ((W^p v - v) . n + p var H)``.

    On a smooth surface ``W^p v - v`` is the Gaussian's shrinkage ``-p var H n`` (``var`` the kernel's
    per-vertex variance, as in :func:`curvature_noise`), so the surface stays where it is; a noisy one
    loses the offsets its neighbours do not share, and the depth buffer (the outline's depth edges)
    sees the surface that the denoised normals and curvature describe. ``passes = 0``: the mesh's own.
    """
    if not isinstance(mesh, Mesh):
        raise DTypeError(f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__}")
    passes = check_int(passes, "passes", 0, 4 * MAX_PASSES)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if passes == 0:
        return v.copy()
    op = _operator(mesh, check_positive(sigma_rel, "sigma_rel"))
    k, bad = _k(curvature, mesh)
    coo = op.tocoo()
    var = np.bincount(coo.row, weights=coo.data * ((v[coo.row] - v[coo.col]) ** 2).sum(axis=1), minlength=len(v)) / 2.0
    h = np.where(bad, 0.0, 0.5 * (k[:, 0] + k[:, 1]))
    cur = v
    for _ in range(passes):
        cur = op @ cur
    n = np.asarray(mesh.vertex_normals, dtype=np.float64)
    step = ((cur - v) * n).sum(axis=1) + passes * var * h
    return v + n * step[:, None]


def denoised_mesh(mesh: Any, passes: int | None = None) -> tuple[Mesh, PrincipalCurvatures, float]:
    """``(mesh', curvature, planar_threshold)`` to rasterise ``mesh`` with, denoised at its own noise.

    ``mesh'`` is ``mesh`` itself, with its own curvature and planar threshold, when it is not noisy
    (:func:`curvature_noise`); else the same faces with :func:`denoised_positions` and
    :func:`denoised_normals`, and
    :func:`denoised_curvatures`' curvature and threshold, at the measured number of passes.
    ``passes`` forces that many smoothing passes whatever the measurement (``0``: the mesh as it is).
    Cached in ``mesh.cache`` (the derived mesh keeps its own cache: smoothed normals, GL buffers).

    Raises:
        DTypeError: not a Mesh. MeshError: as :func:`curvature_noise`. ParameterError: a bad ``passes``.
    """
    if not isinstance(mesh, Mesh):
        raise DTypeError(f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__}")
    if passes is not None:
        passes = check_int(passes, "passes", 0, 4 * MAX_PASSES)
    key = f"denoise:mesh:{passes}"
    hit = mesh.cache.get(key)
    if hit is not None:
        return hit  # type: ignore[no-any-return]
    p = curvature_noise(mesh).passes if passes is None else passes
    if p:
        pc, threshold = denoised_curvatures(mesh, passes=p)
    else:
        pc, threshold = principal_curvatures(mesh), planar_threshold(mesh)
    out = mesh
    if p:
        out = Mesh(
            denoised_positions(mesh, p, pc), mesh.faces, name=mesh.name, vertex_normals=denoised_normals(mesh, p)
        )
        out.repairs = getattr(mesh, "repairs", {})
        out.cache["denoise:mesh:0"] = (out, pc, threshold)
    result = (out, pc, threshold)
    mesh.cache[key] = result
    return result
