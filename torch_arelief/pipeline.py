"""Thin compositions of the primitives: mesh -> G-buffer -> style -> image.

These are what the ``arelief`` command and the examples use; each is a few
lines on top of the public primitives, in the spirit of nvdiffrast's samples.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from . import defaults
from .arm import ARM
from .checks import MAX_NUM_SCALES, check_int, check_positive, check_samples
from .compose import composite
from .errors import ParameterError
from .gbuffer import GBuffer
from .geometry.curvature import PrincipalCurvatures, principal_curvatures
from .geometry.denoise import DENOISE, denoised_mesh
from .geometry.mesh import Mesh, load_mesh
from .geometry.refine import MAX_DISPLAY_LEVELS, display_levels, display_mesh
from .geometry.scene import builtin_scene
from .geometry.smoothing import smoothed_normals
from .progress import Progress
from .render.camera import Camera, side_yaw
from .render.rasterizer import _check_size, curvature_array
from .render.rasterizer import rasterize as render_rasterize
from .styles.base import as_arm
from .styles.registry import STYLES, style_names, style_spec

__all__ = [
    "SHADING_STYLES",
    "DEFAULT_ARMS",
    "VIEWS",
    "build_shader",
    "view_camera",
    "rasterize",
    "visualize",
    "load_arm",
]

#: Styles that are a module from G-buffer to image (what ``export`` writes): the registry's names.
SHADING_STYLES = style_names()
#: The ARM each style uses unless told otherwise (from the registry).
DEFAULT_ARMS = {name: spec.arm for name, spec in STYLES.items() if spec.arm is not None}
#: G-buffer views ``arelief render --style`` also draws (:func:`visualize`); not styles.
VIEWS = ("normals", "curvature")
#: The default view of the built-in scene (:data:`torch_arelief.defaults.PITCH_BUILTIN`).
DEFAULT_PITCH = defaults.PITCH_BUILTIN
#: The default view of a mesh file (:data:`torch_arelief.defaults.PITCH_MESH`).
MESH_PITCH = defaults.PITCH_MESH


def load_arm(spec: Any, default: str | None = None) -> ARM | None:
    """An :class:`~torch_arelief.ARM` from a preset name, a PNG path, an ARM, a texture, or ``None``
    (then ``default``, itself ``None`` or a preset): :func:`~torch_arelief.styles.base.as_arm` with a default."""
    if spec is None:
        spec = default
    if spec is None:
        return None
    if not isinstance(spec, (ARM, torch.Tensor, str, os.PathLike)):
        spec = str(spec)  # a number names neither a preset nor a file: the ParameterError below says so
    return as_arm(spec)


def build_shader(style: str, **options: Any) -> nn.Module:
    """The module of the registry's ``style`` (:data:`torch_arelief.styles.STYLES`), from a G-buffer
    to a composited image.

    ``options`` are constructor keywords (``arm``, ``sigma``, ``scale``, ``light``, ``background``,
    ``toon``, ``temperature``, ``contrast``, ``num_scales``, ``source``, ...); ``None`` keeps the
    module's default, and keywords a style does not read are ignored, so one set of options (a
    command line's) serves every style. ``arm`` is anything :func:`~torch_arelief.styles.base.as_arm`
    reads (a preset, a PNG path, an ARM, a texture); unset, each style's registry ARM.

    Raises:
        ParameterError: an unknown style; ARMError / ParameterError from the module's own checks.
    """
    spec = style_spec(style)
    read = set(spec.keywords())
    return spec.build(**{k: v for k, v in options.items() if k in read})


def view_camera(
    mesh: Any,
    size: tuple[int, int],
    yaw: float | None = None,
    pitch: float | None = None,
    projection: str = "perspective",
    *,
    up: str = "y",
    builtin: bool = False,
    zoom: float = defaults.ZOOM,
) -> Any:
    """The default camera: :meth:`Camera.fit` to the mesh, for an image of ``size = (H, W)``.

    ``pitch=None`` is ``DEFAULT_PITCH`` (35 degrees) for the built-in scene
    (``builtin=True``) and ``MESH_PITCH`` (10 degrees, a front view) for a mesh;
    ``yaw=None`` looks across the mesh's longest horizontal extent
    (:func:`~torch_arelief.render.camera.side_yaw`: 0 or 90 degrees; 0 for the built-in
    scene); ``up`` is the mesh's up axis (:meth:`Camera.fit`); ``zoom`` magnifies
    (2: twice as close; 0.25: four times as far, about a sixteenth of the pixels).
    """
    h, w = size
    if pitch is None:
        pitch = DEFAULT_PITCH if builtin else MESH_PITCH
    if yaw is None:
        yaw = 0.0 if builtin else side_yaw(mesh, up)
    zoom = check_positive(zoom, "zoom")
    cam = Camera.fit(
        mesh,
        yaw=yaw,
        pitch=pitch,
        projection=projection,
        aspect=w / h,  # type: ignore[arg-type]
        up=up,
    )
    if zoom == 1.0:
        return cam
    if cam.projection == "orthographic":
        assert cam.ortho_height is not None  # Camera.fit sets it for an orthographic camera
        return dataclasses.replace(cam, ortho_height=cam.ortho_height / zoom)
    return cam.orbit(distance=cam.distance / zoom)


def rasterize(
    mesh: Any = None,
    size: int | tuple[int, int] = defaults.SIZE,
    camera: Camera | Sequence[Camera] | None = None,
    *,
    samples: int = defaults.SAMPLES,
    cull_backfaces: bool = True,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
    curvature: Any = None,
    attributes: Mapping[str, Any] | None = None,
    normal_attributes: Iterable[str] = (),
    planar_threshold: float | None = None,
    yaw: float | None = None,
    pitch: float | None = None,
    projection: str = "perspective",
    up: str = "y",
    num_scales: int | None = None,
    denoise: bool | int = DENOISE,
    refine: bool | int = True,
    zoom: float = defaults.ZOOM,
    progress: Progress | None = None,
    name: str | None = None,
) -> GBuffer:
    """Mesh -> curvature -> G-buffer: :func:`torch_arelief.render.rasterize` with the curvature computed.

    The arguments up to ``planar_threshold`` are the renderer's
    (:func:`torch_arelief.render.rasterizer.rasterize`), with the same names
    and meaning, except that here everything has a default:

    - ``mesh``: a :class:`Mesh`, a path, or ``None`` for the built-in scene;
    - ``camera``: default :func:`view_camera`'s (``yaw``, ``pitch``,
      ``projection``, ``up``, ``zoom``; a view at ``MESH_PITCH`` across the mesh's
      longest horizontal extent for a mesh (``yaw=None``), ``DEFAULT_PITCH`` for the
      built-in scene); those five are ignored when a camera is given;
    - ``curvature``: default ``principal_curvatures(mesh)`` (libigl, cached in
      ``mesh.cache``), where the renderer's default is no curvature.

    ``denoise`` (default :data:`~torch_arelief.geometry.denoise.DENOISE`): when neither
    ``curvature`` nor ``planar_threshold`` is given, a noisy mesh is rasterised denoised at its own
    noise (:func:`~torch_arelief.geometry.denoise.denoised_mesh`: curvature, vertex normals and
    positions smoothed over a radius set by the measured noise, D faded where ``|K|`` is below what is left
    of it), which keeps cel shading and X-Toon free of speckle; a mesh whose fine structure is
    detail, not noise, is rasterised as it is. An int forces that many smoothing passes; ``False``
    is the mesh as it is.

    ``refine`` (default ``True``): a low-poly mesh, whose triangles are longer on screen than
    :data:`~torch_arelief.defaults.DISPLAY_EDGE_PIXELS` (median edge), is rasterised subdivided for
    display (:func:`~torch_arelief.geometry.refine.display_mesh`): drawn as its Loop limit surface
    (a subdivision-surface display, creases kept; it lies a fraction of an edge inside a convex mesh's
    triangles), with the curvature and the attributes carried by Loop's rules instead of linear
    interpolation, so that ``L`` and D are not drawn as
    facets and fans (the "stars" of low-poly meshes). The levels come from
    :func:`~torch_arelief.geometry.refine.display_levels` (0 for a mesh whose triangles are already a
    few pixels wide); an int forces that many levels; ``False`` (or 0) rasterises the mesh's own triangles.

    With ``num_scales`` the multi-scale smoothed normals are rasterised too,
    as ``extras["smoothed_normals"]`` (for object-space exaggerated shading).
    ``progress`` (a :class:`~torch_arelief.progress.Progress`) announces each step that
    runs over a second (loading ``name``, the curvature, rasterising) on a terminal.

    Raises:
        ParameterError, DTypeError: a bad ``samples``, ``num_scales``, size or
            camera, before any mesh is loaded or any curvature computed.
    """
    # Bounds first: a bad number must not cost a mesh load and a curvature pass.
    check_samples(samples)
    check_positive(zoom, "zoom")
    size = _check_size(size)
    if not isinstance(denoise, bool):
        check_int(denoise, "denoise (smoothing passes)", 0, 64)
    if not isinstance(refine, bool):
        check_int(refine, "refine (display levels)", 0, MAX_DISPLAY_LEVELS)
    if num_scales is not None:
        check_int(num_scales, "num_scales", 0, MAX_NUM_SCALES)
    progress = progress or Progress(enabled=False)
    builtin = mesh is None
    with progress.step(f"loading {name or getattr(mesh, 'name', None) or 'the mesh'}"):
        if builtin:
            mesh = builtin_scene()
        elif not isinstance(mesh, Mesh):
            mesh = load_mesh(mesh)
    if camera is None:
        camera = view_camera(mesh, size, yaw, pitch, projection, up=up, builtin=builtin, zoom=zoom)
    with progress.step(f"curvature ({mesh.num_vertices:,} vertices)"):
        if curvature is None and planar_threshold is None and denoise is not False:
            mesh, curvature, planar_threshold = denoised_mesh(mesh, None if denoise is True else denoise)
        elif curvature is None:
            curvature = principal_curvatures(mesh)
        if num_scales is not None:
            attributes = {**(attributes or {}), "smoothed_normals": smoothed_normals(mesh, num_scales)}
            names = (normal_attributes,) if isinstance(normal_attributes, str) else tuple(normal_attributes)
            normal_attributes = (*names, "smoothed_normals")
    cameras = [camera] if isinstance(camera, Camera) else list(camera)
    levels = max(display_levels(mesh, c, size) for c in cameras) if refine is True and cameras else int(refine)
    if levels:
        with progress.step(f"display refinement ({levels} level(s), {mesh.num_faces * 4**levels:,} faces)"):
            mesh, curvature, attributes, _ = display_mesh(mesh, _as_curvature(curvature, mesh), levels, attributes)
    with progress.step(f"rasterising {size[1]}x{size[0]}, {samples} sample(s) per pixel"):
        return render_rasterize(
            mesh,
            size,
            camera,
            samples=samples,
            cull_backfaces=cull_backfaces,
            device=device,
            dtype=dtype,
            curvature=curvature,
            attributes=attributes,
            normal_attributes=normal_attributes,
            planar_threshold=planar_threshold,
        )


def _as_curvature(curvature: Any, mesh: Mesh) -> Any:
    """``curvature`` as :class:`PrincipalCurvatures` for :func:`display_mesh`, checked as the renderer
    checks it (:func:`~torch_arelief.render.rasterizer.curvature_array`; an array gets no bad vertex);
    ``None`` stays ``None``."""
    if curvature is None or isinstance(curvature, PrincipalCurvatures):
        return curvature
    k = curvature_array(curvature, mesh.num_vertices).astype(np.float64)
    return PrincipalCurvatures(k[:, 0], k[:, 1], np.zeros(len(k), bool))


def visualize(gbuffer: GBuffer, what: str, background: Any = 1.0) -> torch.Tensor:
    """A G-buffer channel as a picture: ``"normals"`` ((n + 1) / 2) or ``"curvature"`` (D as colour).

    ``curvature`` shows the convexity direction D: red grows with k1, green
    with k2, so caps are yellow, cups dark, saddles red, planes mid-grey.
    """

    m = gbuffer.mask
    if what == "normals":
        img = 0.5 * (gbuffer.normal + 1.0)
    elif what == "curvature":
        d = gbuffer.convexity
        img = torch.cat([0.5 * (d + 1.0), torch.full_like(d[:, :1], 0.5)], dim=1)
    else:
        raise ParameterError(f"what: expected 'normals' or 'curvature', got {what!r}")
    return composite(img, m, background)
