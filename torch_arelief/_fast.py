"""Fused CPU kernels (numba) for the curvedness, the descriptor and the cel-shading layer.

They compute what :func:`torch_arelief.relief.curvedness_reference` documents:
the stack ``X = [m, m n]`` on the image grown by one zero pixel, smoothed by a
separable Gaussian (zero padding), ``n~ = F / max(M, eps)``, central
differences, ``L = |J|_F`` gated by the mask, without the dozen intermediate
torch tensors a composition of ops would allocate.

The Gaussian runs two ways, chosen by the kernel radius ``r = ceil(truncate *
sigma)``:

- ``r <= FIR_MAX_RADIUS`` (or an image at most ``4 r`` wide): the exact sampled
  kernel of the reference (an FIR filter), equal to the reference up to float
  rounding; it is symmetric, so the backward pass is the same filter applied to
  the gradient (an exact adjoint);
- larger ``r`` (see :func:`uses_two_level`): the curvedness of the image halved
  by 2x2 means, at ``sigma_h = sqrt(sigma^2 - 1/4) / 2``, brought back by
  coverage-normalised bilinear doubling (:func:`_two_level`; recursively for
  longer kernels still; its backward: :class:`_TwoLevelFn`, the adjoints of
  the doubling and of the 2x2 means around the half-resolution level's own
  backward). Its cost does not grow with ``sigma``. It approximates
  the reference: ``max |L - L_ref| <= TWO_LEVEL_ERROR_BOUND * max L_ref`` on
  analytic surfaces (tested in tests/test_fast.py; measured 0.4-2 %, and
  6-11 % on random masks full of holes, where the IIR filter it replaced
  measured 20-24 %).

The forward kernels (:mod:`torch_arelief._kernels`) run in strips of rows, one
strip per thread at a time: the vertical pass of the strip's rows, then per row
the horizontal pass, the normalisation and what follows, so that the smoothed
stack never leaves the core's cache. Inside an object, where the kernel window
is all mask 1, the mass is a known constant and is neither filtered nor
divided by. :func:`cel_fused` runs the whole inference
layer that way (curvedness, ``tanh``, ``S``, bilinear ARM lookup with border
clamping and ``align_corners=True``, compositing); pixels outside a row's
extent of non-zero mask are the background and skip the lookup.
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Sequence
from typing import Any

import torch

from .checks import MASS_EPS, NORM_EPS, tracing
from .filters import gaussian_kernels1d

__all__ = [
    "NUMBA_AVAILABLE",
    "FIR_MAX_RADIUS",
    "TWO_LEVEL_ERROR_BOUND",
    "fast_applicable",
    "curvedness_fast",
    "cel_fused",
    "uses_two_level",
    "gbuffer_split",
]

try:  # numba is the optional ``fast`` extra
    import numba as _nb
    import numpy as _np

    NUMBA_AVAILABLE = True
except ImportError:  # pragma: no cover - exercised by monkeypatching the flag
    _nb = None  # type: ignore[assignment]
    _np = None  # type: ignore[assignment]
    NUMBA_AVAILABLE = False

#: Kernels with a radius up to this run as the exact FIR filter; longer ones at half resolution.
FIR_MAX_RADIUS = 12
#: Tested bound of the two-level path on analytic surfaces: max |L - L_ref| / max L_ref.
TWO_LEVEL_ERROR_BOUND = 0.05
# Keep NaN/inf semantics (no nnan/ninf): the kernels test finiteness to contain broken normals.
_KERNELS: dict[str, Any] = {}
# Rational minimax tanh (as in Eigen): |error| < 4e-7 in float32, 3e-8 in float64; vectorises.
_TANH = (
    9.0,
    4.89352455891786e-03,
    6.37261928875436e-04,
    1.48572235717979e-05,
    5.12229709037114e-08,
    -8.60467152213735e-11,
    2.00018790482477e-13,
    -2.76076847742355e-16,
    4.89352518554385e-03,
    2.26843463243900e-03,
    1.18534705686654e-04,
    1.19825839466702e-06,
)


def _build_kernels() -> dict[str, Any]:
    """The numba kernels of :mod:`torch_arelief._kernels` (imported on first use: importing stays cheap)."""
    if _KERNELS:
        return _KERNELS
    from . import _kernels as K

    _KERNELS.update(
        {
            name: getattr(K, name)
            for name in (
                "prepare",
                "fir",
                "normalise",
                "curv_strips",
                "cel_strips",
                "cel_from_l",
                "relief_strips",
                "relief_from_l",
                "counter_stack",
                "counter_mid",
                "half_stack",
                "upsample_curvedness",
                "pack_quads",
                "upsample_backward",
                "half_stack_backward",
                "curv_backward",
                "input_grads",
                "gbuffer_split",
            )
        }
    )
    return _KERNELS


# ----------------------------------------------------------------------------- filters
def _consts() -> tuple[float, float]:
    return MASS_EPS, NORM_EPS * NORM_EPS


def fast_applicable(normal: torch.Tensor, mask: torch.Tensor) -> bool:
    """Whether ``backend="auto"`` may take the numba path for these (validated) tensors."""
    if not NUMBA_AVAILABLE:
        return False
    if type(normal) is not torch.Tensor or type(mask) is not torch.Tensor:  # fake / functional tensors
        return False
    if normal.device.type != "cpu" or mask.device.type != "cpu":
        return False
    if normal.dtype not in (torch.float32, torch.float64):
        return False
    return not tracing()


@functools.lru_cache(maxsize=64)
def _gaussian(sigma: float, truncate: float, dtype: torch.dtype) -> Any:
    """The sampled Gaussian as a numpy array, cached: a handful of tiny torch ops before a
    kernel launch cost more than they seem (measured: about 0.4 ms at 1024^2, 2 threads)."""
    return gaussian_kernels1d(sigma, truncate, dtype=dtype)[0].numpy()


@functools.lru_cache(maxsize=8)
def _typed(values: tuple[float, ...], dtype: Any) -> Any:
    """A small constant numpy array (cached, never written)."""
    return _np.array(values, dtype=dtype)


def _background_values(background: Any) -> tuple[float, ...] | None:
    """The background as a tuple of floats, or ``None`` when it is not 1 or 3 finite values."""
    if isinstance(background, (int, float)):
        vals: tuple[float, ...] = (float(background),)
    else:
        try:
            if isinstance(background, torch.Tensor):
                vals = tuple(float(v) for v in background.detach().flatten().tolist())
            else:
                vals = tuple(float(v) for v in background)
        except (TypeError, ValueError):
            return None
    if len(vals) not in (1, 3) or not all(math.isfinite(v) for v in vals):
        return None
    return vals


_WORKSPACE = threading.local()


#: Filter configurations (radius, threads) whose strip buffers stay allocated.
_WORKSPACE_CONFIGS = 8


def _workspace(H: int, W: int, dtype: Any, r: int) -> dict[str, Any]:
    """Scratch arrays reused across calls (fresh multi-MB allocations cost more in page faults
    than the kernels themselves), per calling thread: the whole-image arrays of the current image
    size (shared by every filter configuration), and the strip buffers of the last few filter
    configurations, one strip buffer per numba thread (alternating sigmas does not reallocate)."""
    np = _np
    from ._kernels import STRIP

    nt = int(_nb.get_num_threads())
    dt = np.dtype(dtype)
    Hp, Wp = H + 2, W + 2
    images = getattr(_WORKSPACE, "images", None)
    if images is None or images["key"] != (H, W, dt.str):
        images = {
            "key": (H, W, dt.str),
            "E": np.empty((H, 2), dtype=np.int64),  # per row: extent of the pixels with mask != 0
        }
        _WORKSPACE.images = images
        _WORKSPACE.configs = {}
    configs: dict[Any, dict[str, Any]] = _WORKSPACE.configs
    key = (r, nt)
    ws = configs.pop(key, None)
    if ws is None:
        ws = {
            "images": images,
            "E": images["E"],
            "WX": np.zeros((nt, 4, STRIP + 2 + 2 * r, _row_pitch(Wp, dt)), dtype=dt),  # a strip's X rows
            "WR": np.zeros((nt, STRIP + 2 + 2 * r, 4), dtype=np.int64),  # their extents and runs of ones
            "WV": np.zeros((nt, 4, STRIP + 2, Wp + 2 * r), dtype=dt),  # r zero columns each side stay 0
            "WY": np.empty((nt, 1, Wp), dtype=dt),  # the smoothed mass M on the rims (strip_normals)
            "WN": np.empty((nt, 3, STRIP + 2, Wp), dtype=dt),
            "WS": np.empty((nt, 3, W), dtype=dt),
            "WI": np.empty((nt, W), dtype=np.int32),
        }
        while len(configs) >= _WORKSPACE_CONFIGS:
            configs.pop(next(iter(configs)))  # the least recently used
    configs[key] = ws  # (re)inserted last: most recently used
    return ws


def _row_pitch(n: int, dtype: Any) -> int:
    """Row length (elements) >= ``n`` whose byte pitch is an odd number of 64-byte lines, so that
    the 2r + 1 rows a vertical filter tap reads fall in different L1 sets (a pitch near a multiple
    of 4 KiB maps them all to the same set)."""
    per_line = max(1, 64 // _np.dtype(dtype).itemsize)
    lines = -(-n // per_line)
    return (lines + (1 - lines % 2)) * per_line


def _backward_buffers(ws: dict[str, Any]) -> dict[str, Any]:
    """The backward pass's whole-image arrays (the forward needs none: its strips keep their own
    rows), made on the first backward of an image size and kept with its workspace."""
    images = ws["images"]
    bw = images.get("backward")
    if bw is None:
        np = _np
        H, W, dts = images["key"]
        Hp, Wp, dt = H + 2, W + 2, np.dtype(dts)
        bw = {name: np.empty((c, Hp, Wp), dtype=dt) for name, c in (("Y", 4), ("N", 3), ("GF", 4), ("GX", 4))}
        bw["X"] = np.zeros((4, Hp, Wp), dtype=dt)  # the stack; its one-pixel ring stays 0
        bw["A"] = np.zeros((6, Hp + 2, Wp + 2), dtype=dt)  # dLoss/dJ; its two-pixel ring stays 0
        images["backward"] = bw
    return bw


def _smooth_into(X: Any, Y: Any, g: Any, ws: dict[str, Any]) -> None:
    """The whole Gaussian (FIR) of a ``(4, Hp, Wp)`` stack (zero padding outside), ``X -> Y``."""
    _build_kernels()["fir"](X, g, Y, ws["WV"])


def _prepared(normal: Any, mask: Any, g: Any, whole: bool = False) -> dict[str, Any]:
    """The workspace of one image; ``whole`` (the backward pass) also prepares its whole stack X."""
    H, W = mask.shape
    ws = _workspace(H, W, normal.dtype, (g.shape[0] - 1) // 2)
    if whole:
        t = normal.dtype.type
        _build_kernels()["prepare"](normal, mask, _backward_buffers(ws)["X"], ws["E"], t(0), t(1))
    return ws


def _strips(ws: dict[str, Any]) -> tuple[Any, ...]:
    return ws["WX"], ws["WR"], ws["WV"], ws["WY"], ws["WN"], ws["WS"]


class _CurvednessFn(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float) -> torch.Tensor:
        k = _build_kernels()
        normal_c = normal.detach().contiguous()
        mask_c = mask.detach().to(normal.dtype).contiguous()
        B, _, H, W = normal_c.shape
        g = _gaussian(sigma, truncate, normal.dtype)
        out = torch.empty((B, 1, H, W), dtype=normal.dtype)
        eps_m, eps2 = _consts()
        t = _np.dtype(normal_c.numpy().dtype).type
        nn_, mm_, oo = normal_c.numpy(), mask_c.numpy(), out.numpy()
        for b in range(B):
            ws = _prepared(nn_[b], mm_[b, 0], g)
            k["curv_strips"](nn_[b], mm_[b, 0], ws["E"], g, t(eps_m), t(eps2), t(0.25), oo[b, 0], *_strips(ws))
        ctx.save_for_backward(normal_c, mask_c)
        ctx.params = (sigma, truncate, mask.dtype)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx: Any, gout: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        normal_c, mask_c = ctx.saved_tensors
        sigma, truncate, mask_dtype = ctx.params
        k = _build_kernels()
        np = _np
        B, _, H, W = normal_c.shape
        g = _gaussian(sigma, truncate, normal_c.dtype)
        eps_m, eps2 = _consts()
        gout_c = gout.detach().to(normal_c.dtype).contiguous().numpy()
        gnormal = torch.empty_like(normal_c)
        gmask = torch.empty_like(mask_c)
        nn_, mm_ = normal_c.numpy(), mask_c.numpy()
        t = nn_.dtype.type
        for b in range(B):
            ws = _prepared(nn_[b], mm_[b, 0], g, whole=True)
            bw = _backward_buffers(ws)
            X, Y, N, A, GF, GX = bw["X"], bw["Y"], bw["N"], bw["A"], bw["GF"], bw["GX"]
            _smooth_into(X, Y, g, ws)
            k["normalise"](Y, t(eps_m), t(1.0), N)
            k["curv_backward"](Y, N, X, gout_c[b, 0], t(eps_m), t(eps2), t(0.5), A, GF, ws["WS"])
            _smooth_into(GF, GX, g, ws)  # the Gaussian is symmetric: its own adjoint
            k["input_grads"](nn_[b], mm_[b, 0], GX, gnormal.numpy()[b], gmask.numpy()[b, 0])
        gn = gnormal if ctx.needs_input_grad[0] else None
        gm = gmask.to(mask_dtype) if ctx.needs_input_grad[1] else None
        return gn, gm, None, None


def curvedness_fast(normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float) -> torch.Tensor:
    """Curvedness on the numba path; inputs already validated (CPU, float32/float64).

    Equal to :func:`torch_arelief.relief.curvedness_reference` up to rounding for
    kernel radii ``<= FIR_MAX_RADIUS`` and within ``TWO_LEVEL_ERROR_BOUND`` above;
    differentiable w.r.t. ``normal`` and ``mask`` (no double backward).
    """
    r = max(1, int(math.ceil(truncate * sigma)))
    if uses_two_level(r, int(normal.shape[-2]), int(normal.shape[-1])):
        return _two_level(normal, mask, float(sigma), float(truncate))
    return _CurvednessFn.apply(normal, mask, float(sigma), float(truncate))


def uses_two_level(radius: int, height: int, width: int) -> bool:
    """Whether the curvedness of this kernel radius on this image runs on the half-resolution level.

    Only for kernels longer than ``FIR_MAX_RADIUS`` on images several kernels
    wide (on small images the exact FIR is cheap).
    """
    return radius > FIR_MAX_RADIUS and min(height, width) > 4 * radius


def _two_level(normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float) -> torch.Tensor:
    """Curvedness for a long kernel from the half-resolution level.

    The stack ``X = [m, m n]`` is averaged over 2x2 blocks (a box of variance 1/4
    per axis), the curvedness of the half-resolution image is taken at
    ``sigma_h = sqrt(sigma^2 - 1/4) / 2`` (exact FIR there, or the next level for
    longer kernels still), and brought back by bilinear interpolation normalised
    by the interpolated coverage (so the background does not dim the silhouette),
    halved (a normal change per half-resolution pixel is twice that per pixel),
    and gated by the mask. An approximation of the reference: see
    ``TWO_LEVEL_ERROR_BOUND``. Numba kernels both ways (:class:`_TwoLevelFn`
    when a gradient is wanted); :func:`_two_level_torch` is the same function
    in torch ops, which the tests hold the kernels to.
    """
    if torch.is_grad_enabled() and (normal.requires_grad or mask.requires_grad):
        return _TwoLevelFn.apply(normal, mask, sigma, truncate)
    return _two_level_numba(normal, mask, sigma, truncate)


def _two_level_torch(normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float) -> torch.Tensor:
    """:func:`_two_level` in torch ops (autograd differentiates it): the reference for its kernels."""
    import torch.nn.functional as F

    finite = torch.isfinite(normal).all(dim=1, keepdim=True) & torch.isfinite(mask)
    zero = torch.zeros((), dtype=normal.dtype)
    m = torch.where(finite, mask, zero)
    x = torch.cat([m, torch.where(finite, normal, zero) * m], dim=1)
    H, W = int(normal.shape[-2]), int(normal.shape[-1])
    if H % 2 or W % 2:
        x = F.pad(x, (0, W % 2, 0, H % 2))
    xh = F.avg_pool2d(x, 2)
    mh = xh[:, :1]
    gh = mh > 0
    nh = torch.where(gh, xh[:, 1:] / torch.where(gh, mh, torch.ones((), dtype=mh.dtype)), zero)
    lh = curvedness_fast(nh, mh, math.sqrt(sigma * sigma - 0.25) / 2.0, truncate)

    def up(t: torch.Tensor) -> torch.Tensor:
        return F.interpolate(t, scale_factor=2.0, mode="bilinear", align_corners=False)[..., :H, :W]

    num, den = up(lh), up(gh.to(lh.dtype))
    covered = den > 0
    lval = torch.where(covered, num / torch.where(covered, den, torch.ones((), dtype=den.dtype)), zero)
    return lval * (0.5 * (m > 0).to(lval.dtype))


def _half_level(normal_c: torch.Tensor, mask_c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The half-resolution level ``(nh, mh)`` of contiguous inputs (:func:`~torch_arelief._kernels.half_stack`)."""
    B, _, H, W = normal_c.shape
    nh = torch.empty((B, 3, (H + 1) // 2, (W + 1) // 2), dtype=normal_c.dtype)
    mh = torch.empty((B, 1, (H + 1) // 2, (W + 1) // 2), dtype=normal_c.dtype)
    one = normal_c.numpy().dtype.type(1)
    nt = int(_nb.get_num_threads())
    for b in range(B):
        _build_kernels()["half_stack"](
            normal_c.numpy()[b], mask_c.numpy()[b, 0], nh.numpy()[b], mh.numpy()[b, 0], one - one, one, nt
        )
    return nh, mh


def _upsampled(lh: torch.Tensor, mh: torch.Tensor, normal_c: torch.Tensor, mask_c: torch.Tensor) -> torch.Tensor:
    """The level's curvedness ``lh`` brought back to full resolution (:func:`~torch_arelief._kernels.upsample_curvedness`)."""
    B, _, H, W = normal_c.shape
    lh_c = lh.detach().contiguous()
    out = torch.empty((B, 1, H, W), dtype=normal_c.dtype)
    one = normal_c.numpy().dtype.type(1)
    nt = int(_nb.get_num_threads())
    for b in range(B):
        _build_kernels()["upsample_curvedness"](
            lh_c.numpy()[b, 0],
            mh.detach().numpy()[b, 0],
            normal_c.numpy()[b],
            mask_c.numpy()[b, 0],
            out.numpy()[b, 0],
            one,
            nt,
        )
    return out


def _two_level_numba(normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float) -> torch.Tensor:
    """:func:`_two_level` without autograd, in numba kernels (the torch ops cost several times more)."""
    normal_c = normal.detach().contiguous()
    mask_c = mask.detach().to(normal.dtype).contiguous()
    nh, mh = _half_level(normal_c, mask_c)
    with torch.no_grad():
        lh = curvedness_fast(nh, mh, math.sqrt(sigma * sigma - 0.25) / 2.0, truncate)
    return _upsampled(lh, mh, normal_c, mask_c)


class _TwoLevelFn(torch.autograd.Function):
    """:func:`_two_level` with its backward in kernels: the adjoints of the coverage-normalised
    doubling (:func:`~torch_arelief._kernels.upsample_backward`) and of the 2x2 means
    (:func:`~torch_arelief._kernels.half_stack_backward`) around the half-resolution level's own
    backward (autograd through :func:`curvedness_fast`)."""

    @staticmethod
    def forward(ctx: Any, normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float) -> torch.Tensor:
        normal_c = normal.detach().contiguous()
        mask_c = mask.detach().to(normal.dtype).contiguous()
        nh, mh = _half_level(normal_c, mask_c)
        with torch.enable_grad():  # the half-resolution level keeps its own graph for the backward
            nh_g, mh_g = nh.requires_grad_(), mh.requires_grad_()
            lh = curvedness_fast(nh_g, mh_g, math.sqrt(sigma * sigma - 0.25) / 2.0, truncate)
        out = _upsampled(lh, mh_g, normal_c, mask_c)
        ctx.save_for_backward(normal_c, mask_c)
        ctx.level = (nh_g, mh_g, lh)
        ctx.mask_dtype = mask.dtype
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx: Any, gout: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        normal_c, mask_c = ctx.saved_tensors
        nh_g, mh_g, lh = ctx.level
        k = _build_kernels()
        np = _np
        B, _, H, W = normal_c.shape
        Hh, Wh = int(mh_g.shape[-2]), int(mh_g.shape[-1])
        nn_, mm_ = normal_c.numpy(), mask_c.numpy()
        one = nn_.dtype.type(1)
        nt = int(_nb.get_num_threads())
        g = gout.detach().to(normal_c.dtype).contiguous().numpy()
        mh = mh_g.detach()
        glh = torch.empty((B, 1, Hh, Wh), dtype=normal_c.dtype)
        T = np.empty((H, Wh), dtype=nn_.dtype)
        for b in range(B):
            k["upsample_backward"](g[b, 0], mh.numpy()[b, 0], nn_[b], mm_[b, 0], glh.numpy()[b, 0], T, one, nt)
        # the level's graph stays for further backward calls through the same output (retain_graph)
        gnh, gmh = torch.autograd.grad(lh, (nh_g, mh_g), glh, retain_graph=True, allow_unused=True)
        gnh = torch.zeros_like(nh_g) if gnh is None else gnh.contiguous()
        gmh = torch.zeros_like(mh_g) if gmh is None else gmh.contiguous()
        gnormal = torch.empty_like(normal_c)
        gmask = torch.empty_like(mask_c)
        nh = nh_g.detach()
        for b in range(B):
            k["half_stack_backward"](
                nn_[b],
                mm_[b, 0],
                nh.numpy()[b],
                mh.numpy()[b, 0],
                gnh.numpy()[b],
                gmh.numpy()[b, 0],
                gnormal.numpy()[b],
                gmask.numpy()[b, 0],
                one,
                nt,
            )
        gn = gnormal if ctx.needs_input_grad[0] else None
        gm = gmask.to(ctx.mask_dtype) if ctx.needs_input_grad[1] else None
        return gn, gm, None, None


_QUADS: dict[str, Any] = {}


def _quads(texture: torch.Tensor, dtype: torch.dtype) -> Any:
    """The texture's bilinear patches (:func:`torch_arelief._kernels.pack_quads`: two complex
    numbers per texel), cached while the texture is unchanged (same storage and version counter)."""
    key = (texture.data_ptr(), texture._version, tuple(texture.shape), texture.dtype, dtype)
    # the texture itself is kept and compared by identity: a freed texture's storage can be reused
    # by a new one at the same address with the same version (two ARM presets made one after the
    # other drew the first one's patches)
    if _QUADS.get("key") != key or _QUADS.get("texture") is not texture:
        tex = texture.detach().to(dtype).contiguous().numpy()
        C, th, tw = tex.shape
        P = _np.empty((C, 2 * th * tw), dtype=_np.complex64 if tex.dtype == _np.float32 else _np.complex128)
        _build_kernels()["pack_quads"](tex, P)
        _QUADS.clear()
        # Hold the texture: were it freed, a new texture could get the same address and
        # version counter (a temporary ARM per call does) and read these stale patches.
        _QUADS.update(key=key, P=P, texture=texture)
    return _QUADS["P"]


def cel_fused(
    normal: torch.Tensor,
    convexity: torch.Tensor,
    mask: torch.Tensor,
    texture: torch.Tensor,
    sigma: float,
    scale: float,
    truncate: float,
    background: float | Sequence[float],
) -> torch.Tensor | None:
    """The whole cel-shading layer in one fused pass (inference: no autograd).

    Returns ``None`` when this configuration is not covered (the caller then
    composes the torch ops): textures of 1 or 3 channels, a grey or colour
    background (not RGBA output).
    """
    np = _np
    C = int(texture.shape[0])
    bgv = _background_values(background)
    if C not in (1, 3) or bgv is None or (C == 3 and len(bgv) != 3):
        return None
    co = max(C, len(bgv))
    if len(bgv) == 1:
        bgv = bgv * co
    th, tw = int(texture.shape[1]), int(texture.shape[2])
    if 2 * th * tw >= 2**31:  # int32 patch indices
        return None
    dtype = normal.dtype
    k = _build_kernels()
    B, _, H, W = normal.shape
    nn_ = normal.detach().contiguous().numpy()
    mm_ = (mask if mask.dtype == dtype else mask.to(dtype)).detach().contiguous().numpy()
    cc_ = (convexity if convexity.dtype == dtype else convexity.to(dtype)).detach().contiguous().numpy()
    P = _quads(texture, dtype)
    bgn = _typed(bgv, nn_.dtype)
    g = _gaussian(sigma, truncate, dtype)
    eps_m, eps2 = _consts()
    out = torch.empty((B, co, H, W), dtype=dtype)
    oo = out.numpy()
    t = np.dtype(nn_.dtype).type
    tc = _typed(_TANH, nn_.dtype)
    r = (g.shape[0] - 1) // 2
    if uses_two_level(r, H, W):  # L from the half-resolution level, then the lookup and compositing
        lval = _two_level(normal.detach(), mask.detach().to(dtype), sigma, truncate).contiguous().numpy()
        nt = int(_nb.get_num_threads())
        WS = np.empty((nt, 3, W), dtype=nn_.dtype)
        WI = np.empty((nt, W), dtype=np.int32)
        for b in range(B):
            k["cel_from_l"](
                lval[b, 0],
                cc_[b],
                mm_[b, 0],
                t(1.0 / scale),
                tc,
                t(0.5 * (tw - 1)),
                t(0.5 * (th - 1)),
                tw,
                P,
                bgn,
                oo[b],
                WS,
                WI,
            )
        return out
    for b in range(B):
        ws = _prepared(nn_[b], mm_[b, 0], g)
        k["cel_strips"](
            nn_[b],
            mm_[b, 0],
            ws["E"],
            g,
            t(eps_m),
            t(eps2),
            t(0.25),
            t(1.0 / scale),
            tc,
            t(0.5 * (tw - 1)),
            t(0.5 * (th - 1)),
            tw,
            cc_[b],
            P,
            bgn,
            oo[b],
            *_strips(ws),
            ws["WI"],
        )
    return out


def relief_fused(
    normal: torch.Tensor, convexity: torch.Tensor, mask: torch.Tensor, sigma: float, scale: float, truncate: float
) -> torch.Tensor:
    """The descriptor ``S = D tanh(L / scale)`` in one fused pass (inference: no autograd).

    Inputs validated by the caller (CPU, float32/float64 ``normal``; ``convexity``
    and ``mask`` are converted to its dtype). Equal to the composed
    :func:`~torch_arelief.relief.apparent_relief` up to float rounding for kernel
    radii ``<= FIR_MAX_RADIUS``, and within the two-level bound above.
    """
    np = _np
    dtype = normal.dtype
    k = _build_kernels()
    B, _, H, W = normal.shape
    nn_ = normal.detach().contiguous().numpy()
    mm_ = (mask if mask.dtype == dtype else mask.to(dtype)).detach().contiguous().numpy()
    cc_ = (convexity if convexity.dtype == dtype else convexity.to(dtype)).detach().contiguous().numpy()
    g = _gaussian(sigma, truncate, dtype)
    eps_m, eps2 = _consts()
    out = torch.empty((B, 2, H, W), dtype=dtype)
    oo = out.numpy()
    t = np.dtype(nn_.dtype).type
    tc = _typed(_TANH, nn_.dtype)
    r = (g.shape[0] - 1) // 2
    if uses_two_level(r, H, W):
        lval = _two_level(normal.detach(), mask.detach().to(dtype), sigma, truncate).contiguous().numpy()
        for b in range(B):
            k["relief_from_l"](lval[b, 0], cc_[b], mm_[b, 0], t(1.0 / scale), tc, oo[b])
        return out
    for b in range(B):
        ws = _prepared(nn_[b], mm_[b, 0], g)
        k["relief_strips"](
            nn_[b],
            mm_[b, 0],
            ws["E"],
            g,
            t(eps_m),
            t(eps2),
            t(0.25),
            t(1.0 / scale),
            tc,
            cc_[b],
            oo[b],
            ws["WX"],
            ws["WR"],
            ws["WV"],
            ws["WY"],
            ws["WN"],
            ws["WS"],
        )
    return out


def counter_intensity_fused(
    normal: torch.Tensor,
    mask: torch.Tensor,
    relief: torch.Tensor,
    light: torch.Tensor,
    smoothing: float,
    truncate: float,
) -> torch.Tensor:
    """:func:`~torch_arelief.styles.counter.counter_intensity_at_scale` for inference on the CPU:
    the stack, the two FIR averages and the formula between them in numba kernels (the torch
    elementwise ops around two blurs cost more than the blurs). ``light``: ``(B | 1, 3, 1, 1)``."""
    from ._kernels import STRIP

    np = _np
    dtype = normal.dtype
    k = _build_kernels()
    B, _, H, W = normal.shape
    nn_ = normal.detach().contiguous().numpy()
    mm_ = (mask if mask.dtype == dtype else mask.to(dtype)).detach().contiguous().numpy()
    rr_ = (relief if relief.dtype == dtype else relief.to(dtype)).detach().contiguous().numpy()
    ll_ = light.detach().to(dtype).reshape(-1, 3).contiguous().numpy()
    g = _gaussian(smoothing, truncate, dtype)
    r = (g.shape[0] - 1) // 2
    nt = int(_nb.get_num_threads())
    dt = nn_.dtype
    t = dt.type
    eps_m, _ = _consts()
    WV = np.zeros((nt, 5, STRIP, W + 2 * r), dtype=dt)  # the FIR's r zero columns each side stay 0
    X = np.empty((5, H, W), dtype=dt)
    Y = np.empty((5, H, W), dtype=dt)
    Z = np.empty((1, H, W), dtype=dt)
    out = torch.empty((B, 1, H, W), dtype=dtype)
    oo = out.numpy()
    for b in range(B):
        k["counter_stack"](nn_[b], mm_[b, 0], rr_[b, 0], X, t(0), t(1))
        k["fir"](X, g, Y, WV)
        k["counter_mid"](Y, mm_[b, 0], ll_[b if ll_.shape[0] > 1 else 0], t(eps_m), Z)
        k["fir"](Z, g, oo[b], WV)
        np.divide(oo[b, 0], np.maximum(Y[0], t(eps_m)), out=oo[b, 0])
    return out


def gbuffer_split(st0: Any, st1: Any, planar_threshold: float) -> dict[str, torch.Tensor]:
    """The rasterizer's two float32 read-backs -> GBuffer fields in one fused pass (no supersampling)."""
    B, h, w, _ = st0.shape
    out = {
        name: torch.empty((B, c, h, w), dtype=torch.float32)
        for name, c in (("normal", 3), ("position", 3), ("depth", 1), ("curvature", 2), ("convexity", 2), ("mask", 1))
    }
    _build_kernels()["gbuffer_split"](
        st0,
        st1,
        _np.float32(planar_threshold),
        *(out[n].numpy() for n in ("normal", "position", "depth", "curvature", "convexity", "mask")),
    )
    return out
