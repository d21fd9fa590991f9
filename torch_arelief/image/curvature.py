"""Principal curvatures and the convexity direction D from normal (and depth) images alone.

The shape operator is computed exactly in camera space from the normal image
and the pixels' viewing rays, with no mesh. For pixel ``(u, v)`` (column,
row; see :mod:`~torch_arelief.image.intrinsics`) with viewing ray ``rho`` and
unit normal ``n``, the surface point is ``P = d rho`` and its tangents along
the pixel axes follow from ``n . P_u = 0``::

    P_u = d (rho_u - (n . rho_u) / (n . rho) rho),    P_v likewise

(orthographic: ``rho`` is the view axis ``(0, 0, -1)`` and ``rho_u`` the pixel's
width). With ``n_u, n_v`` central differences of the normal image,

    I  = [P_u . P_u, P_u . P_v; ., P_v . P_v]
    II = [n_u . P_u, (n_u . P_v + n_v . P_u) / 2; ., n_v . P_v]
    S  = I^-1 II,   H = tr(S) / 2,   K = det(S),   k1,2 = H +- sqrt(max(H^2 - K, 0))

Convex is positive (a sphere of radius R with outward normals has
``k1 = k2 = +1/R``), ``k1 >= k2``, as on the mesh path.

Units. ``S`` scales as ``1 / d``: the computation runs at the depth where a
pixel is one unit wide ("inverse pixels": the normal's turn per pixel of
surface), and is converted to inverse mesh units when the scale is known:
perspective with ``depth`` (``k * fy / d``) or an orthographic camera with a
pixel size / ``ortho_height`` (``k / pixel_size``). Otherwise the result stays
in inverse pixels. D = K / |K| does not depend on depth at all, so it needs
only the normals and the camera's intrinsics.

Which pixels get a curvature (every other pixel gets 0, and D = 0 there):

- foreground: ``mask > 0.5`` with a finite normal;
- not grazing: ``|n . view| >= grazing`` (default 0.1, about 84 degrees), with
  ``view`` the unit direction to the eye; grazing or back-facing pixels are
  unreliable (``n . rho`` nearly 0 blows up the tangents);
- stencils: a neighbour joins a difference only if it is foreground, not
  grazing, and (with ``depth``) not across an occlusion: a *relative depth jump*
  ``|d_q - d_p| / min(d_p, d_q) > depth_jump`` (default 0.03) marks a
  discontinuity. Central differences where both neighbours along an axis
  qualify, one-sided where one does; a pixel with neither along some axis is
  treated as planar (0). Without ``depth`` occlusions cannot be told from
  creases.
- with ``sigma``, pixels whose smoothing window (radius ``ceil(3 sigma)``, plus
  one for the differences) reaches a depth discontinuity are planar too (the smoothing would mix the two
  surfaces).

Planar threshold (D, as on the mesh path): ``D = planar_ramp(|K|, t) K / |K|``
with :func:`~torch_arelief.convexity.planar_ramp`. By default ``t`` applies to
``|K|`` in inverse pixels (``threshold_units="pixel"``, default
:data:`DEFAULT_PLANAR_THRESHOLD` = 1e-3 / pixel, a curvature radius of 1000
pixels: the mesh path's default ``0.5 / diagonal`` for an object whose
bounding box spans 500 pixels); this keeps D independent of depth. With
``threshold_units="mesh"`` ``t`` is in inverse mesh units, as the mesh path's
``planar_threshold(mesh)`` (needs the scale: depth with a perspective camera,
or an orthographic pixel size); a mesh threshold ``t_m`` equals the pixel
threshold ``t_m * d / fy`` (perspective) or ``t_m * pixel_size``.
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F

from ..checks import (
    check_float,
    check_positive,
    check_range,
    check_same_device,
    check_shape,
    check_tensor,
    tracing,
)
from ..convexity import planar_ramp
from ..errors import MissingDependencyError, ParameterError
from ..filters import gaussian_kernels1d
from ._fast import (
    NUMBA_AVAILABLE,
    core_fast,
    fast_applicable,
    occlusion_band_fast,
    smooth_normals_fast,
)
from .intrinsics import CameraLike, Intrinsics, as_intrinsics
from .quadric import check_radius, quadric_core

__all__ = [
    "image_curvatures",
    "image_convexity",
    "curvature_validity",
    "normals_from_depth",
    "DEFAULT_DEPTH_JUMP",
    "DEFAULT_GRAZING",
    "DEFAULT_PLANAR_THRESHOLD",
    "DEFAULT_UNIT_TOLERANCE",
    "METHODS",
]

#: Relative depth jump between neighbours that counts as an occlusion boundary.
DEFAULT_DEPTH_JUMP = 0.03
#: ``|n . view|`` below this is grazing (unreliable; treated as planar).
DEFAULT_GRAZING = 0.1
#: Planar threshold on ``|K|`` in inverse pixels (a curvature radius of 1000 pixels).
DEFAULT_PLANAR_THRESHOLD = 1e-3
#: Foreground normals may differ from unit length by this much before it is an error.
DEFAULT_UNIT_TOLERANCE = 1e-2

_TINY = 1e-12


# ------------------------------------------------------------------ checks
def _check_inputs(
    normal: Any, mask: Any, depth: Any, normalize: bool, tolerance: float, values: bool = True
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    b = check_shape(normal, ["B", "3", "H", "W"], "normal")
    check_float(normal, "normal")
    B, H, W = str(b["B"]), str(b["H"]), str(b["W"])
    check_tensor(mask, "mask")
    check_shape(mask, [B, "1", H, W], "mask")
    check_same_device(normal=normal, mask=mask)
    mask = mask.to(normal.dtype)
    if depth is not None:
        check_shape(depth, [B, "1", H, W], "depth")
        check_float(depth, "depth")
        check_same_device(normal=normal, depth=depth)
        depth = depth.to(normal.dtype)
    if normalize:
        length = _length(normal)
        normal = torch.where(length > _TINY, normal / length.clamp_min(_TINY), torch.zeros_like(normal))
    if tracing() or not values:
        return normal, mask, depth
    sq = _length(normal) ** 2
    fg = (mask > 0.5) & torch.isfinite(sq)
    dev = (sq.sqrt() - 1).abs()
    off = fg & (dev > tolerance)
    depth_nan_neg = depth_bad = 0
    if depth is not None:
        depth_nan_neg = int((~(depth >= 0)).sum())
        depth_bad = int((fg & ~((depth > 0) & torch.isfinite(depth))).sum())
    _raise_bad_values(
        {
            "off_unit": float(off.sum()),
            "worst_deviation": float((dev * off).max()) if bool(off.any()) else 0.0,
            "depth_nan_or_negative": float(depth_nan_neg),
            "depth_bad_foreground": float(depth_bad),
        },
        tolerance,
    )
    return normal, mask, depth


def _prepare(
    normal: Any, mask: Any, depth: Any, normalize: bool, tolerance: float, backend: str
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, bool]:
    """Shape checks, then the value checks in torch, or in the kernel's first pass when it runs."""
    normal, mask, depth = _check_inputs(normal, mask, depth, normalize, tolerance, values=False)
    fast = _use_fast(backend, normal, mask, depth)
    if not fast:
        _check_inputs(normal, mask, depth, False, tolerance)
    return normal, mask, depth, fast


