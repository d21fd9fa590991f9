"""Per-vertex principal curvatures and the convexity direction D.

The paper's shape descriptor needs, per vertex, the signed principal
curvatures ``k1 >= k2`` (convex positive for outward normals, so a sphere of
radius ``R`` has ``k1 = k2 = +1/R``) and the scale-free convexity direction
``D = K / |K|`` with ``K = (k1, k2)``. Curvature comes from libigl's quadric
fit (``igl.principal_curvature``), which is too slow to run per frame on large
meshes, so the result is cached in ``mesh.cache``.

Sign convention, measured on libigl 2.6: an icosphere with outward
(counter-clockwise seen from outside) winding gets ``PV1 = PV2 = +1/R`` and
the same sphere with reversed faces gets ``-1/R``; the sign therefore follows
the face winding, which is why :func:`~torch_arelief.geometry.mesh.load_mesh` makes
closed meshes outward-wound. The code still checks the order ``k1 >= k2``
itself instead of trusting the backend.
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from typing import Any, NamedTuple

import numpy as np
import torch

from ..checks import check_int, check_positive, require
from ..convexity import planar_ramp
from ..errors import DTypeError, MeshError, ParameterError, ShapeError
from .dynamic_curvature import (
    DEFAULT_RINGS,
    DEFAULT_SMOOTHING,
    CurvatureOperator,
    TorchCurvatures,
)
from .mesh import Mesh

__all__ = [
    "METHODS",
    "PrincipalCurvatures",
    "principal_curvatures",
    "planar_threshold",
    "convexity_direction",
    "DEFAULT_PLANAR_REL",
    "OPERATOR_CACHE_SIZE",
]

#: Relative planar threshold: ``|K| < DEFAULT_PLANAR_REL / diagonal`` counts as
#: flat. With 0.5 a point is planar when its curvature radius ``1/|K|`` exceeds
#: twice the object's bounding-box diagonal, i.e. the surface bends by less than
#: about a radian across the whole object. That is far flatter than any visible
#: feature (a bump on the object has a radius well below the object size) but
#: well above the quadric fit's noise on a plane, which is ~0 on exact planes and
#: a few percent of ``1/diagonal`` on tessellated curved meshes.
DEFAULT_PLANAR_REL = 0.5

#: Topologies whose :class:`CurvatureOperator` (neighbour tables) ``principal_curvatures(V, F)``
#: keeps, least recently used first out. A 100k-vertex mesh's 5-ring tables take about 130 MiB (measured).
OPERATOR_CACHE_SIZE = 4
_OPERATORS: OrderedDict[tuple[Any, ...], CurvatureOperator] = OrderedDict()
_OPERATORS_LOCK = threading.Lock()


class PrincipalCurvatures(NamedTuple):
    """Signed principal curvatures per vertex, in inverse mesh units.

    Attributes:
        k1: ``(V,)`` float64, the larger principal curvature.
        k2: ``(V,)`` float64, the smaller one; ``k1 >= k2`` everywhere.
        bad: ``(V,)`` bool, vertices where the fit failed (too few neighbours,
            unreferenced, non-finite result); their ``k1`` and ``k2`` are 0.
    """

    k1: np.ndarray
    k2: np.ndarray
    bad: np.ndarray


def _as_mesh(mesh: Any) -> Any:

    if isinstance(mesh, Mesh):
        return mesh
    raise DTypeError(f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__}")


METHODS = ("libigl", "quadric")


def principal_curvatures(
    mesh_or_vertices: Any,
    faces: Any = None,
    *,
    method: str | None = None,
    radius: int = 5,
    rings: int | None = None,
    smoothing: int | None = None,
) -> Any:
    """Principal curvatures of a mesh, or of a batch of frames with fixed faces.

    Two methods (curvature estimators):

    - ``"libigl"`` (the default for a :class:`Mesh`): libigl's quadric fit on
      the ``radius``-ring of each vertex, cached in ``mesh.cache``; about
      1-2 s per 100k vertices, so computed once per static mesh.
    - ``"quadric"`` (the default for vertex arrays): the vectorised torch fit
      of :class:`~torch_arelief.geometry.dynamic_curvature.CurvatureOperator`
      (libigl's osculating quadric with its tilt terms on the ``rings``-ring,
      then ``smoothing`` passes of the curvature tensor) on ``(V, 3)`` or ``(T, V, 3)`` frames, on
      CPU or CUDA. The same fit as libigl's, at libigl's default 5-ring: D
      within 5 deg of libigl's on 98.5-99.9 % of the shared meshes'
      non-planar vertices (see the README's "Dynamic scenes" section for
      speed and accuracy; ``rings=1`` for coarse meshes). The operator's
      topology tables are built once per faces and kept for the last
      :data:`OPERATOR_CACHE_SIZE` topologies (keyed by the faces' content), so
      calling this per frame costs about what a kept ``CurvatureOperator`` does.

    Args:
        mesh_or_vertices: a :class:`~torch_arelief.geometry.mesh.Mesh`, or
            vertex positions ``(V, 3)`` / ``(T, V, 3)`` (numpy or torch) with
            ``faces``.
        faces: ``(F, 3)`` triangle indices, required with vertex arrays, not
            allowed with a Mesh.
        method: ``"libigl"`` or ``"quadric"``; default: libigl for a Mesh,
            quadric for arrays.
        radius: libigl's k-ring size, an int >= 2.
        rings: quadric fit rings (default 5).
        smoothing: quadric tensor-smoothing passes (default 0).

    Returns:
        For a Mesh: :class:`PrincipalCurvatures` with ``k1, k2`` float64
        ``(V,)`` numpy arrays and ``bad`` (cached per method and parameters:
        treat as read-only). For vertex arrays: a
        :class:`~torch_arelief.geometry.dynamic_curvature.TorchCurvatures` of
        tensors shaped like the frames (``(V,)`` or ``(T, V)``).

    Raises:
        DTypeError: ``mesh`` is not a Mesh or arrays, ``radius`` not an int.
        ParameterError: ``radius < 2``, an unknown ``method``, ``faces`` given
            with a Mesh or missing with arrays, non-finite vertices (the
            message names frame and vertex).
        ShapeError: frames not ``(V, 3)``/``(T, V, 3)`` for these faces.
        MeshError: libigl failed on this mesh (the message names it).

    Example:
        >>> import trimesh
        >>> from torch_arelief.geometry.mesh import Mesh
        >>> s = trimesh.creation.icosphere(subdivisions=4, radius=2.0)
        >>> pc = principal_curvatures(Mesh(s.vertices, s.faces))
        >>> bool(abs(pc.k1.mean() - 0.5) < 0.03 and (pc.k1 >= pc.k2).all())
        True
        >>> q = principal_curvatures(s.vertices, s.faces)  # the same fit, vectorised, per frame
        >>> round(float(q.k1.mean()), 4) == round(float(pc.k1.mean()), 4)
        True
    """

    if method is not None and method not in METHODS:
        raise ParameterError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    if isinstance(mesh_or_vertices, Mesh):
        if faces is not None:
            raise ParameterError("faces: a Mesh carries its own faces; pass faces only with vertex arrays")
        if (method or "libigl") == "quadric":
            return _quadric_of_mesh(mesh_or_vertices, rings, smoothing)
        return _libigl(mesh_or_vertices, radius)
    if not isinstance(mesh_or_vertices, (np.ndarray, torch.Tensor, list, tuple)):
        raise DTypeError(
            f"mesh: expected a torch_arelief.Mesh or vertex arrays (V, 3) / (T, V, 3), "
            f"got {type(mesh_or_vertices).__name__}"
        )
    if faces is None:
        raise ParameterError(
            f"faces: vertex arrays need faces (F, 3); got vertices of type {type(mesh_or_vertices).__name__} "
            "and no faces (or pass a torch_arelief.Mesh)"
        )
    op = _operator(faces, _num_vertices(mesh_or_vertices), **_quadric_kwargs(rings, smoothing))
    if (method or "quadric") == "quadric":
        return op(mesh_or_vertices)
    # libigl per frame: a reference (slow), same input and output types as the torch path.
    x = op.check_frames(mesh_or_vertices)
    f = op.faces.cpu().numpy()
    out = [_libigl(Mesh(fr.cpu().double().numpy(), f, name=f"frame {t}"), radius) for t, fr in enumerate(x)]
    k1, k2, bad = (torch.from_numpy(np.stack([getattr(o, a) for o in out])) for a in ("k1", "k2", "bad"))
    if getattr(mesh_or_vertices, "ndim", 3) == 2:
        return TorchCurvatures(k1[0], k2[0], bad[0])
    return TorchCurvatures(k1, k2, bad)


def _num_vertices(v: Any) -> int | None:
    shape = getattr(v, "shape", None)
    if shape is None:
        try:
            shape = np.shape(v)
        except Exception:  # noqa: BLE001 - check_frames reports the real problem
            return None
    return int(shape[-2]) if len(shape) >= 2 else None


def _faces_key(faces: Any) -> tuple[Any, ...] | None:
    """The content of ``faces``: a SHA-1 of its bytes, its dtype and its shape (never ``id()``:
    an array edited in place, or a new array at a recycled address, must not hit)."""
    if isinstance(faces, torch.Tensor):
        a = faces.detach().cpu().contiguous().numpy()
    else:
        try:
            a = np.ascontiguousarray(faces)
        except (TypeError, ValueError):
            raise DTypeError(f"faces: expected an integer (F, 3) array, got {type(faces).__name__}") from None
    if a.dtype == object:  # ragged or mixed input: not cached, CurvatureOperator names the problem
        return None
    digest = hashlib.sha1(memoryview(a.reshape(-1)).cast("B"), usedforsecurity=False).hexdigest()
    return digest, a.dtype.str, a.shape


def _operator(faces: Any, num_vertices: int | None, *, rings: int, smoothing: int) -> CurvatureOperator:
    """The :class:`CurvatureOperator` of these faces, from the last :data:`OPERATOR_CACHE_SIZE` topologies.

    Building the tables costs seconds on 100k vertices; a call with the same faces
    (equal content, vertex count, rings and smoothing) reuses them.
    """
    content = _faces_key(faces)
    key = None if content is None else (*content, num_vertices, rings, smoothing)
    if key is not None:
        with _OPERATORS_LOCK:
            op = _OPERATORS.get(key)
            if op is not None:
                _OPERATORS.move_to_end(key)
                return op
    op = CurvatureOperator(faces, rings=rings, smoothing=smoothing, num_vertices=num_vertices)
    if key is not None:
        with _OPERATORS_LOCK:
            _OPERATORS[key] = op
            while len(_OPERATORS) > OPERATOR_CACHE_SIZE:
                _OPERATORS.popitem(last=False)
    return op


def _quadric_kwargs(rings: int | None, smoothing: int | None) -> dict[str, int]:
    return {
        "rings": DEFAULT_RINGS if rings is None else rings,
        "smoothing": DEFAULT_SMOOTHING if smoothing is None else smoothing,
    }


def _quadric_of_mesh(m: Any, rings: int | None, smoothing: int | None) -> PrincipalCurvatures:
    kw = _quadric_kwargs(rings, smoothing)
    key = f"principal_curvatures:quadric:r{kw['rings']}:s{kw['smoothing']}"
    hit = m.cache.get(key)
    if hit is not None:
        return hit
    op = CurvatureOperator(m.faces, m.num_vertices, **kw, dtype=torch.float64)
    pc = op(torch.from_numpy(np.ascontiguousarray(m.vertices, dtype=np.float64)))
    result = PrincipalCurvatures(pc.k1.numpy(), pc.k2.numpy(), pc.bad.numpy())
    m.cache[key] = result
    return result


def _libigl(mesh: Any, radius: int) -> PrincipalCurvatures:
    m = _as_mesh(mesh)
    radius = check_int(radius, "radius", minimum=2)
    key = f"principal_curvatures:r{radius}"
    hit = m.cache.get(key)
    if hit is not None:
        return hit
    igl = require("igl", "mesh", "principal_curvatures")

    v = np.ascontiguousarray(m.vertices, dtype=np.float64)
    f = np.ascontiguousarray(m.faces, dtype=np.int64)
    n = len(v)
    try:
        out = igl.principal_curvature(v, f, radius, True)
    except Exception as exc:  # noqa: BLE001 - any backend failure becomes a MeshError
        raise MeshError(f"{m.name}: libigl principal_curvature failed ({type(exc).__name__}: {exc})") from None
    if len(out) < 5:
        raise MeshError(
            f"{m.name}: libigl principal_curvature returned {len(out)} values, expected 5 "
            "(PD1, PD2, PV1, PV2, bad_vertices; libigl >= 2.5 is needed)"
        )
    pv1 = np.asarray(out[2], dtype=np.float64).reshape(-1)
    pv2 = np.asarray(out[3], dtype=np.float64).reshape(-1)
    if pv1.shape != (n,) or pv2.shape != (n,):
        raise MeshError(f"{m.name}: libigl returned curvature of shape {pv1.shape}/{pv2.shape}, expected ({n},)")
    bad = np.zeros(n, dtype=bool)
    bad_idx = np.asarray(out[4], dtype=np.int64).reshape(-1)
    bad_idx = bad_idx[(bad_idx >= 0) & (bad_idx < n)]
    bad[bad_idx] = True
    # Vertices no face references get 0 from libigl without always being listed.
    referenced = np.zeros(n, dtype=bool)
    referenced[f.reshape(-1)] = True
    bad |= ~referenced
    bad |= ~(np.isfinite(pv1) & np.isfinite(pv2))

    k1 = np.maximum(pv1, pv2)
    k2 = np.minimum(pv1, pv2)
    k1[bad] = 0.0
    k2[bad] = 0.0
    result = PrincipalCurvatures(k1, k2, bad)
    m.cache[key] = result
    return result


def planar_threshold(mesh: Any, rel: float = DEFAULT_PLANAR_REL) -> float:
    """The ``|K|`` below which a point of ``mesh`` counts as planar: ``rel / diagonal``.

    Scale-aware: scaling the mesh by ``s`` scales curvature by ``1/s`` and the
    threshold with it, so the same points stay planar. See
    :data:`DEFAULT_PLANAR_REL` for why 0.5.

    Args:
        mesh: a :class:`~torch_arelief.geometry.mesh.Mesh`.
        rel: the threshold times the bounding-box diagonal, > 0.

    Returns:
        The threshold in inverse mesh units.

    Raises:
        ParameterError: ``rel <= 0``, or the mesh has zero extent.

    Example:
        >>> import trimesh
        >>> from torch_arelief.geometry.mesh import Mesh
        >>> b = trimesh.creation.box(extents=(1.0, 2.0, 2.0))
        >>> round(planar_threshold(Mesh(b.vertices, b.faces)), 6)
        0.166667
    """
    m = _as_mesh(mesh)
    rel = check_positive(rel, "rel")
    diag = m.diagonal
    if not diag > 0:
        raise ParameterError(f"{m.name}: the mesh has zero extent, no planar threshold exists")
    return rel / diag


def convexity_direction(k1: Any, k2: Any, threshold: float) -> np.ndarray:
    """The convexity direction ``D = w(|K|) K / |K|``, fading smoothly to ``(0, 0)`` on planes.

    ``w = planar_ramp(|K|, threshold)`` (:func:`torch_arelief.convexity.planar_ramp`):
    0 below ``threshold / 2``, 1 above ``1.5 * threshold``, a C1 smoothstep in
    between (half weight at the threshold). A hard cut would switch vertices on
    and off as a deforming surface passes through flatness; the ramp makes D
    continuous in the curvatures. This is the per-vertex reference; the
    rasterizer interpolates ``K`` per pixel and applies the same rule.

    Args:
        k1: ``(V,)`` larger principal curvature.
        k2: ``(V,)`` smaller principal curvature.
        threshold: planar threshold on ``|K|`` (>= 0, see :func:`planar_threshold`).

    Returns:
        ``(V, 2)`` float64 array: unit vectors ``(d1, d2)`` where ``|K| >= 1.5 t``,
        shorter ones in the ramp, zeros below ``t / 2``.

    Raises:
        ShapeError: ``k1`` and ``k2`` are not 1-D arrays of the same length.
        ParameterError: ``threshold`` negative or not finite.

    Example:
        >>> d = convexity_direction([2.0, 1.0, 1e-9], [2.0, -1.0, 0.0], 1e-3)
        >>> d.round(4).tolist()
        [[0.7071, 0.7071], [0.7071, -0.7071], [0.0, 0.0]]
    """
    a = np.asarray(k1, dtype=np.float64)
    b = np.asarray(k2, dtype=np.float64)
    if a.ndim != 1 or b.shape != a.shape:
        raise ShapeError(f"convexity_direction: expected k1 and k2 of shape (V,), got {a.shape} and {b.shape}")
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float, np.floating)):
        raise DTypeError(f"threshold: expected a number, got {type(threshold).__name__}")
    t = float(threshold)
    if not math.isfinite(t) or t < 0:
        raise ParameterError(f"threshold: expected a finite number >= 0, got {t}")
    k = np.stack([a, b], axis=1)
    norm = np.hypot(a, b)
    w = planar_ramp(norm, t)
    ok = np.isfinite(norm) & (norm > 0) & (w > 0)
    scale = np.divide(w, norm, out=np.zeros_like(norm), where=ok)
    return k * scale[:, None]
