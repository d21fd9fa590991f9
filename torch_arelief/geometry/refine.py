"""Refinement: a new tessellation of the same surface (midpoint), and the smooth surface a
low-poly mesh samples (display).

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

:func:`display_mesh` is the other use: a low-poly mesh drawn as the smooth surface its vertices
sample. Each of its triangles covers many pixels; its linearly interpolated normals then have a
derivative that is constant per triangle and jumps at its edges (the flat triangles' foreshortening
jumps there too), so the curvedness ``L`` (a Gaussian derivative of the normal image) is drawn as
facets, and the per-vertex D, interpolated linearly, as fans: the "stars". :func:`display_mesh`
subdivides it 1-to-4 ``levels`` times onto its Loop limit surface (a subdivision-surface display),
and carries the per-vertex data (curvature, attributes) by Loop's rules, whose basis functions are smooth
(C2 at regular vertices, C1 at the others). :func:`display_levels` picks the levels from the
triangles' size on screen: none for a mesh whose triangles are already a few pixels wide.
"""

from __future__ import annotations

import math
from typing import Any, overload

import numpy as np
import scipy.sparse as sp

from .. import defaults
from ..checks import check_int, check_positive
from ..errors import DTypeError, MeshError, ShapeError
from .curvature import PrincipalCurvatures
from .mesh import Mesh

__all__ = [
    "CREASE_ANGLE",
    "DISPLAY_EDGE_PIXELS",
    "MAX_DISPLAY_LEVELS",
    "display_frames",
    "display_levels",
    "display_mesh",
    "loop_operators",
    "refine_midpoint",
]

#: The on-screen edge length (pixels) display refinement aims under: the curvedness' Gaussian
#: derivative (``sigma = 2`` px, a support of about 12 px) smooths what is left at this size.
DISPLAY_EDGE_PIXELS = defaults.DISPLAY_EDGE_PIXELS
#: At most this many levels (64 triangles per original one).
MAX_DISPLAY_LEVELS = defaults.MAX_DISPLAY_LEVELS
#: Edges whose two faces meet at more than this many degrees are creases of the display surface.
CREASE_ANGLE = defaults.CREASE_ANGLE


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


# ---------------------------------------------------------------- Loop display refinement
def _edge_table(faces: np.ndarray, nv: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(a, b, inv, nfaces)``: the unique edges ``a < b`` (in :func:`_edge_keys` order), each face
    edge's index ``inv (F, 3)`` (edge i joins corners i and i + 1) and each edge's face count."""
    key = _edge_keys(faces, nv)
    edges, inv = np.unique(key.ravel(), return_inverse=True)
    return edges // nv, edges % nv, inv.reshape(key.shape), np.bincount(inv.ravel(), minlength=len(edges))


def _sharp_edges(vertices: np.ndarray, faces: np.ndarray, inv: np.ndarray, ne: int, angle: float) -> np.ndarray:
    """Interior edges whose two faces' normals differ by more than ``angle`` degrees (a CAD part's edges)."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    total = np.zeros((ne, 3))
    np.add.at(total, inv.ravel(), np.repeat(fn, 3, axis=0))
    # two unit normals at angle t sum to a vector of length 2 cos(t / 2)
    return np.linalg.norm(total, axis=1) < 2.0 * math.cos(math.radians(angle) / 2.0)


