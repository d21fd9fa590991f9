"""A full G-buffer from what another renderer gives: normal and/or depth images (``GBuffer.from_images``)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .. import defaults
from ..checks import check_range, result_dtype
from ..errors import DTypeError, InputWarning, ParameterError, ShapeError
from .curvature import (
    DEFAULT_DEPTH_JUMP,
    DEFAULT_GRAZING,
    DEFAULT_PLANAR_THRESHOLD,
    DEFAULT_UNIT_TOLERANCE,
    _check_inputs,
    _check_options,
    _core,
    _direction,
    _prepare,
    _to_units,
    normals_from_depth,
)
from .intrinsics import CameraLike, as_intrinsics
from .io import PASS_KINDS, find_pass, read_image_array, read_passes

__all__ = [
    "gbuffer_fields_from_images",
    "NORMAL_SPACES",
    "CONVENTIONS",
    "ORIGINS",
    "MESSAGES",
    "facing_away_share",
    "silhouette_orientation",
    "flat_shading_share",
]

NORMAL_SPACES = ("camera", "world")
#: ``"gl"``: green = +Y up (OpenGL, Blender, this library); ``"dx"``: green = +Y down (DirectX, Unreal).
CONVENTIONS = ("gl", "dx")


#: How the messages of :func:`gbuffer_fields_from_images` name a fix: the API's keywords, or the
#: ``arelief render`` flags (the command line passes ``messages="cli"``).
MESSAGES = ("api", "cli")
_WORDS = {
    "api": {
        "world": "normal_space='world', view_matrix=<the 4x4 world -> camera matrix> (Blender: "
        "camera.matrix_world.inverted())",
        "invert": "view_matrix=<its inverse> (world -> camera)",
        "facing": "facing_check=False",
        "normalize": "normalize=True",
        "origin": "origin='bottom'",
        "convention": "convention='dx'",
        "coverage": "coverage_tolerance=<a larger share>",
        "pass": "passes={'%s': NAME}",
    },
    "cli": {
        "world": "--normal-space world --view-matrix FILE (or --camera FILE.json; Blender: "
        "camera.matrix_world.inverted())",
        "invert": "its inverse as --view-matrix (world -> camera)",
        "facing": "--no-facing-check",
        "normalize": "--normalize",
        "origin": "--origin bottom",
        "convention": "--convention dx",
        "coverage": "--normalize",
        "pass": "--pass %s=NAME",
    },
}
ORIGINS = ("top", "bottom")
#: The facing check: a foreground pixel faces away when ``n . v < FACING_AWAY`` (``v`` towards the
#: camera). Measured once on the 8 shared meshes (the library's rasteriser, default view, 256², 4
#: sub-samples): no camera-space pixel has ``n . v < 0`` (interpolated normals of other renderers can
#: dip slightly below 0 at grazing silhouettes: the margin); the same maps in Blender's Z-up world put
#: 14-22 % of the foreground below -0.3 (fandisk 4.7 %).
FACING_AWAY = -0.3
#: Refused when more than this share of the foreground faces away.
FACING_REFUSE = 0.10
#: Warned about above this share (fandisk's world-space map is warned about, not refused).
FACING_WARN = 0.02


def _load(
    value: Any,
    name: str,
    kind: str = "normal",
    pass_name: str | None = None,
    hint: str = "",
    side_names: Mapping[str, str] | None = None,
) -> tuple[torch.Tensor, str, dict[str, np.ndarray]]:
    """``(B, C, H, W)`` float tensor, how it was stored (``uint8``/``uint16``: unsigned encoding), and the
    other passes of the same file (``"depth"``, ``"alpha"``: a renderer's multilayer EXR holds them all)."""
    side: dict[str, np.ndarray] = {}
    if isinstance(value, (str, Path)):
        if Path(value).suffix.lower() == ".exr":
            passes = read_passes(value)
            a = find_pass(passes, kind, pass_name, path=value, hint=hint)
            assert a is not None  # required (the default): find_pass raises when the pass is missing
            for other in ("depth", "alpha"):
                if other != kind:
                    given = (side_names or {}).get(other)
                    o = find_pass(passes, other, given, path=value, required=given is not None, hint=hint)
                    if o is not None:
                        side[other] = o
            stored = "float"
        else:
            if pass_name is not None:
                raise ParameterError(
                    f"{name}: {value}: a pass name is for EXR files; got {pass_name!r} for a "
                    f"{Path(value).suffix or 'suffix-less'} file"
                )
            a, stored = read_image_array(value)
        return torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)))[None], stored, side
    if isinstance(value, np.ndarray):
        stored = {np.dtype(np.uint8): "uint8", np.dtype(np.uint16): "uint16"}.get(value.dtype, "float")
        if value.dtype.kind not in "fiub":
            raise DTypeError(f"{name}: expected a numeric array, got dtype {value.dtype}")
        a = value.astype(np.float32)
        if stored != "float":
            a = a / (255.0 if stored == "uint8" else 65535.0)
        if a.ndim == 2:
            a = a[None, None]
        elif a.ndim == 3:  # numpy images are channels-last (H, W, C), as files and imageio give them
            a = a.transpose(2, 0, 1)[None] if a.shape[-1] <= 4 else a[None]
        value = torch.from_numpy(np.ascontiguousarray(a))
        return value, stored, side
    if isinstance(value, torch.Tensor):
        if value.dim() == 2:
            value = value[None, None]
        elif value.dim() == 3:
            value = value[None]
        if value.dim() != 4:
            raise ShapeError(f"{name}: expected (B, C, H, W), (C, H, W) or (H, W), got shape {tuple(value.shape)}")
        if value.dtype == torch.uint8:
            return value.float() / 255.0, "uint8", side
        if not value.is_floating_point():
            raise DTypeError(f"{name}: expected a float or uint8 tensor, got {value.dtype}")
        return value, "float", side
    raise DTypeError(f"{name}: expected a file path, a numpy array or a tensor, got {type(value).__name__}")


