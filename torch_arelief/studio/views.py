"""What the studio computes on the server: meshes, views, per-pixel inputs, and their binary framing.

Everything here is plain Python and torch (no web framework), so it is tested
and benchmarked without a server. The GL work (rasterising a view) happens in
one worker thread that owns the EGL context (:class:`ViewRenderer`); the
browser does the ARM lookup and the style from what :func:`pack_view` sends.

Binary framing (both directions, :func:`frame` / :func:`unframe`)::

    uint32 little-endian N | N bytes of UTF-8 JSON header | zero padding to a multiple of 8 | payload

The view payload is two ``(H, W, 4)`` float16 images, row 0 at the top, one
after the other: ``in0 = (s1, s2, mask, base)`` and ``in1 = (nx, ny, nz, detail)``
with ``S`` the descriptor, ``n`` the camera-space normal, and ``base`` /
``detail`` the exaggerated-shading terms ``k_b n_b . l`` and
``sum_{i<b} k_i c_i`` (0 for the other styles). ARM and toon textures travel
as float32 ``(h, w, C)`` (channels last, row 0 = ``k2 = +1`` / full detail).
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

import numpy as np
import torch

from .. import defaults
from ..arm import PRESETS
from ..checks import MIN_SCALE
from ..errors import AReliefError, ParameterError, RequestError
from ..geometry.denoise import denoised_mesh
from ..geometry.mesh import load_mesh, renderable
from ..geometry.refine import display_levels, display_mesh
from ..geometry.scene import builtin_scene
from ..geometry.smoothing import DEFAULT_NUM_SCALES, smoothed_normals
from ..pipeline import DEFAULT_ARMS, view_camera
from ..relief import DEFAULT_SCALE, apparent_relief, auto_scale
from ..render.camera import side_yaw
from ..render.context import create_context
from ..render.rasterizer import GLRasterizer
from ..styles.base import light_tensor
from ..styles.exaggerated import (
    DEFAULT_CONTRAST,
    DEFAULT_LAMBDA,
    exaggerated_terms,
    scale_weights,
)
from ..styles.registry import GLSL_DIR, STYLES
from ..styles.xtoon import TOON_PRESETS

__all__ = [
    "RequestError",
    "BUILTIN",
    "MESH_SUFFIXES",
    "MAX_UPLOAD_BYTES",
    "MAX_ARM_SIZE",
    "MAX_VIEW_SIZE",
    "STUDIO_STYLES",
    "MeshLibrary",
    "ViewParams",
    "ViewRenderer",
    "frame",
    "unframe",
    "pack_view",
    "pack_mesh",
    "displayed_mesh",
    "payload_bytes",
    "page_config",
    "mesh_bounds",
    "decode_texture",
]

#: The name of the procedural built-in scene in the mesh list.
BUILTIN = "builtin"
#: File suffixes offered from a ``--meshes`` folder (what trimesh reads).
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
#: Largest request body the server reads (bytes); larger ones get 413.
MAX_UPLOAD_BYTES = 16 * 2**20
#: Largest ARM side the server accepts (texels).
MAX_ARM_SIZE = 2048
#: Largest view side (pixels).
MAX_VIEW_SIZE = 2048
#: Styles the page offers: the registry's styles that have a studio shader.
STUDIO_STYLES = tuple(name for name, spec in STYLES.items() if spec.glsl is not None)

_MAX_LISTED = 2000


# ------------------------------------------------------------------- framing
def frame(header: dict[str, Any], payload: bytes | memoryview = b"") -> bytes:
    """Header + payload in the studio's binary framing (module docstring)."""
    head = json.dumps(header, separators=(",", ":")).encode("utf-8")
    pad = (-(4 + len(head))) % 8
    return struct.pack("<I", len(head)) + head + b"\0" * pad + bytes(payload)


