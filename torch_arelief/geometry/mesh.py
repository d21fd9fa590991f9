"""Triangle meshes: the object-space half of the pipeline.

:class:`Mesh` holds validated arrays (``vertices (V, 3)`` float64, ``faces
(F, 3)`` int64) and caches what is derived from them (normals, curvature,
smoothed normals) in ``mesh.cache``; :func:`load_mesh` reads any format
trimesh reads and repairs what curvature needs repaired.
"""

from __future__ import annotations

import hashlib
import os
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from ..checks import check_input_file, require
from ..errors import DTypeError, MeshError, ParameterError

__all__ = [
    "Mesh",
    "load_mesh",
    "renderable",
    "DEFAULT_MERGE_TOLERANCE",
    "MAX_COORDINATE",
    "ARCHIVE_SUFFIXES",
    "RENDER_DIAGONAL",
]

#: Bounding-box diagonals the rasteriser resolves as they are (float32 GL buffers and
#: depth): below (1e-6 renders a handful of pixels) or above, a picture is made of the
#: mesh rescaled to a unit diagonal, which its shading does not depend on (D is
#: scale-free, curvedness is measured on screen); a G-buffer, whose depth and
#: positions are in mesh units, is refused instead (:func:`renderable`).
RENDER_DIAGONAL = (1e-5, 1e12)

#: File name endings of compressed files and archives. trimesh would unpack them
#: into memory with no bound on the unpacked size (a 785-byte file can hold 1 GiB),
#: so :func:`load_mesh` refuses them and a batch folder search skips them: unpack
#: the mesh first, where the unpacked size is seen.
ARCHIVE_SUFFIXES = (
    ".zip",
    ".bz2",
    ".gz",
    ".tgz",
    ".tbz",
    ".tbz2",
    ".tar",
    ".xz",
    ".txz",
    ".lzma",
    ".7z",
    ".zst",
    ".zstd",
    ".rar",
    ".z",
    ".lz4",
    ".br",
)

#: Largest |coordinate| a mesh may have: beyond it squared lengths overflow float32.
MAX_COORDINATE = 1e18


#: ``mesh.cache`` keys holding per-process objects (GL buffers) that never pickle.
_PROCESS_LOCAL = ("gl_buffers:",)


