"""Per-frame principal curvatures in torch, for meshes that deform with fixed faces.

libigl's k-ring quadric fit costs 1-2 s per 100k vertices, fine once per static
mesh but not per frame. :class:`CurvatureOperator` builds the topology tables
of one connectivity once (directed edges, face corners, valences) and then
computes the principal curvatures of any batch of frames ``(T, V, 3)`` with a
handful of vectorised tensor operations, on CPU or CUDA, with no Python loop
over vertices.

The method (``"quadric"``) is libigl's osculating-quadric fit over each
vertex's ``rings``-ring (default 5, libigl's default ``radius``, so that a
deforming mesh is shaded at the scale of a static one), followed by optional
smoothing of the curvature tensor:

1. area-weighted vertex normal ``n`` and a tangent frame ``(t1, t2, n)``;
2. each neighbour ``j`` of vertex ``i`` in local coordinates
   ``(u, v, w) = ((x_j - x_i) . t1, . t2, . n) / s_i`` (``s_i`` a mean
   neighbour distance, so every fit is well conditioned in float32);
   neighbours whose normal faces away from ``n`` (``n_j . n < 0``: the far
   side of a thin part or of a crease that a wide ring wraps) leave the fit
   unless fewer than 5 would remain, as libigl's projection-plane check does
   (``same_side``);
3. least squares ``w = a u^2 + b uv + c v^2 + d u + e v`` (five unknowns: the
   linear terms correct the tilt of the estimated normal), solved per vertex
   by a closed-form Cholesky of the 5x5 normal equations; vertices with
   fewer than 5 neighbours (boundaries) keep ``n`` and fit the 3 quadratic
   terms only; fewer than 3 neighbours is a failed ("bad") vertex;
4. the exact shape operator of that height field at the origin,
   ``W = I^-1 II`` (first and second fundamental forms with ``f_u = d``,
   ``f_v = e``), convex positive, and its closed-form eigenvalues
   ``k1 >= k2``;
5. ``smoothing`` passes (default 0) average the tensor
   ``S = J I^-1 II I^-1 J^T`` over each vertex's one ring, weighted by vertex
   area (Rusinkiewicz 2004's smoothing pass), before the eigenvalues.

Two backends compute the same numbers: ``"fast"`` (numba), one loop per vertex over
its whole ring with the 17 sums of the normal equations in registers (the CPU
default when the ``fast`` extra is installed and no tensor smoothing is
asked for), and ``"reference"`` (torch), dense ``(K, V)`` neighbour tables and
elementwise passes (CUDA, ``compile=True``, tensor smoothing; rings above the
99.9th percentile of the ring sizes are thinned to that width).

Scale and accuracy: a quadric fitted over a ring of radius ``rho`` is biased
by about ``(rho k)^2``, so the 5-ring needs a mesh fine for its curvature
(the 80k-vertex jittered torus of the tests: D 0.06 deg mean error, k1
within 0.8 %); on coarse meshes ``rings=1`` (with ``smoothing=1``) is the
accurate choice (20k-vertex torus: 0.09 deg, 0.8 %) and the 5-ring's k1 is
2 % off. Against libigl's default on the shared meshes D is within 5 deg on
98.5-99.9 % of the non-planar vertices. Speed: see the README's "Dynamic
scenes" section and ``benchmarks/bench_dynamic.py``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch

from ..checks import check_int
from ..errors import DTypeError, MeshError, ParameterError, ShapeError

__all__ = ["CurvatureOperator", "TorchCurvatures", "DEFAULT_SMOOTHING"]

#: Smoothing passes of the curvature tensor by default (see the module docstring).
DEFAULT_SMOOTHING = 0
#: Rings of neighbours in the fit by default: libigl's default ``radius``, so that a
#: deforming mesh is shaded at the scale of a static one.
DEFAULT_RINGS = 5
#: At most this many neighbours per vertex enter the torch path's fit table (``None``:
#: as wide as the 99.9th percentile of the ring sizes); the numba kernel takes whole rings.
DEFAULT_MAX_NEIGHBOURS: int | None = None
#: Backends of :class:`CurvatureOperator`: implementations of the same fit, the names every
#: ``backend=`` of the library takes (``"fast"``: the numba kernel; ``"reference"``: torch).
BACKENDS = ("auto", "fast", "reference")
_OLD_BACKENDS = {"numba": "fast", "torch": "reference"}


class TorchCurvatures(NamedTuple):
    """Principal curvatures of a batch of frames, as tensors.

    Attributes:
        k1: ``(T, V)`` (or ``(V,)`` for one frame) the larger principal curvature.
        k2: same shape, the smaller one; ``k1 >= k2``.
        bad: same shape, bool: vertices where the fit failed (fewer than 3
            neighbours, unreferenced, degenerate); their ``k1 = k2 = 0``.
        normals: ``(T, V, 3)`` (or ``(V, 3)``) the area-weighted unit vertex
            normals the fit started from (0 where undefined), free to reuse for
            rendering; ``None`` from backends that do not make them.
    """

    k1: torch.Tensor
    k2: torch.Tensor
    bad: torch.Tensor
    normals: torch.Tensor | None = None


#: Dense neighbour-table width: vertices with more neighbours (rare: fans around
#: filled holes) send the extra edges through a small scatter list instead, so one
#: high-valence vertex does not widen the table for all.
_MAX_DENSE_VALENCE = 12


def _fit_table(
    src: np.ndarray, dst: np.ndarray, n: int, rings: int, cap: int | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The fit neighbours of every vertex: its ``rings``-ring, at most ``cap`` of them.

    Returns a ``(K, n)`` int64 table (slot-major, so per-slot arrays are contiguous
    over vertices) padded with the vertex itself, the count per vertex, and the
    whole ring, never thinned, as CSR rows (``indptr``, ``indices``: the numba
    kernel's input). ``cap=None``: the table is as wide as the 99.9th percentile
    of the ring sizes (only the 0.1 % largest rings are thinned).
    Larger neighbourhoods are subsampled with an even stride through the
    vertex's sorted neighbour list, always keeping its whole one-ring: a
    least-squares fit over an evenly thinned patch changes little, and the
    cost per frame is set by ``cap``, not by the ring size.
    """
    import scipy.sparse as sp

    one = sp.csr_matrix((np.ones(len(src), np.float32), (src, dst)), shape=(n, n))
    reach = one.copy()
    frontier = one
    for _ in range(rings - 1):
        frontier = frontier @ one + frontier
        frontier.data[:] = 1.0
        reach = frontier
    reach = reach.tocsr()
    reach.setdiag(0)
    reach.eliminate_zeros()
    reach.sort_indices()
    indptr, indices = reach.indptr, reach.indices
    count = np.diff(indptr)
    ring1 = np.diff(one.indptr)
    # The table width follows the typical count, not the largest (one fan of 40 around a
    # filled hole would otherwise widen every vertex's slots): the 99.9th percentile.
    k = max(5, int(np.ceil(np.quantile(count, 0.999))) if n else 5)
    k = int(k if cap is None else min(cap, k))
    table = np.tile(np.arange(n, dtype=np.int64), (k, 1))
    # One ring first (always kept), then the outer rings thinned evenly.
    for i0 in range(0, n, 1 << 16):  # in blocks: a (k, block) scratch, not (k, n) of int64 at once
        rows = np.arange(i0, min(n, i0 + (1 << 16)))
        c = count[rows]
        r1 = ring1[rows]
        take = np.minimum(c, k)
        j = np.arange(k)[:, None]
        # positions into the row's sorted neighbour list: even stride over the row
        pos = np.where(c[None] <= k, j, (j * c[None]) // np.maximum(take[None], 1))
        ok = j < take[None]
        table[:, rows] = np.where(ok, indices[np.minimum(indptr[rows][None] + pos, len(indices) - 1)], rows[None])
        # make sure the one-ring is in: overwrite the first slots with it where the row was thinned
        thinned = (c > k) & (r1 <= k)
        if thinned.any():
            o = one.indptr
            for slot in range(int(r1[thinned].max())):
                sel = thinned & (slot < r1)
                rr = rows[sel]
                table[slot, rr] = one.indices[o[rr] + slot]
        count[rows] = take
    return table, count.astype(np.int64), indptr.astype(np.int64), indices.astype(np.int32)


def _solve_spd(a: list[list[torch.Tensor]], b: list[torch.Tensor]) -> list[torch.Tensor]:
    """Solve ``a x = b`` for a batch of small SPD systems held entry by entry.

    ``a[i][j]`` and ``b[i]`` are tensors of one shape (the batch). Written out as
    a Cholesky factorisation: ``torch.linalg.solve`` on 100k 5x5 systems loops
    over LAPACK calls on CPU and costs several times more than these
    vectorised steps on contiguous arrays.
    """
    n = len(b)
    L: list[list[Any]] = [[None] * n for _ in range(n)]
    inv: list[Any] = [None] * n
    for j in range(n):
        s = a[j][j]
        for k in range(j):
            s = s - L[j][k] * L[j][k]
        inv[j] = torch.rsqrt(s.clamp_min(1e-30))
        for i in range(j + 1, n):
            s = a[i][j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s * inv[j]
    y: list[Any] = [None] * n
    for i in range(n):
        s = b[i]
        for k in range(i):
            s = s - L[i][k] * y[k]
        y[i] = s * inv[i]
    x: list[Any] = [None] * n
    for i in reversed(range(n)):
        s = y[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * x[k]
        x[i] = s * inv[i]
    return x


def _take(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x[..., idx]`` for ``(T, C, V)``: ``index_select`` on the last axis of a 3-D tensor
    took 52 ms for 600k indices here, against 2-4 ms on the 2-D view."""
    t, c, v = x.shape
    return x.reshape(t * c, v).index_select(1, idx).view(t, c, len(idx))


def _scatter(out: torch.Tensor, idx: torch.Tensor, src: torch.Tensor) -> torch.Tensor:
    """``out[..., idx] += src`` for ``(T, C, V)`` (in place, on the 2-D view, see :func:`_take`)."""
    t, c, v = out.shape
    out.view(t * c, v).index_add_(1, idx, src.reshape(t * c, -1))
    return out


def _dot3(a: torch.Tensor, b: torch.Tensor, dim: int) -> torch.Tensor:
    """Dot product over a size-3 axis ``dim``, as explicit products (faster than ``sum`` here)."""
    a0, a1, a2 = a.unbind(dim)
    b0, b1, b2 = b.unbind(dim)
    return a0 * b0 + a1 * b1 + a2 * b2


def _cross3(a: torch.Tensor, b: torch.Tensor, dim: int) -> torch.Tensor:
    a0, a1, a2 = a.unbind(dim)
    b0, b1, b2 = b.unbind(dim)
    return torch.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], dim)


def _unit(a: torch.Tensor, dim: int) -> torch.Tensor:
    return a * torch.rsqrt(_dot3(a, a, dim).clamp_min(1e-30)).unsqueeze(dim)


def _moments(u: torch.Tensor, v: torch.Tensor, w: torch.Tensor) -> list[torch.Tensor]:
    """Per-neighbour terms of the normal equations of ``w = a u^2 + b uv + c v^2 + d u + e v``.

    The 15 entries of the symmetric 5x5 matrix are 12 distinct monomials; with
    the 5 right-hand-side terms that is 17 arrays (see :func:`_normal_equations`).
    """
    uu, uv, vv = u * u, u * v, v * v
    return [
        uu * uu,
        uu * uv,
        uu * vv,
        uv * vv,
        vv * vv,  # u4 u3v u2v2 uv3 v4
        uu * u,
        uu * v,
        vv * u,
        vv * v,  # u3 u2v uv2 v3
        uu,
        uv,
        vv,  # u2 uv v2
        w * uu,
        w * uv,
        w * vv,
        w * u,
        w * v,
    ]


def _normal_equations(m: list[torch.Tensor]) -> tuple[list[list[torch.Tensor]], list[torch.Tensor]]:
    u4, u3v, u2v2, uv3, v4, u3, u2v, uv2, v3, u2, uv, v2 = m[:12]
    a = [
        [u4, u3v, u2v2, u3, u2v],
        [u3v, u2v2, uv3, u2v, uv2],
        [u2v2, uv3, v4, uv2, v3],
        [u3, u2v, uv2, u2, uv],
        [u2v, uv2, v3, uv, v2],
    ]
    return a, list(m[12:])


class CurvatureOperator:
    """Principal curvatures of frames with fixed connectivity (topology tables built once).

    Args:
        faces: ``(F, 3)`` integer triangle indices (numpy or torch).
        num_vertices: ``V``; default ``faces.max() + 1``.
        rings: the fit's k-ring (>= 1); default :data:`DEFAULT_RINGS` (libigl's).
        max_neighbours: width cap of the torch path's neighbour table (>= 5,
            larger rings thinned evenly, their one-ring kept); ``None``: the
            99.9th percentile of the ring sizes. The numba kernel fits whole rings.
        smoothing: passes of curvature-tensor smoothing (>= 0); default
            :data:`DEFAULT_SMOOTHING`.
        device: where the tables live and the work runs (default CPU); frames
            on another device are moved here.
        dtype: floating dtype of the computation (float32 default; float64
            for reference work).
        compile: run the per-frame work through ``torch.compile`` (fused
            loops, about 4x faster on CPU here; a one-off compile per batch
            size, a minute or more; needs a C++ compiler, falls back to eager
            with a warning). Applies to the reference (torch) backend.
        same_side: leave out of each fit the neighbours whose normal faces
            away from the vertex's (libigl's projection-plane check; see the
            module docstring).
        backend: ``"auto"`` (fast on the CPU when numba is installed, without
            tensor smoothing or ``compile``; reference otherwise), ``"fast"``
            (the numba kernel) or ``"reference"`` (torch: CUDA, smoothing, compile).

    Raises:
        ShapeError: ``faces`` is not ``(F, 3)``.
        MeshError: an index is negative or not below ``num_vertices``.
        DTypeError, ParameterError: bad ``rings``, ``smoothing``, ``dtype``,
            ``backend`` (or ``"fast"`` where it cannot run).

    Example:
        >>> import trimesh
        >>> s = trimesh.creation.icosphere(subdivisions=5, radius=2.0)
        >>> op = CurvatureOperator(s.faces)
        >>> frames = torch.tensor(np.stack([s.vertices, 2 * s.vertices]), dtype=torch.float32)
        >>> pc = op(frames)
        >>> pc.k1.shape, [round(float(v), 2) for v in pc.k1.mean(dim=1)]
        (torch.Size([2, 10242]), [0.5, 0.25])
    """

    def __init__(
        self,
        faces: Any,
        num_vertices: int | None = None,
        *,
        rings: int = DEFAULT_RINGS,
        max_neighbours: int | None = DEFAULT_MAX_NEIGHBOURS,
        smoothing: int = DEFAULT_SMOOTHING,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
        compile: bool = False,
        same_side: bool = True,
        backend: str = "auto",
    ) -> None:
        if backend not in BACKENDS:
            hint = f" ({backend!r} is now {_OLD_BACKENDS[backend]!r})" if backend in _OLD_BACKENDS else ""
            raise ParameterError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}{hint}")
        self.backend = backend
        if not isinstance(same_side, bool):
            raise DTypeError(f"same_side: expected a bool, got {type(same_side).__name__}")
        self.same_side = same_side
        if not isinstance(compile, bool):
            raise DTypeError(f"compile: expected a bool, got {type(compile).__name__}")
        self.compile = compile
        self._compiled: Any = None
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
            raise DTypeError(f"dtype: expected a floating torch.dtype, got {dtype!r}")
        self.smoothing = check_int(smoothing, "smoothing", minimum=0)
        self.dtype = dtype
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        if isinstance(faces, torch.Tensor):
            f = faces.detach().to("cpu")
        else:
            try:
                f = torch.as_tensor(np.asarray(faces))
            except (TypeError, ValueError):
                raise DTypeError(f"faces: expected an integer (F, 3) array, got {type(faces).__name__}") from None
        if f.dim() != 2 or f.shape[1] != 3 or f.shape[0] == 0:
            raise ShapeError(f"faces: expected a non-empty (F, 3) array of triangles, got shape {tuple(f.shape)}")
        if f.is_floating_point() or f.dtype == torch.bool or f.is_complex():
            raise DTypeError(f"faces: expected integer indices, got dtype {f.dtype}")
        f = f.to(torch.int64)
        vmax, vmin = int(f.max()), int(f.min())
        n = vmax + 1 if num_vertices is None else check_int(num_vertices, "num_vertices", minimum=1)
        if vmin < 0 or vmax >= n:
            raise MeshError(f"faces: indices must lie in [0, {n - 1}] for {n} vertices, got [{vmin}, {vmax}]")
        self.num_vertices = n
        self.num_faces = int(f.shape[0])
        self.rings = check_int(rings, "rings", minimum=1)
        self.max_neighbours = None if max_neighbours is None else check_int(max_neighbours, "max_neighbours", minimum=5)
        # Directed one-ring edges (i -> j), each once, sorted by i.
        src = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1)
        dst = f[:, [1, 0, 2, 1, 0, 2]].reshape(-1)
        keep = src != dst
        key = torch.unique(src[keep] * n + dst[keep])
        src, dst = key // n, key % n
        valence = torch.bincount(src, minlength=n)
        start = torch.cumsum(valence, 0) - valence
        rank = torch.arange(len(src)) - start[src]
        width = max(1, int(min(int(valence.max()) if len(src) else 1, _MAX_DENSE_VALENCE)))
        dense = rank < width
        # Smoothing table (one ring): padding points at a zero column appended after the last vertex.
        smo = torch.full((width, n), n, dtype=torch.int64)
        smo[rank[dense], src[dense]] = dst[dense]
        fit, count, indptr, indices = _fit_table(src.numpy(), dst.numpy(), n, self.rings, self.max_neighbours)
        self._csr = (indptr, indices)
        # The one-rings as CSR rows too (the edges are sorted by source): the numba kernel's length unit.
        self._csr1 = (np.concatenate([[0], np.cumsum(valence.numpy())]).astype(np.int64), dst.numpy().astype(np.int32))
        dev = self.device
        self.width = width
        self.fit_width = int(fit.shape[0])
        self.faces = f.to(dev)
        self._geo = torch.from_numpy(fit).reshape(-1).to(dev)
        self._smo = smo.reshape(-1).to(dev)
        self._ov_src = src[~dense].to(dev)
        self._ov_dst = dst[~dense].to(dev)
        self.num_edges = int(len(src))
        referenced = torch.zeros(n, dtype=torch.bool)
        referenced[f.reshape(-1)] = True
        cnt = torch.from_numpy(count)
        self.valence = valence.to(dev)
        self.fit_count = cnt.to(dev)
        self.referenced = referenced.to(dev)
        self._partial = (cnt < 5).to(dev)
        self._any_partial = bool(self._partial.any())
        self._inv_count = (1.0 / cnt.clamp_min(1).to(dtype)).to(dev)
        self._referenced_np = referenced.numpy()
        # Faces around each vertex, as CSR rows (the numba kernel's normals).
        corner_v = f.reshape(-1).numpy()
        order = np.argsort(corner_v, kind="stable")
        self._vf = (
            np.concatenate([[0], np.cumsum(np.bincount(corner_v, minlength=n))]).astype(np.int64),
            (order // 3).astype(np.int32),
        )
        self._faces_np = np.ascontiguousarray(f.numpy().astype(np.int32))
        if backend == "fast":
            from ._fast_curvature import NUMBA_AVAILABLE

            if not NUMBA_AVAILABLE:
                raise ParameterError("backend: 'fast' needs numba (pip install 'torch_arelief[fast]')")
            if self.device.type != "cpu" or self.smoothing or compile:
                raise ParameterError(
                    f"backend: 'fast' runs on the CPU without tensor smoothing or torch.compile; got "
                    f"device={self.device}, smoothing={self.smoothing}, compile={compile}"
                )
        self._valid = (torch.arange(self.fit_width).unsqueeze(1) < cnt.unsqueeze(0)).to(dev)  # (Kf, V)

    def __repr__(self) -> str:
        return (
            f"CurvatureOperator(V={self.num_vertices}, F={self.num_faces}, rings={self.rings}, "
            f"neighbours<={self.fit_width}, smoothing={self.smoothing}, device={self.device}, dtype={self.dtype})"
        )

    # ----------------------------------------------------------------- public
    def check_frames(self, vertices: Any, name: str = "vertices") -> torch.Tensor:
        """``vertices`` as a ``(T, V, 3)`` tensor of this operator's dtype and device.

        Raises:
            DTypeError: not numeric.
            ShapeError: not ``(V, 3)`` or ``(T, V, 3)`` with this operator's ``V``.
            ParameterError: a NaN or infinite coordinate (the message names the
                frame and the vertex).
        """
        if isinstance(vertices, torch.Tensor):
            x = vertices
        else:
            try:
                x = torch.as_tensor(np.asarray(vertices, dtype=np.float64))
            except (TypeError, ValueError):
                raise DTypeError(f"{name}: expected a numeric (T, V, 3) array, got {type(vertices).__name__}") from None
        if not (x.is_floating_point() or x.dtype in (torch.int32, torch.int64)):
            raise DTypeError(f"{name}: expected a floating (T, V, 3) tensor, got dtype {x.dtype}")
        if x.dim() == 2:
            x = x.unsqueeze(0)
        if x.dim() != 3 or x.shape[1] != self.num_vertices or x.shape[2] != 3:
            raise ShapeError(
                f"{name}: expected shape ({self.num_vertices}, 3) or (T, {self.num_vertices}, 3) for this "
                f"connectivity, got {tuple(x.shape)}"
            )
        bad = ~torch.isfinite(x).all(dim=-1)
        if bool(bad.any()):
            t, v = (int(i) for i in torch.nonzero(bad)[0])
            raise ParameterError(
                f"{name}: frame {t}, vertex {v} has a non-finite coordinate {x[t, v].tolist()} "
                f"({int(bad.sum())} such vertices in all)"
            )
        return x.to(device=self.device, dtype=self.dtype)

    def __call__(self, vertices: Any) -> TorchCurvatures:
        """Principal curvatures of ``(V, 3)`` or ``(T, V, 3)`` frames.

        Returns:
            :class:`TorchCurvatures` of shape ``(T, V)`` (``(V,)`` for a
            ``(V, 3)`` input), on this operator's device and dtype.
        """
        single = getattr(vertices, "ndim", None) == 2
        x = self.check_frames(vertices)
        with torch.no_grad():
            if self.resolved_backend == "fast":
                from ._fast_curvature import fit_frames

                k1, k2, bad, n = fit_frames(
                    x, self._faces_np, self._vf, self._csr, self._csr1, self._referenced_np, self.same_side
                )
            else:
                k1, k2, bad, n = self._run(x.permute(0, 2, 1).contiguous())
                n = n.permute(0, 2, 1)
        if single:
            return TorchCurvatures(k1[0], k2[0], bad[0], n[0])
        return TorchCurvatures(k1, k2, bad, n)

    @property
    def resolved_backend(self) -> str:
        """``"fast"`` (numba) or ``"reference"`` (torch): what runs. ``"auto"`` takes the numba kernel
        on the CPU when numba is installed, without tensor smoothing and without ``compile``."""
        if self.backend != "auto":
            return self.backend
        from ._fast_curvature import NUMBA_AVAILABLE

        ok = NUMBA_AVAILABLE and self.device.type == "cpu" and not self.smoothing and not self.compile
        return "fast" if ok else "reference"

    def vertex_normals(self, vertices: Any) -> torch.Tensor:
        """Area-weighted unit vertex normals ``(T, V, 3)`` of the frames (0 where undefined)."""
        x = self.check_frames(vertices).permute(0, 2, 1).contiguous()
        n, _ = self._normals(x)
        return n.permute(0, 2, 1).contiguous()

    # --------------------------------------------------------------- internal
    def _run(self, xs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        if not self.compile:
            return self._compute(xs)
        if self._compiled is None:
            # Inductor fuses the ~300 elementwise passes into a few loops (about 4x on CPU
            # here), at a one-off compile of a minute or more per batch size T; it needs a
            # C++ compiler, so a failure falls back to eager once, with a warning.
            self._compiled = torch.compile(self._compute, dynamic=False)
        try:
            return self._compiled(xs)
        except Exception as exc:  # noqa: BLE001 - any compile failure: run eagerly instead
            import warnings

            warnings.warn(
                f"CurvatureOperator: torch.compile failed ({type(exc).__name__}: {exc}); running eagerly",
                RuntimeWarning,
                stacklevel=3,
            )
            self.compile = False
            return self._compute(xs)

    def _normals(self, xs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``xs`` ``(T, 3, V)`` -> unit area-weighted normals ``(T, 3, V)`` and vertex areas ``(T, V)``."""
        f = self.faces
        p0, p1, p2 = (_take(xs, f[:, c]) for c in range(3))
        fn = _cross3(p1 - p0, p2 - p0, 1)  # (T, 3, F), |fn| = 2 area
        a2 = torch.sqrt(_dot3(fn, fn, 1)).unsqueeze(1)
        acc = torch.zeros((xs.shape[0], 4, self.num_vertices), dtype=xs.dtype, device=xs.device)
        src = torch.cat([fn, a2], 1)
        for c in range(3):
            _scatter(acc, f[:, c], src)
        vn = acc[:, :3]
        ln = torch.sqrt(_dot3(vn, vn, 1)).unsqueeze(1)
        n = torch.where(ln > 0, vn / ln.clamp_min(1e-30), torch.zeros_like(vn))
        return n, acc[:, 3] / 6.0

    def _compute(self, xs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        T, V, K = xs.shape[0], self.num_vertices, self.width
        n, area = self._normals(xs)
        # Tangent frame without branches (Duff et al. 2017, "Building an orthonormal basis, revisited").
        nx, ny, nz = n.unbind(1)
        sg = torch.where(nz >= 0, torch.ones_like(nz), -torch.ones_like(nz))
        ia = -1.0 / (sg + nz)
        bb = nx * ny * ia
        t1 = torch.stack([1.0 + sg * nx * nx * ia, sg * bb, -sg * nx], 1)
        t2 = torch.stack([bb, sg + ny * ny * ia, -ny], 1)

        # Neighbour offsets in the local frame, dense table (T, 3, Kf, V).
        Kf = self.fit_width
        d = _take(xs, self._geo).view(T, 3, Kf, V) - xs.unsqueeze(2)
        s = torch.sqrt(_dot3(d, d, 1)).sum(1) * self._inv_count  # mean distance (T, V)
        s_safe = torch.where(s > 0, s, torch.ones_like(s))
        inv_s = 1.0 / s_safe
        # The frame scaled by 1 / s gives the unit-free coordinates in one product each.
        si = inv_s.unsqueeze(1)
        u, v, w = (_dot3(d, (e * si).unsqueeze(2), 1) for e in (t1, t2, n))  # (T, Kf, V)
        if self.same_side:
            # libigl's projection-plane check: a neighbour whose normal faces away from the
            # vertex's (the far side of a thin part or a crease inside a wide ring) leaves the
            # fit, unless fewer than 5 would remain. A zero offset adds nothing to the normal
            # equations, so leaving is zeroing.
            keep = _dot3(_take(n, self._geo).view(T, 3, Kf, V), n.unsqueeze(2), 1) > 0  # (T, Kf, V)
            enough = (keep & self._valid).sum(1, keepdim=True) >= 5
            keep = keep | ~enough
            u, v, w = (torch.where(keep, t, torch.zeros_like(t)) for t in (u, v, w))
        m = [t.sum(1) for t in _moments(u, v, w)]
        A, b = _normal_equations(m)
        one, zero = torch.ones_like(s), torch.zeros_like(s)
        if self._any_partial:
            # Boundary vertices (< 5 neighbours): keep the estimated normal, fit a, b, c only.
            p = self._partial
            A = [
                [
                    torch.where(p, (one if i == j else zero), A[i][j]) if (i >= 3 or j >= 3) else A[i][j]
                    for j in range(5)
                ]
                for i in range(5)
            ]
            b = [torch.where(p, zero, b[i]) if i >= 3 else b[i] for i in range(5)]
        # A tiny ridge keeps exactly symmetric stencils (regular grids) positive definite.
        ridge = 1e-7 * (A[0][0] + A[1][1] + A[2][2] + A[3][3] + A[4][4])
        A = [[A[i][j] + ridge if i == j else A[i][j] for j in range(5)] for i in range(5)]
        qa, qb, qc, qd, qe = _solve_spd(A, b)
        # Back to mesh units: second derivatives scale with 1 / s, slopes are unitless.
        fuu, fuv, fvv = 2.0 * qa * inv_s, qb * inv_s, 2.0 * qc * inv_s
        E, F, G = 1.0 + qd * qd, qd * qe, 1.0 + qe * qe
        rg = torch.rsqrt(1.0 + qd * qd + qe * qe)
        # Convex positive: an outward-facing cap bends away from n (f_uu < 0).
        L, M, N = -fuu * rg, -fuv * rg, -fvv * rg
        idet = 1.0 / (E * G - F * F)
        iE, iF, iG = G * idet, -F * idet, E * idet  # I^-1
        p11, p12, p21, p22 = iE * L + iF * M, iE * M + iF * N, iF * L + iG * M, iF * M + iG * N
        q11 = p11 * iE + p12 * iF  # Q = I^-1 II I^-1
        q12 = p11 * iF + p12 * iG
        q22 = p21 * iF + p22 * iG
        xu = t1 + qd.unsqueeze(1) * n  # X_u, X_v: (T, 3, V)
        xv = t2 + qe.unsqueeze(1) * n
        # The fitted normal (of the graph w = d u + e v) and an orthonormal tangent basis.
        nf = _unit(n - qd.unsqueeze(1) * t1 - qe.unsqueeze(1) * t2, 1)
        e1 = _unit(xu, 1)
        e2 = _cross3(nf, e1, 1)
        bad = (self.fit_count < 3) | ~self.referenced
        bad = bad.unsqueeze(0) | (s <= 0) | (area <= 0)
        if self.smoothing == 0:
            # Without smoothing the 2x2 matrix in (e1, e2) comes straight from Q.
            a1, b1 = _dot3(xu, e1, 1), zero
            a2, b2 = _dot3(xv, e1, 1), _dot3(xv, e2, 1)
            # J^T e = coordinates: X_u = a1 e1, X_v = a2 e1 + b2 e2
            m11 = q11 * a1 * a1 + 2 * q12 * a1 * a2 + q22 * a2 * a2
            m12 = q12 * a1 * b2 + q22 * a2 * b2
            m22 = q22 * b2 * b2
            del b1
        else:
            # S = J Q J^T, 6 unique entries (xx, yy, zz, xy, xz, yz), (T, 6, V).
            ux, uy, uz = xu.unbind(1)
            vx, vy, vz = xv.unbind(1)

            def sym(i: torch.Tensor, j: torch.Tensor, k: torch.Tensor, l: torch.Tensor) -> torch.Tensor:
                return q11 * i * j + q12 * (i * l + k * j) + q22 * k * l

            S6 = torch.stack(
                [
                    sym(ux, ux, vx, vx),
                    sym(uy, uy, vy, vy),
                    sym(uz, uz, vz, vz),
                    sym(ux, uy, vx, vy),
                    sym(ux, uz, vx, vz),
                    sym(uy, uz, vy, vz),
                ],
                1,
            )
            bad = bad | ~torch.isfinite(S6).all(1)
            wgt = torch.where(bad, zero, area).unsqueeze(1)
            S6 = torch.where(bad.unsqueeze(1), torch.zeros_like(S6), S6)
            for _ in range(self.smoothing):
                sw = torch.cat([S6 * wgt, wgt], 1)  # (T, 7, V)
                pad = torch.cat([sw, torch.zeros_like(sw[:, :, :1])], 2)
                acc = sw + _take(pad, self._smo).view(T, 7, K, V).sum(2)
                if len(self._ov_src):
                    acc = _scatter(acc, self._ov_src, _take(sw, self._ov_dst))
                den = acc[:, 6:]
                S6 = torch.where(den > 0, acc[:, :6] / den.clamp_min(1e-30), S6)
            sxx, syy, szz, sxy, sxz, syz = S6.unbind(1)

            def quad(a: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
                ax_, ay_, az_ = a.unbind(1)
                cx_, cy_, cz_ = c.unbind(1)
                return (
                    sxx * ax_ * cx_
                    + syy * ay_ * cy_
                    + szz * az_ * cz_
                    + sxy * (ax_ * cy_ + ay_ * cx_)
                    + sxz * (ax_ * cz_ + az_ * cx_)
                    + syz * (ay_ * cz_ + az_ * cy_)
                )

            m11, m12, m22 = quad(e1, e1), quad(e1, e2), quad(e2, e2)
        mean = 0.5 * (m11 + m22)
        half = 0.5 * (m11 - m22)
        disc = torch.sqrt(half * half + m12 * m12)
        k1, k2 = mean + disc, mean - disc
        bad = bad | ~(torch.isfinite(k1) & torch.isfinite(k2))
        return torch.where(bad, zero, k1), torch.where(bad, zero, k2), bad, n