def unframe(body: bytes) -> tuple[dict[str, Any], memoryview]:
    """Split a framed body; :class:`RequestError` (400) when it is not one."""
    if len(body) < 4:
        raise RequestError(f"body: expected a framed message (4-byte header length first), got {len(body)} bytes")
    (n,) = struct.unpack_from("<I", body, 0)
    if n > len(body) - 4 or n > 65536:
        raise RequestError(f"body: header length {n} does not fit in a body of {len(body)} bytes")
    try:
        header = json.loads(bytes(body[4 : 4 + n]).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise RequestError(f"body: the header is not JSON ({exc})") from None
    if not isinstance(header, dict):
        raise RequestError(f"body: expected a JSON object header, got {type(header).__name__}")
    start = 4 + n + ((-(4 + n)) % 8)
    return header, memoryview(body)[start:]


def _int_field(header: dict[str, Any], name: str, lo: int, hi: int) -> int:
    v = header.get(name)
    if isinstance(v, bool) or not isinstance(v, int):
        raise RequestError(f"{name}: expected an int in [{lo}, {hi}], got {v!r}")
    if not lo <= v <= hi:
        raise RequestError(f"{name}: expected an int in [{lo}, {hi}], got {v}")
    return v


def decode_texture(header: dict[str, Any], payload: memoryview, what: str = "arm") -> torch.Tensor:
    """A float32 ``(h, w, C)`` payload -> a validated ``(C, h, w)`` texture in ``[0, 1]``."""
    c = header.get("channels")
    if c not in (1, 3, 4) or isinstance(c, bool):
        raise RequestError(f"{what}: expected channels 1, 3 or 4, got {c!r}")
    h = _int_field(header, "height", 2, MAX_ARM_SIZE)
    w = _int_field(header, "width", 2, MAX_ARM_SIZE)
    expected = h * w * c * 4
    if len(payload) != expected:
        raise RequestError(f"{what}: expected {h}x{w}x{c} float32 values ({expected} bytes), got {len(payload)} bytes")
    arr = np.frombuffer(payload, dtype="<f4").reshape(h, w, c)
    if not np.isfinite(arr).all():
        raise RequestError(f"{what}: expected finite values, got NaN or infinity")
    lo, hi = float(arr.min()), float(arr.max())
    if lo < 0.0 or hi > 1.0:
        raise RequestError(f"{what}: expected values in [0, 1], got range [{lo:.4g}, {hi:.4g}]")
    return torch.from_numpy(arr.copy()).permute(2, 0, 1).contiguous()


def encode_texture(texture: torch.Tensor, **extra: Any) -> bytes:
    """A ``(C, h, w)`` texture as a framed float32 ``(h, w, C)`` message."""
    t = texture.detach().float().cpu()
    c, h, w = t.shape
    data = np.ascontiguousarray(t.permute(1, 2, 0).numpy(), dtype="<f4")
    return frame({"channels": int(c), "height": int(h), "width": int(w), **extra}, data.tobytes())


# -------------------------------------------------------------------- meshes
class MeshLibrary:
    """The meshes a studio may open: the built-in scene, the command line's MESH, and files under ``folder``.

    Only files whose resolved path lies under ``folder`` are ever read: names
    with ``..``, absolute paths and symbolic links leading out are refused.
    Loaded meshes (with their cached curvature) are kept for the last few names.
    """

    def __init__(self, mesh: str | Path | None = None, folder: str | Path | None = None, keep: int = 3) -> None:
        self.folder = None if folder is None else Path(folder).resolve()
        if self.folder is not None and not self.folder.is_dir():
            raise ParameterError(f"--meshes: {folder} is not a folder")
        self.initial: Path | None = None
        if mesh is not None:
            p = Path(mesh)
            if not p.is_file():
                raise ParameterError(f"MESH: {mesh} is not a file")
            self.initial = p.resolve()
        self._keep = keep
        self._cache: OrderedDict[str, Any] = OrderedDict()
        self._lock = threading.Lock()

    @property
    def default(self) -> str:
        """The mesh a new page opens."""
        return self._initial_name() if self.initial is not None else BUILTIN

    def _initial_name(self) -> str:
        assert self.initial is not None
        if self.folder is not None and self.initial.is_relative_to(self.folder):
            return self.initial.relative_to(self.folder).as_posix()
        return self.initial.name

    def names(self) -> list[str]:
        """Every name :meth:`resolve` accepts, the default first."""
        out = [BUILTIN]
        if self.initial is not None:
            out.insert(0, self._initial_name())
        if self.folder is not None:
            found = []
            for p in sorted(self.folder.rglob("*")):
                if p.suffix.lower() in MESH_SUFFIXES and p.is_file() and p.resolve().is_relative_to(self.folder):
                    found.append(p.relative_to(self.folder).as_posix())
                    if len(found) >= _MAX_LISTED:
                        break
            out += [n for n in found if n not in out]
        return out

    def resolve(self, name: Any) -> Path | None:
        """The file behind ``name`` (``None`` for the built-in scene); :class:`RequestError` otherwise."""
        if not isinstance(name, str) or not name or len(name) > 1024 or "\0" in name:
            raise RequestError(f"mesh: expected a mesh name from the list, got {name!r}")
        if name == BUILTIN:
            return None
        if self.initial is not None and name == self._initial_name():
            return self.initial
        if PurePosixPath(name).is_absolute() or PureWindowsPath(name).is_absolute() or name.startswith(("/", "\\")):
            raise RequestError(f"mesh: expected a name relative to the meshes folder, got the absolute path {name!r}")
        parts = PurePosixPath(name.replace("\\", "/")).parts
        if ".." in parts:
            raise RequestError(f"mesh: '..' is not allowed in a mesh name, got {name!r}")
        if self.folder is None:
            raise RequestError(
                f"mesh: no --meshes folder was given, so only {self.names()} can be opened; got {name!r}", 404
            )
        path = (self.folder / name).resolve()
        if not path.is_relative_to(self.folder):
            raise RequestError(f"mesh: {name!r} leads out of the meshes folder", 400)
        if path.suffix.lower() not in MESH_SUFFIXES or not path.is_file():
            raise RequestError(f"mesh: no mesh file {name!r} in the meshes folder", 404)
        return path

    def load(self, name: str) -> Any:
        """The :class:`~torch_arelief.Mesh` for ``name`` (cached)."""
        path = self.resolve(name)
        key = "" if path is None else str(path)
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
        if path is None:
            mesh = builtin_scene()
        else:
            mesh = renderable(load_mesh(path))  # a picture: a tiny or huge mesh is drawn rescaled
        with self._lock:
            self._cache[key] = mesh
            while len(self._cache) > self._keep:
                self._cache.popitem(last=False)
        return mesh


# --------------------------------------------------------------------- views
def _num(d: dict[str, Any], name: str, default: float, lo: float, hi: float) -> float:
    v = d.get(name, default)
    if v is None:
        return default
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RequestError(f"{name}: expected a number in [{lo:g}, {hi:g}], got {v!r}")
    if not _finite(v):
        raise RequestError(f"{name}: expected a finite number in [{lo:g}, {hi:g}], got a number beyond the float range")
    v = float(v)
    if not math.isfinite(v) or not lo <= v <= hi:
        raise RequestError(f"{name}: expected a finite number in [{lo:g}, {hi:g}], got {v!r}")
    return v


@dataclass(frozen=True)
class ViewParams:
    """One view request, validated: everything that needs new per-pixel inputs."""

    mesh: str = BUILTIN
    width: int = 512
    height: int = 512
    yaw: float | None = None  # None: the default view (pipeline.view_camera: across the longest extent)
    pitch: float | None = None  # None: defaults.default_pitch (the built-in scene's or a mesh's)
    zoom: float = defaults.ZOOM
    sigma: float = defaults.SIGMA
    scale: float | None = None
    style: str = defaults.STYLE
    # Only exaggerated shading's terms depend on these on the server.
    light: tuple[float, float, float] = defaults.LIGHT
    contrast: float = DEFAULT_CONTRAST
    num_scales: int = DEFAULT_NUM_SCALES

    @classmethod
    def from_json(cls, d: Any, default_mesh: str = BUILTIN) -> ViewParams:
        if not isinstance(d, dict):
            raise RequestError(f"view: expected a JSON object, got {type(d).__name__}")
        known = {f for f in cls.__dataclass_fields__} | {"session"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise RequestError(f"view: unknown fields {unknown}; expected some of {sorted(known)}")
        style = d.get("style", defaults.STYLE)
        if style not in STUDIO_STYLES:
            raise RequestError(f"style: expected one of {', '.join(STUDIO_STYLES)}, got {style!r}")
        light = d.get("light", cls.light)
        if (
            not isinstance(light, (list, tuple))
            or len(light) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and _finite(v) for v in light)
            or not 0 < math.hypot(*(float(v) for v in light)) < math.inf
        ):
            # hypot, not a sum of squares: [0, 0, 1e308] is a direction, its square overflows
            raise RequestError(f"light: expected 3 finite numbers, not all 0, got {light!r}")
        scale = d.get("scale")
        if scale is not None:
            scale = _num(d, "scale", 0.05, 1e-6, 1e3)
        num_scales = d.get("num_scales", DEFAULT_NUM_SCALES)
        if isinstance(num_scales, bool) or not isinstance(num_scales, int) or not 0 <= num_scales <= 8:
            raise RequestError(f"num_scales: expected an int in [0, 8], got {num_scales!r}")
        mesh = d.get("mesh", default_mesh)
        return cls(
            mesh=mesh,
            width=_int_field({"width": d.get("width", 512)}, "width", 8, MAX_VIEW_SIZE),
            height=_int_field({"height": d.get("height", 512)}, "height", 8, MAX_VIEW_SIZE),
            yaw=None if d.get("yaw") is None else _num(d, "yaw", 0.0, -1e6, 1e6),
            pitch=None if d.get("pitch") is None else _num(d, "pitch", 0.0, -89.0, 89.0),
            zoom=_num(d, "zoom", defaults.ZOOM, 0.1, 20.0),
            sigma=_num(d, "sigma", defaults.SIGMA, 0.3, 32.0),
            scale=scale,
            style=style,
            # unit length here: a direction of length 1e308 must not overflow float32 downstream
            light=tuple(float(v) / math.hypot(*(float(u) for u in light)) for v in light),  # type: ignore[arg-type]
            contrast=_num(d, "contrast", DEFAULT_CONTRAST, 1e-3, 1e3),
            num_scales=num_scales,
        )


@dataclass
class View:
    """A computed view: the G-buffer, the descriptor and what was sent."""

    params: ViewParams
    gbuffer: Any
    s: torch.Tensor
    scale: float
    base: torch.Tensor | None = None
    detail: torch.Tensor | None = None
    timings: dict[str, float] = field(default_factory=dict)


class ViewRenderer:
    """Rasterises views in one worker thread, which owns the GL context.

    moderngl contexts are bound to the thread that made them current, so every
    GL call (and the torch work after it, to keep views in order) runs in
    :attr:`executor`. :meth:`close` releases the rasterizers and the context
    in that thread and stops it.
    """

    def __init__(self, library: MeshLibrary) -> None:
        self.library = library
        self.executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="arelief-studio-gl")
        self._ctx: Any = None
        self._rasters: dict[tuple[int, int], Any] = {}
        self._scales: dict[tuple[str, float], float] = {}
        self.closed = False
        self.gl_renderer: str | None = None

    # The methods below run in the worker thread only.
    def _raster(self, h: int, w: int) -> Any:

        if self._ctx is None:
            self._ctx = create_context()
        r = self._rasters.get((h, w))
        if r is None:
            if len(self._rasters) >= 4:  # a few sizes at most; each holds framebuffers
                _, old = self._rasters.popitem()
                old.release()
            r = self._rasters[(h, w)] = GLRasterizer((h, w), samples=defaults.STUDIO_SAMPLES, context=self._ctx)
            self.gl_renderer = r.gl_renderer
        return r

    def compute(self, p: ViewParams) -> View:
        """G-buffer, ``S`` and (exaggerated) the shading terms for one view."""
        if self.closed:
            raise RequestError("the studio server is shutting down", 503)
        t0 = time.perf_counter()
        mesh = self.library.load(p.mesh)
        t1 = time.perf_counter()
        if p.yaw is None:  # the default view, resolved once so the page orbits from a number
            p = replace(p, yaw=0.0 if p.mesh == BUILTIN else side_yaw(mesh))
        cam = view_camera(mesh, (p.height, p.width), p.yaw, p.pitch, builtin=p.mesh == BUILTIN)
        if p.zoom != 1.0:
            cam = cam.orbit(distance=cam.distance / p.zoom)
        attributes = normal_attributes = None
        smoothed = "smoothed_normals" in STYLES[p.style].reads
        if smoothed:
            normal_attributes = ("smoothed_normals",)
        raster = self._raster(p.height, p.width)
        shaded, curvature, threshold, sn = displayed_mesh(mesh, p.mesh, p.num_scales if smoothed else None)
        if smoothed:
            attributes = {"smoothed_normals": sn}
        gb = raster(
            shaded,
            cam,
            curvature=curvature,
            attributes=attributes,
            normal_attributes=normal_attributes or (),
            planar_threshold=threshold,
        )
        t2 = time.perf_counter()
        scale = p.scale
        if scale is None:
            # L0 is fitted once per mesh and sigma (on its first view) and then kept: re-fitting
            # per view would make the shading of the same surface flicker while orbiting.
            key = (p.mesh, p.sigma)
            if key not in self._scales:
                self._scales[key] = DEFAULT_SCALE if p.mesh == BUILTIN else auto_scale(gb.normal, gb.mask, p.sigma)
            scale = self._scales[key]
        with torch.no_grad():
            s = apparent_relief(gb.normal, gb.convexity, gb.mask, p.sigma, scale)
        base = detail = None
        if smoothed:
            base, detail = _exaggerated_terms(gb.extras["smoothed_normals"], p.light, p.contrast)
        t3 = time.perf_counter()
        return View(
            p,
            gb,
            s,
            float(scale),
            base,
            detail,
            {"mesh_ms": 1e3 * (t1 - t0), "raster_ms": 1e3 * (t2 - t1), "relief_ms": 1e3 * (t3 - t2)},
        )

    def close(self) -> None:
        """Release every GL object and the context (in the worker thread), then stop the thread."""
        if self.closed:
            return
        self.closed = True

        def release() -> None:
            for r in self._rasters.values():
                r.release()
            self._rasters.clear()
            if self._ctx is not None:
                self._ctx.release()
                self._ctx = None

        try:
            self.executor.submit(release).result(timeout=30)
        finally:
            self.executor.shutdown(wait=True, cancel_futures=True)