def _towards_camera(intr: Any, H: int, W: int, dtype: torch.dtype) -> torch.Tensor:
    """``(1, 3, H, W)``: the unit direction from each pixel's point towards the camera."""
    if intr.is_orthographic:
        return torch.tensor([0.0, 0.0, 1.0], dtype=dtype).reshape(1, 3, 1, 1)
    p = intr.resolve(H, W)
    u = (torch.arange(W, dtype=dtype) + 0.5).reshape(1, 1, 1, -1)
    v = (torch.arange(H, dtype=dtype) + 0.5).reshape(1, 1, -1, 1)
    ray = torch.cat(
        [
            ((u - p["cx"]) / p["fx"]).expand(1, 1, H, W),
            ((p["cy"] - v) / p["fy"]).expand(1, 1, H, W),
            -torch.ones(1, 1, H, W, dtype=dtype),
        ],
        1,
    )
    return -ray / ray.norm(dim=1, keepdim=True)


def facing_away_share(
    normal: torch.Tensor, mask: torch.Tensor, camera: CameraLike = None, threshold: float = FACING_AWAY
) -> float:
    """The share of the foreground (``mask > 0.5``) whose camera-space normal faces away from the camera
    (``n . v < threshold``, ``v`` the unit direction towards the camera): about 0 for a camera-space
    map (grazing silhouettes dip only slightly below 0), a large share for a world-space map."""
    intr = as_intrinsics(camera)
    fg = mask > 0.5
    if not bool(fg.any()):
        return 0.0
    nv = (normal * _towards_camera(intr, normal.shape[2], normal.shape[3], normal.dtype)).sum(1, keepdim=True)
    return float((fg & (nv < threshold)).sum() / fg.sum())


def silhouette_orientation(normal: torch.Tensor, mask: torch.Tensor) -> tuple[float, float, int]:
    """``(sx, sy, count)``: the mean of the normals' x (y) at the mask's right and left (top and bottom)
    edges, signed so that normals pointing out of the shape count positive. An occluding contour's
    normals point outwards (about +1 each); rows read bottom-up or a DirectX green channel give
    ``sy`` near -1 while ``sx`` stays near +1. ``count``: the edge pixels measured (image borders excluded)."""
    fg = mask > 0.5
    nx, ny = normal[:, 0:1], normal[:, 1:2]
    f = fg[..., 1:-1, 1:-1]
    up, down = ~fg[..., :-2, 1:-1] & f, ~fg[..., 2:, 1:-1] & f
    left, right = ~fg[..., 1:-1, :-2] & f, ~fg[..., 1:-1, 2:] & f
    c = lambda t: t[..., 1:-1, 1:-1]  # noqa: E731
    n_y, n_x = int(up.sum() + down.sum()), int(left.sum() + right.sum())
    sy = float((c(ny)[up].sum() - c(ny)[down].sum()) / max(n_y, 1))
    sx = float((c(nx)[right].sum() - c(nx)[left].sum()) / max(n_x, 1))
    return sx, sy, min(n_x, n_y)


