"""Headless OpenGL G-buffer rasterizer (moderngl + EGL).

One draw pass per camera writes every G-buffer channel into float32 colour
attachments, which are read back with ``read_into`` into preallocated numpy
arrays and wrapped with ``torch.from_numpy``. OpenGL's bottom-up,
channels-last layout is converted to the project's channels-first, row-0-top
tensors in :func:`_gl_to_nchw` and nowhere else; no matrix or winding is
flipped to get there.

Attachments (all ``RGBA32F``)::

    0: normal.xyz, k1              camera-space unit normal facing the eye (coverage: |n| > 0)
    1: position.xyz, k2            camera space; depth = -z (positive)
                                   (k1, k2): the per-vertex curvature it was given, interpolated;
                                   D = w(|K|) K / |K| per pixel (w = planar_ramp,
                                   smoothstep(0.5 t, 1.5 t, |K|))
    2+: extra attributes, 4 channels per attachment

The rasterizer renders per-vertex attributes and knows nothing of how they
were made: curvature is an input (``curvature=``, from
:func:`~torch_arelief.principal_curvatures` or a deforming mesh's per-frame fit),
as pytorch3d's rasterizer knows nothing of shading.
:func:`torch_arelief.pipeline.rasterize` is the composition (mesh -> cached
curvature -> G-buffer) that most callers want.

Anti-aliasing is **supersampling**: ``samples = s * s`` renders at ``s``
times the size in each axis and box-filters ``s x s`` blocks; the mask
becomes the covered fraction, normals are renormalised and the other
channels are the average over the covered samples. (MSAA resolves of float
targets are implementation-defined for non-colour data, supersampling is
the same on every driver.)
"""

from __future__ import annotations

import itertools
import math
import weakref
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch

from .. import _fast, defaults
from ..checks import check_image_pixels, check_int, check_samples
from ..convexity import planar_ramp
from ..errors import DTypeError, GLContextError, ParameterError, ShapeError
from ..gbuffer import GBuffer
from ..geometry.curvature import planar_threshold as _planar_threshold
from ..geometry.mesh import Mesh
from .camera import Camera
from .context import build_program, context_info, create_context, make_current

__all__ = ["GLRasterizer", "curvature_array", "rasterize"]

_CORE_ATTACHMENTS = 2
_token = itertools.count()


def _check_size(size: Any) -> tuple[int, int]:
    if isinstance(size, bool):
        raise DTypeError(f"size: expected an int or (H, W) ints, got {size!r}")
    if isinstance(size, int):
        size = (size, size)
    if not isinstance(size, (tuple, list)) or len(size) != 2:
        raise ParameterError(f"size: expected an int or a pair (H, W), got {size!r}")
    h = check_int(size[0], "size[0] (H)", minimum=1)
    w = check_int(size[1], "size[1] (W)", minimum=1)
    return h, w


def _numpy(value: Any) -> np.ndarray:
    return value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)


def curvature_array(curvature: Any, n: int) -> np.ndarray:
    """``(n, 2)`` float32 ``(k1, k2)`` from a :class:`~torch_arelief.geometry.curvature.PrincipalCurvatures`
    (or anything with ``k1`` and ``k2``) or an ``(n, 2)`` array or tensor; checked: finite, one row
    per vertex, typed errors (a bool is the old switch, refused with what to pass instead)."""
    if isinstance(curvature, bool):
        raise DTypeError(
            f"curvature: expected None (no curvature), PrincipalCurvatures or a ({n}, 2) "
            f"array of (k1, k2), got {curvature}: the rasterizer does not compute curvature; pass "
            "curvature=principal_curvatures(mesh), or use torch_arelief.pipeline.rasterize"
        )
    if hasattr(curvature, "k1") and hasattr(curvature, "k2"):
        curvature = np.stack([_numpy(curvature.k1), _numpy(curvature.k2)], axis=1)
    k = _per_vertex(curvature, "curvature", n)
    if k.shape[1] != 2:
        raise ShapeError(f"curvature: expected shape ({n}, 2) of (k1, k2), got {k.shape}")
    return k