def _length(normal: torch.Tensor) -> torch.Tensor:
    # Written out: torch's norm over a strided channel dimension is slow on CPU.
    x, y, z = normal[:, 0:1], normal[:, 1:2], normal[:, 2:3]
    return torch.sqrt(x * x + y * y + z * z)


def _raise_bad_values(stats: dict[str, float], tolerance: float) -> None:
    if stats["off_unit"] > 0:
        raise ParameterError(
            f"normal: expected unit-length normals on foreground pixels (|‖n‖ - 1| <= {tolerance}), "
            f"got {int(stats['off_unit'])} pixels off, by up to {stats['worst_deviation']:.3g}; "
            "pass normalize=True to renormalise"
        )
    if stats["depth_nan_or_negative"] > 0:
        raise ParameterError(
            f"depth: expected values >= 0 without NaN, got {int(stats['depth_nan_or_negative'])} NaN or negative pixels"
        )
    if stats["depth_bad_foreground"] > 0:
        raise ParameterError(
            f"depth: expected a positive finite depth on every foreground pixel, got "
            f"{int(stats['depth_bad_foreground'])} foreground pixels with 0 or inf"
        )


def _check_options(sigma: Any, grazing: Any, depth_jump: Any) -> tuple[float | None, float, float]:
    s = None if sigma is None else check_positive(sigma, "sigma")
    g = check_range(grazing, "grazing", 0.0, 1.0)
    j = check_positive(depth_jump, "depth_jump")
    return s, g, j


