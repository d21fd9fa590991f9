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

from collections.abc import Mapping
from typing import Any

import kornia.filters as KF
import torch
from torch import nn

from . import _fast, defaults
from .checks import (
    MASS_EPS,
    MIN_SCALE,
    NORM_EPS,
    check_backend,
    check_normal_mask,
    check_pixels,
    check_positive,
    check_range,
    check_scale,
    check_sigma_for_image,
    clean_values,
    full_precision,
)
from .errors import MissingDependencyError, ParameterError
from .filters import gaussian_kernels1d
from .gbuffer import GBuffer, unpack
from .image.option import ConvexityLike, ConvexitySource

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
#: Gaussian kernels are truncated at ``ceil(DEFAULT_TRUNCATE * sigma)`` pixels.
DEFAULT_TRUNCATE = defaults.TRUNCATE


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
    m = smoothed[:, :1].clamp_min(MASS_EPS)
    n = smoothed[:, 1:] / m
    # normalized=True: the kernel is [-1/2, 0, 1/2] (exact on ramps)
    grad = KF.spatial_gradient(n, mode="diff", order=1, normalized=True)  # (B, 3, 2, H+2, W+2)
    grad = grad[..., 1:-1, 1:-1]
    sq = (grad * grad).sum(dim=(1, 2)).unsqueeze(1)
    eps2 = NORM_EPS * NORM_EPS
    lval = torch.where(sq > eps2, torch.sqrt(sq.clamp_min(eps2)), torch.zeros_like(sq))
    return lval * (mask > 0).to(lval.dtype)


def smoothed_stack(
    normal: torch.Tensor, mask: torch.Tensor, sigma: float = DEFAULT_SIGMA, truncate: float = DEFAULT_TRUNCATE
) -> torch.Tensor:
    """``[G * m, G * (m n)]`` on the image grown by one pixel: ``(B, 4, H + 2, W + 2)``."""
    g, _ = gaussian_kernels1d(sigma, truncate, device=normal.device, dtype=normal.dtype)
    x = torch.cat([mask, normal * mask], dim=1)  # (B, 4, H, W)
    x = torch.nn.functional.pad(x, (1, 1, 1, 1))
    return KF.filter2d_separable(x, g[None], g[None], border_type="constant", normalized=False)


def _reference(normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float) -> torch.Tensor:
    normal, mask = _contain_nonfinite(normal, mask)
    return clean_values(_jacobian_norm(smoothed_stack(normal, mask, sigma, truncate), mask))


@full_precision
def curvedness_reference(
    normal: torch.Tensor, mask: torch.Tensor, sigma: float = DEFAULT_SIGMA, truncate: float = DEFAULT_TRUNCATE
) -> torch.Tensor:
    """The reference curvedness: kornia's separable Gaussian and spatial gradient, as documented above.

    Kept as the ground truth every faster backend is tested against; it is also
    what exports to ONNX and what runs on CUDA.
    """
    normal, mask = check_normal_mask(normal, mask)
    return _reference(normal, mask, _check_sigma(sigma, normal), check_positive(truncate, "truncate"))


def _curvedness(normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float, backend: str) -> torch.Tensor:
    """:func:`curvedness` on checked inputs (the styles' internal path)."""
    if backend == "reference":
        return _reference(normal, mask, sigma, truncate)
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
    return _reference(normal, mask, sigma, truncate)