def _per_vertex(value: Any, name: str, n: int) -> np.ndarray:
    """``(V, C)`` float32 array of finite values; ``(V,)`` becomes ``(V, 1)``."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    try:
        a = np.asarray(value, dtype=np.float32)
    except (TypeError, ValueError):
        raise DTypeError(f"{name}: expected a numeric (V, C) array, got {type(value).__name__}") from None
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != n or a.shape[1] == 0:
        raise ShapeError(f"{name}: expected a per-vertex array of shape ({n}, C), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{name}: expected finite values, got NaN or infinity")
    return a


def _per_frame(value: Any, name: str, n: int, c: int) -> np.ndarray:
    """``(T, n, c)`` float32 array of finite values (``(n, c)`` becomes ``T = 1``)."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    try:
        a = np.asarray(value, dtype=np.float32)
    except (TypeError, ValueError):
        raise DTypeError(f"{name}: expected a numeric (T, {n}, {c}) array, got {type(value).__name__}") from None
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (n, c) or a.shape[0] == 0:
        raise ShapeError(f"{name}: expected shape (T, {n}, {c}), got {a.shape}")
    bad = ~np.isfinite(a).all(axis=2)
    if bad.any():
        t, v = (int(i) for i in np.argwhere(bad)[0])
        raise ParameterError(f"{name}: frame {t}, vertex {v} is not finite ({a[t, v].tolist()})")
    return a


