"""Thin compositions of the primitives: mesh -> G-buffer -> style -> image.

These are what the ``arelief`` command and the examples use; each is a few
lines on top of the public primitives, in the spirit of nvdiffrast's samples.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping, Sequence

import torch
from torch import nn

from . import defaults
from .checks import MAX_NUM_SCALES, check_int, check_samples
from .errors import ParameterError
from .gbuffer import GBuffer
from .geometry.curvature import principal_curvatures
from .geometry.mesh import Mesh, load_mesh
from .geometry.scene import builtin_scene
from .geometry.smoothing import smoothed_normals
from .render.camera import Camera
from .render.rasterizer import _check_size
from .render.rasterizer import rasterize as render_rasterize

__all__ = [
    "SHADING_STYLES",
    "DEFAULT_ARMS",
    "build_shader",
    "view_camera",
    "rasterize",
    "visualize",
    "load_arm",
]

#: Styles that are a module from G-buffer to image (what ``export`` writes).
SHADING_STYLES = ("cel", "descriptor", "lambert", "xtoon", "counter", "exaggerated")
#: The ARM each style uses unless told otherwise.
DEFAULT_ARMS = {"cel": "convexity", "descriptor": "colorcode", "xtoon": "relief",
                "counter": "relief", "exaggerated": "relief"}
#: The default view of the built-in scene (:data:`torch_arelief.defaults.PITCH_BUILTIN`).
DEFAULT_PITCH = defaults.PITCH_BUILTIN
#: The default view of a mesh file (:data:`torch_arelief.defaults.PITCH_MESH`).
MESH_PITCH = defaults.PITCH_MESH


def load_arm(spec: Any, default: str | None = None) -> Any:
    """An :class:`~torch_arelief.ARM` from a preset name, a PNG path, an ARM or ``None`` (the default)."""
    from pathlib import Path

    from .arm import ARM, PRESETS

    if spec is None:
        spec = default
    if spec is None or isinstance(spec, ARM):
        return spec
    if isinstance(spec, torch.Tensor):
        return ARM(spec)
    text = str(spec)
    if text in PRESETS:
        return ARM.preset(text)
    if text.lower().endswith(".png") or Path(text).exists():
        return ARM.load(text)
    raise ParameterError(f"arm: expected a preset ({', '.join(PRESETS)}) or a PNG file, got {text!r}")


def build_shader(
    style: str,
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
    source: str = "gbuffer",
) -> nn.Module:
    """The module for ``style``, from a G-buffer to a composited image.

    Unset parameters keep each module's defaults. ``descriptor`` is cel shading
    through the colour-code ARM (the paper's Fig. 1b).
    """
    from . import styles

    if style not in SHADING_STYLES:
        raise ParameterError(f"style: expected one of {', '.join(SHADING_STYLES)}, got {style!r}")
    kw: dict[str, Any] = {"background": background}
    if style != "lambert":
        kw["arm"] = load_arm(arm, DEFAULT_ARMS[style])
        if sigma is not None:
            kw["sigma"] = sigma
        if scale is not None:
            kw["scale"] = scale
    if light is not None and style not in ("cel", "descriptor"):
        kw["light"] = light
    if style in ("cel", "descriptor"):
        return styles.CelShading(**kw)
    if style == "lambert":
        return styles.LambertShading(**kw)
    if style == "xtoon":
        if toon is not None:
            kw["toon"] = toon
        return styles.XToonShading(**kw)
    if style == "counter":
        if temperature is not None:
            kw["temperature"] = temperature
        return styles.CounterShading(**kw)
    if contrast is not None:
        kw["contrast"] = contrast
    if num_scales is not None:
        kw["num_scales"] = num_scales
    return styles.ExaggeratedShading(source=source, **kw)


def view_camera(
    mesh: Any, size: tuple[int, int], yaw: float = 0.0, pitch: float | None = None,
    projection: str = "perspective", *, up: str = "y", builtin: bool = False,
) -> Any:
    """The default camera: :meth:`Camera.fit` to the mesh, for an image of ``size = (H, W)``.

    ``pitch=None`` is ``DEFAULT_PITCH`` (35 degrees) for the built-in scene
    (``builtin=True``) and ``MESH_PITCH`` (10 degrees, a front view) for a mesh;
    ``up`` is the mesh's up axis (:meth:`Camera.fit`).
    """
    h, w = size
    if pitch is None:
        pitch = DEFAULT_PITCH if builtin else MESH_PITCH
    return Camera.fit(mesh, yaw=yaw, pitch=pitch, projection=projection, aspect=w / h,  # type: ignore[arg-type]
                      up=up)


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
    yaw: float = 0.0,
    pitch: float | None = None,
    projection: str = "perspective",
    up: str = "y",
    num_scales: int | None = None,
) -> GBuffer:
    """Mesh -> curvature -> G-buffer: :func:`torch_arelief.render.rasterize` with the curvature computed.

    The arguments up to ``planar_threshold`` are the renderer's
    (:func:`torch_arelief.render.rasterizer.rasterize`), with the same names
    and meaning, except that here everything has a default:

    - ``mesh``: a :class:`Mesh`, a path, or ``None`` for the built-in scene;
    - ``camera``: default :func:`view_camera`'s (``yaw``, ``pitch``,
      ``projection``, ``up``; a front view at ``MESH_PITCH`` for a mesh,
      ``DEFAULT_PITCH`` for the built-in scene); those four are ignored when a
      camera is given;
    - ``curvature``: default ``principal_curvatures(mesh)`` (libigl, cached in
      ``mesh.cache``), where the renderer's default is no curvature.

    With ``num_scales`` the multi-scale smoothed normals are rasterised too,
    as ``extras["smoothed_normals"]`` (for object-space exaggerated shading).

    Raises:
        ParameterError, DTypeError: a bad ``samples``, ``num_scales``, size or
            camera, before any mesh is loaded or any curvature computed.
    """
    # Bounds first: a bad number must not cost a mesh load and a curvature pass.
    check_samples(samples)
    size = _check_size(size)
    if num_scales is not None:
        check_int(num_scales, "num_scales", 0, MAX_NUM_SCALES)
    builtin = mesh is None
    if builtin:
        mesh = builtin_scene()
    elif not isinstance(mesh, Mesh):
        mesh = load_mesh(mesh)
    if camera is None:
        camera = view_camera(mesh, size, yaw, pitch, projection, up=up, builtin=builtin)
    if curvature is None:
        curvature = principal_curvatures(mesh)
    if num_scales is not None:
        attributes = {**(attributes or {}), "smoothed_normals": smoothed_normals(mesh, num_scales)}
        names = (normal_attributes,) if isinstance(normal_attributes, str) else tuple(normal_attributes)
        normal_attributes = (*names, "smoothed_normals")
    return render_rasterize(
        mesh, size, camera, samples=samples, cull_backfaces=cull_backfaces, device=device, dtype=dtype,
        curvature=curvature, attributes=attributes, normal_attributes=normal_attributes,
        planar_threshold=planar_threshold,
    )


def visualize(gbuffer: GBuffer, what: str, background: Any = 1.0) -> torch.Tensor:
    """A G-buffer channel as a picture: ``"normals"`` ((n + 1) / 2) or ``"curvature"`` (D as colour).

    ``curvature`` shows the convexity direction D: red grows with k1, green
    with k2, so caps are yellow, cups dark, saddles red, planes mid-grey.
    """
    from .compose import composite

    m = gbuffer.mask
    if what == "normals":
        img = 0.5 * (gbuffer.normal + 1.0)
    elif what == "curvature":
        d = gbuffer.convexity
        img = torch.cat([0.5 * (d + 1.0), torch.full_like(d[:, :1], 0.5)], dim=1)
    else:
        raise ParameterError(f"what: expected 'normals' or 'curvature', got {what!r}")
    return composite(img, m, background)