class Mesh:
    """A validated, connected triangle mesh with a cache of derived data.

    Args:
        vertices: ``(V, 3)`` positions (converted to float64).
        faces: ``(F, 3)`` vertex indices (converted to int64), counter-clockwise
            seen from outside.
        name: what error messages call the mesh (the file name for loaded meshes).
        vertex_normals: optional ``(V, 3)`` normals for the rasterizer to interpolate, instead
            of the area-weighted ones (any non-zero length: it renormalises per pixel; see
            :func:`~torch_arelief.geometry.refine.refine_midpoint`).

    Raises:
        MeshError: empty arrays, wrong shapes, non-finite coordinates, indices
            out of range, vertex normals of the wrong shape, non-finite or zero.
    """

    def __init__(self, vertices: Any, faces: Any, name: str = "<arrays>", *, vertex_normals: Any = None) -> None:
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
        big = float(np.abs(v).max())
        if big > MAX_COORDINATE:
            # Squared lengths (normals, areas, curvature, the float32 GPU buffers) overflow past this.
            raise MeshError(
                f"{name}: coordinates up to {big:.3g} overflow: squared lengths exceed the float32 range "
                f"(3.4e38); expected |coordinates| <= {MAX_COORDINATE:.0e} (rescale the mesh)"
            )
        lo, hi = int(f.min()), int(f.max())
        if lo < 0 or hi >= len(v):
            raise MeshError(f"{name}: face indices out of range: expected 0..{len(v) - 1}, got {lo}..{hi}")
        self.vertices: np.ndarray = v
        self.faces: np.ndarray = f
        #: Derived data (curvature, smoothed normals, GPU buffers) keyed by name.
        self.cache: dict[str, Any] = {}
        #: What :func:`load_mesh` repaired (empty for meshes built from arrays).
        self.repairs: dict[str, Any] = {}
        self._normals_given = vertex_normals is not None
        if vertex_normals is not None:
            vn = np.asarray(vertex_normals, dtype=np.float64)
            if vn.shape != v.shape:
                raise MeshError(f"{name}: expected vertex_normals of shape {v.shape}, got {vn.shape}")
            bad = int((~np.isfinite(vn).all(axis=1) | ~(np.linalg.norm(vn, axis=1) > 0)).sum())
            if bad:
                raise MeshError(f"{name}: {bad} vertex normals are zero, NaN or infinite")
            self.__dict__["vertex_normals"] = np.ascontiguousarray(vn)  # what the cached property returns

    # ----------------------------------------------------------------- basics
    def __getstate__(self) -> dict[str, Any]:
        # GL buffers live in one process's context: a pickled mesh (sent to a
        # DataLoader or process-pool worker) carries its geometry and its
        # numeric cache (curvature, smoothed normals), never context objects.
        state = self.__dict__.copy()
        state["cache"] = {k: v for k, v in self.cache.items() if not k.startswith(_PROCESS_LOCAL)}
        return state

    @cached_property
    def content_hash(self) -> str:
        """SHA-256 (hex) of the vertex and face arrays: the key of on-disk caches.

        Two meshes with the same hash have bit-identical geometry, whatever their
        names or files. Treat ``vertices``/``faces`` as read-only once hashed.
        """
        h = hashlib.sha256()
        for a in (self.vertices, self.faces):
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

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
        """``(V, 3)`` unit vertex normals, area-weighted average of face normals (or those
        given to the constructor)."""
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

    @classmethod
    def from_trimesh(cls, mesh: Any, *, repair: bool = True, name: str | None = None) -> Mesh:
        """A Mesh from a ``trimesh.Trimesh`` (or Scene); with ``repair`` as :func:`load_mesh` does."""
        if repair:
            out = load_mesh(mesh)
        else:
            v, f = _arrays_of(mesh, name or f"<{type(mesh).__name__}>")
            out = cls(v, f)
        if name is not None:
            out.name = name
        return out

    def to_trimesh(self) -> Any:
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def transformed(self, matrix: Any) -> Mesh:
        """A copy moved by a ``(4, 4)`` affine matrix (the cache is not carried over; vertex
        normals given to the constructor are carried, by the inverse transpose)."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4):
            raise MeshError(f"{self.name}: expected a (4, 4) transform, got {m.shape}")
        v = self.vertices @ m[:3, :3].T + m[:3, 3]
        faces = self.faces if np.linalg.det(m[:3, :3]) > 0 else self.faces[:, ::-1]
        vn = self.vertex_normals @ np.linalg.inv(m[:3, :3]) if getattr(self, "_normals_given", False) else None
        return Mesh(v, faces, name=self.name, vertex_normals=vn)


#: Vertices closer than this times the bounding-box diagonal are merged. Large
#: enough for positions written at float32 precision by different exporters
#: (relative error ~6e-8), far below any real feature size.
DEFAULT_MERGE_TOLERANCE = 1e-6


def _trimesh_module() -> Any:
    return require("trimesh", "mesh", "load_mesh")


def _read(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a file with trimesh, turning every failure into a MeshError."""
    name = str(path)
    check_input_file(path, "mesh file", MeshError)
    trimesh = _trimesh_module()
    formats = sorted(set(trimesh.available_formats()))
    lname = path.name.lower()
    if lname.endswith(ARCHIVE_SUFFIXES):
        raise MeshError(
            f"{name}: expected an uncompressed mesh file, got a compressed archive "
            f"('{next(e for e in ARCHIVE_SUFFIXES if lname.endswith(e))}'): its unpacked size is unbounded, "
            "so it is not read; unpack it and give the mesh file"
        )
    # Longest match first so "x.tar.gz" is an archive, not a bare ".gz".
    ext = next((e for e in sorted(formats, key=len, reverse=True) if lname.endswith("." + e)), "")
    if not ext:
        got = f"'{path.suffix.lower()}'" if path.suffix else "no extension"
        raise MeshError(f"{name}: unsupported file extension: expected one of {', '.join(formats)}, got {got}")
    if path.stat().st_size == 0:
        raise MeshError(f"{name}: the file is empty")
    try:
        source = _utf8_source(path, ext)
        if source is None:
            loaded = trimesh.load(str(path), force="mesh", process=False)
        else:
            loaded = trimesh.load(
                source,
                file_type=ext,
                force="mesh",
                process=False,
                resolver=trimesh.resolvers.FilePathResolver(str(path)),
            )
    except Exception as exc:  # noqa: BLE001 - trimesh raises anything on bad content
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        if isinstance(exc, ImportError):
            # A missing optional decoder of trimesh's is not the file's fault: say what is missing.
            raise MeshError(
                f"{name}: cannot read the .{ext} file: trimesh needs a package that is not installed "
                f"({type(exc).__name__}: {msg})"
            ) from None
        if "out of bounds" in msg or "outside the range" in msg:
            raise MeshError(f"{name}: face indices out of range ({type(exc).__name__}: {msg})") from None
        raise MeshError(
            f"{name}: cannot read the .{ext} file, it is corrupt or not a mesh "
            f"({type(exc).__name__}{': ' + msg if msg else ''})"
        ) from None
    if isinstance(loaded, trimesh.Trimesh) and len(loaded.faces) == 0:
        # force="mesh" turns a point cloud into an empty mesh; say what the file holds.
        try:
            plain = trimesh.load(str(path), process=False)
        except Exception:  # noqa: BLE001 - the empty-mesh message below still holds
            plain = None
        n = len(getattr(plain, "vertices", ()))
        if n:
            raise MeshError(f"{name}: expected a triangle mesh, got a point cloud of {n} vertices (no faces)")
    return _arrays_of(loaded, name)