def _frame_normals(pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals of every frame ``(T, V, 3)`` float32, as ``Mesh.vertex_normals``."""
    out = np.zeros_like(pos)
    idx = faces.reshape(-1)
    for t in range(pos.shape[0]):
        p = pos[t].astype(np.float64)
        fn = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])  # 2 * area
        vn = np.stack([np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=len(p)) for c in range(3)], 1)
        ln = np.linalg.norm(vn, axis=1, keepdims=True)
        vn = np.divide(vn, ln, out=np.zeros_like(vn), where=ln > 0)
        vn[ln[:, 0] == 0] = (0.0, 0.0, 1.0)
        out[t] = vn
    return out


def _fused_split_available() -> bool:
    """Whether the numba read-back kernel (the optional ``fast`` extra) can be used."""
    return bool(_fast.NUMBA_AVAILABLE)


def _channel_norm(t: torch.Tensor) -> torch.Tensor:
    """``|t|`` over the channels of ``(B, C, H, W)``, as explicit products: ``Tensor.norm(dim=1)``
    took 185 ms on a 2-channel 1024^2 image here, this takes about 1 ms."""
    sq = t[:, :1] * t[:, :1]
    for c in range(1, t.shape[1]):
        sq = sq + t[:, c : c + 1] * t[:, c : c + 1]
    return torch.sqrt(sq)


def _gl_to_nchw(stage: np.ndarray, channels: slice = slice(None)) -> torch.Tensor:
    """``(B, h, w, 4)`` bottom-up read-back -> ``(B, C, h, w)`` with row 0 at the top
    (``channels`` picks a subset, so each G-buffer field is copied once, contiguous).

    The one place where OpenGL's layout meets the project's convention. The
    flip and the transpose are one strided numpy copy, done in bands of rows
    so that each band's source stays in cache: at 1024^2 RGBA32F that took
    2.6 ms against 8 ms for the whole-image copy and ~90 ms for ``torch.flip``
    of the permuted view (measured on this project's CPU machine).
    """
    stage = stage[..., channels]
    b, h, w, c = stage.shape
    out = np.empty((b, c, h, w), np.float32)
    src = stage[:, ::-1].transpose(0, 3, 1, 2)
    band = max(1, (1 << 20) // max(1, w * 16))  # ~1 MiB of source (4 floats a pixel) per band
    for i in range(b):
        for r0 in range(0, h, band):
            out[i, :, r0 : r0 + band] = src[i, :, r0 : r0 + band]
    return torch.from_numpy(out)


def _box_down(x: torch.Tensor, s: int) -> torch.Tensor:
    if s == 1:
        return x
    # avg_pool2d: the same block means, 5-10x faster than a reshape + mean over two strided axes
    # (measured at 1024² -> 512²: 47 ms against 5 ms per 3-channel tensor on one thread)
    return torch.nn.functional.avg_pool2d(x.contiguous(), s)


class _MeshBuffers:
    """GL buffers of one mesh in one rasterizer's context (cached in ``mesh.cache``)."""

    def __init__(self, ctx: Any, mesh: Any) -> None:
        vn = np.asarray(mesh.vertex_normals, dtype=np.float32)
        interleaved = np.ascontiguousarray(np.hstack([mesh.vertices.astype(np.float32), vn]))
        self.vbo = ctx.buffer(interleaved.tobytes())
        self.ibo = ctx.buffer(np.ascontiguousarray(mesh.faces, dtype=np.uint32).tobytes())
        self.curv = ctx.buffer(reserve=mesh.num_vertices * 8)
        self.curv_source: str | None = None
        self.extras: dict[int, Any] = {}  # pass index -> buffer
        self.vaos: dict[tuple[int, int], Any] = {}  # (pass index, slots) -> vao
        self.num_vertices = mesh.num_vertices
        # True once render_frames wrote other positions into vbo: the next plain
        # render of the mesh uploads its own vertices again (vbo only, no rebuild).
        self.vertices_replaced = False

    def write_vertices(self, positions: np.ndarray, normals: np.ndarray) -> None:
        """Overwrite the interleaved position/normal buffer in place (same size: no reallocation)."""
        data = np.empty((self.num_vertices, 6), np.float32)
        data[:, :3] = positions
        data[:, 3:] = normals
        self.vbo.write(data.tobytes())

    def write_curvature(self, k: np.ndarray | None, source: str | None) -> None:
        """Upload ``(V, 2)`` curvature (``None``: zeros) unless ``source`` says it is already there."""
        if source is not None and source == self.curv_source:
            return
        data = np.zeros((self.num_vertices, 2), np.float32) if k is None else k
        self.curv.write(np.ascontiguousarray(data, dtype=np.float32).tobytes())
        self.curv_source = source

    def vao(self, ctx: Any, prog: Any, pass_index: int, slots: int, extra: np.ndarray | None) -> Any:
        content = [(self.vbo, "3f 3f", "a_position", "a_normal"), (self.curv, "2f", "a_curvature")]
        if slots:
            assert extra is not None
            data = extra.tobytes()
            buf = self.extras.get(pass_index)
            if buf is None or buf.size != len(data):
                if buf is not None:
                    buf.release()
                    for key in [k for k in self.vaos if k[0] == pass_index]:
                        self.vaos.pop(key).release()
                buf = self.extras[pass_index] = ctx.buffer(data)
            else:
                buf.write(data)
            content.append((buf, f"{4 * slots}f", "a_extra"))
        key = (pass_index, slots)
        vao = self.vaos.get(key)
        if vao is None:
            vao = self.vaos[key] = ctx.vertex_array(prog, content, self.ibo, index_element_size=4)
        return vao

    def release(self) -> None:
        for vao in self.vaos.values():
            vao.release()
        for buf in [self.vbo, self.ibo, self.curv, *self.extras.values()]:
            buf.release()
        self.vaos.clear()
        self.extras.clear()


class GLRasterizer:
    """Rasterise a mesh into a :class:`~torch_arelief.GBuffer` with headless OpenGL.

    Args:
        size: ``(H, W)`` of the output (or one int for a square image); any
            size, non-square and odd included. ``fov_y`` / ``ortho_height`` is
            vertical, so a wide image sees more, never a squashed object.
        samples: anti-aliasing sub-samples per pixel by **supersampling**:
            1 for none, or a square ``s * s`` (4, 9, 16, ..., 64; the default
            :data:`torch_arelief.defaults.SAMPLES` is 4, 2x2) rendering at ``s``
            times the size per axis then averaging ``s x s`` blocks (see the
            module docstring for what each channel averages to); 0 is an error.
        cull_backfaces: skip triangles facing away from the camera (faster;
            open meshes show no inside). With ``False`` back faces are drawn
            two-sided: their normals are negated to face the eye.
        device: where the output tensors go (default CPU).
        dtype: floating dtype of the output tensors.
        context: an existing ``moderngl.Context`` to share (not released by
            this rasterizer); by default a new EGL context is created.

    Raises:
        ParameterError, DTypeError: bad size, samples or dtype.
        MissingDependencyError: moderngl is not installed (extra ``gl``).
        GLContextError: no headless context could be created (the message
            says what to install).

    Example:
        >>> import trimesh
        >>> from torch_arelief import Mesh, Camera
        >>> s = trimesh.creation.icosphere(subdivisions=3)
        >>> mesh = Mesh(s.vertices, s.faces)
        >>> from torch_arelief import principal_curvatures
        >>> with GLRasterizer((48, 64)) as rast:  # doctest: +SKIP
        ...     g = rast(mesh, Camera.fit(mesh, aspect=64 / 48), curvature=principal_curvatures(mesh))
        >>> g.normal.shape  # doctest: +SKIP
        torch.Size([1, 3, 48, 64])
    """

    def __init__(
        self,
        size: int | tuple[int, int],
        *,
        samples: int = defaults.SAMPLES,
        cull_backfaces: bool = True,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
        context: Any = None,
    ) -> None:
        self.size = _check_size(size)
        self._ss = check_samples(samples)
        self.samples = samples
        if not isinstance(cull_backfaces, bool):
            raise DTypeError(f"cull_backfaces: expected a bool, got {type(cull_backfaces).__name__}")
        self.cull_backfaces = cull_backfaces
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
            raise DTypeError(f"dtype: expected a floating torch.dtype, got {dtype!r}")
        self.dtype = dtype
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        # The memory bound (README "Reliability"), before a context or a buffer exists.
        check_image_pixels(self.size[0], self.size[1], "size", supersampling=self._ss)
        self._owns_ctx = context is None
        self.ctx = create_context() if context is None else context
        self._token = next(_token)
        self._meshes: list[weakref.ref] = []
        self._programs: dict[int, Any] = {}
        self._fbos: dict[tuple[int, int, int], Any] = {}
        self._stages: dict[tuple[int, int, int, int], np.ndarray] = {}
        self._released = False
        info = context_info(self.ctx)
        self.gl_renderer: str = str(info["GL_RENDERER"])
        self._max_slots = int(info["GL_MAX_DRAW_BUFFERS"] or 8) - _CORE_ATTACHMENTS
        max_rb = int(info["GL_MAX_RENDERBUFFER_SIZE"] or 0)
        h, w = self.size
        if max_rb and max(h, w) * self._ss > max_rb:
            if self._owns_ctx:
                self.ctx.release()
            raise ParameterError(
                f"size: {h}x{w} with {self.samples} samples needs {h * self._ss}x{w * self._ss} "
                f"render targets, above this GL's limit of {max_rb}"
            )

    # ----------------------------------------------------------------- public
    def __call__(
        self,
        mesh: Any,
        camera: Camera | Sequence[Camera],
        *,
        curvature: Any = None,
        attributes: Mapping[str, Any] | None = None,
        normal_attributes: Iterable[str] = (),
        planar_threshold: float | None = None,
    ) -> GBuffer:
        """Render ``mesh`` from ``camera`` (or a list of cameras: batch ``B``).

        Args:
            mesh: a :class:`~torch_arelief.Mesh`. Its GL buffers are uploaded
                once and cached in ``mesh.cache`` for this rasterizer.
            camera: a :class:`~torch_arelief.Camera` or a sequence of them.
            curvature: the per-vertex principal curvatures to interpolate:
                a :class:`~torch_arelief.geometry.curvature.PrincipalCurvatures`
                (``principal_curvatures(mesh)``, cached per mesh), a
                ``TorchCurvatures`` or a ``(V, 2)`` array of ``(k1, k2)``.
                ``None`` (the default) renders no curvature: ``K = D = 0``
                everywhere. The rasterizer never computes curvature itself;
                :func:`torch_arelief.pipeline.rasterize` does it for you.
            attributes: ``{name: (V, C) array}`` of extra per-vertex data,
                interpolated into ``extras[name]`` ``(B, C, H, W)`` (0 on
                the background), packed 4 channels per attachment.
            normal_attributes: names in ``attributes`` holding object-space
                normals in groups of 3 (``C = 3 k``): each group is rotated
                to camera space, renormalised per pixel and negated on
                back faces like :attr:`GBuffer.normal`. This is how
                multi-scale smoothed normals arrive:
                ``attributes={"smoothed_normals": (V, 3 * (b + 1))}``.
            planar_threshold: ``t`` of the smooth planar ramp: ``D = 0`` below
                ``t / 2``, unit length above ``1.5 t``, a smoothstep between
                (see :func:`torch_arelief.convexity.planar_ramp`); default
                ``planar_threshold(mesh)``.

        Returns:
            A :class:`~torch_arelief.GBuffer` (see the class for each field):
            ``normal`` unit and facing the eye on foreground (``n . v > 0``
            with ``v`` the direction to the eye, hence ``n_z > 0`` under
            orthographic projection and everywhere but far off-axis grazing
            angles under perspective), exactly 0 on background; interpolated
            vertex normals that point away from the eye at silhouettes are
            bent to ``n . v = 1e-3``; ``convexity`` D; ``depth`` = ``-z``;
            ``position`` in camera space; ``mask``; ``extras["curvature"]``
            = interpolated ``(k1, k2)`` plus the requested attributes.

        Raises:
            DTypeError: ``mesh`` is not a Mesh, a camera is not a Camera,
                ``curvature`` is a bool (the old ``True``/``False`` switches).
            ShapeError: an attribute or curvature array is not ``(V, C)``.
            ParameterError: non-finite attributes, bad normal groups, a bad
                threshold, or an attribute named ``"curvature"``.
            GLContextError: the rasterizer was released.
        """
        if self._released:
            raise GLContextError("GLRasterizer: this rasterizer was released; create a new one")
        if not isinstance(mesh, Mesh):
            raise DTypeError(
                f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__} "
                "(wrap arrays with Mesh(vertices, faces))"
            )
        cameras = (
            [camera] if isinstance(camera, Camera) else list(camera) if isinstance(camera, (list, tuple)) else None
        )
        if not cameras or not all(isinstance(c, Camera) for c in cameras):
            raise DTypeError(f"camera: expected a Camera or a non-empty list of Cameras, got {camera!r}")
        k, thr = self._curvature(mesh, curvature, planar_threshold)
        names, extra, normal_groups = self._pack(mesh, attributes, normal_attributes)
        make_current(self.ctx)  # several rasterizers (contexts) may live in one process
        core, extra_stages = self._draw(mesh, cameras, k, "none" if k is None else None, thr, extra, normal_groups)
        return self._assemble(core, extra_stages, names, normal_groups, cameras, thr)

    def render_frames(
        self,
        mesh: Any,
        vertices: Any,
        camera: Camera | Sequence[Camera],
        *,
        curvature: Any = None,
        normals: Any = None,
        planar_threshold: float | None = None,
    ) -> GBuffer:
        """Render ``T`` frames of a deforming mesh (fixed faces) as one batch ``B = T``.

        The mesh's GL buffers (index buffer, vertex arrays, programs, targets)
        are made once and kept; each frame only rewrites the vertex and
        curvature buffers in place, so a deforming mesh costs an upload of
        ``V x 8`` floats per frame, not a rebuild.

        Args:
            mesh: the :class:`~torch_arelief.Mesh` carrying the faces (e.g.
                :attr:`~torch_arelief.animation.MeshSequence.base`); its own
                vertices are restored for later plain renders.
            vertices: ``(T, V, 3)`` positions per frame (numpy or torch).
            camera: one :class:`~torch_arelief.Camera` for every frame or a
                sequence of ``T`` (turntable, zoom).
            curvature: ``(T, V, 2)`` per-frame ``(k1, k2)``, or ``None``
                (``K = D = 0``).
            normals: ``(T, V, 3)`` per-frame vertex normals; default
                area-weighted normals of each frame.
            planar_threshold: as in :meth:`__call__`; default
                ``planar_threshold(mesh)`` (one value for the whole sequence,
                so D does not flicker with the bounding box).

        Returns:
            A :class:`~torch_arelief.GBuffer` with ``B = T``, as :meth:`__call__`.

        Raises:
            DTypeError: ``mesh`` is not a Mesh, a camera is not a Camera.
            ShapeError: arrays not ``(T, V, C)`` for this mesh, or ``T`` cameras
                do not match ``T`` frames.
            ParameterError: non-finite values, a bad threshold.
            GLContextError: the rasterizer was released.
        """
        if self._released:
            raise GLContextError("GLRasterizer: this rasterizer was released; create a new one")
        if not isinstance(mesh, Mesh):
            raise DTypeError(f"mesh: expected a torch_arelief.Mesh, got {type(mesh).__name__}")
        n = mesh.num_vertices
        pos = _per_frame(vertices, "vertices", n, 3)
        T = pos.shape[0]
        cameras = (
            [camera] * T if isinstance(camera, Camera) else list(camera) if isinstance(camera, (list, tuple)) else None
        )
        if not cameras or not all(isinstance(c, Camera) for c in cameras):
            raise DTypeError(f"camera: expected a Camera or a list of Cameras, got {camera!r}")
        if len(cameras) != T:
            raise ShapeError(f"camera: expected one camera or {T} (one per frame), got {len(cameras)}")
        nrm = _frame_normals(pos, mesh.faces) if normals is None else _per_frame(normals, "normals", n, 3)
        if nrm.shape[0] != T:
            raise ShapeError(f"normals: expected {T} frames, got {nrm.shape[0]}")
        kk = None if curvature is None else _per_frame(curvature, "curvature", n, 2)
        if kk is not None and kk.shape[0] != T:
            raise ShapeError(f"curvature: expected {T} frames, got {kk.shape[0]}")
        _, thr = self._curvature(mesh, None, planar_threshold)
        make_current(self.ctx)
        bufs = self._buffers(mesh)
        zeros = np.zeros((n, 2), np.float32)

        def upload(b: int) -> None:
            bufs.write_vertices(pos[b], nrm[b])
            bufs.write_curvature(zeros if kk is None else kk[b], None)

        bufs.vertices_replaced = True
        core, extra_stages = self._draw(mesh, cameras, zeros, None, thr, None, set(), before_item=upload)
        return self._assemble(core, extra_stages, [], set(), cameras, thr)

    def _draw(
        self,
        mesh: Any,
        cameras: list[Camera],
        k: Any,
        k_source: str | None,
        thr: float,
        extra: np.ndarray | None,
        normal_groups: set[int],
        before_item: Any = None,
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        ctx = self.ctx
        bufs = self._buffers(mesh)
        if before_item is None and bufs.vertices_replaced:
            bufs.write_vertices(mesh.vertices.astype(np.float32), np.asarray(mesh.vertex_normals, np.float32))
            bufs.vertices_replaced = False
            bufs.curv_source = None
        if before_item is None:
            bufs.write_curvature(k, k_source)

        slots_total = 0 if extra is None else extra.shape[1] // 4
        passes = [(0, min(slots_total, self._max_slots))]
        while sum(p[1] for p in passes) < slots_total:
            passes.append((len(passes), min(slots_total - sum(p[1] for p in passes), self._max_slots)))

        B = len(cameras)
        H, W = self.size
        h, w = H * self._ss, W * self._ss
        aspect = W / H
        core = [self._stage(i, B, h, w) for i in range(_CORE_ATTACHMENTS)]
        extra_stages = [self._stage(_CORE_ATTACHMENTS + j, B, h, w) for j in range(slots_total)]

        ctx.enable(ctx.DEPTH_TEST)
        if self.cull_backfaces:
            ctx.enable(ctx.CULL_FACE)
            ctx.front_face = "ccw"
            ctx.cull_face = "back"
        else:
            ctx.disable(ctx.CULL_FACE)
        first_slot = 0
        for pass_index, slots in passes:
            prog = self._program(slots)
            fbo = self._fbo(h, w, _CORE_ATTACHMENTS + slots)
            chunk = None
            if slots:
                chunk = np.ascontiguousarray(extra[:, 4 * first_slot : 4 * (first_slot + slots)])
                flags = np.zeros(4 * slots, np.float32)
                for c in range(4 * first_slot, 4 * (first_slot + slots)):
                    flags[c - 4 * first_slot] = float(c in normal_groups)
                prog["u_extra_normal"].write(flags.tobytes())
            vao = bufs.vao(ctx, prog, pass_index, slots, chunk)
            fbo.use()
            for b, cam in enumerate(cameras):
                if before_item is not None:
                    before_item(b)
                prog["u_view"].write(np.ascontiguousarray(cam.view_matrix().T, np.float32).tobytes())
                prog["u_proj"].write(np.ascontiguousarray(cam.projection_matrix(aspect).T, np.float32).tobytes())
                prog["u_ortho"].value = cam.is_orthographic
                fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                vao.render(ctx.TRIANGLES)
                if pass_index == 0:
                    for i, stage in enumerate(core):
                        fbo.read_into(stage[b], components=4, attachment=i, dtype="f4")
                for j in range(slots):
                    fbo.read_into(
                        extra_stages[first_slot + j][b], components=4, attachment=_CORE_ATTACHMENTS + j, dtype="f4"
                    )
            first_slot += slots
        return core, extra_stages

    def release(self) -> None:
        """Free every GL object this rasterizer made (and its context if it owns it)."""
        if self._released:
            return
        make_current(self.ctx)
        for ref in self._meshes:
            m = ref()
            if m is not None:
                entry = m.cache.pop(self._cache_key, None)
                if entry is not None:
                    entry.release()
        for obj in [*self._programs.values(), *self._fbos.values()]:
            obj.release()
        self._meshes.clear()
        self._programs.clear()
        self._fbos.clear()
        self._stages.clear()
        if self._owns_ctx:
            self.ctx.release()
        self._released = True

    def __enter__(self) -> GLRasterizer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()

    def __repr__(self) -> str:
        h, w = self.size
        return (
            f"GLRasterizer(size=({h}, {w}), samples={self.samples}, cull_backfaces={self.cull_backfaces}, "
            f"renderer={self.gl_renderer!r})"
        )

    # --------------------------------------------------------------- internal
    @property
    def _cache_key(self) -> str:
        return f"gl_buffers:{self._token}"

    def _buffers(self, mesh: Any) -> _MeshBuffers:
        entry = mesh.cache.get(self._cache_key)
        if entry is None:
            entry = mesh.cache[self._cache_key] = _MeshBuffers(self.ctx, mesh)
            self._meshes = [r for r in self._meshes if r() is not None]
            self._meshes.append(weakref.ref(mesh))
        return entry

    def _program(self, slots: int) -> Any:
        prog = self._programs.get(slots)
        if prog is None:
            prog = self._programs[slots] = build_program(self.ctx, "gbuffer.vert", "gbuffer.frag", {"N_EXTRA": slots})
        return prog

    def _fbo(self, h: int, w: int, n: int) -> Any:
        key = (h, w, n)
        fbo = self._fbos.get(key)
        if fbo is None:
            ctx = self.ctx
            fbo = self._fbos[key] = ctx.framebuffer(
                color_attachments=[ctx.renderbuffer((w, h), 4, dtype="f4") for _ in range(n)],
                depth_attachment=ctx.depth_renderbuffer((w, h)),
            )
        return fbo

    def _stage(self, index: int, b: int, h: int, w: int) -> np.ndarray:
        """Preallocated read-back array, reused across calls (its data is copied out)."""
        key = (index, b, h, w)
        arr = self._stages.get(key)
        if arr is None:
            arr = self._stages[key] = np.empty((b, h, w, 4), np.float32)
        return arr

    def _curvature(self, mesh: Any, curvature: Any, threshold: Any) -> tuple[np.ndarray | None, float]:
        """``(V, 2)`` float32 ``(k1, k2)`` (``None``: no curvature) and the planar threshold."""
        if threshold is None:
            thr = mesh.cache.get("planar_threshold:default")
            if thr is None:
                thr = mesh.cache["planar_threshold:default"] = _planar_threshold(mesh)
        else:
            if isinstance(threshold, bool) or not isinstance(threshold, (int, float)):
                raise DTypeError(f"planar_threshold: expected a number, got {type(threshold).__name__}")
            thr = float(threshold)
            if not (math.isfinite(thr) and thr >= 0):
                raise ParameterError(f"planar_threshold: expected a finite number >= 0, got {thr}")
        if curvature is None:
            return None, thr
        return curvature_array(curvature, mesh.num_vertices), thr

    def _pack(
        self, mesh: Any, attributes: Mapping[str, Any] | None, normal_attributes: Iterable[str]
    ) -> tuple[list[tuple[str, int, int]], np.ndarray | None, set[int]]:
        """Concatenate the extra attributes, padded to whole vec4 slots."""
        if isinstance(normal_attributes, str):
            normal_attributes = (normal_attributes,)
        normal_names = list(normal_attributes)
        attributes = dict(attributes or {})
        for n in normal_names:
            if n not in attributes:
                raise ParameterError(f"normal_attributes: {n!r} is not in attributes (got {sorted(attributes)})")
        names: list[tuple[str, int, int]] = []
        arrays = []
        normal_channels: set[int] = set()
        c0 = 0
        for name, value in attributes.items():
            if not isinstance(name, str) or not name:
                raise DTypeError(f"attributes: expected non-empty string names, got {name!r}")
            if name == "curvature":
                raise ParameterError("attributes: the name 'curvature' is reserved for the interpolated (k1, k2)")
            a = _per_vertex(value, f"attributes[{name!r}]", mesh.num_vertices)
            if name in normal_names:
                if a.shape[1] % 3:
                    raise ShapeError(
                        f"attributes[{name!r}]: a normal attribute needs groups of 3 channels, got {a.shape[1]}"
                    )
                normal_channels.update(range(c0, c0 + a.shape[1]))
            names.append((name, c0, c0 + a.shape[1]))
            arrays.append(a)
            c0 += a.shape[1]
        if not arrays:
            return names, None, normal_channels
        slots = -(-c0 // 4)
        packed = np.zeros((mesh.num_vertices, 4 * slots), np.float32)
        packed[:, :c0] = np.hstack(arrays)
        return names, packed, normal_channels

    def _assemble(
        self,
        core: list[np.ndarray],
        extra_stages: list[np.ndarray],
        names: list[tuple[str, int, int]],
        normal_channels: set[int],
        cameras: list[Camera],
        planar_threshold: float,
    ) -> GBuffer:
        s = self._ss
        # Attachments: (n, k1) and (p, k2). Coverage: the shader writes unit normals
        # on every covered sample and the background keeps the clear value 0.
        inv = None
        if s == 1 and _fused_split_available():
            f = _fast.gbuffer_split(core[0], core[1], planar_threshold)
            normal, position, k, mask, convexity, depth = (
                f["normal"],
                f["position"],
                f["curvature"],
                f["mask"],
                f["convexity"],
                f["depth"],
            )
        else:
            normal = _gl_to_nchw(core[0], slice(0, 3))
            position = _gl_to_nchw(core[1], slice(0, 3))
            k = torch.cat([_gl_to_nchw(core[0], slice(3, 4)), _gl_to_nchw(core[1], slice(3, 4))], dim=1)
            mask = (
                normal[:, :1] * normal[:, :1] + normal[:, 1:2] * normal[:, 1:2] + normal[:, 2:3] * normal[:, 2:3] > 0
            ).to(normal.dtype)
            if s > 1:
                normal, position, k, mask = (_box_down(t, s) for t in (normal, position, k, mask))
                inv = torch.where(mask > 0, 1.0 / mask.clamp_min(1e-12), torch.zeros_like(mask))
                normal = normal / _channel_norm(normal).clamp_min(1e-12)
                position, k = position * inv, k * inv
            len_k = _channel_norm(k)
            # D = w(|K|) K / |K| with the smooth planar ramp shared by every path.
            w = planar_ramp(len_k, planar_threshold)
            scale = torch.where((len_k > 0) & (w > 0), w / len_k.clamp_min(1e-30), torch.zeros_like(len_k))
            convexity = k * scale
            depth = -position[:, 2:3]
        extras: dict[str, torch.Tensor] = {"curvature": k}
        if extra_stages:
            ex = torch.cat([_box_down(_gl_to_nchw(st), s) for st in extra_stages], dim=1)
            if inv is not None:
                ex = ex * inv
            rot = torch.from_numpy(np.stack([c.view_matrix()[:3, :3] for c in cameras]).astype(np.float32))
            for name, c0, c1 in names:
                t = ex[:, c0:c1]
                if c0 in normal_channels:
                    b, c, hh, ww = t.shape
                    g = t.reshape(b, c // 3, 3, hh, ww)
                    g = g / g.norm(dim=2, keepdim=True).clamp_min(1e-12)
                    g = torch.einsum("bij,bgjhw->bgihw", rot, g)
                    t = g.reshape(b, c, hh, ww)
                extras[name] = t
        dev, dt = self.device, self.dtype
        conv = lambda t: t.to(device=dev, dtype=dt, memory_format=torch.contiguous_format)  # noqa: E731
        return GBuffer(
            normal=conv(normal),
            convexity=conv(convexity),
            depth=conv(depth),
            position=conv(position),
            mask=conv(mask),
            extras={k: conv(v) for k, v in extras.items()},
        )


def rasterize(
    mesh: Any,
    size: int | tuple[int, int],
    camera: Camera | Sequence[Camera],
    *,
    samples: int = defaults.SAMPLES,
    cull_backfaces: bool = True,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
    curvature: Any = None,
    attributes: Mapping[str, Any] | None = None,
    normal_attributes: Iterable[str] = (),
    planar_threshold: float | None = None,
) -> GBuffer:
    """One-shot :class:`GLRasterizer`: create, render, release.

    Convenient for a single image; keep a :class:`GLRasterizer` to render
    many (it keeps the context and the mesh's GL buffers). The arguments are
    the constructor's and :meth:`GLRasterizer.__call__`'s (``curvature=None``:
    ``K = D = 0``). :func:`torch_arelief.pipeline.rasterize` takes the same
    arguments, computes the curvature and picks a camera when none is given.
    """
    with GLRasterizer(size, samples=samples, cull_backfaces=cull_backfaces, device=device, dtype=dtype) as r:
        return r(
            mesh,
            camera,
            curvature=curvature,
            attributes=attributes,
            normal_attributes=normal_attributes,
            planar_threshold=planar_threshold,
        )