def flat_shading_share(normal: torch.Tensor, mask: torch.Tensor) -> tuple[float, int]:
    """``(share, facets)``: the share of horizontally adjacent foreground pairs whose float normals are
    equal (to 1e-6), and how many distinct such facet normals there are. A flat-shaded curved surface
    (an OBJ without ``vn`` imported flat) has both high; a planar object has few facets."""
    fg = (mask > 0.5)[..., :, 1:] & (mask > 0.5)[..., :, :-1]
    if not bool(fg.any()):
        return 0.0, 0
    same = ((normal[..., :, 1:] - normal[..., :, :-1]).abs().amax(1, keepdim=True) < 1e-6) & fg
    share = float(same.sum() / fg.sum())
    facets = normal[..., :, 1:].permute(0, 2, 3, 1)[same[:, 0]]
    n_facets = int(torch.unique((facets * 1e3).round(), dim=0).shape[0]) if facets.numel() else 0
    return share, n_facets


def _view_rotation(view_matrix: Any, camera: Any) -> torch.Tensor:
    if view_matrix is None and camera is not None and hasattr(camera, "view_matrix"):
        view_matrix = camera.view_matrix()
    if view_matrix is None:
        raise ParameterError(
            "normal_space='world': expected a view matrix (world -> camera, 4x4 or 3x3) or a Camera, got neither"
        )
    v = torch.as_tensor(np.asarray(view_matrix, dtype=np.float64))
    if v.shape not in ((4, 4), (3, 3)):
        raise ShapeError(f"view_matrix: expected a 4x4 or 3x3 matrix, got shape {tuple(v.shape)}")
    r = v[:3, :3]
    if not torch.isfinite(r).all() or (r @ r.T - torch.eye(3, dtype=r.dtype)).abs().max() > 1e-3:
        raise ParameterError("view_matrix: expected a rigid world -> camera transform (orthonormal rotation)")
    return r


def _refuse_or_warn_facing(
    n: torch.Tensor, m: torch.Tensor, intr: Any, normal_space: str, rotation: Any, words: dict[str, str]
) -> None:
    """The facing check of :func:`gbuffer_fields_from_images` (camera-space normals after any conversion)."""
    share = facing_away_share(n, m, intr)
    if share <= FACING_WARN:
        return
    pct = f"{100 * share:.0f} % of the foreground faces away from the camera (n . v < {FACING_AWAY})"
    if normal_space == "world":
        # the inverse (transpose) of the rotation: a camera -> world matrix given for world -> camera
        back = torch.einsum("ij,bjhw->bihw", rotation.T @ rotation.T, n)
        if facing_away_share(back, m, intr) < min(share, FACING_WARN):
            fix = f"the view matrix looks like camera -> world (Blender's camera.matrix_world): pass {words['invert']}"
        else:
            fix = "the view matrix does not match the normals' world frame"
        msg = f"normal: after the world -> camera rotation {pct}: {fix}"
    else:
        msg = (
            f"normal: expected camera-space normals (front-facing n . v > 0), but {pct}: a world-space map? "
            f"pass {words['world']}; for a camera-space map that shows back faces, {words['facing']}"
        )
    if share > FACING_REFUSE:
        raise ParameterError(msg)
    warnings.warn(msg, InputWarning, stacklevel=4)


