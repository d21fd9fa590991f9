"""Curvedness L and the Apparent Relief descriptor S (the paper's steps 2 and 3).

Both are pure torch: batched, differentiable, any device, exportable to ONNX.

Curvedness is the Frobenius norm of the Jacobian of the camera-space normal
image, measured with Gaussian derivatives at scale ``sigma`` (pixels). The
background must not leak in, so the normal image is smoothed by *normalised
convolution* with the mask ``m``, and the smoothed field is differentiated::

    M  = G * m,   F = G * (m n)       (Gaussian, zero padding outside the image)
    n~ = F / M                        (the mask-normalised smoothed normal)
    J  = [d n~/dx, d n~/dy]           (central differences, kornia's spatial_gradient "diff")
    L  = |J|_F                        on foreground pixels, 0 on background pixels

``G`` is the sampled Gaussian of standard deviation ``sigma`` truncated at
``ceil(truncate * sigma)`` pixels and normalised to sum 1, so ``d/dx`` of the
smoothed field is a discrete Gaussian derivative (kernel ``(g[x+1] - g[x-1]) / 2``,
exact on ramps). Outside the image counts as background (zero padding), also
for the differences at the image border. A constant normal field (a plane)
gives ``n~`` constant wherever ``M > 0``, hence ``J = 0`` exactly, right up to
its silhouette. ``L`` is a normal change per pixel: the same surface drawn
smaller on screen has a larger ``L`` (automatic level of detail).

The descriptor is ``S = D * L_n`` with ``L_n = tanh(L / scale)`` in ``[0, 1)``.
Pixels whose normal is not finite (NaN/inf) are treated as background: they
get ``L = 0`` and ``S = 0`` and do not spread into their neighbours; NaN/inf
coverage in the mask is background too, and coverage is clamped to ``[0, 1]``
(the library-wide policy, README "Reliability"). ``sigma`` is bounded by the
image (``checks.check_sigma_for_image``): a Gaussian wider than the image
only smooths it to a constant.
"""
from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from .checks import (
    MAX_SIGMA, check_float, check_not_meta, check_positive, check_same_device, check_shape, check_sigma_for_image,
    check_tensor, clean_mask, clean_values,
)
from . import defaults
from .errors import DTypeError, MissingDependencyError, ParameterError
from .gbuffer import GBuffer

__all__ = [
    "gaussian_kernels1d",
    "curvedness",
    "curvedness_reference",
    "normalize_curvedness",
    "auto_scale",
    "apparent_relief",
    "Curvedness",
    "ApparentRelief",
    "DEFAULT_SIGMA",
    "DEFAULT_SCALE",
    "DEFAULT_TRUNCATE",
    "MIN_SCALE",
]

#: Default filter scale in pixels (:data:`torch_arelief.defaults.SIGMA`).
DEFAULT_SIGMA = defaults.SIGMA
#: Default curvedness scale ``L0`` of ``L_n = tanh(L / L0)`` (:data:`torch_arelief.defaults.SCALE`).
DEFAULT_SCALE = defaults.SCALE
#: Smallest curvedness scale ``L0`` accepted (what :func:`auto_scale` also floors at).
MIN_SCALE = 1e-6
#: Gaussian kernels are truncated at ``ceil(DEFAULT_TRUNCATE * sigma)`` pixels.
DEFAULT_TRUNCATE = defaults.TRUNCATE
# Clamp for the normalised-convolution denominator; only bites on background pixels.
_MASS_EPS = 1e-4
# |J|^2 below _NORM_EPS^2 counts as exactly 0. The double-where form keeps gradients
# finite where J = 0 (planes), and unlike `sqrt(x + eps^2)` it survives ONNX graph
# optimisation, which folds away the addition of tiny constants.
_NORM_EPS = 1e-6
# Longest Gaussian kernel radius built (pixels): DEFAULT_TRUNCATE * MAX_SIGMA with room for
# a larger truncate; bounds the kernels' memory and work before anything is allocated.
_MAX_RADIUS = int(8 * MAX_SIGMA)


