"""Rendering a :class:`MeshSequence` frame by frame: curvature, G-buffer, style.

:class:`Animator` is the composition behind ``arelief animate``: curvature by
the vectorised per-frame fit (once for a rigid shot, per frame where the shape changes),
:meth:`GLRasterizer.render_frames` (vertex buffers rewritten in place), and one
style module built once. The curvedness scale ``L0`` is fitted on the first
frame and kept: re-fitting it per frame would rescale ``S`` every frame and
bring back the popping that the descriptor avoids.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import torch

from .. import defaults
from ..checks import check_bool, check_device, check_int, check_positive, check_samples
from ..errors import DTypeError, ParameterError, ShapeError
from ..geometry.curvature import METHODS, PrincipalCurvatures, principal_curvatures
from ..geometry.mesh import Mesh
from ..geometry.refine import display_frames, display_levels, display_mesh
from ..pipeline import SHADING_STYLES, build_shader
from ..relief import DEFAULT_SIGMA, auto_scale
from ..render.camera import Camera, side_yaw
from ..render.rasterizer import GLRasterizer
from .sequence import MeshSequence

__all__ = ["Animator", "turntable_cameras", "zoom_cameras", "DEFAULT_PITCH"]

#: Pitch of the default animation camera: a mesh's (:data:`torch_arelief.defaults.PITCH_MESH`).
DEFAULT_PITCH = defaults.PITCH_MESH


def turntable_cameras(camera: Any, degrees: float, frames: int) -> list[Any]:
    """``frames`` cameras orbiting the target by ``degrees`` in all, in equal steps.

    The step is ``degrees / frames``, so a 360-degree turntable loops without
    a repeated frame.
    """
    n = check_int(frames, "frames", minimum=1)
    return [camera.orbit(yaw=float(degrees) * i / n) for i in range(n)]


def zoom_cameras(camera: Any, start: float, end: float, frames: int) -> list[Any]:
    """``frames`` cameras from ``start`` to ``end`` times the camera's distance, geometrically.

    A geometric progression is a constant zoom speed on screen: distance
    ``x (1 + eps)`` per frame.
    """
    n = check_int(frames, "frames", minimum=1)
    a, b = check_positive(start, "zoom start"), check_positive(end, "zoom end")
    d0 = camera.distance
    f = [a * (b / a) ** (i / max(1, n - 1)) for i in range(n)]
    return [camera.orbit(distance=d0 * s) for s in f]


class Animator:
    """Renders sequences in one style at one size, keeping everything that can be kept.

    Args:
        style: one of :data:`torch_arelief.pipeline.SHADING_STYLES`
            (``exaggerated`` uses image-space smoothed normals here).
        size: ``(H, W)``.
        arm, sigma, light, background, toon, contrast, num_scales, temperature, outline: as
            :func:`torch_arelief.pipeline.build_shader` (``outline=None``: the style's registry default; 0: none).
        scale: the curvedness scale ``L0``; default: fitted on the first frame
            rendered (:func:`torch_arelief.relief.auto_scale`) and kept.
        samples: supersampling sub-samples per pixel: 1 none, a square 4, 9, ..., 64
            (default :data:`torch_arelief.defaults.SAMPLES`, 4: 2x2).
        rings, smoothing: the curvature operator's (``CurvatureOperator``).
        static_method: the curvature estimator of a rigid shot (computed once):
            ``"libigl"`` (default, the look of ``arelief render``) or ``"quadric"``
            (the per-frame fit, the look of the deforming shots); the ``method``
            of :func:`~torch_arelief.principal_curvatures`.
        batch: frames per curvature and raster batch.
        device: where the curvature runs (CPU default; ``"cuda"`` when present).
        compile: ``torch.compile`` the curvature (see ``CurvatureOperator``).
        refine: draw a rigid shot of a low-poly mesh refined for display, as ``arelief render``
            does (:func:`~torch_arelief.geometry.refine.display_mesh`), at the levels its closest view
            needs, the same for every frame (a deforming sequence: each frame on the subdivision
            surface of its own vertices, its normals and curvature carried alike); ``False``: the
            mesh's own triangles.

    Attributes:
        timings: accumulated seconds per stage (``curvature``, ``raster``,
            ``shade``) over every frame rendered.
    """

    def __init__(
        self,
        style: str = "cel",
        size: int | tuple[int, int] = (512, 512),
        *,
        arm: Any = None,
        sigma: float | None = None,
        scale: float | None = None,
        light: Any = None,
        background: Any = 1.0,
        toon: Any = None,
        contrast: float | None = None,
        num_scales: int | None = None,
        temperature: float | None = None,
        outline: float | None = None,
        samples: int = defaults.SAMPLES,
        rings: int | None = None,
        smoothing: int | None = None,
        batch: int = 4,
        device: Any = None,
        static_method: str = "libigl",
        compile: bool = False,
        refine: bool = True,
    ) -> None:

        if style not in SHADING_STYLES:
            raise ParameterError(f"style: expected one of {', '.join(SHADING_STYLES)}, got {style!r}")
        self.style = style
        self.size = (size, size) if isinstance(size, int) else tuple(size)
        self.shader_kwargs = dict(
            arm=arm,
            sigma=sigma,
            light=light,
            background=background,
            toon=toon,
            contrast=contrast,
            num_scales=num_scales,
            temperature=temperature,
            outline=outline,
        )
        self.scale = None if scale is None else check_positive(scale, "scale")
        check_samples(samples)
        self.samples = samples
        self.batch = check_int(batch, "batch", minimum=1)
        self.curvature_kwargs: dict[str, Any] = {}
        if rings is not None:
            self.curvature_kwargs["rings"] = rings
        if smoothing is not None:
            self.curvature_kwargs["smoothing"] = smoothing
        if device is not None:
            self.curvature_kwargs["device"] = str(check_device(device, "device"))
        if compile:
            self.curvature_kwargs["compile"] = True
        if static_method not in METHODS:
            raise ParameterError(f"static_method: expected one of {', '.join(METHODS)}, got {static_method!r}")
        self.static_method = static_method
        self.refine = check_bool(refine, "refine")
        self.timings = {"curvature": 0.0, "raster": 0.0, "shade": 0.0}
        self._rast: Any = None
        self._shader: Any = None

    # ----------------------------------------------------------------- public
    @property
    def rasterizer(self) -> Any:
        if self._rast is None:
            self._rast = GLRasterizer(self.size, samples=self.samples)
        return self._rast

    def default_camera(self, seq: MeshSequence, yaw: float | None = None, pitch: float = DEFAULT_PITCH) -> Any:
        """A camera fitted to the union of all frames (so nothing leaves the view); ``yaw=None`` is
        the default view's, across the longest horizontal extent (``arelief render``'s)."""

        # Every frame's vertices (no faces needed for framing: the first frame's are reused).
        hull = Mesh(seq.frames.reshape(-1, 3), seq.faces, name="all frames")
        h, w = self.size
        return Camera.fit(hull, yaw=side_yaw(hull) if yaw is None else yaw, pitch=pitch, aspect=w / h)

    def fit_scale(self, gbuffer: Any) -> float:
        """``L0`` for this animation from a G-buffer of its first frame (kept afterwards)."""

        sigma = self.shader_kwargs["sigma"] or DEFAULT_SIGMA
        return auto_scale(gbuffer.normal[:1], gbuffer.mask[:1], sigma)

    def frames(
        self, seq: MeshSequence, cameras: Any, *, static: bool | None = None, skip: Sequence[int] = ()
    ) -> Iterator[tuple[int, torch.Tensor]]:
        """Yield ``(index, image (C, H, W))`` for every frame of ``seq``.

        Args:
            seq: the frames (one frame with several cameras is a rigid shot).
            cameras: one camera or one per frame; with a single-frame ``seq``
                and ``N`` cameras, ``N`` images of that frame.
            static: compute curvature once (default: whether every frame is
                the same shape).
            skip: frame indices not to render (resuming a frames folder); frame
                0 is always rendered, since ``L0`` is fitted on it.
        """

        cams = [cameras] if isinstance(cameras, Camera) else list(cameras)
        if not cams or not all(isinstance(c, Camera) for c in cams):
            raise DTypeError(f"cameras: expected a Camera or a list of Cameras, got {cameras!r}")
        T = len(seq)
        if T == 1 and len(cams) > 1:
            n = len(cams)
            static = True
        else:
            n = T
            if len(cams) == 1:
                cams = cams * T
            if len(cams) != T:
                raise ShapeError(f"cameras: expected one camera or {T} (one per frame), got {len(cams)}")
        static = seq.is_static if static is None else static
        skip_set = {int(i) for i in skip if int(i) != 0}
        todo = [i for i in range(n) if i not in skip_set]
        k_static = None
        bad_static = None
        if static and self.static_method == "libigl" and self.curvature_kwargs.get("device", "cpu") != "cpu":
            # honoured or refused, never ignored (issue 30): libigl's fit runs on the CPU
            raise ParameterError(
                f"device={self.curvature_kwargs['device']!r}: a static mesh's curvature is libigl's fit, which runs "
                "on the CPU; pass static_method='quadric' to compute it on that device, or leave device unset"
            )
        if static:
            t0 = time.perf_counter()
            if self.static_method == "libigl":
                pc = principal_curvatures(seq.base)
                k_static = np.stack([pc.k1, pc.k2], 1).astype(np.float32)
                bad_static = np.asarray(pc.bad, bool)
            else:
                k_static = seq.curvatures([0], **self.curvature_kwargs)[0]
            self.timings["curvature"] += time.perf_counter() - t0
        # A rigid shot (a turntable, a zoom) of a low-poly mesh is drawn refined for display, as
        # arelief render draws it (geometry.refine.display_mesh), at one level for every frame:
        # the levels the closest view needs, so no frame switches tessellation (no popping).
        display = None
        frame_ids = [0] * n if T == 1 else list(range(n))
        if static and self.refine and all(np.array_equal(seq.frames[f], seq.base.vertices) for f in set(frame_ids)):
            levels = max(display_levels(seq.base, c, self.size) for c in cams)
            if levels:
                bad = np.zeros(len(k_static), dtype=np.bool_) if bad_static is None else bad_static
                pc = PrincipalCurvatures(k_static[:, 0].astype(np.float64), k_static[:, 1].astype(np.float64), bad)
                mesh_d, pc_d, _, _ = display_mesh(seq.base, pc, levels)
                display = (mesh_d, np.stack([pc_d.k1, pc_d.k2], 1).astype(np.float32))
        # A deforming sequence: every frame on the subdivision surface of its own vertices (the same
        # operator for all, the levels of the rest shape's closest view), its normals and curvature
        # carried by the same rules.
        moving = 0
        if not static and self.refine:
            moving = max(display_levels(seq.base, c, self.size) for c in cams)
        for b0 in range(0, len(todo), self.batch):
            idx = todo[b0 : b0 + self.batch]
            t0 = time.perf_counter()
            nrm = None
            if static:
                k = k_static
            else:
                # the fit's own vertex normals go to the rasterizer: no second normal pass
                k, nrm = seq.curvatures(idx, batch=self.batch, with_normals=True, **self.curvature_kwargs)
            t1 = time.perf_counter()
            rast = self.rasterizer
            if static:
                fi = [0] * len(idx) if T == 1 else idx
                if display is not None:
                    gb = rast(display[0], [cams[i] for i in idx], curvature=display[1])
                elif all(np.array_equal(seq.frames[f], seq.base.vertices) for f in set(fi)):
                    gb = rast(seq.base, [cams[i] for i in idx], curvature=k)
                else:
                    gb = rast.render_frames(
                        seq.base, seq.frames[fi], [cams[i] for i in idx], curvature=np.repeat(k[None], len(idx), 0)
                    )
            elif moving:
                base_d, frames_d, k_d, n_d = display_frames(seq.base, moving, seq.frames[idx], k, nrm)
                gb = rast.render_frames(base_d, frames_d, [cams[i] for i in idx], curvature=k_d, normals=n_d)
            else:
                gb = rast.render_frames(seq.base, seq.frames[idx], [cams[i] for i in idx], curvature=k, normals=nrm)
            t2 = time.perf_counter()
            if self._shader is None:
                scale = self.scale if self.scale is not None else self.fit_scale(gb)
                self.scale = scale
                self._shader = build_shader(self.style, scale=scale, source="image", **self.shader_kwargs)
            with torch.no_grad():
                img = self._shader(gb)
            t3 = time.perf_counter()
            self.timings["curvature"] += t1 - t0
            self.timings["raster"] += t2 - t1
            self.timings["shade"] += t3 - t2
            for j, i in enumerate(idx):
                yield i, img[j]

    def render(self, seq: MeshSequence, cameras: Any, **kwargs: Any) -> torch.Tensor:
        """All frames as one ``(T, C, H, W)`` float tensor (for measuring; see :meth:`frames`)."""
        return torch.stack([im for _, im in self.frames(seq, cameras, **kwargs)])

    def release(self) -> None:
        """Free the GL context."""
        if self._rast is not None:
            self._rast.release()
            self._rast = None

    def __enter__(self) -> Animator:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()