# Formats that are (or may be) plain text, which trimesh decodes itself, falling back on
# charset_normalizer for anything that is not UTF-8.
_TEXT_FORMATS = ("obj", "off", "stl")
_BOM = b"\xef\xbb\xbf"


def _utf8_source(path: Path, ext: str) -> Any:
    """``None`` when trimesh can read ``path`` as it is, else the text re-encoded as UTF-8 (a BytesIO).

    A text mesh with one non-UTF-8 byte (a Latin-1 comment: ``# café``) is a valid
    mesh; decoding it as Latin-1 (which maps every byte) keeps the numbers exact and
    spares trimesh's charset guessing, which needs an extra package and reports its
    absence as the file's fault. Binary STL (84-byte header and count, 50 bytes a
    face) is left to trimesh.
    """
    import io

    if ext == "ply":
        return _ply_source(path)
    if ext not in _TEXT_FORMATS:
        return None
    data = path.read_bytes()
    if ext == "stl" and len(data) >= 84 and 84 + 50 * int.from_bytes(data[80:84], "little") == len(data):
        return None
    bom = data.startswith(_BOM)
    if bom:  # a UTF-8 byte-order mark (Windows editors) is not part of the first line
        data = data[len(_BOM) :]
    try:
        data.decode("utf-8")
        return io.BytesIO(data) if bom else None
    except UnicodeDecodeError:
        return io.BytesIO(data.decode("latin-1").encode("utf-8"))


def _ply_source(path: Path) -> Any:
    """``None`` when the PLY header is ASCII, else the file with the header's other bytes made '?'.

    A PLY header is ASCII by the format; a comment written in Latin-1 (``comment café``)
    is harmless, but trimesh decodes the header as UTF-8 and calls the file corrupt.
    Only comment text can hold such bytes usefully, so replacing them keeps the mesh
    exact; the body (binary or ASCII numbers) is left as it is.
    """
    import io

    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    end = head.find(b"end_header")
    if end < 0:
        return None  # trimesh says what is wrong with the file
    header = head[:end]
    if header.startswith(_BOM):
        header = header[len(_BOM) :]
    elif all(b < 128 for b in header):
        return None
    clean = bytes(b if b < 128 else 0x3F for b in header)
    return io.BytesIO(clean + path.read_bytes()[end:])


