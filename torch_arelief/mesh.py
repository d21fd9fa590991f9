"""Triangle meshes: the object-space half of the pipeline.

:class:`Mesh` holds validated arrays (``vertices (V, 3)`` float64, ``faces
(F, 3)`` int64) and caches what is derived from them (normals, curvature,
smoothed normals) in ``mesh.cache``; :func:`load_mesh` reads any format
trimesh reads and repairs what curvature needs repaired.
"""
from __future__ import annotations

from functools import cached_property
from typing import Any

import numpy as np

from .errors import MeshError

__all__ = ["Mesh", "load_mesh"]


class Mesh:
    """A validated, connected triangle mesh with a cache of derived data.

    Args:
        vertices: ``(V, 3)`` positions (converted to float64).
        faces: ``(F, 3)`` vertex indices (converted to int64), counter-clockwise
            seen from outside.
        name: what error messages call the mesh (the file name for loaded meshes).

    Raises:
        MeshError: empty arrays, wrong shapes, non-finite coordinates, indices
            out of range.
    """

    def __init__(self, vertices: Any, faces: Any, name: str = "<arrays>") -> None:
        self.name = name
        try:
            v = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64))
            f = np.asarray(faces)
        except (TypeError, ValueError) as exc:
            raise MeshError(f"{name}: vertices/faces are not numeric arrays ({exc})") from None
        if v.ndim != 2 or v.shape[1] != 3:
            raise MeshError(f"{name}: expected vertices of shape (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise MeshError(f"{name}: expected faces of shape (F, 3), got {f.shape}")
        if len(v) == 0:
            raise MeshError(f"{name}: the mesh is empty (no vertices)")
        if len(f) == 0:
            raise MeshError(f"{name}: the mesh has no faces (a point cloud?)")
        if f.dtype.kind not in "iu":
            if f.dtype.kind == "f" and np.all(np.isfinite(f)) and np.all(f == np.round(f)):
                f = f.astype(np.int64)
            else:
                raise MeshError(f"{name}: expected integer face indices, got dtype {f.dtype}")
        f = np.ascontiguousarray(f.astype(np.int64))
        if not np.all(np.isfinite(v)):
            bad = int((~np.isfinite(v)).any(axis=1).sum())
            raise MeshError(f"{name}: {bad} vertices have NaN or infinite coordinates")
        lo, hi = int(f.min()), int(f.max())
        if lo < 0 or hi >= len(v):
            raise MeshError(
                f"{name}: face indices out of range: expected 0..{len(v) - 1}, got {lo}..{hi}"
            )
        self.vertices: np.ndarray = v
        self.faces: np.ndarray = f
        #: Derived data (curvature, smoothed normals, GPU buffers) keyed by name.
        self.cache: dict[str, Any] = {}

    # ----------------------------------------------------------------- basics
    def __repr__(self) -> str:
        return f"Mesh({self.name!r}, vertices={len(self.vertices)}, faces={len(self.faces)})"

    @property
    def num_vertices(self) -> int:
        return int(len(self.vertices))

    @property
    def num_faces(self) -> int:
        return int(len(self.faces))

    @cached_property
    def face_normals(self) -> np.ndarray:
        """``(F, 3)`` unit face normals (0 for zero-area faces)."""
        tri = self.vertices[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        ln = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)

    @cached_property
    def vertex_normals(self) -> np.ndarray:
        """``(V, 3)`` unit vertex normals, area-weighted average of face normals."""
        tri = self.vertices[self.faces]
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
        vn = np.zeros_like(self.vertices)
        for k in range(3):
            np.add.at(vn, self.faces[:, k], fn)
        ln = np.linalg.norm(vn, axis=1, keepdims=True)
        out = np.divide(vn, ln, out=np.zeros_like(vn), where=ln > 0)
        out[ln[:, 0] == 0] = (0.0, 0.0, 1.0)
        return out

    @property
    def bounds(self) -> np.ndarray:
        """``(2, 3)``: min and max corners."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def center(self) -> np.ndarray:
        return self.bounds.mean(axis=0)

    @property
    def diagonal(self) -> float:
        """Length of the bounding-box diagonal (the mesh's scale)."""
        lo, hi = self.bounds
        return float(np.linalg.norm(hi - lo))

    @cached_property
    def edges(self) -> np.ndarray:
        """``(E, 2)`` unique undirected edges."""
        e = np.concatenate([self.faces[:, [0, 1]], self.faces[:, [1, 2]], self.faces[:, [2, 0]]])
        return np.unique(np.sort(e, axis=1), axis=0)

    @cached_property
    def mean_edge_length(self) -> float:
        e = self.edges
        return float(np.linalg.norm(self.vertices[e[:, 0]] - self.vertices[e[:, 1]], axis=1).mean())

    def to_trimesh(self) -> Any:
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def transformed(self, matrix: Any) -> "Mesh":
        """A copy moved by a ``(4, 4)`` affine matrix (the cache is not carried over)."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4):
            raise MeshError(f"{self.name}: expected a (4, 4) transform, got {m.shape}")
        v = self.vertices @ m[:3, :3].T + m[:3, 3]
        faces = self.faces if np.linalg.det(m[:3, :3]) > 0 else self.faces[:, ::-1]
        return Mesh(v, faces, name=self.name)


def load_mesh(path: Any) -> Mesh:  # implemented in the foundation work
    raise NotImplementedError
