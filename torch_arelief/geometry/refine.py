"""Midpoint refinement: a new tessellation of the same surface, shaded the same.

:func:`refine_midpoint` splits the selected faces 1-to-4 at their edge
midpoints and splits each neighbour that shares a split edge into 2 or 3
(no T-junctions). New vertices lie on the old edges, so the piecewise-linear
surface is the same set of points; each midpoint carries the mean of its
edge's two vertex normals, not renormalised, so the normal field the
rasterizer interpolates (linearly, then renormalised per pixel) is the same
field. A refined mesh therefore rasterises to the same normal, depth and
mask buffers, up to float rounding, while everything computed from its
vertices (the k-ring curvature fit, smoothing by rings) sees a different
mesh. That is what it is for: to tell what depends on the surface from what
depends on its tessellation (``benchmarks/bench_image.py --tessellation``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import DTypeError, MeshError
from .mesh import Mesh

__all__ = ["refine_midpoint"]


def refine_midpoint(mesh: Mesh, faces: Any = None) -> Mesh:
    """The mesh with ``faces`` split 1-to-4 at their edge midpoints (all faces by default).

    Args:
        mesh: a :class:`~torch_arelief.geometry.mesh.Mesh`.
        faces: which faces to split: ``None`` (all), a bool mask of shape ``(F,)`` or
            integer face indices.

    Returns:
        A new :class:`Mesh` (name ``"<name> refined"``) whose first ``V`` vertices are the old ones,
        followed by one midpoint per split edge; faces keep their winding. Its
        ``vertex_normals`` are the old mesh's, and the mean of the two end normals at each midpoint
        (not unit), so the interpolated shading is unchanged. A face that shares one or two split
        edges with split faces is split into 2 or 3 triangles; an edge is split once whichever
        faces share it.

    Raises:
        DTypeError: ``faces`` is neither a bool mask nor integer indices.
        MeshError: a mask of the wrong length, or an index out of range.

    Example:
        >>> import trimesh
        >>> s = trimesh.creation.icosphere(subdivisions=1)
        >>> m = Mesh(s.vertices, s.faces)
        >>> r = refine_midpoint(m)
        >>> r.num_faces == 4 * m.num_faces, r.num_vertices == m.num_vertices + len(m.edges)
        (True, True)
        >>> half = refine_midpoint(m, m.vertices[m.faces].mean(1)[:, 0] > 0)
        >>> bool(abs(half.to_trimesh().area - m.to_trimesh().area) < 1e-12)
        True
    """
    if not isinstance(mesh, Mesh):
        raise DTypeError(f"mesh: expected a torch_arelief Mesh, got {type(mesh).__name__}")
    f = mesh.faces
    nf, nv = len(f), mesh.num_vertices
    select = _selection(faces, nf, mesh.name)
    key = _edge_keys(f, nv)  # (F, 3): edge i joins corners i and i + 1
    split = np.unique(key[select])
    marked = np.isin(key, split)
    a, b = split // nv, split % nv
    v = np.concatenate([mesh.vertices, 0.5 * (mesh.vertices[a] + mesh.vertices[b])])
    vn = np.asarray(mesh.vertex_normals, np.float64)
    n = np.concatenate([vn, 0.5 * (vn[a] + vn[b])])
    mid = np.where(marked, nv + np.searchsorted(split, key), -1)  # the midpoint on each face edge
    count = marked.sum(1)
    out = [f[count == 0]]
    # three split edges: the corner triangles and the midpoint triangle
    c, m = f[count == 3], mid[count == 3]
    out += [
        np.stack(t, 1)
        for t in (
            (c[:, 0], m[:, 0], m[:, 2]),
            (m[:, 0], c[:, 1], m[:, 1]),
            (m[:, 2], m[:, 1], c[:, 2]),
            (m[:, 0], m[:, 1], m[:, 2]),
        )
    ]
    # one split edge (p, q) at m, opposite corner r: (p, m, r), (m, q, r)
    p, q, r, mp, _, _ = _rotated(f, mid, count == 1, np.argmax(marked, 1))
    out += [np.stack((p, mp, r), 1), np.stack((mp, q, r), 1)]
    # two split edges, (q, r) at mq and (r, p) at mr, (p, q) kept: (p, q, mq), (p, mq, mr), (mr, mq, r)
    p, q, r, _, mq, mr = _rotated(f, mid, count == 2, np.argmin(marked, 1))
    out += [np.stack((p, q, mq), 1), np.stack((p, mq, mr), 1), np.stack((mr, mq, r), 1)]
    return Mesh(v, np.concatenate(out), name=f"{mesh.name} refined", vertex_normals=n)


def _selection(faces: Any, nf: int, name: str) -> np.ndarray:
    if faces is None:
        return np.ones(nf, bool)
    sel = np.asarray(faces)
    if sel.dtype == np.bool_:
        if sel.shape != (nf,):
            raise MeshError(f"{name}: faces: expected a bool mask of shape ({nf},), got {sel.shape}")
        return sel
    if sel.dtype.kind not in "iu" or sel.ndim != 1:
        raise DTypeError(
            f"faces: expected None, a bool mask or 1-D integer face indices, got {sel.dtype} of shape {sel.shape}"
        )
    if sel.size and (sel.min() < 0 or sel.max() >= nf):
        raise MeshError(f"{name}: faces: expected indices in 0..{nf - 1}, got {sel.min()}..{sel.max()}")
    out = np.zeros(nf, bool)
    out[sel] = True
    return out


def _edge_keys(f: np.ndarray, nv: int) -> np.ndarray:
    e = np.sort(np.stack([f, np.roll(f, -1, axis=1)], -1), -1)  # (F, 3, 2): corners i and i + 1
    return e[..., 0] * nv + e[..., 1]


def _rotated(f: np.ndarray, mid: np.ndarray, rows: np.ndarray, first: np.ndarray) -> tuple[np.ndarray, ...]:
    """Corners ``p, q, r`` and the midpoints of edges ``(p, q), (q, r), (r, p)`` of the faces in
    ``rows``, rotated so that ``p`` is corner ``first``."""
    i = first[rows]
    idx = np.arange(len(i))
    c, m = f[rows], mid[rows]
    return tuple(x[idx, (i + k) % 3] for x in (c, m) for k in range(3))