def _exaggerated_terms(
    smoothed: torch.Tensor, light: tuple[float, float, float], contrast: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """``base = n_b . l`` and ``detail = sum_{i<b} k_i c_i / k_b``: the style's own terms
    (:func:`~torch_arelief.styles.exaggerated.exaggerated_terms`) with the detail divided by ``k_b``.

    The browser finishes ``E = 1/2 + 1/2 (base + r detail) / (1 + r w)`` per
    stroke, with ``w = sum_{i<b} k_i / k_b`` (:func:`detail_weight`): the torch
    function's renormalised weights, numerator and denominator divided by ``k_b``.
    """
    with torch.no_grad():
        k = scale_weights(smoothed.shape[1] // 3 - 1, DEFAULT_LAMBDA, dtype=smoothed.dtype)
        l = light_tensor(list(light), smoothed.device, smoothed.dtype)
        base, detail = exaggerated_terms(smoothed, l, contrast, k)
        return base, detail / k[-1]


def detail_weight(num_scales: int) -> float:
    """``w = sum_{i<b} k_i / k_b``: the browser's denominator ``1 + r w`` (see :func:`_exaggerated_terms`)."""
    k = scale_weights(int(num_scales), DEFAULT_LAMBDA, dtype=torch.float64)
    return float(k[:-1].sum() / k[-1])


def style_info() -> dict[str, dict[str, Any]]:
    """What the page needs of each studio style, from the registry: its shader, default ARM, the ARM
    channels it reads and its defaults (``/api/config``)."""
    info: dict[str, dict[str, Any]] = {}
    for name in STUDIO_STYLES:
        spec = STYLES[name]
        module = spec.build(**spec.per_pixel)
        info[name] = {
            "glsl": spec.glsl_source(),
            "arm": spec.arm,
            "arm_channels": list(spec.arm_channels),
            "light": spec.light,
            "ambient": float(getattr(module, "ambient", 0.0)),
            "contrast": float(getattr(module, "contrast", DEFAULT_CONTRAST)),
            "num_scales": int(getattr(module, "num_scales", DEFAULT_NUM_SCALES)),
            "lam": float(getattr(module, "lam", DEFAULT_LAMBDA)),
            "smoothed_normals": "smoothed_normals" in spec.reads,
            "summary": spec.summary,
            # the registry's default outline width (0: none) where the registry has outlines
            "outline": float(spec.outline or 0.0),
            "neighbours": spec.neighbours,
        }
    return info


def view_defaults() -> dict[str, Any]:
    """The page's starting view parameters (:mod:`torch_arelief.defaults`): one set for every entry point."""
    return {
        "light": list(defaults.LIGHT),
        "pitch_builtin": defaults.PITCH_BUILTIN,
        "pitch_mesh": defaults.PITCH_MESH,
        "sigma": defaults.SIGMA,
        "zoom": defaults.ZOOM,
        "background": defaults.BACKGROUND,
        "fov": defaults.FOV,
        "truncate": defaults.TRUNCATE,
        "scale": defaults.SCALE,
        "min_scale": MIN_SCALE,
        "flat_curvedness": defaults.FLAT_CURVEDNESS,
    }


def page_config(
    meshes: list[str], mesh: str, style: str, size: tuple[int, int], arm: str | None, *, exported: bool = False
) -> dict[str, Any]:
    """What ``/api/config`` answers (and an exported page's ``data/config.json``): styles, presets,
    meshes, each style's shader and defaults from the registry, and the limits."""
    h, w = size
    return {
        "styles": list(STUDIO_STYLES),
        "presets": list(PRESETS),
        "toons": list(TOON_PRESETS),
        "default_arms": DEFAULT_ARMS,
        "style_info": style_info(),
        "defaults": view_defaults(),
        "meshes": meshes,
        "mesh": mesh,
        "style": style,
        "width": w,
        "height": h,
        "arm": arm,
        "limits": {"upload_bytes": MAX_UPLOAD_BYTES, "arm_size": MAX_ARM_SIZE, "view_size": MAX_VIEW_SIZE},
        "exported": exported,
        "outline": outline_info(),
    }


def outline_info() -> dict[str, Any]:
    """The outline's studio shader (``styles/glsl/outline.glsl``) and defaults: the page draws it as
    the last step of a style whose registry entry has an outline width."""
    return {
        "glsl": (GLSL_DIR / "outline.glsl").read_text(encoding="utf-8"),
        "colour": defaults.OUTLINE_COLOUR,
        "depth_jump": defaults.OUTLINE_DEPTH_JUMP,
    }


def pack_view(view: View) -> bytes:
    """The framed float16 per-pixel inputs of a view (module docstring)."""
    gb = view.gbuffer
    h, w = view.params.height, view.params.width
    zero = torch.zeros(1, 1, h, w)
    base = view.base if view.base is not None else zero
    detail = view.detail if view.detail is not None else zero
    in0 = torch.cat([view.s, gb.mask, base], dim=1)[0]
    in1 = torch.cat([gb.normal, detail], dim=1)[0]
    data = torch.stack([in0, in1]).permute(0, 2, 3, 1).contiguous().numpy().astype("<f2")
    header = {
        "width": w,
        "height": h,
        "dtype": "float16",
        "layout": ["s1,s2,mask,base", "nx,ny,nz,detail"],
        "sigma": view.params.sigma,
        "scale": view.scale,
        "style": view.params.style,
        "mesh": view.params.mesh,
        "yaw": view.params.yaw,
        "pitch": view.params.pitch,
        "zoom": view.params.zoom,
        "foreground": int((gb.mask > 0).sum()),
        "timings": view.timings,
        "detail_weight": (
            detail_weight(gb.extras["smoothed_normals"].shape[1] // 3 - 1) if view.detail is not None else 0.0
        ),
    }
    return frame(header, data.tobytes())


def mesh_bounds(mesh: Any) -> tuple[list[float], float]:
    """The bounding sphere :meth:`~torch_arelief.Camera.fit` frames: the bounding-box centre and the
    distance to the farthest vertex (float64), which the page's camera (``static/js/camera.js``) reads."""
    pts = np.asarray(mesh.vertices, dtype=np.float64)
    center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    radius = float(np.linalg.norm(pts - center, axis=1).max())
    radius = max(radius, 1e-6 * max(1.0, float(np.abs(center).max())))
    return [float(c) for c in center], radius


def _default_yaw(mesh: Any, name: str) -> float:
    """The yaw of the first view, as ``arelief render``'s: across the mesh's longest horizontal extent
    where the library chooses one (``render.camera.side_yaw``), 0 for the built-in scene."""
    return 0.0 if name == BUILTIN else float(side_yaw(mesh, "y"))


#: The view size at which the studio chooses a mesh's display refinement (its first view's).
DISPLAY_VIEW = (512, 512)


def displayed_mesh(mesh: Any, name: str, num_scales: int | None = None) -> tuple[Any, Any, float, Any]:
    """``(mesh', curvature, planar_threshold, smoothed_normals)``: the mesh the studio draws, the page
    and the server alike. A noisy scan is denoised at its own noise (``geometry.denoise``), and a
    low-poly mesh refined for display (``geometry.refine.display_mesh``) at the levels its first view
    (:data:`DISPLAY_VIEW`, the default camera) needs, as ``arelief render`` does; kept for every
    later view so that orbiting and zooming draw the same triangles. ``smoothed_normals``
    (``num_scales`` given) are ``mesh'``'s, else ``None``."""
    shaded, k, threshold = denoised_mesh(mesh)
    key = f"studio:display:{name}"
    levels = mesh.cache.get(key)
    if levels is None:
        cam = view_camera(mesh, DISPLAY_VIEW, _default_yaw(mesh, name), None, builtin=name == BUILTIN)
        levels = mesh.cache[key] = display_levels(shaded, cam, DISPLAY_VIEW)
    attrs = None if num_scales is None else {"smoothed_normals": smoothed_normals(shaded, num_scales)}
    out, k, attrs, _ = display_mesh(shaded, k, levels, attrs)
    return out, k, threshold, (attrs or {}).get("smoothed_normals")


def pack_mesh(mesh: Any, name: str, num_scales: int = DEFAULT_NUM_SCALES) -> bytes:
    """A mesh as the page rasterises it, curvature baked in, in the studio's framing.

    Payload, one array after the other, little-endian: positions ``(V, 3)`` float32,
    vertex normals ``(V, 3)`` float32, principal curvatures ``(k1, k2)`` ``(V, 2)`` float32
    (:func:`~torch_arelief.principal_curvatures`, cached per mesh), multi-scale smoothed
    normals ``(V, 3 (b + 1))`` float32 (:func:`~torch_arelief.geometry.smoothing.smoothed_normals`,
    object space, finest first) and faces ``(F, 3)`` uint32. The header carries the counts,
    the bounding sphere (:func:`mesh_bounds`), the planar threshold of D and the curvedness
    scale ``L0`` the page starts from (``None``: fit it on the first view, as the server does).
    """
    if isinstance(num_scales, bool) or not isinstance(num_scales, int) or not 0 <= num_scales <= 8:
        raise RequestError(f"num_scales: expected an int in [0, 8], got {num_scales!r}")
    # denoised at its own noise and refined for display, as arelief render draws it (displayed_mesh)
    shaded, k, threshold, sn = displayed_mesh(mesh, name, num_scales)
    curv = np.stack([np.asarray(k.k1, np.float32), np.asarray(k.k2, np.float32)], axis=1)
    sn = np.asarray(sn, np.float32)
    arrays = [
        np.asarray(shaded.vertices, np.float32),
        np.asarray(shaded.vertex_normals, np.float32),
        curv,
        sn,
        np.asarray(shaded.faces, np.uint32),
    ]
    center, radius = mesh_bounds(mesh)
    header = {
        "name": name,
        "vertices": int(shaded.num_vertices),
        "faces": int(len(shaded.faces)),
        # the mesh's own counts (vertices, faces: as drawn, refined for display)
        "source_vertices": int(mesh.num_vertices),
        "source_faces": int(len(mesh.faces)),
        "smoothed_channels": int(sn.shape[1]),
        "num_scales": num_scales,
        "center": center,
        "radius": radius,
        "bbox": [
            [float(v) for v in np.asarray(mesh.vertices).min(axis=0)],
            [float(v) for v in np.asarray(mesh.vertices).max(axis=0)],
        ],
        "planar_threshold": float(threshold),
        "builtin": name == BUILTIN,
        "scale": DEFAULT_SCALE if name == BUILTIN else None,
        "yaw": _default_yaw(mesh, name),
        "layout": [
            "positions f32 (V,3)",
            "normals f32 (V,3)",
            "curvature f32 (V,2)",
            "smoothed_normals f32 (V,3(b+1))",
            "faces u32 (F,3)",
        ],
    }
    return frame(header, payload_bytes(arrays))


def payload_bytes(arrays: list[np.ndarray]) -> bytes:
    """Arrays one after the other, little-endian, C order: the mesh payloads' packer."""
    return b"".join(np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<"), copy=False).tobytes() for a in arrays)


def _finite(v: float) -> bool:
    try:
        return math.isfinite(float(v))
    except OverflowError:  # a JSON integer beyond the float range
        return False


def error_message(exc: BaseException) -> tuple[int, str]:
    """HTTP status and message for an exception raised while serving a request."""
    if isinstance(exc, RequestError):
        return exc.status, str(exc)
    if isinstance(exc, AReliefError):
        return 400, str(exc)
    return 500, f"{type(exc).__name__}: {exc}"