@full_precision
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
        ``(B, 1, H, W)`` normal change per pixel, >= 0, exactly 0 on background; computed in
        float32 for half-precision inputs and returned in their dtype (:func:`~torch_arelief.checks.full_precision`).

    Example:
        >>> n = torch.zeros(1, 3, 16, 16); n[:, 2] = 1
        >>> curvedness(n, torch.ones(1, 1, 16, 16)).abs().max() < 1e-5
        tensor(True)
    """
    backend = check_backend(backend)
    normal, mask = check_normal_mask(normal, mask)
    sigma = _check_sigma(sigma, normal)
    truncate = check_positive(truncate, "truncate")
    return _curvedness(normal, mask, sigma, truncate, backend)


def normalize_curvedness(lval: torch.Tensor, scale: float = DEFAULT_SCALE) -> torch.Tensor:
    """``L_n = tanh(L / scale)``: smooth, monotone, 0 at 0, into ``[0, 1)``; ``scale >= MIN_SCALE``."""
    return torch.tanh(lval / check_scale(scale))


def auto_scale(
    normal: torch.Tensor, mask: torch.Tensor, sigma: float = DEFAULT_SIGMA, quantile: float = 0.5, factor: float = 2.0
) -> float:
    """A curvedness normalisation ``L0`` fitted to a view: ``factor`` times the ``quantile`` of ``L``
    over the foreground pixels that are curved on screen (``L >= defaults.FLAT_CURVEDNESS``).

    Detailed scans (armadillo, lucy) have a large ``L`` almost everywhere at
    the default ``L0``, which pushes ``S`` onto the rim of the disk; twice the
    median puts the median pixel at ``L_n = tanh(0.5) ~ 0.46``. Flat pixels
    take no part: over a box or a CAD part whose planes cover half the view,
    the median would be float rounding (``L0`` at :data:`MIN_SCALE`), and every
    pixel within reach of an edge's filter tail would saturate, a band with a
    ragged inner border. A view with no curved pixel (a plane) keeps
    :data:`DEFAULT_SCALE`. Fit it once (for the first frame of an animation, say)
    and keep it: re-fitting every frame would bring back the temporal popping
    the descriptor avoids.

    Example:
        >>> n = torch.zeros(1, 3, 16, 16); n[:, 2] = 1  # a plane facing the camera
        >>> auto_scale(n, torch.ones(1, 1, 16, 16)) == DEFAULT_SCALE
        True
    """
    quantile = check_range(quantile, "quantile", 0.0, 1.0)
    factor = check_positive(factor, "factor")
    lval = curvedness(normal, mask, sigma)
    fg = lval[(mask > 0.5) & (lval >= defaults.FLAT_CURVEDNESS)]
    if fg.numel() == 0:
        return DEFAULT_SCALE
    return max(MIN_SCALE, factor * _quantile(fg.detach().double(), quantile))


def _quantile(values: torch.Tensor, q: float) -> float:
    """``torch.quantile(values, q)`` (the linear rule) of a 1-D tensor of any length: torch's refuses
    more than 2**24 values, which a batch of views reaches (64 at 512² fully covered)."""
    pos = (values.numel() - 1) * q
    lo = int(pos)
    hi = min(lo + 1, values.numel() - 1)
    v_lo = float(torch.kthvalue(values, lo + 1).values)
    v_hi = float(torch.kthvalue(values, hi + 1).values) if hi != lo else v_lo
    return v_lo + (v_hi - v_lo) * (pos - lo)


def _apparent_relief(
    normal: torch.Tensor,
    convexity: torch.Tensor,
    mask: torch.Tensor,
    sigma: float,
    scale: float,
    truncate: float,
    backend: str,
) -> torch.Tensor:
    """:func:`apparent_relief` on checked inputs (the styles' internal path)."""
    if backend != "reference" and not (
        torch.is_grad_enabled() and (normal.requires_grad or convexity.requires_grad or mask.requires_grad)
    ):
        # inference on CPU float32/float64: one fused numba pass (curvedness, tanh, the product with D)
        if _fast.fast_applicable(normal, mask) and type(convexity) is torch.Tensor and convexity.device.type == "cpu":
            return _fast.relief_fused(normal, convexity, mask, sigma, scale, truncate)
    ln = torch.tanh(_curvedness(normal, mask, sigma, truncate, backend) / scale)
    # Non-finite D (also a float32 value that overflows the descriptor's dtype) counts as planar.
    return clean_values(convexity.to(ln.dtype)) * ln


@full_precision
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
    backend = check_backend(backend)
    check_pixels(normal=normal, convexity=convexity, mask=mask)
    normal, mask = check_normal_mask(normal, mask)
    return _apparent_relief(
        normal,
        convexity,
        mask,
        _check_sigma(sigma, normal),
        check_scale(scale),
        check_positive(truncate, "truncate"),
        backend,
    )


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

    #: The G-buffer fields :meth:`forward` reads, in order.
    gbuffer_inputs = ("normal", "mask")

    def __init__(
        self, sigma: float = DEFAULT_SIGMA, *, truncate: float = DEFAULT_TRUNCATE, backend: str = "auto"
    ) -> None:
        super().__init__()
        self.sigma = check_positive(sigma, "sigma")
        self.truncate = check_positive(truncate, "truncate")
        self.backend = check_backend(backend)

    def forward(self, *inputs: GBuffer | torch.Tensor) -> torch.Tensor:
        normal, mask = unpack(inputs, self.gbuffer_inputs)
        return curvedness(normal, mask, self.sigma, truncate=self.truncate, backend=self.backend)

    def extra_repr(self) -> str:
        return f"sigma={self.sigma}, truncate={self.truncate}, backend={self.backend!r}"


class ApparentRelief(nn.Module):
    """Module twin of :func:`apparent_relief`.

    Args:
        sigma, scale, truncate, backend: as :func:`apparent_relief`.
        convexity: where D comes from (a :class:`~torch_arelief.image.option.ConvexitySource`,
            held as the ``convexity`` submodule): the inputs' (``"mesh"``), the normal image's
            (:func:`~torch_arelief.image.image_convexity`; ``"image"``, or an
            :class:`~torch_arelief.image.ImageConvexity`), or the inputs' when they carry one
            and the image's otherwise (``"auto"``, the default).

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

    #: The G-buffer fields :meth:`forward` reads, in order.
    gbuffer_inputs = ("normal", "convexity", "mask")

    def __init__(
        self,
        sigma: float = DEFAULT_SIGMA,
        scale: float = DEFAULT_SCALE,
        *,
        truncate: float = DEFAULT_TRUNCATE,
        backend: str = "auto",
        convexity: ConvexityLike = "auto",
    ) -> None:
        super().__init__()
        self.sigma = check_positive(sigma, "sigma")
        self.scale = check_scale(scale)
        self.truncate = check_positive(truncate, "truncate")
        self.backend = check_backend(backend)
        self.convexity = ConvexitySource(convexity)

    @property
    def convexity_source(self) -> str:
        """``"auto"``, ``"mesh"`` or ``"image"``: the mode of the ``convexity`` submodule."""
        return self.convexity.mode

    def forward(self, *inputs: GBuffer | torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        return self._run(inputs, depth)

    @full_precision
    def _run(self, inputs: tuple[Any, ...], depth: torch.Tensor | None) -> torch.Tensor:
        # the image convexity, too, in float32 for half-precision inputs (the precision policy)
        return self.forward_fields(self.convexity.resolve(inputs, self.gbuffer_inputs, depth, "ApparentRelief"))

    def forward_fields(self, fields: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """``S`` of named tensors with D resolved (``normal``, ``convexity``, ``mask``)."""
        return apparent_relief(
            fields["normal"],
            fields["convexity"],
            fields["mask"],
            self.sigma,
            self.scale,
            truncate=self.truncate,
            backend=self.backend,
        )

    def extra_repr(self) -> str:
        return f"sigma={self.sigma}, scale={self.scale}, backend={self.backend!r}"