def _renormalise(
    n: torch.Tensor,
    m: torch.Tensor,
    explicit_coverage: bool,
    normalize: bool,
    tolerance: float,
    coverage_tolerance: float,
    words: dict[str, str],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit normals on the foreground and at antialiased edges, checked in the user's words."""
    length = n.norm(dim=1, keepdim=True)
    fg = (m > 0.5) & torch.isfinite(length)
    if explicit_coverage:
        # A renderer's normal pass is the pixel filter's mean of unit normals: at most the coverage long,
        # shorter where the normals vary within the pixel (silhouettes, creases, fine detail; Cycles' bunny
        # at 128^2: 15 % of the fully covered pixels, down to 0.62). Renormalised where coverage > 0.
        filt = (m > 0) & torch.isfinite(length)
        short = filt & ((length < (1.0 - coverage_tolerance) * m) | (length > 1.0 + tolerance))
        if bool(short.any()) and not normalize:
            ratio = (length / m.clamp_min(1e-12))[short]
            raise ParameterError(
                f"normal: with a coverage (mask or alpha) expected normals at least {1 - coverage_tolerance:g} x the "
                f"coverage long (a filtered, coverage-weighted pass, as at antialiased edges) and at most "
                f"{1 + tolerance:g}, got {int(short.sum())} pixels with length/coverage from "
                f"{float(ratio.min()):.3g} to {float(ratio.max()):.3g}; pass {words['normalize']} to renormalise "
                f"them all"
            )
        fix = filt & (length > 1e-12)
    else:
        fix = torch.zeros_like(fg)
    if not normalize:
        off = fg & ~fix & ((length - 1).abs() > tolerance)
        if bool(off.any()):
            raise ParameterError(
                f"normal: expected unit-length normals on foreground pixels (|‖n‖ - 1| <= {tolerance}), got "
                f"{int(off.sum())} pixels off, by up to {float((length - 1).abs()[off].max()):.3g}; pass "
                f"{words['normalize']} to renormalise"
            )
    else:
        fix = fix | (fg & (length > 1e-12))
    n = torch.where(fix, n / length.clamp_min(1e-12), n)
    return n, m


def gbuffer_fields_from_images(
    normal: Any = None,
    depth: Any = None,
    mask: Any = None,
    camera: CameraLike = None,
    *,
    normal_space: str = "camera",
    view_matrix: Any = None,
    convention: str = "gl",
    encoding: str = "auto",
    depth_scale: float = 1.0,
    normalize: bool = False,
    tolerance: float = DEFAULT_UNIT_TOLERANCE,
    sigma: float | None = None,
    planar_threshold: float = DEFAULT_PLANAR_THRESHOLD,
    grazing: float = DEFAULT_GRAZING,
    depth_jump: float = DEFAULT_DEPTH_JUMP,
    dtype: torch.dtype | None = None,
    device: torch.device | str | None = None,
    curvature: bool = True,
    origin: str = "top",
    far: float = defaults.FAR_DEPTH,
    passes: Mapping[str, str] | None = None,
    coverage_tolerance: float = defaults.COVERAGE_TOLERANCE,
    facing_check: bool = True,
    messages: str = "api",
) -> dict[str, Any]:
    """The fields of :meth:`torch_arelief.GBuffer.from_images` (which builds the G-buffer from them).

    With ``curvature=False`` no curvature is computed: ``convexity`` is 0 and there is no
    ``extras["curvature"]``, so the G-buffer carries no D and every style module's
    ``convexity="auto"`` computes D from its normals with the module's own settings
    (``"mesh"`` is then an error; see :mod:`torch_arelief.image.option`).

    A renderer's file as it comes: an EXR ``normal`` is searched for its normal pass
    (:func:`~torch_arelief.image.io.find_pass`; ``passes={"normal": NAME, "depth": NAME, "alpha": NAME}``
    names them), and its depth and alpha passes stand for ``depth`` and ``mask`` when those are
    ``None``. ``origin="bottom"``: the rows are bottom-up (an OpenGL read-back). A depth ``>= far``
    or not finite is background. At antialiased edges (``0 < coverage < 1``, from ``mask`` or the
    alpha, fractional somewhere) filtered, coverage-weighted normals are renormalised wherever the
    coverage is > 0 (down to ``coverage_tolerance`` x the coverage). Checks that
    refuse (or warn, :class:`~torch_arelief.errors.InputWarning`) with the fix: normals facing away
    from the camera (a world-space map given as camera space; ``facing_check=False`` skips it),
    silhouette normals pointing into the shape (rows bottom-up or a DirectX green channel), a
    flat-shaded float map (a warning). ``messages="cli"`` names the fixes as ``arelief`` flags.

    ``dtype=None``: the precision policy (:func:`torch_arelief.checks.full_precision`): computed in
    float64, returned in the dtype of the floating tensor inputs (bfloat16 / float16 from a network
    stay so), float32 for files, arrays and uint8."""
    if not isinstance(curvature, bool):
        raise DTypeError(f"curvature: expected a bool, got {type(curvature).__name__}")
    if messages not in MESSAGES:
        raise ParameterError(f"messages: expected one of {MESSAGES}, got {messages!r}")
    words = _WORDS[messages]
    if normal is None and depth is None:
        raise ParameterError("from_images: expected a normal map, a depth map or both, got neither")
    if normal_space not in NORMAL_SPACES:
        raise ParameterError(f"normal_space: expected one of {NORMAL_SPACES}, got {normal_space!r}")
    if convention not in CONVENTIONS:
        raise ParameterError(f"convention: expected one of {CONVENTIONS}, got {convention!r}")
    if origin not in ORIGINS:
        raise ParameterError(f"origin: expected one of {ORIGINS} (where row 0 is), got {origin!r}")
    if encoding not in ("auto", "unit", "signed"):
        raise ParameterError(f"encoding: expected 'auto', 'unit' or 'signed', got {encoding!r}")
    if not (isinstance(depth_scale, (int, float)) and math.isfinite(depth_scale) and depth_scale > 0):
        raise ParameterError(f"depth_scale: expected a number > 0, got {depth_scale!r}")
    if not (isinstance(far, (int, float)) and not isinstance(far, bool) and far > 0):
        raise ParameterError(f"far: expected a number > 0 (depths at or beyond it are background), got {far!r}")
    cov_tol = check_range(coverage_tolerance, "coverage_tolerance", 0.0, 1.0)
    if not isinstance(facing_check, bool):
        raise DTypeError(f"facing_check: expected a bool, got {type(facing_check).__name__}")
    names = dict(passes or {})
    bad = sorted(set(names) - set(PASS_KINDS))
    if bad or not all(isinstance(v, str) for v in names.values()):
        raise ParameterError(
            f"passes: expected {{kind: name}} with kinds in {PASS_KINDS} and string names, got {passes!r}"
        )
    if dtype is None:
        given = [t for t in (normal, depth, mask) if isinstance(t, torch.Tensor) and t.is_floating_point()]
        dtype = result_dtype(*given) if given else torch.float32
    intr = as_intrinsics(camera)
    s, g, j = _check_options(sigma, grazing, depth_jump)
    alpha = None
    n = d = m = None
    side: dict[str, np.ndarray] = {}
    if normal is not None:
        n, stored, side = _load(
            normal,
            "normal",
            "normal",
            names.get("normal"),
            words["pass"] % "normal",
            {k: v for k, v in names.items() if (k == "depth" and depth is None) or (k == "alpha" and mask is None)},
        )
        if n.shape[1] == 4:
            n, alpha = n[:, :3], n[:, 3:]
        if n.shape[1] != 3:
            raise ShapeError(f"normal: expected 3 channels (or 4 with alpha), got {n.shape[1]}")
        if (encoding == "unit") or (encoding == "auto" and stored != "float"):
            n = 2.0 * n - 1.0
        n = n.to(torch.float64)
        if "alpha" in side and mask is None and alpha is None:
            alpha = torch.from_numpy(np.ascontiguousarray(side["alpha"].transpose(2, 0, 1)))[None]
    else:
        stored = "float"
    if depth is None and "depth" in side:
        depth = side["depth"][None].transpose(0, 3, 1, 2).copy()  # (1, 1, H, W)
        depth = torch.from_numpy(depth)
    if depth is not None:
        d, _, _ = _load(
            depth,
            "depth",
            "depth",
            None if isinstance(depth, torch.Tensor) else names.get("depth"),
            words["pass"] % "depth",
        )
        if d.shape[1] != 1:
            raise ShapeError(f"depth: expected 1 channel, got {d.shape[1]}")
        d = d.to(torch.float64) * depth_scale
        if (d < 0).any():
            raise ParameterError(
                f"depth: expected values >= 0 (a distance along the view axis), got "
                f"{int((d < 0).sum())} negative pixels"
            )
    if mask is not None:
        m, _, _ = _load(mask, "mask", "alpha", names.get("alpha"), words["pass"] % "alpha")
        if m.shape[1] in (2, 4):  # grey/colour + alpha: the alpha is the coverage
            m = m[:, -1:]
        elif m.shape[1] == 3:
            m = m.mean(1, keepdim=True)
        m = m.to(torch.float64)
    elif alpha is not None:
        m = alpha.to(torch.float64)
    # A filtered coverage (fractional somewhere: an antialiased render) comes with filtered normals; a
    # binary mask does not, and its foreground normals must be unit length.
    explicit_coverage = m is not None and bool(((m > 0) & (m < 1)).any())
    ref = n if n is not None else d
    assert ref is not None
    for name, t in (("depth", d), ("mask", m)):
        if t is not None and (t.shape[0] != ref.shape[0] or t.shape[2:] != ref.shape[2:]):
            raise ShapeError(
                f"{name}: expected batch and size {ref.shape[0]} x {tuple(ref.shape[2:])} (as the "
                f"{'normal' if n is not None else 'depth'} map), got shape {tuple(t.shape)}"
            )
    if origin == "bottom":  # an OpenGL read-back: row 0 is the bottom; the values are unchanged
        n, d, m = (None if t is None else torch.flip(t, [2]) for t in (n, d, m))
    if m is None:
        m = torch.ones_like(ref[:, :1])
        if n is not None:  # background: pixels whose normal is nowhere near unit length (0, or (0,0,0) in 8-bit)
            m = m * ((n.norm(dim=1, keepdim=True) - 1).abs() < 0.5)
    if d is not None:  # far or non-finite depth is background (Blender: 1e10), whatever the coverage says
        m = torch.where(torch.isfinite(d) & (d < far), m, torch.zeros_like(m))
        if n is None:
            m = m * (d > 0)
    if n is not None:
        n = torch.where(torch.isfinite(n), n, torch.zeros_like(n))
        m = torch.where(torch.isfinite(n).all(1, keepdim=True), m, torch.zeros_like(m))
    fg = m > 0.5
    if d is not None:
        d = torch.where(fg, d, torch.zeros_like(d))
    rotation = None
    if n is not None:
        if convention == "dx":
            n = n * torch.tensor([1.0, -1.0, 1.0], dtype=n.dtype).reshape(1, 3, 1, 1)
        if normal_space == "world":
            rotation = _view_rotation(view_matrix, camera)
            n = torch.einsum("ij,bjhw->bihw", rotation, n)
        n, m = _renormalise(n, m, explicit_coverage, normalize, float(tolerance), cov_tol, words)
        n = torch.where(fg, n, torch.zeros_like(n))
        if facing_check:
            _refuse_or_warn_facing(n, m, intr, normal_space, rotation, words)
            sx, sy, count = silhouette_orientation(n, m)
            if count >= 16 and sy < -0.3 and sx > 0.3:
                raise ParameterError(
                    f"normal: the normals at the top and bottom of the silhouette point into the shape "
                    f"(mean outward y {sy:+.2f}, x {sx:+.2f}): the rows are bottom-up (an OpenGL read-back: pass "
                    f"{words['origin']}) or the green channel is DirectX's (pass {words['convention']})"
                )
        if stored == "float":
            share, facets = flat_shading_share(n, m)
            if share > 0.5 and facets > 64:
                warnings.warn(
                    f"normal: the map looks flat-shaded ({100 * share:.0f} % of neighbouring pixels have equal "
                    f"normals, in {facets} facets): curvature will follow the facets; render with smooth "
                    f"normals (Blender: Shade Smooth; an OBJ with vn lines)",
                    InputWarning,
                    stacklevel=3,
                )
        n = torch.where(fg, n, torch.zeros_like(n))
    else:
        n = normals_from_depth(d, m, intr, depth_jump=j)  # type: ignore[arg-type]
    extras: dict[str, torch.Tensor] = {}
    if curvature:
        n, m, d, fast = _prepare(n, m, d, False, tolerance, "auto")
        k, ok = _core(n, m, d, intr, s, g, j, fast, tolerance)
        conv = _direction(k, ok, intr, d, float(planar_threshold), "pixel")
        extras["curvature"] = _to_units(k, intr, d, ok)
    else:  # the same input checks, no curvature
        n, m, d = _check_inputs(n, m, d, False, tolerance)
        conv = torch.zeros_like(n[:, :2])
    H, W = n.shape[2], n.shape[3]
    pos = torch.zeros_like(n)
    if d is not None:
        p = intr.resolve(H, W)
        u = (torch.arange(W, dtype=n.dtype) + 0.5).reshape(1, 1, 1, -1)
        v = (torch.arange(H, dtype=n.dtype) + 0.5).reshape(1, 1, -1, 1)
        if intr.is_orthographic:
            x, y = ((u - W / 2) * p["sx"]).expand_as(d), ((H / 2 - v) * p["sy"]).expand_as(d)
        else:
            x, y = d * (u - p["cx"]) / p["fx"], d * (p["cy"] - v) / p["fy"]
        pos = torch.where(fg, torch.cat([x, y, -d], dim=1), torch.zeros_like(pos))
    else:
        d = torch.zeros_like(m)
    mask_out = torch.where(fg, m, torch.zeros_like(m))
    fields: dict[str, Any] = {
        k: v.to(device=device, dtype=dtype)
        for k, v in dict(normal=n, convexity=conv, depth=d, position=pos, mask=mask_out).items()
    }
    fields["extras"] = {k: v.to(device=device, dtype=dtype) for k, v in extras.items()}
    return fields