def gaussian_kernels1d(
    sigma: float,
    truncate: float = DEFAULT_TRUNCATE,
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The sampled Gaussian and its derivative, as correlation kernels.

    Returns ``(g, d)``, each of shape ``(2r + 1,)`` with ``r = ceil(truncate * sigma)``:
    ``g`` sums to 1, and correlating a unit ramp ``f(x) = x`` with ``d`` gives
    exactly 1 (so ``d`` is the derivative of the Gaussian, flipped for correlation).

    Example:
        >>> g, d = gaussian_kernels1d(1.0)
        >>> g.shape, round(float(g.sum()), 6)
        (torch.Size([7]), 1.0)
    """
    sigma = check_positive(sigma, "sigma")
    truncate = check_positive(truncate, "truncate")
    if truncate * sigma > _MAX_RADIUS:
        raise ParameterError(
            f"truncate * sigma: expected a kernel radius of at most {_MAX_RADIUS} pixels, "
            f"got {truncate:g} * {sigma:g} = {truncate * sigma:g}"
        )
    r = max(1, int(math.ceil(truncate * sigma)))
    x = torch.arange(-r, r + 1, dtype=torch.float64)
    g = torch.exp(-0.5 * (x / sigma) ** 2)
    g = g / g.sum()
    d = x * g
    d = d / (x * d).sum()
    return g.to(device=device, dtype=dtype), d.to(device=device, dtype=dtype)


def _check_normal_mask(normal: Any, mask: Any, clean: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    b = check_shape(normal, ["B", "3", "H", "W"], "normal")
    check_float(normal, "normal")
    check_tensor(mask, "mask")
    check_shape(mask, [str(b["B"]), "1", str(b["H"]), str(b["W"])], "mask")
    check_same_device(normal=normal, mask=mask)
    check_not_meta(normal=normal, mask=mask)
    if mask.dtype != normal.dtype:
        mask = mask.to(normal.dtype)
    # The non-finite policy: NaN/inf coverage is background; coverage is clamped to [0, 1].
    return normal, clean_mask(mask) if clean else mask


def _check_sigma(sigma: Any, normal: torch.Tensor) -> float:
    return check_sigma_for_image(check_positive(sigma, "sigma"), normal.shape[2], normal.shape[3])


def _contain_nonfinite(normal: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    finite = torch.isfinite(normal).all(dim=1, keepdim=True)
    normal = torch.where(finite, normal, torch.zeros_like(normal))
    mask = torch.where(finite, mask, torch.zeros_like(mask))
    return normal, mask


def _jacobian_norm(smoothed: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """L from the smoothed stack ``[M, F]`` ``(B, 4, H + 2, W + 2)`` (one pixel of zero-padded
    margin); shared by every torch backend, mirrored by the fused CPU kernels."""
    import kornia.filters as KF

    m = smoothed[:, :1].clamp_min(_MASS_EPS)
    n = smoothed[:, 1:] / m
    # normalized=True: the kernel is [-1/2, 0, 1/2] (exact on ramps)
    grad = KF.spatial_gradient(n, mode="diff", order=1, normalized=True)  # (B, 3, 2, H+2, W+2)
    grad = grad[..., 1:-1, 1:-1]
    sq = (grad * grad).sum(dim=(1, 2)).unsqueeze(1)
    eps2 = _NORM_EPS * _NORM_EPS
    lval = torch.where(sq > eps2, torch.sqrt(sq.clamp_min(eps2)), torch.zeros_like(sq))
    return lval * (mask > 0).to(lval.dtype)


def smoothed_stack(
    normal: torch.Tensor, mask: torch.Tensor, sigma: float = DEFAULT_SIGMA, truncate: float = DEFAULT_TRUNCATE
) -> torch.Tensor:
    """``[G * m, G * (m n)]`` on the image grown by one pixel: ``(B, 4, H + 2, W + 2)``."""
    import kornia.filters as KF

    g, _ = gaussian_kernels1d(sigma, truncate, device=normal.device, dtype=normal.dtype)
    x = torch.cat([mask, normal * mask], dim=1)  # (B, 4, H, W)
    x = torch.nn.functional.pad(x, (1, 1, 1, 1))
    return KF.filter2d_separable(x, g[None], g[None], border_type="constant", normalized=False)


def curvedness_reference(
    normal: torch.Tensor, mask: torch.Tensor, sigma: float = DEFAULT_SIGMA, truncate: float = DEFAULT_TRUNCATE
) -> torch.Tensor:
    """The reference curvedness: kornia's separable Gaussian and spatial gradient, as documented above.

    Kept as the ground truth every faster backend is tested against; it is also
    what exports to ONNX and what runs on CUDA.
    """
    normal, mask = _check_normal_mask(normal, mask)
    sigma = _check_sigma(sigma, normal)
    normal, mask = _contain_nonfinite(normal, mask)
    return clean_values(_jacobian_norm(smoothed_stack(normal, mask, sigma, truncate), mask))


def curvedness(
    normal: torch.Tensor,
    mask: torch.Tensor,
    sigma: float = DEFAULT_SIGMA,
    *,
    truncate: float = DEFAULT_TRUNCATE,
    backend: str = "auto",
) -> torch.Tensor:
    """Image-space curvedness ``L`` of a camera-space normal image.

    Args:
        normal: ``(B, 3, H, W)`` camera-space unit normals, 0 on background.
        mask: ``(B, 1, H, W)`` foreground coverage in ``[0, 1]``.
        sigma: Gaussian scale in pixels (> 0).
        truncate: kernel radius in units of sigma.
        backend: ``"auto"`` (the fastest available: the fused numba kernels of
            :mod:`torch_arelief._fast` for CPU float32/float64 tensors when numba is
            installed and nothing is tracing / exporting / compiling; the
            reference otherwise), ``"fast"`` (the numba kernels, or an error where
            they cannot run) or ``"reference"`` (kornia separable filters).
            Both give the same ``L`` up to float rounding for kernel radii up to
            ``_fast.FIR_MAX_RADIUS`` (sigma <= 4 at the default truncation) or
            images at most four radii wide; longer kernels take the fast path's
            half-resolution level, within ``_fast.TWO_LEVEL_ERROR_BOUND`` (5 %) of
            max L. On the fast path the gradient reaches ``normal`` and ``mask``
            but double backward is not supported.

    Returns:
        ``(B, 1, H, W)`` normal change per pixel, >= 0, exactly 0 on background.

    Example:
        >>> n = torch.zeros(1, 3, 16, 16); n[:, 2] = 1
        >>> curvedness(n, torch.ones(1, 1, 16, 16)).abs().max() < 1e-5
        tensor(True)
    """
    if backend not in ("auto", "fast", "reference"):
        raise ParameterError(f"backend: expected 'auto', 'fast' or 'reference', got {backend!r}")
    if backend == "reference":
        return curvedness_reference(normal, mask, sigma, truncate)
    from . import _fast

    normal, mask = _check_normal_mask(normal, mask)
    sigma = _check_sigma(sigma, normal)
    truncate = check_positive(truncate, "truncate")
    if backend == "fast":
        if not _fast.NUMBA_AVAILABLE:
            raise MissingDependencyError("numba", "fast", "curvedness(backend='fast')")
        if normal.device.type != "cpu" or normal.dtype not in (torch.float32, torch.float64):
            raise ParameterError(
                "backend: 'fast' expected CPU float32/float64 tensors, "
                f"got {normal.dtype} on {normal.device}; use backend='auto' or 'reference'"
            )
        return clean_values(_fast.curvedness_fast(normal, mask, sigma, truncate))
    if _fast.fast_applicable(normal, mask):
        # Finite normals far from unit length (1e30) can still overflow the squares: such
        # pixels count as background (L = 0), like non-finite ones.
        return clean_values(_fast.curvedness_fast(normal, mask, sigma, truncate))
    return curvedness_reference(normal, mask, sigma, truncate)


def _check_scale(scale: Any) -> float:
    scale = check_positive(scale, "scale")
    if scale < MIN_SCALE:
        # Below it 1 / scale overflows float32 and 0 / scale is NaN on flat pixels.
        raise ParameterError(f"scale: expected a number >= {MIN_SCALE:g} (normal change per pixel), got {scale:g}")
    return scale


def normalize_curvedness(lval: torch.Tensor, scale: float = DEFAULT_SCALE) -> torch.Tensor:
    """``L_n = tanh(L / scale)``: smooth, monotone, 0 at 0, into ``[0, 1)``; ``scale >= MIN_SCALE``."""
    scale = _check_scale(scale)
    return torch.tanh(lval / scale)


def auto_scale(
    normal: torch.Tensor, mask: torch.Tensor, sigma: float = DEFAULT_SIGMA, quantile: float = 0.5, factor: float = 2.0
) -> float:
    """A curvedness normalisation ``L0`` fitted to a view: ``factor`` times the ``quantile`` of ``L``.

    Detailed scans (armadillo, lucy) have a large ``L`` almost everywhere at
    the default ``L0``, which pushes ``S`` onto the rim of the disk; twice the
    median puts the median pixel at ``L_n = tanh(0.5) ~ 0.46``. Fit it once
    (for the first frame of an animation, say) and keep it: re-fitting every
    frame would bring back the temporal popping the descriptor avoids.
    """
    lval = curvedness(normal, mask, sigma)
    fg = lval[mask > 0.5]
    if fg.numel() == 0:
        return DEFAULT_SCALE
    return max(MIN_SCALE, factor * float(torch.quantile(fg.float(), quantile)))


def apparent_relief(
    normal: torch.Tensor,
    convexity: torch.Tensor,
    mask: torch.Tensor,
    sigma: float = DEFAULT_SIGMA,
    scale: float = DEFAULT_SCALE,
    *,
    truncate: float = DEFAULT_TRUNCATE,
    backend: str = "auto",
) -> torch.Tensor:
    """The Apparent Relief descriptor ``S = D * tanh(L / scale)``.

    Args:
        normal: ``(B, 3, H, W)`` camera-space unit normals, 0 on background.
        convexity: ``(B, 2, H, W)`` convexity direction ``D`` (unit or 0).
        mask: ``(B, 1, H, W)`` foreground coverage.
        sigma: Gaussian scale of the curvedness, in pixels.
        scale: curvedness ``L0`` that maps to ``tanh(1) ~ 0.76``.
        truncate, backend: as :func:`curvedness`. With ``"auto"`` (or ``"fast"``) and
            nothing needing a gradient, CPU float32/float64 inputs run as one fused
            numba pass (curvedness, ``tanh`` and the product with ``D``), equal to the
            composed ops up to float rounding.

    Returns:
        ``(B, 2, H, W)``: ``S`` in the unit disk, ``(k1, k2)`` order; 0 on background.

    Example:
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> apparent_relief(n, torch.zeros(1, 2, 8, 8), torch.ones(1, 1, 8, 8)).shape
        torch.Size([1, 2, 8, 8])
    """
    normal, mask = _check_normal_mask(normal, mask)
    b = check_shape(normal, ["B", "3", "H", "W"], "normal")
    check_shape(convexity, [str(b["B"]), "2", str(b["H"]), str(b["W"])], "convexity")
    check_float(convexity, "convexity")
    check_same_device(normal=normal, convexity=convexity)
    if backend in ("auto", "fast"):
        fused = _relief_fused(normal, convexity, mask, sigma, scale, truncate)
        if fused is not None:
            return fused
    lval = curvedness(normal, mask, sigma, truncate=truncate, backend=backend)
    ln = normalize_curvedness(lval, scale)
    # Non-finite D (also a float32 value that overflows the descriptor's dtype) counts as planar.
    conv = clean_values(convexity.to(ln.dtype))
    return conv * ln


def _relief_fused(
    normal: torch.Tensor, convexity: torch.Tensor, mask: torch.Tensor, sigma: float, scale: float, truncate: float
) -> torch.Tensor | None:
    """``S`` in one fused numba pass (:func:`torch_arelief._fast.relief_fused`), or ``None`` where it
    does not apply: a gradient is wanted (training takes the differentiable curvedness and torch
    ops), the tensors are not plain CPU float32/float64, numba is missing, or a trace/export runs."""
    from . import _fast

    if torch.is_grad_enabled() and (normal.requires_grad or convexity.requires_grad or mask.requires_grad):
        return None
    if not (_fast.fast_applicable(normal, mask) and type(convexity) is torch.Tensor
            and convexity.device.type == "cpu" and convexity.is_floating_point()):
        return None
    # the reference path's bounds, checked before the kernels run
    sigma = _check_sigma(sigma, normal)
    scale = _check_scale(scale)
    truncate = check_positive(truncate, "truncate")
    return _fast.relief_fused(normal, convexity, mask, sigma, scale, truncate)


def _unpack(inputs: tuple[Any, ...], names: tuple[str, ...]) -> tuple[torch.Tensor, ...]:
    """Accept ``(gbuffer,)`` or the tensors named in ``names``."""
    if len(inputs) == 1 and isinstance(inputs[0], GBuffer):
        g = inputs[0]
        return tuple(getattr(g, n) for n in names)
    if len(inputs) != len(names):
        raise DTypeError(
            f"expected a GBuffer or {len(names)} tensors ({', '.join(names)}), got {len(inputs)} arguments"
        )
    return inputs  # type: ignore[return-value]


class Curvedness(nn.Module):
    """Module twin of :func:`curvedness`.

    Shape:
        - Input: a :class:`GBuffer`, or ``normal (B, 3, H, W)`` and ``mask (B, 1, H, W)``.
        - Output: ``(B, 1, H, W)``.

    Example:
        >>> n = torch.zeros(2, 3, 8, 8); n[:, 2] = 1
        >>> Curvedness(sigma=1.0)(n, torch.ones(2, 1, 8, 8)).shape
        torch.Size([2, 1, 8, 8])
    """

    def __init__(self, sigma: float = DEFAULT_SIGMA, *, truncate: float = DEFAULT_TRUNCATE, backend: str = "auto") -> None:
        super().__init__()
        self.sigma = check_positive(sigma, "sigma")
        self.truncate = check_positive(truncate, "truncate")
        self.backend = backend

    def forward(self, *inputs: Any) -> torch.Tensor:
        normal, mask = _unpack(inputs, ("normal", "mask"))
        return curvedness(normal, mask, self.sigma, truncate=self.truncate, backend=self.backend)

    def extra_repr(self) -> str:
        return f"sigma={self.sigma}, truncate={self.truncate}, backend={self.backend!r}"


def _apparent_relief_option(cls: Any) -> Any:
    # Imported here, not at the top: torch_arelief.image imports this module's helpers lazily.
    from .image.option import convexity_option

    return convexity_option(cls)


@_apparent_relief_option
class ApparentRelief(nn.Module):
    """Module twin of :func:`apparent_relief`.

    ``convexity="auto" | "mesh" | "image"`` (or an :class:`~torch_arelief.image.ImageConvexity`)
    says where D comes from: the inputs' (``"mesh"``), the normal image's
    (:func:`~torch_arelief.image.image_convexity`; ``"image"``), or the inputs' when they
    carry one and the image's otherwise (``"auto"``); see :mod:`torch_arelief.image.option`.

    Shape:
        - Input: a :class:`GBuffer`, or ``normal (B, 3, H, W)``,
          ``convexity (B, 2, H, W)`` and ``mask (B, 1, H, W)``; with D from the image,
          ``normal`` and ``mask`` (and optionally ``depth=``).
        - Output: ``S (B, 2, H, W)``.

    Example:
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> ApparentRelief()(n, torch.zeros(1, 2, 8, 8), torch.ones(1, 1, 8, 8)).shape
        torch.Size([1, 2, 8, 8])
    """

    def __init__(
        self,
        sigma: float = DEFAULT_SIGMA,
        scale: float = DEFAULT_SCALE,
        *,
        truncate: float = DEFAULT_TRUNCATE,
        backend: str = "auto",
    ) -> None:
        super().__init__()
        self.sigma = check_positive(sigma, "sigma")
        self.scale = _check_scale(scale)
        self.truncate = check_positive(truncate, "truncate")
        self.backend = backend

    #: The G-buffer fields :meth:`forward` reads, in order.
    gbuffer_inputs = ("normal", "convexity", "mask")

    def forward(self, *inputs: Any) -> torch.Tensor:
        normal, convexity, mask = _unpack(inputs, ("normal", "convexity", "mask"))
        return apparent_relief(
            normal, convexity, mask, self.sigma, self.scale, truncate=self.truncate, backend=self.backend
        )

    def extra_repr(self) -> str:
        return f"sigma={self.sigma}, scale={self.scale}, backend={self.backend!r}"