def _vertex_rules(
    a: np.ndarray, b: np.ndarray, crease: np.ndarray, nv: int, limit: bool
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Rows, columns, weights of Loop's vertex rule (``limit=False``) or of its limit position
    (``limit=True``). A vertex on no crease edge, of valence ``n``: ``(1 - n w) v + w sum(neighbours)``,
    ``w = beta = (5/8 - (3/8 + 1/4 cos(2 pi / n))^2) / n``, or at the limit ``w = 1 / (3 / (8 beta) + n)``;
    on exactly two crease edges: ``3/4 v + 1/8 (b1 + b2)`` (at the limit ``2/3 v + 1/6 (b1 + b2)``,
    the cubic B-spline's) of its crease neighbours; on one or more than two: a corner, kept."""
    valence = np.bincount(np.r_[a, b], minlength=nv)
    creases = np.bincount(np.r_[a[crease], b[crease]], minlength=nv)
    n = np.maximum(valence, 1).astype(np.float64)
    beta = (5 / 8 - (3 / 8 + 0.25 * np.cos(2 * math.pi / n)) ** 2) / n
    w = 1.0 / (3.0 / (8.0 * beta) + n) if limit else beta
    side = 1 / 6 if limit else 1 / 8
    smooth, line = (creases == 0) & (valence > 0), creases == 2
    w_ab = np.where(smooth[a], w[a], np.where(line[a] & crease, side, 0.0))  # the weight of b in a's row
    w_ba = np.where(smooth[b], w[b], np.where(line[b] & crease, side, 0.0))
    self_w = np.where(smooth, 1.0 - n * w, np.where(line, 1.0 - 2 * side, 1.0))
    return [np.arange(nv), a, b], [np.arange(nv), b, a], [self_w, w_ab, w_ba]


def _loop_level(
    faces: np.ndarray, nv: int, edges: tuple[np.ndarray, np.ndarray, np.ndarray], crease: np.ndarray
) -> tuple[sp.csr_matrix, sp.csr_matrix, np.ndarray]:
    """One 1-to-4 level: ``(loop, flat, faces')`` for the edge table ``edges = (a, b, inv)``
    (:func:`_edge_table`) and its ``crease`` mask (boundary, non-manifold or sharp edges).

    ``loop`` and ``flat`` map the ``nv`` old vertices' data to the new ``nv + E`` vertices (the old
    ones first, then one per edge, in :func:`_edge_keys` order). ``flat`` puts each edge vertex at
    its edge's midpoint. ``loop`` is Loop's (1987) rules: an edge that is not a crease
    ``3/8 (a + b) + 1/8 (c + d)``, ``c, d`` the corners opposite it; a crease its midpoint; the
    vertices by :func:`_vertex_rules`. All weights are >= 0 and sum to 1, so ``k1 >= k2`` and
    bounds carry over.
    """
    a, b, inv = edges
    ne = len(a)
    smooth_e = ~crease
    rows_e = nv + np.arange(ne)
    flat = sp.csr_matrix(
        (np.r_[np.ones(nv), np.full(2 * ne, 0.5)], (np.r_[np.arange(nv), rows_e, rows_e], np.r_[np.arange(nv), a, b])),
        shape=(nv + ne, nv),
    )
    fe = inv.ravel()
    opposite = faces[:, [2, 0, 1]].ravel()  # edge i joins corners i and i + 1: corner i + 2 is opposite
    on = smooth_e[fe]
    half = np.where(smooth_e, 3 / 8, 1 / 2)
    vr, vc, vw = _vertex_rules(a, b, crease, nv, limit=False)
    rows = np.concatenate([rows_e, rows_e, nv + fe[on], *vr])
    cols = np.concatenate([a, b, opposite[on], *vc])
    vals = np.concatenate([half, half, np.full(int(on.sum()), 1 / 8), *vw])
    loop = sp.csr_matrix((vals, (rows, cols)), shape=(nv + ne, nv))
    m = nv + inv  # (F, 3): the edge vertex on edge i
    c = faces
    new = np.concatenate(
        [
            np.stack((c[:, 0], m[:, 0], m[:, 2]), 1),
            np.stack((m[:, 0], c[:, 1], m[:, 1]), 1),
            np.stack((m[:, 2], m[:, 1], c[:, 2]), 1),
            np.stack((m[:, 0], m[:, 1], m[:, 2]), 1),
        ]
    )
    return loop, flat, new


def loop_operators(
    faces: Any, num_vertices: int, levels: int, vertices: Any = None, crease_angle: float = CREASE_ANGLE
) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix, np.ndarray, np.ndarray]:
    """``(loop, flat, limit, faces', parent)`` of ``levels`` 1-to-4 subdivisions of a triangle mesh.

    ``loop @ x`` carries per-vertex data ``x (V, C)`` to the refined vertices by Loop's rules
    (:func:`_loop_level`); ``flat @ x`` by linear interpolation on the old triangles (``flat @
    vertices``: the same flat surface); ``limit`` maps the refined vertices to their limit positions
    (:func:`_vertex_rules`), so ``limit @ loop @ x`` is on Loop's limit surface. Boundary and
    non-manifold edges are creases, and with ``vertices`` given so are the edges whose faces meet at
    more than ``crease_angle`` degrees (a box stays a box); the halves of a crease edge are creases
    at the next level. ``parent (F',)`` is the old face each new one lies in. Level 0 is the
    identity for ``loop`` and ``flat``.

    Example:
        >>> f = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])  # a tetrahedron
        >>> loop, flat, limit, f2, parent = loop_operators(f, 4, 1)
        >>> loop.shape, f2.shape, bool(np.allclose(loop.sum(1), 1)), bool(np.allclose(limit.sum(1), 1))
        ((10, 4), (16, 3), True, True)
    """
    f = np.asarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ShapeError(f"faces: expected shape (F, 3), got {f.shape}")
    nv = check_int(num_vertices, "num_vertices", 1)
    levels = check_int(levels, "levels", 0, MAX_DISPLAY_LEVELS)
    if f.size and (f.min() < 0 or f.max() >= nv):
        raise MeshError(f"faces: expected vertex indices in 0..{nv - 1}, got {f.min()}..{f.max()}")
    v = None if vertices is None else np.asarray(vertices, np.float64)
    if v is not None and v.shape != (nv, 3):
        raise ShapeError(f"vertices: expected shape ({nv}, 3), got {v.shape}")
    a, b, inv, nfaces = _edge_table(f, nv)
    crease = nfaces != 2
    if v is not None:
        crease |= _sharp_edges(v, f, inv, len(a), crease_angle)
    loop = flat = sp.identity(nv, format="csr")
    parent = np.arange(len(f))
    n = nv
    for _ in range(levels):
        lo, fl, f = _loop_level(f, n, (a, b, inv), crease)
        loop, flat = (lo @ loop).tocsr(), (fl @ flat).tocsr()
        parent = np.tile(parent, 4)
        old, n_old, n = crease, n, lo.shape[0]
        a, b, inv, nfaces = _edge_table(f, n)
        # an edge (old vertex, edge vertex) is half of that old edge: a crease if the old one was
        half = (a < n_old) & (b >= n_old)
        crease = (nfaces != 2) | (half & old[np.clip(b - n_old, 0, len(old) - 1)])
    vr, vc, vw = _vertex_rules(a, b, crease, n, limit=True)
    limit = sp.csr_matrix((np.concatenate(vw), (np.concatenate(vr), np.concatenate(vc))), shape=(n, n))
    return loop, flat, limit, f, parent


def display_levels(mesh: Mesh, camera: Any, size: tuple[int, int], edge_pixels: float = DISPLAY_EDGE_PIXELS) -> int:
    """How many levels :func:`display_mesh` needs for ``mesh`` seen by ``camera`` at ``size`` ``(H, W)``.

    ``ceil(log2(e / edge_pixels))`` clamped to ``0 .. MAX_DISPLAY_LEVELS``, ``e`` the median length in
    pixels of the faces' edges (three per face) in front of the camera; each level halves it. 0 for a
    mesh whose triangles are already a few pixels wide (a scan), 2-3 for a low-poly mesh filling the view.
    """
    check_positive(edge_pixels, "edge_pixels")
    v = np.asarray(mesh.vertices, np.float64)
    f = mesh.faces
    if not len(f):
        return 0
    # the faces' three edges each (an interior edge counted twice): no sort into unique edges
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    front = ((v - np.asarray(camera.eye, np.float64)) @ np.asarray(camera.forward, np.float64)) > 0
    keep = front[e[:, 0]] & front[e[:, 1]]
    if not keep.any():
        return 0
    px = camera.project(v, (int(size[0]), int(size[1])))
    length = np.linalg.norm(px[e[keep, 0]] - px[e[keep, 1]], axis=1)
    med = float(np.median(length))
    if not math.isfinite(med) or med <= edge_pixels:
        return 0
    return int(min(MAX_DISPLAY_LEVELS, math.ceil(math.log2(med / edge_pixels))))


@overload
def display_mesh(
    mesh: Mesh, curvature: PrincipalCurvatures, levels: int, attributes: dict[str, Any] | None = None
) -> tuple[Mesh, PrincipalCurvatures, dict[str, Any], np.ndarray]: ...
@overload
def display_mesh(
    mesh: Mesh, curvature: None, levels: int, attributes: dict[str, Any] | None = None
) -> tuple[Mesh, None, dict[str, Any], np.ndarray]: ...
def display_mesh(
    mesh: Mesh,
    curvature: PrincipalCurvatures | None,
    levels: int,
    attributes: dict[str, Any] | None = None,
) -> tuple[Mesh, PrincipalCurvatures | None, dict[str, Any], np.ndarray]:
    """``(mesh', curvature', attributes', parent)``: ``mesh`` refined ``levels`` times for display.

    ``mesh'`` lies on Loop's limit surface of ``mesh`` (``limit @ loop @ vertices``,
    :func:`loop_operators`): the smooth surface a modelling tool's subdivision-surface display draws,
    with creases (:data:`CREASE_ANGLE`, boundaries) kept, so a box stays a box. Like that display it
    is an approximating surface: it lies inside a convex mesh's triangles, by a fraction of an edge
    (an 80-face icosphere covers 12 % fewer pixels, a 1,000-face bunny 2 %); an interpolating one
    (solved for the vertices) was tried and rejected: it ripples where long triangles meet short ones
    (a capsule's cylinder and caps). Its vertex
    normals are its own (area-weighted; ``mesh``'s given normals carried by the rules instead when it
    has them). ``curvature'`` carries ``(k1, k2)`` by the same rules over the good vertices only (a
    refined vertex whose weights all fall on bad vertices is bad); ``attributes'`` are the per-vertex
    ``(V, C)`` arrays carried by them; ``parent`` is each new face's old face. ``levels = 0``
    returns ``mesh`` itself. Cached in ``mesh.cache`` per level (the refined mesh keeps its own cache).

    Raises:
        DTypeError: not a Mesh. ParameterError: a bad ``levels``. ShapeError: an attribute or the
            curvature has not one row per vertex.
    """
    if not isinstance(mesh, Mesh):
        raise DTypeError(f"mesh: expected a torch_arelief Mesh, got {type(mesh).__name__}")
    levels = check_int(levels, "levels", 0, MAX_DISPLAY_LEVELS)
    nv = mesh.num_vertices
    for name, arr in (attributes or {}).items():
        if np.shape(arr)[:1] != (nv,):
            raise ShapeError(f"attributes[{name!r}]: expected {nv} rows (one per vertex), got shape {np.shape(arr)}")
    if curvature is not None and np.shape(curvature.k1) != (nv,):
        raise ShapeError(f"curvature: expected {nv} values per curvature, got shape {np.shape(curvature.k1)}")
    if levels == 0:  # the mesh itself (its cache, its GL buffers), its data as they are
        return mesh, curvature, dict(attributes or {}), np.arange(mesh.num_faces)
    key = f"display:{levels}"
    hit = mesh.cache.get(key)
    if hit is None:
        v = np.asarray(mesh.vertices, np.float64)
        loop, _, limit, faces, parent = loop_operators(mesh.faces, nv, levels, v)
        carry = (limit @ loop).tocsr()
        given = getattr(mesh, "_normals_given", False)
        normals = None
        if given:
            n = carry @ np.asarray(mesh.vertex_normals, np.float64)
            normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        out = Mesh(carry @ v, faces, name=f"{mesh.name} display x{4**levels}", vertex_normals=normals)
        out.repairs = getattr(mesh, "repairs", {})
        hit = mesh.cache[key] = (out, carry, parent)
    out, carry, parent = hit

    def carried(x: Any) -> np.ndarray:
        arr = np.asarray(x, np.float64)
        return np.asarray(carry @ arr.reshape(nv, -1)).reshape((carry.shape[0], *arr.shape[1:]))

    k = None
    if curvature is not None:
        good = ~np.asarray(curvature.bad, bool)
        w = carried(good.astype(np.float64))
        ok = w > 1e-9
        k1 = np.where(ok, carried(np.where(good, curvature.k1, 0.0)) / np.maximum(w, 1e-9), 0.0)
        k2 = np.where(ok, carried(np.where(good, curvature.k2, 0.0)) / np.maximum(w, 1e-9), 0.0)
        k = PrincipalCurvatures(k1, np.minimum(k1, k2), ~ok)
    attrs = {name: carried(arr) for name, arr in (attributes or {}).items()}
    return out, k, attrs, parent


def display_frames(
    mesh: Mesh, levels: int, frames: Any, curvature: Any, normals: Any = None
) -> tuple[Mesh, np.ndarray, np.ndarray, np.ndarray | None]:
    """A deforming sequence of ``mesh``'s connectivity refined for display: ``(mesh', frames',
    curvature', normals')``, every frame on the subdivision surface of its own vertices.

    ``frames (T, V, 3)``, ``curvature (T, V, 2)`` and ``normals (T, V, 3)`` (or ``None``) are carried
    by the operator of :func:`display_mesh` (the rest shape ``mesh``'s creases), the normals
    renormalised; the results are float32 ``(T, V', C)``, ``mesh'`` is the refined rest shape (its
    faces are every frame's). ``levels = 0`` returns the arrays as float32.
    """
    data = {"p": np.asarray(frames, np.float64), "k": np.asarray(curvature, np.float64)}
    if normals is not None:
        data["n"] = np.asarray(normals, np.float64)
    for name, arr in data.items():
        if arr.ndim != 3 or arr.shape[1] != mesh.num_vertices:
            raise ShapeError(f"{name}: expected shape (T, {mesh.num_vertices}, C), got {arr.shape}")
    shown, _, out, _ = display_mesh(mesh, None, levels, {k: v.transpose(1, 0, 2) for k, v in data.items()})
    got = {k: np.asarray(v).transpose(1, 0, 2) for k, v in out.items()}
    n = got.get("n")
    if n is not None:
        n = (n / np.maximum(np.linalg.norm(n, axis=2, keepdims=True), 1e-12)).astype(np.float32)
    return shown, got["p"].astype(np.float32), got["k"].astype(np.float32), n