def _arrays_of(obj: Any, name: str) -> tuple[np.ndarray, np.ndarray]:
    trimesh = _trimesh_module()
    if isinstance(obj, trimesh.Scene):
        # force="mesh" already concatenates; this is the path for Scene objects passed in.
        geoms = [g for g in obj.dump(concatenate=False) if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise MeshError(f"{name}: the scene holds no triangle geometry")
        obj = trimesh.util.concatenate(geoms)
    if not isinstance(obj, trimesh.Trimesh):
        kind = "a point cloud" if isinstance(obj, trimesh.PointCloud) else type(obj).__name__
        raise MeshError(f"{name}: expected a triangle mesh, got {kind} (no faces)")
    v = np.asarray(obj.vertices)
    f = np.asarray(obj.faces)
    if v.size == 0 and f.size == 0:
        raise MeshError(f"{name}: the mesh is empty (no vertices, no faces: no geometry, or not a mesh file)")
    if f.size == 0:
        raise MeshError(f"{name}: the file has {len(v)} vertices but no faces (a point cloud?)")
    return v, f


def _merge_close(v: np.ndarray, tol: float) -> np.ndarray:
    """Index of each vertex's representative among vertices within ``tol``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(v)
    if tol <= 0:
        _, inverse = np.unique(v, axis=0, return_inverse=True)
        return inverse.reshape(-1)
    pairs = cKDTree(v).query_pairs(r=tol, output_type="ndarray")
    if len(pairs) == 0:
        return np.arange(n)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return labels


def _repair(
    v: np.ndarray, f: np.ndarray, name: str, merge_tolerance: float
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    repairs: dict[str, Any] = {}
    lo, hi = v.min(axis=0), v.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))

    # 1. Merge split vertices (soups, UV/normal seams): curvature needs one surface.
    labels = _merge_close(v, merge_tolerance * diag)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    v = v[first]
    f = inverse.reshape(-1)[f]
    repairs["merged_vertices"] = int(len(labels) - len(first))

    # 2. Degenerate faces: repeated indices (often created by the merge) or zero area.
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    tri = v[f]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    degenerate = repeated | (area2 <= 1e-14 * max(diag, 1e-300) ** 2)
    f = f[~degenerate]
    repairs["degenerate_faces"] = int(degenerate.sum())

    # 3. Duplicate faces (same vertex set, either winding): keep the first.
    if len(f):
        _, keep = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
        keep.sort()
        repairs["duplicate_faces"] = int(len(f) - len(keep))
        f = f[keep]
    else:
        repairs["duplicate_faces"] = 0
    if len(f) == 0:
        if np.any(area2 > 0):
            raise MeshError(
                f"{name}: no non-degenerate faces left: every face's area is below 1e-14 of the squared "
                f"bounding-box diagonal ({diag:.3g}); the coordinates span too many orders of magnitude "
                f"(|x| from {float(np.abs(v).min()):.3g} to {float(np.abs(v).max()):.3g}) for float precision"
            )
        merged = repairs["merged_vertices"]
        why = (
            (
                f", after merging {merged} vertices closer than {merge_tolerance * diag:.3g} "
                f"(merge_tolerance {merge_tolerance:g} x the bounding-box diagonal {diag:.3g})"
            )
            if merged
            else ""
        )
        raise MeshError(f"{name}: no non-degenerate faces left (every face has zero area{why})")

    # 4. Unreferenced vertices.
    used = np.zeros(len(v), dtype=bool)
    used[f.reshape(-1)] = True
    remap = np.cumsum(used) - 1
    repairs["unreferenced_vertices"] = int((~used).sum())
    v = v[used]
    f = remap[f]

    # 5. Consistent winding, outward on each closed body.
    trimesh = _trimesh_module()
    tm = trimesh.Trimesh(v, f, process=False)
    before = tm.faces.copy()
    try:
        trimesh.repair.fix_winding(tm)
        trimesh.repair.fix_inversion(tm, multibody=True)
    except Exception as exc:  # noqa: BLE001 - leave the winding as read
        repairs["winding_error"] = f"{type(exc).__name__}: {exc}"
        tm = trimesh.Trimesh(v, f, process=False)
    f = np.asarray(tm.faces, dtype=np.int64)
    # A face is flipped when its cyclic order changed (same set, opposite cycle).
    same_cycle = np.zeros(len(f), dtype=bool)
    for k in range(3):
        same_cycle |= np.all(np.roll(before, k, axis=1) == f, axis=1)
    repairs["flipped_faces"] = int((~same_cycle).sum())
    repairs["watertight"] = bool(tm.is_watertight)
    repairs["winding_consistent"] = bool(tm.is_winding_consistent)
    repairs["components"] = int(len(trimesh.graph.connected_components(tm.face_adjacency, nodes=np.arange(len(f)))))
    return v, f, repairs


def load_mesh(path: Any, *, merge_tolerance: float = DEFAULT_MERGE_TOLERANCE) -> Mesh:
    """Read a triangle mesh and repair what curvature estimation needs repaired.

    Reads every format trimesh reads (OBJ, PLY, STL, OFF, GLB/GLTF, ...);
    scenes with several geometries are concatenated with their transforms
    applied; polygons are triangulated. Then, in order: vertices closer than
    ``merge_tolerance * diagonal`` are merged whatever their UV or normal
    attributes (STL soups, UV seams), faces with repeated indices or zero
    area are dropped, duplicate faces are dropped, unreferenced vertices are
    dropped, the winding is made consistent, and each closed (watertight)
    body is wound outward (positive signed volume). What was done is recorded
    in ``mesh.repairs``.

    Args:
        path: a file path (``str`` or ``os.PathLike``), or a ``trimesh.Trimesh``
            / ``trimesh.Scene`` already in memory.
        merge_tolerance: merge distance relative to the bounding-box
            diagonal, >= 0 (0 merges only identical positions).

    Returns:
        A :class:`Mesh` named after the file, with ``repairs`` a dict of
        counts: ``merged_vertices``, ``degenerate_faces``, ``duplicate_faces``,
        ``unreferenced_vertices``, ``flipped_faces``, and the flags
        ``watertight``, ``winding_consistent`` and the number of ``components``.

    Raises:
        MeshError: missing file, unsupported extension, unreadable or corrupt
            content, no faces (point cloud), empty mesh, NaN or infinite
            coordinates, face indices out of range; the message names the
            file and the reason.
        DTypeError: ``path`` is neither a path nor a trimesh object.

    Example:
        >>> import trimesh
        >>> s = trimesh.creation.icosphere(subdivisions=2)
        >>> inside_out = trimesh.Trimesh(s.vertices, s.faces[:, ::-1], process=False)
        >>> m = load_mesh(inside_out)
        >>> m.repairs["flipped_faces"], bool(m.to_trimesh().volume > 0)
        (320, True)
    """
    if isinstance(merge_tolerance, bool) or not isinstance(merge_tolerance, (int, float)):
        raise DTypeError(f"merge_tolerance: expected a number, got {type(merge_tolerance).__name__}")
    if not (np.isfinite(merge_tolerance) and merge_tolerance >= 0):
        raise ParameterError(f"merge_tolerance: expected a finite number >= 0, got {merge_tolerance}")
    if isinstance(path, (str, os.PathLike)):
        p = Path(path)
        name = str(p)
        v, f = _read(p)
    else:
        trimesh = _trimesh_module()
        if not isinstance(path, (trimesh.Trimesh, trimesh.Scene, trimesh.PointCloud)):
            raise DTypeError(f"path: expected a file path or a trimesh.Trimesh, got {type(path).__name__}")
        name = f"<{type(path).__name__}>"
        v, f = _arrays_of(path, name)
    # Validate through the Mesh constructor first: it names NaNs, bad indices, shapes.
    raw = Mesh(v, f, name=name)
    v2, f2, repairs = _repair(raw.vertices, raw.faces, name, float(merge_tolerance))
    mesh = Mesh(v2, f2, name=name)
    mesh.repairs = repairs
    return mesh


def renderable(mesh: Mesh, *, rescale: bool = True) -> Mesh:
    """``mesh`` as the rasteriser can draw it: as it is when its bounding-box diagonal is within
    :data:`RENDER_DIAGONAL`, else rescaled to a unit diagonal about its centre (``rescale=True``:
    for pictures, whose shading is scale-free), or a :class:`~torch_arelief.errors.MeshError`
    (``rescale=False``: for G-buffers, whose depth and positions are in mesh units).

    Before this, a mesh scaled by 1e-8 rendered blank with exit status 0 (issue 30).
    """
    lo, hi = RENDER_DIAGONAL
    d = mesh.diagonal
    if lo <= d <= hi:
        return mesh
    if not rescale:
        raise MeshError(
            f"{mesh.name}: expected a mesh whose bounding-box diagonal is in [{lo:g}, {hi:g}] mesh units, got "
            f"{d:.3g}: its G-buffer (depth, positions, in mesh units) cannot be rasterised precisely; rescale the mesh"
        )
    rescaled = Mesh((mesh.vertices - mesh.center) / d, mesh.faces, name=mesh.name)
    rescaled.repairs = getattr(mesh, "repairs", {})
    return rescaled