METHODS = ("derivative", "quadric")


def _check_method(
    method: Any, sigma: float | None, depth: Any, radius: Any, max_samples: Any
) -> tuple[float, int] | None:
    """``None`` for ``method="derivative"``; the quadric fit's ``(radius, max_samples)`` otherwise."""
    if method not in METHODS:
        raise ParameterError(f"method: expected 'derivative' or 'quadric', got {method!r}")
    if method == "derivative":
        return None

    if sigma is not None:
        raise ParameterError(
            f"sigma: method='quadric' fits positions over its radius and takes no pre-smoothing, got sigma={sigma}"
        )
    if depth is None:
        raise ParameterError(
            "depth: method='quadric' fits the camera-space positions and needs the depth map, got None"
        )
    if tracing():
        raise ParameterError(
            "method='quadric' cannot be traced or exported (its window would unroll into the graph); "
            "use method='derivative'"
        )
    return check_radius(radius, max_samples)


def _quadric(
    normal: torch.Tensor,
    mask: torch.Tensor,
    depth: torch.Tensor,
    intr: Intrinsics,
    fit: tuple[float, int],
    grazing: float,
    backend: str,
    to_units: bool,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``method="quadric"``: curvatures in mesh units (``to_units``) or inverse pixels, and the ok map."""

    fast = _use_fast(backend, normal, mask, depth)
    k, ok = quadric_core(normal, mask, depth, intr, fit[0], grazing, fit[1], fast=fast)
    if to_units:
        return k, ok
    fp = _footprint(intr, depth, k.shape[2], k.shape[3])
    fp = 1.0 if fp is None else fp
    if isinstance(fp, torch.Tensor):
        return torch.where(ok, k * fp, torch.zeros_like(k)), ok
    return k * fp, ok


def _use_fast(backend: str, *tensors: torch.Tensor | None) -> bool:
    if backend not in ("auto", "fast", "reference"):
        raise ParameterError(f"backend: expected 'auto', 'fast' or 'reference', got {backend!r}")
    if backend == "reference":
        return False

    ok = fast_applicable(*tensors)
    if backend == "fast" and not ok:
        if not NUMBA_AVAILABLE:
            raise MissingDependencyError("numba", "fast", "image_curvatures(backend='fast')")
        raise ParameterError(
            "backend: 'fast' expected CPU float32/float64 tensors without gradient outside export; "
            "use backend='auto' or 'reference'"
        )
    return ok


def _upcast(normal: torch.Tensor) -> tuple[torch.Tensor, torch.dtype]:
    """Half-precision inputs are computed in float32 (their differences would drown in rounding)."""
    if normal.dtype in (torch.float16, torch.bfloat16):
        return normal.float(), normal.dtype
    return normal, normal.dtype


# ------------------------------------------------------------------ pieces
def _rays(intr: Intrinsics, H: Any, W: Any, ref: torch.Tensor) -> tuple[Any, Any, float]:
    """Per-pixel ray ``(a, b, -1)`` (``a`` ``(1, 1, 1, W)``, ``b`` ``(1, 1, H, 1)``; 0 orthographic)
    and the pixel aspect ``ex`` = width / height of a pixel's footprint."""
    p = intr.resolve(H, W)
    if intr.is_orthographic:
        return 0.0, 0.0, 1.0  # square pixels: resolve() gives sx = sy
    u = torch.arange(W, device=ref.device, dtype=ref.dtype) + 0.5
    v = torch.arange(H, device=ref.device, dtype=ref.dtype) + 0.5
    a = ((u - p["cx"]) / p["fx"]).reshape(1, 1, 1, -1)
    b = ((p["cy"] - v) / p["fy"]).reshape(1, 1, -1, 1)
    ex = float(intr.fy) / float(intr.fx) if intr.fx is not None and intr.fy is not None else 1.0
    return a, b, ex


def _footprint(intr: Intrinsics, depth: torch.Tensor | None, H: Any, W: Any) -> Any:
    """World units per pixel (the factor from inverse pixels to inverse mesh units), or ``None``."""
    p = intr.resolve(H, W)
    if intr.is_orthographic:
        return p["sy"] if intr.has_scale else None
    if depth is None:
        return None
    return depth / p["fy"]


def _shift(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The right, left, lower and upper neighbours of every pixel (zero outside the image)."""
    xp = F.pad(x, (1, 1, 1, 1))
    return xp[..., 1:-1, 2:], xp[..., 1:-1, :-2], xp[..., 2:, 1:-1], xp[..., :-2, 1:-1]


def _no_jump(d: torch.Tensor, dq: torch.Tensor, jump: float) -> torch.Tensor:
    return (dq - d).abs() <= jump * torch.minimum(d, dq)


def _neighbour_ok(reliable: torch.Tensor, depth: torch.Tensor | None, jump: float) -> tuple[torch.Tensor, ...]:
    """Which of the four neighbours may join a difference (bool, ``(B, 1, H, W)`` each)."""
    ok = [q > 0.5 for q in _shift(reliable.to(torch.float32 if not reliable.is_floating_point() else reliable.dtype))]
    if depth is not None:
        ok = [o & _no_jump(depth, dq, jump) for o, dq in zip(ok, _shift(depth))]
    return tuple(ok)


def _diff(
    x: torch.Tensor, nxt: torch.Tensor, prv: torch.Tensor, ok_n: torch.Tensor, ok_p: torch.Tensor
) -> torch.Tensor:
    """Central difference where both neighbours qualify, one-sided where one does, 0 where none."""
    z = torch.zeros_like(x)
    return torch.where(ok_n & ok_p, 0.5 * (nxt - prv), torch.where(ok_n, nxt - x, torch.where(ok_p, x - prv, z)))


def _smooth_normals(normal: torch.Tensor, fg: torch.Tensor, sigma: float) -> torch.Tensor:
    """Mask-normalised Gaussian smoothing of the normals (as the curvedness), renormalised."""
    g, _ = gaussian_kernels1d(sigma, device=normal.device, dtype=normal.dtype)
    m = fg.to(normal.dtype)
    x = torch.cat([m, normal * m], dim=1)
    r = g.numel() // 2
    x = F.pad(x, (r, r, r, r))
    C = x.shape[1]
    x = F.conv2d(x, g.reshape(1, 1, 1, -1).expand(C, 1, 1, -1), groups=C)
    x = F.conv2d(x, g.reshape(1, 1, -1, 1).expand(C, 1, -1, 1), groups=C)
    n = x[:, 1:] / x[:, :1].clamp_min(1e-6)
    n = n / _length(n).clamp_min(_TINY)
    return torch.where(fg, n, torch.zeros_like(n))


def _dilate(x: torch.Tensor, r: int) -> torch.Tensor:
    """Max over the ``(2r + 1)²`` window, as two 1-D passes (a square max is separable: the
    same values, 2 (2r + 1) instead of (2r + 1)² comparisons per pixel)."""
    k = 2 * r + 1
    x = F.max_pool2d(x, (1, k), stride=1, padding=(0, r))
    return F.max_pool2d(x, (k, 1), stride=1, padding=(r, 0))


def _occlusion_band(fg: torch.Tensor, depth: torch.Tensor, jump: float, sigma: float) -> torch.Tensor:
    """Pixels within ``ceil(3 sigma) + 1`` (the smoothing kernel's radius, plus the difference
    stencil) of a foreground neighbour across a depth jump (bool)."""
    fgf = fg.to(depth.dtype)
    ok = [q > 0.5 for q in _shift(fgf)]
    nj = [_no_jump(depth, dq, jump) for dq in _shift(depth)]
    occl = fg & ((ok[0] & ~nj[0]) | (ok[1] & ~nj[1]) | (ok[2] & ~nj[2]) | (ok[3] & ~nj[3]))
    r = int(math.ceil(3.0 * sigma)) + 1
    return _dilate(occl.to(depth.dtype), r) > 0.5


def _core(
    normal: torch.Tensor,
    mask: torch.Tensor,
    depth: torch.Tensor | None,
    intr: Intrinsics,
    sigma: float | None,
    grazing: float,
    jump: float,
    fast: bool = False,
    tolerance: float = math.inf,
    to_units: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(k, ok)``: curvatures ``(B, 2, H, W)`` in inverse pixels (with ``to_units``: in the
    units of :func:`image_curvatures`), 0 where not ok, and the bool ``(B, 1, H, W)`` map of
    pixels that have one."""
    H, W = normal.shape[2], normal.shape[3]
    a, b, ex = _rays(intr, H, W, normal)
    if fast:
        units, scale = 0, 1.0
        if to_units:  # the kernel converts in the same pass (see core_fast)
            fp = _footprint(intr, None, H, W) if intr.is_orthographic else None
            if fp is not None:
                units, scale = 2, 1.0 / float(fp)
            elif not intr.is_orthographic and depth is not None:
                units, scale = 1, float(intr.resolve(H, W)["fy"])

        if sigma is not None:
            normal, fg = smooth_normals_fast(normal, mask, sigma)
            mask = fg.to(normal.dtype)  # 0 where a non-finite normal was: as the torch path's fg
        k_f, ok_f, stats = core_fast(normal, mask, depth, a, b, ex, grazing, jump, tolerance, units, scale)
        _raise_bad_values(stats, tolerance)
        if sigma is not None and depth is not None:
            ok_f = ok_f & ~occlusion_band_fast(fg, depth, jump, int(math.ceil(3.0 * sigma)) + 1)
            k_f = torch.where(ok_f, k_f, torch.zeros_like(k_f))
        return k_f, ok_f
    fg = (mask > 0.5) & torch.isfinite(_length(normal))
    normal = torch.where(fg, normal, torch.zeros_like(normal))
    if sigma is not None:
        normal = _smooth_normals(normal, fg, sigma)
    nx, ny, nz = normal[:, 0:1], normal[:, 1:2], normal[:, 2:3]
    ndr = nx * a + ny * b - nz  # n . rho, negative when front-facing
    rho_len = torch.sqrt(torch.as_tensor(a * a + b * b + 1.0, dtype=normal.dtype, device=normal.device))
    nlen = _length(normal)
    reliable = fg & (-ndr >= grazing * rho_len * nlen) & (nlen > _TINY)
    ok_r, ok_l, ok_d, ok_t = _neighbour_ok(reliable, depth, jump)
    n_r, n_l, n_d, n_t = _shift(normal)
    nu = _diff(normal, n_r, n_l, ok_r, ok_l)
    nv = _diff(normal, n_d, n_t, ok_d, ok_t)
    ok = reliable & (ok_r | ok_l) & (ok_d | ok_t)
    if sigma is not None and depth is not None:
        ok = ok & ~_occlusion_band(fg, depth, jump, sigma)
    inv = 1.0 / torch.where(ok, ndr, -torch.ones_like(ndr))
    # Tangents at the depth where one pixel is one unit high (see the module docstring).
    pu = (ex - nx * ex * a * inv, -nx * ex * b * inv, nx * ex * inv)
    pv = (ny * a * inv, -1.0 + ny * b * inv, -ny * inv)
    nu_c = (nu[:, 0:1], nu[:, 1:2], nu[:, 2:3])
    nv_c = (nv[:, 0:1], nv[:, 1:2], nv[:, 2:3])

    def dot(p: tuple[Any, ...], q: tuple[Any, ...]) -> torch.Tensor:
        return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]

    e, f, g = dot(pu, pu), dot(pu, pv), dot(pv, pv)
    l2, n2 = dot(nu_c, pu), dot(nv_c, pv)
    m2 = 0.5 * (dot(nu_c, pv) + dot(nv_c, pu))
    det = e * g - f * f
    inv_det = 1.0 / torch.where(ok, det, torch.ones_like(det))
    h = 0.5 * (e * n2 - 2.0 * f * m2 + g * l2) * inv_det
    k = (l2 * n2 - m2 * m2) * inv_det
    disc = h * h - k
    eps = 1e-30 if normal.dtype == torch.float64 else 1e-20
    root = torch.where(disc > eps, torch.sqrt(disc.clamp_min(eps)), torch.zeros_like(disc))
    z = torch.zeros_like(h)
    k1 = torch.where(ok, h + root, z)
    k2 = torch.where(ok, h - root, z)
    k_px = torch.cat([k1, k2], dim=1)
    return (_to_units(k_px, intr, depth, ok) if to_units else k_px), ok


def _to_units(k: torch.Tensor, intr: Intrinsics, depth: torch.Tensor | None, ok: torch.Tensor) -> torch.Tensor:
    fp = _footprint(intr, depth, k.shape[2], k.shape[3])
    if fp is None:
        return k
    if isinstance(fp, torch.Tensor):
        return torch.where(ok, k / torch.where(ok, fp, torch.ones_like(fp)), torch.zeros_like(k))
    return k / fp


# ------------------------------------------------------------------ public
def image_curvatures(
    normal: torch.Tensor,
    mask: torch.Tensor,
    *,
    depth: torch.Tensor | None = None,
    camera: CameraLike = None,
    sigma: float | None = None,
    grazing: float = DEFAULT_GRAZING,
    depth_jump: float = DEFAULT_DEPTH_JUMP,
    normalize: bool = False,
    tolerance: float = DEFAULT_UNIT_TOLERANCE,
    backend: str = "auto",
    method: str = "derivative",
    radius: float | None = None,
    max_samples: int = 16,
) -> torch.Tensor:
    """Principal curvatures ``(k1, k2)`` of the surface seen in a normal image.

    Args:
        normal: ``(B, 3, H, W)`` camera-space unit normals (``n_z > 0`` front-facing), any value on background.
        mask: ``(B, 1, H, W)`` coverage; ``> 0.5`` is foreground.
        depth: optional ``(B, 1, H, W)`` positive distance along the view axis (-Z) in mesh
            units, 0 on background; gives mesh units with a perspective camera and finds
            occlusion boundaries (see the module docstring).
        camera: ``None`` (orthographic, pixel units), an :class:`~torch_arelief.image.Intrinsics`
            or a :class:`~torch_arelief.Camera`.
        sigma: optional pre-smoothing of the normals in pixels (mask-normalised Gaussian, as
            the curvedness), for noisy or quantised (8-bit) normal maps.
        grazing: ``|n . view|`` below which a pixel is unreliable (0: only back-facing).
        depth_jump: relative depth jump that counts as an occlusion.
        normalize: renormalise the normals instead of rejecting ones that are not unit length.
        tolerance: allowed ``|‖n‖ - 1|`` on foreground pixels when ``normalize`` is False.
        backend: ``"auto"`` (the numba kernel of :mod:`torch_arelief.image._fast` for CPU
            float32/64 inputs that need no gradient, outside export; the torch ops otherwise),
            ``"fast"`` or ``"reference"`` (the torch ops: autograd, any device, ONNX).
            float16 / bfloat16 inputs are computed in float32 and returned in their dtype.
        method: ``"derivative"`` (the shape operator from differences of the normal image, see
            the module docstring) or ``"quadric"`` (an osculating-quadric fit of the camera-space
            positions over a 3-D ball of ``radius``, the analogue of the mesh path's libigl fit;
            needs ``depth``, no ``sigma``, not exportable; :mod:`torch_arelief.image.quadric`).
        radius: the quadric fit's radius in mesh units (``method="quadric"``; for a rasterised
            mesh :func:`~torch_arelief.image.scale.ring_radius`).
        max_samples: the quadric fit's window samples per radius on screen at the median depth
            (a stride grid).

    Returns:
        ``(B, 2, H, W)``, ``k1 >= k2``, convex positive; inverse mesh units when the scale is
        known (perspective + depth, or an orthographic camera with a pixel size), inverse
        pixels otherwise. 0 on background and on pixels without a reliable stencil.

    Raises:
        ShapeError: wrong channel counts or mismatched sizes.
        ParameterError: normals not unit length (without ``normalize``), depth negative, NaN,
            or not positive on the foreground; options out of range.

    Example:
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> image_curvatures(n, torch.ones(1, 1, 8, 8)).abs().max()
        tensor(0.)
    """
    intr = as_intrinsics(camera)
    s, g, j = _check_options(sigma, grazing, depth_jump)
    fit = _check_method(method, s, depth, radius, max_samples)
    check_tensor(normal, "normal")
    normal, dtype = _upcast(normal)
    if fit is not None:
        normal, mask, depth = _check_inputs(normal, mask, depth, normalize, tolerance)
        return _quadric(normal, mask, depth, intr, fit, g, backend, to_units=True)[0].to(dtype)
    normal, mask, depth, fast = _prepare(normal, mask, depth, normalize, tolerance, backend)
    k, _ = _core(normal, mask, depth, intr, s, g, j, fast, tolerance, to_units=True)
    return k.to(dtype)


def curvature_validity(
    normal: torch.Tensor,
    mask: torch.Tensor,
    *,
    depth: torch.Tensor | None = None,
    camera: CameraLike = None,
    sigma: float | None = None,
    grazing: float = DEFAULT_GRAZING,
    depth_jump: float = DEFAULT_DEPTH_JUMP,
    backend: str = "auto",
    method: str = "derivative",
    radius: float | None = None,
    max_samples: int = 16,
) -> torch.Tensor:
    """``(B, 1, H, W)`` bool: the pixels that :func:`image_curvatures` gives a curvature
    (foreground, not grazing, a stencil along both axes, away from occlusions; with
    ``method="quadric"``: enough samples in the ball and a well-conditioned fit); the
    other arguments as there."""
    intr = as_intrinsics(camera)
    s, g, j = _check_options(sigma, grazing, depth_jump)
    fit = _check_method(method, s, depth, radius, max_samples)
    check_tensor(normal, "normal")
    normal, _ = _upcast(normal)
    if fit is not None:
        normal, mask, depth = _check_inputs(normal, mask, depth, True, 1.0)
        return _quadric(normal, mask, depth, intr, fit, g, backend, to_units=True)[1]
    normal, mask, depth, fast = _prepare(normal, mask, depth, True, 1.0, backend)
    return _core(normal, mask, depth, intr, s, g, j, fast, 1.0)[1]


def _check_units(threshold_units: str) -> str:
    if threshold_units not in ("pixel", "mesh"):
        raise ParameterError(f"threshold_units: expected 'pixel' or 'mesh', got {threshold_units!r}")
    return threshold_units


def image_convexity(
    normal: torch.Tensor,
    mask: torch.Tensor,
    *,
    depth: torch.Tensor | None = None,
    camera: CameraLike = None,
    sigma: float | None = None,
    planar_threshold: float = DEFAULT_PLANAR_THRESHOLD,
    threshold_units: str = "pixel",
    grazing: float = DEFAULT_GRAZING,
    depth_jump: float = DEFAULT_DEPTH_JUMP,
    normalize: bool = False,
    tolerance: float = DEFAULT_UNIT_TOLERANCE,
    backend: str = "auto",
    method: str = "derivative",
    radius: float | None = None,
    max_samples: int = 16,
) -> torch.Tensor:
    """The convexity direction ``D = planar_ramp(|K|, t) K / |K|`` from a normal image.

    Arguments as :func:`image_curvatures` (``method``, ``radius``, ``max_samples`` included),
    plus ``planar_threshold`` ``t`` (>= 0) in
    ``threshold_units``: ``"pixel"`` (default; ``|K|`` in inverse pixels, D independent of
    depth) or ``"mesh"`` (inverse mesh units, as the mesh path's threshold; needs the scale).

    Returns:
        ``(B, 2, H, W)``: unit or 0, ``(k1, k2)`` order; 0 on background, planar and
        unreliable pixels.

    Example:
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> image_convexity(n, torch.ones(1, 1, 8, 8)).shape
        torch.Size([1, 2, 8, 8])
    """
    intr = as_intrinsics(camera)
    s, g, j = _check_options(sigma, grazing, depth_jump)
    t = check_range(planar_threshold, "planar_threshold", 0.0, math.inf)
    units = _check_units(threshold_units)
    fit = _check_method(method, s, depth, radius, max_samples)
    check_tensor(normal, "normal")
    normal, dtype = _upcast(normal)
    if fit is not None:
        normal, mask, depth = _check_inputs(normal, mask, depth, normalize, tolerance)
        k, ok = _quadric(normal, mask, depth, intr, fit, g, backend, to_units=False)
        return _direction(k, ok, intr, depth, t, units).to(dtype)
    normal, mask, depth, fast = _prepare(normal, mask, depth, normalize, tolerance, backend)
    if units == "mesh" and _footprint(intr, depth, 1, 1) is None:
        raise ParameterError(
            "threshold_units='mesh' needs the image's scale: depth with a perspective camera, or an "
            "orthographic camera with pixel_size / ortho_height"
        )
    k, ok = _core(normal, mask, depth, intr, s, g, j, fast, tolerance)
    return _direction(k, ok, intr, depth, t, units).to(dtype)


def _direction(
    k: torch.Tensor, ok: torch.Tensor, intr: Intrinsics, depth: torch.Tensor | None, t: float, units: str
) -> torch.Tensor:
    sq = (k * k).sum(1, keepdim=True)
    live = ok & (sq > 1e-30)
    norm = torch.sqrt(torch.where(live, sq, torch.ones_like(sq)))
    ramp_of = norm if units == "pixel" else _to_units(norm, intr, depth, ok)
    w = planar_ramp(ramp_of, t)
    return torch.where(live, k * (w / norm), torch.zeros_like(k))


def normals_from_depth(
    depth: torch.Tensor,
    mask: torch.Tensor,
    camera: CameraLike = None,
    *,
    depth_jump: float = DEFAULT_DEPTH_JUMP,
) -> torch.Tensor:
    """Camera-space unit normals from a depth map alone.

    The depth is back-projected along the viewing rays (``P = d rho``; orthographic:
    ``P = ((u - W/2) s, (H/2 - v) s, -d)`` with the pixel size ``s``, 1 when unknown: then
    depth must be in pixel units) and ``n = normalize(P_v x P_u)`` from differences of
    neighbours, central where both qualify and one-sided across masks and depth jumps
    (as :func:`image_curvatures`). A pixel without a neighbour along some axis faces the eye.

    Args:
        depth: ``(B, 1, H, W)`` positive distance along -Z, 0 on background.
        mask: ``(B, 1, H, W)`` coverage (``> 0.5`` foreground).
        camera: see :func:`image_curvatures`.
        depth_jump: relative depth jump that counts as an occlusion.

    Returns:
        ``(B, 3, H, W)`` unit normals with ``n_z > 0`` towards the eye, 0 on background.

    Example:
        >>> n = normals_from_depth(torch.full((1, 1, 8, 8), 5.0), torch.ones(1, 1, 8, 8))[0, :, 4, 4]
        >>> bool((n == torch.tensor([0.0, 0.0, 1.0])).all())  # a plane facing the camera
        True
    """
    b = check_shape(depth, ["B", "1", "H", "W"], "depth")
    check_float(depth, "depth")
    check_shape(mask, [str(b["B"]), "1", str(b["H"]), str(b["W"])], "mask")
    check_same_device(depth=depth, mask=mask)
    intr = as_intrinsics(camera)
    j = check_positive(depth_jump, "depth_jump")
    mask = mask.to(depth.dtype)
    fg = mask > 0.5
    if not tracing():
        if bool(torch.isnan(depth).any()) or bool((depth < 0).any()):
            raise ParameterError("depth: expected values >= 0 without NaN, got NaN or negative pixels")
        if bool((fg & ~((depth > 0) & torch.isfinite(depth))).any()):
            raise ParameterError("depth: expected a positive finite depth on every foreground pixel")
    d = torch.where(fg, depth, torch.ones_like(depth))
    H, W = depth.shape[2], depth.shape[3]
    p = intr.resolve(H, W)
    u = (torch.arange(W, device=depth.device, dtype=depth.dtype) + 0.5).reshape(1, 1, 1, -1)
    v = (torch.arange(H, device=depth.device, dtype=depth.dtype) + 0.5).reshape(1, 1, -1, 1)
    if intr.is_orthographic:
        x = ((u - W * 0.5) * p["sx"]).expand_as(d)
        y = ((H * 0.5 - v) * p["sy"]).expand_as(d)
        pos = torch.cat([x, y, -d], dim=1)
        facing = torch.cat([torch.zeros_like(d), torch.zeros_like(d), torch.ones_like(d)], dim=1)
    else:
        a = (u - p["cx"]) / p["fx"]
        bb = (p["cy"] - v) / p["fy"]
        pos = torch.cat([d * a, d * bb, -d], dim=1)
        facing = -pos / pos.norm(dim=1, keepdim=True)
    ok_r, ok_l, ok_d, ok_t = _neighbour_ok(fg, torch.where(fg, depth, torch.zeros_like(depth)), j)
    p_r, p_l, p_d, p_t = _shift(pos)
    pu = _diff(pos, p_r, p_l, ok_r, ok_l)
    pv = _diff(pos, p_d, p_t, ok_d, ok_t)
    n = torch.cross(pv, pu, dim=1)
    ln = n.norm(dim=1, keepdim=True)
    good = fg & (ok_r | ok_l) & (ok_d | ok_t) & (ln > _TINY)
    n = torch.where(good, n / torch.where(good, ln, torch.ones_like(ln)), facing)
    return torch.where(fg, n, torch.zeros_like(n))
