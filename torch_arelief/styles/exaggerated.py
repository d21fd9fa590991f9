"""ARM-controlled exaggerated shading (Rusinkiewicz, Burns, DeCarlo, SIGGRAPH 2006; the paper's Fig. 2c).

Given unit normals at scales ``n_0`` (finest) ... ``n_b`` (base coat), a light
``l`` and the relief value ``r >= 0`` per pixel:

    l_{i+1} = normalize(l - n_{i+1} (n_{i+1} . l))      light in the tangent plane of the next coarser scale
    c_i     = clamp(a * n_i . l_{i+1}, -1, 1)           i = 0 .. b - 1
    k_i     = sigma_i^lambda / sum_j sigma_j^lambda     i = 0 .. b
    E       = 1/2 + 1/2 (k_b n_b . l + r sum_{i<b} k_i c_i) / (k_b + r sum_{i<b} k_i)
    out     = ambient + (1 - ambient) * E

``c_i`` shades each scale's detail *relative to* the next coarser surface, so
it measures how much scale ``i`` bends towards or away from a light that
grazes the coarser surface; the contrast ``a`` saturates it.

The relief value **selects** the detail terms rather than scaling them down:
the weights are renormalised over the terms that are present (the base coat
with weight ``k_b``, the details with ``r k_i``), so

- ``r = 0`` gives the conventional shading of the base coat at full contrast,
  the half-Lambert ``1/2 + 1/2 n_b . l`` (not the grey ``1/2 + 1/2 k_b n_b . l``
  a plain scaling of the details leaves, which flattened the unselected
  regions of Fig. 2c);
- ``r = 1`` gives Rusinkiewicz et al.'s exaggerated shading exactly (the
  weights sum to 1): ``1/2 + 1/2 (k_b n_b . l + sum k_i c_i)``;
- values in between blend continuously (the result is a rational function of
  ``r`` with a positive denominator), and ``r > 1`` hands the details more of
  the weight (towards ``1/2 + 1/2 sum k_i c_i / sum k_i``). ``r`` is clamped to
  ``>= 0``, where the denominator stays ``>= k_b > 0``.

``E`` is a convex combination of terms in ``[-1, 1]`` mapped to ``[0, 1]``, so
the ambient term lifts the shadows without clipping: it enters as a floor,
``out`` in ``[ambient, 1]``. An ARM that is 1 on convex and 0 elsewhere
exaggerates only convex features and shades the rest conventionally.

Special cases (pinned by the tests):

- ``b = 0`` (only the base coat, 3 channels): ``k_0 = 1`` and the result is the
  half-Lambert ``1/2 + 1/2 n . l`` (with ``ambient = 0``), whatever ``a`` and ``r``.
- All scales equal (a surface without detail, e.g. a sphere's own normals):
  ``l_{i+1}`` is orthogonal to ``n_{i+1} = n_i``, so every ``c_i = 0``: ``r``
  adds no detail whatever its value; it only moves the weight between the
  base coat and the (null) details, ``E = 1/2 + 1/2 n_b . l k_b / (k_b + r
  sum_{i<b} k_i)``: the full half-Lambert at ``r = 0``, Rusinkiewicz's
  ``1/2 + 1/2 k_b n_b . l`` at ``r = 1``.

Defaults: ``a = 30`` and ``lambda = -0.5`` over ``b = 4`` scales, with the
smoothing scales of :mod:`torch_arelief.geometry.smoothing` (``sigma_0`` = 2
mean edge lengths in object space, 3 pixels in image space). Measured with
``examples/fidelity.py`` at 512² (default light, ``L0`` fitted; foreground 5-95 %
spread) on the armadillo, bunny, lucy, spot and fandisk in their front views and
the armadillo, bunny and lucy from behind: exaggerated everywhere 0.78-0.86
(Lambert 0.69-0.87; the old ``a = 10``, ``sigma_0`` = 1 edge gave 0.39-0.68 on the
armadillo, lucy and bunny under the light of ``examples/fig2.py``), and
with the relief ARM 0.71-0.82, above the half-Lambert's 0.44-0.63 on every view.
"""
from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import nn

from ..checks import MAX_NUM_SCALES, _as_float, check_int, check_positive, check_range
from ..compose import Background, check_background, composite
from ..errors import ParameterError, ShapeError
from ..relief import DEFAULT_SCALE, DEFAULT_SIGMA
from ..geometry.smoothing import DEFAULT_IMAGE_SIGMA0, DEFAULT_NUM_SCALES, image_space_smoothed_normals
from ..image.option import convexity_option
from .lambert import (
    DEFAULT_LIGHT, ARMLike, LightLike, _check_inputs, _light_buffer, _tracing, as_arm, light_tensor,
    relief_from_tensors, _unpack,
)

__all__ = [
    "exaggerated_shading",
    "ExaggeratedShading",
    "scale_weights",
    "DEFAULT_CONTRAST",
    "DEFAULT_LAMBDA",
]

#: Default contrast ``a`` (measured on the shared meshes: 10 left the detail terms unsaturated, a grey
#: picture; 20 still did on the back of the armadillo, spread 0.70).
DEFAULT_CONTRAST = 30.0
#: Default ``lambda`` of ``k_i ∝ sigma_i^lambda``: negative favours finer scales.
DEFAULT_LAMBDA = -0.5

# Keeps normalize() finite (and differentiable) where a vector vanishes, e.g. the
# light projected on a tangent plane it is orthogonal to.
_EPS = 1e-6
_SOURCES = ("gbuffer", "image")


def _safe_normalize(x: torch.Tensor, dim: int) -> torch.Tensor:
    # clamp, not `+ eps^2`: ONNX graph optimisation folds away tiny additive constants,
    # which turned 0/0 on background pixels into NaN in onnxruntime.
    return x * torch.rsqrt((x * x).sum(dim=dim, keepdim=True).clamp_min(_EPS * _EPS))


def scale_weights(
    num_scales: int,
    lam: float = DEFAULT_LAMBDA,
    sigmas: Sequence[float] | torch.Tensor | None = None,
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """``(b + 1,)`` weights ``k_i = sigma_i^lambda / sum_j sigma_j^lambda``.

    ``sigmas=None`` means ``sigma_i = sqrt(2)^i`` (only their ratios matter, and
    both smoothing variants grow by ``sqrt(2)``).

    Example:
        >>> scale_weights(2, lam=0.0).tolist()
        [0.3333333432674408, 0.3333333432674408, 0.3333333432674408]
    """
    b = check_int(num_scales, "num_scales", 0)
    lam = _as_float(lam, "lam")
    if sigmas is None:
        s = torch.sqrt(torch.tensor(2.0, dtype=torch.float64)) ** torch.arange(b + 1, dtype=torch.float64)
    else:
        s = torch.as_tensor(
            sigmas.detach().cpu() if isinstance(sigmas, torch.Tensor) else sigmas, dtype=torch.float64
        ).flatten()
        if s.numel() != b + 1:
            raise ShapeError(f"sigmas: expected {b + 1} values (one per scale), got {s.numel()}")
        if not bool((torch.isfinite(s) & (s > 0)).all()):
            raise ParameterError(f"sigmas: expected finite values > 0, got {s.tolist()}")
    # softmax of lam * log(sigma) is sigma^lam / sum sigma^lam without its overflow for large |lam|.
    k = torch.softmax(lam * torch.log(s), dim=0)
    return k.to(device=device, dtype=dtype)


def exaggerated_shading(
    smoothed_normals: torch.Tensor,
    mask: torch.Tensor,
    relief: torch.Tensor | None = None,
    light: LightLike = DEFAULT_LIGHT,
    *,
    contrast: float = DEFAULT_CONTRAST,
    lam: float = DEFAULT_LAMBDA,
    ambient: float = 0.0,
    sigmas: Sequence[float] | torch.Tensor | None = None,
    background: Background = 1.0,
) -> torch.Tensor:
    """Exaggerated shading with the detail terms scaled per pixel by ``r`` (module docstring).

    Args:
        smoothed_normals: ``(B, 3 (b + 1), H, W)`` camera-space normals, finest
            first (channels ``3i .. 3i + 2`` are ``n_i``); renormalised here (the
            rasterizer's interpolation shortens them); 0 on background. ``b >= 0``.
        mask: ``(B, 1, H, W)`` foreground coverage.
        relief: ``(B, 1, H, W)`` relief value ``r``, clamped to ``>= 0`` (``r > 1``
            exaggerates more); ``None`` means ``r = 1`` (plain exaggerated shading).
            ``r = 0`` is the base coat's half-Lambert at full contrast. NaN/inf pixels (here or in the normals) are background.
        light: camera-space direction towards the light.
        contrast: ``a > 0``.
        lam: exponent ``lambda`` of the scale weights.
        ambient: floor in ``[0, 1]``.
        sigmas: the ``b + 1`` smoothing scales for the weights (any unit); default
            ``sqrt(2)^i``.
        background: see :func:`~torch_arelief.composite`.

    Returns:
        ``(B, 1, H, W)`` (``(B, 2, H, W)`` with the mask when ``background is None``).

    Raises:
        ShapeError: a channel count that is not a positive multiple of 3, or
            ``sigmas`` of the wrong length. ParameterError: ``contrast <= 0``,
            ``ambient`` outside ``[0, 1]``, non-positive sigmas.

    Example:
        >>> n = torch.zeros(1, 9, 4, 4); n[:, 2::3] = 1
        >>> exaggerated_shading(n, torch.ones(1, 1, 4, 4), light=(0, 0, 1)).shape
        torch.Size([1, 1, 4, 4])
    """
    normals, mask, relief = _check_inputs(smoothed_normals, mask, relief, normal_name="smoothed_normals", channels="C")
    channels = int(normals.shape[1])
    if channels < 3 or channels % 3 != 0:
        raise ShapeError(
            f"smoothed_normals: expected 3 (b + 1) channels (a positive multiple of 3), got {channels}"
        )
    b = channels // 3 - 1
    a = check_positive(contrast, "contrast")
    ambient = check_range(ambient, "ambient", 0.0, 1.0)
    k = scale_weights(b, lam, sigmas, device=normals.device, dtype=normals.dtype)
    bsz, _, h, w = normals.shape
    n = _safe_normalize(normals.reshape(bsz, b + 1, 3, h, w), dim=2)
    l = light_tensor(light, normals.device, normals.dtype, batch=bsz).unsqueeze(1)  # (B | 1, 1, 3, 1, 1)
    base = (n[:, b] * l[:, 0]).sum(dim=1, keepdim=True)
    total = base
    if b > 0:
        coarse = n[:, 1:]
        lp = _safe_normalize(l - coarse * (coarse * l).sum(dim=2, keepdim=True), dim=2)
        c = (a * (n[:, :b] * lp).sum(dim=2)).clamp(-1.0, 1.0)  # (B, b, H, W)
        detail = (c * k[:b].view(1, b, 1, 1)).sum(dim=1, keepdim=True)
        kd = k[:b].sum()
        if relief is None:  # r = 1: the weights already sum to 1
            total = k[b] * base + detail
        else:
            # renormalised over the terms present: r selects the details, it does not dim the base coat
            rr = relief.clamp_min(0.0)
            total = (k[b] * base + rr * detail) / (k[b] + rr * kd)
    # a convex combination of terms in [-1, 1]; the clamp only guards rounding at huge r
    image = ambient + (1.0 - ambient) * (0.5 + 0.5 * total).clamp(0.0, 1.0)
    return composite(image, mask, background)


@convexity_option
class ExaggeratedShading(nn.Module):
    """The full ARM-controlled exaggerated-shading pipeline on a G-buffer.

    ``r = ARM(S)`` scales the detail terms of :func:`exaggerated_shading`.

    Args:
        arm: an :class:`~torch_arelief.ARM`, a preset name (1 channel), or ``None``
            for ``r = 1`` everywhere (plain exaggerated shading).
        num_scales: ``b >= 0``; the smoothed normals must have ``3 (b + 1)`` channels.
        contrast, lam, ambient: see :func:`exaggerated_shading`.
        sigma, scale: the descriptor's curvedness scale (pixels) and ``L0``.
        light: default light (overridable per call).
        source: ``"gbuffer"`` reads ``gbuffer.extras["smoothed_normals"]`` (object
            space, from the rasterizer); ``"image"`` smooths ``gbuffer.normal`` in
            image space (:func:`~torch_arelief.geometry.smoothing.image_space_smoothed_normals`).
        sigma0: the finest image-space scale in pixels (``source="image"`` only);
            default ``DEFAULT_IMAGE_SIGMA0`` (3 px, chosen at 512²: scale it with the image).
        background: see :func:`~torch_arelief.composite`.

    Shape:
        - Input: a :class:`~torch_arelief.GBuffer` (with ``extras["smoothed_normals"]``
          for ``source="gbuffer"``), or the tensors named by :attr:`gbuffer_inputs`
          in that order; optionally ``light=`` and ``arm=`` (a texture for this call).
        - Output: ``(B, 1, H, W)`` (``(B, 2, H, W)`` with ``background=None``).

    Example:
        >>> from torch_arelief import GBuffer
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> ExaggeratedShading(num_scales=2, source="image")(GBuffer.from_tensors(n)).shape
        torch.Size([1, 1, 8, 8])
    """

    light: torch.Tensor
    style_name = "exaggerated"

    def __init__(
        self,
        arm: ARMLike | None = "relief",
        num_scales: int = DEFAULT_NUM_SCALES,
        contrast: float = DEFAULT_CONTRAST,
        lam: float = DEFAULT_LAMBDA,
        ambient: float = 0.0,
        sigma: float = DEFAULT_SIGMA,
        scale: float = DEFAULT_SCALE,
        light: LightLike = DEFAULT_LIGHT,
        source: str = "gbuffer",
        *,
        sigma0: float = DEFAULT_IMAGE_SIGMA0,
        background: Background = 1.0,
    ) -> None:
        super().__init__()
        self.arm = None if arm is None else as_arm(arm)
        self.num_scales = check_int(num_scales, "num_scales", 0, MAX_NUM_SCALES)
        self.contrast = check_positive(contrast, "contrast")
        self.lam = _as_float(lam, "lam")
        self.ambient = check_range(ambient, "ambient", 0.0, 1.0)
        self.sigma = check_positive(sigma, "sigma")
        self.scale = check_positive(scale, "scale")
        self.register_buffer("light", _light_buffer(light))
        if source not in _SOURCES:
            raise ParameterError(f"source: expected one of {', '.join(_SOURCES)}, got {source!r}")
        self.source = source
        self.sigma0 = check_positive(sigma0, "sigma0")
        self.background = check_background(background)

    @property
    def gbuffer_inputs(self) -> tuple[str, ...]:
        """The G-buffer fields :meth:`forward` reads, in order (used by the ONNX export)."""
        names = ("normal", "convexity", "mask") if self.arm is not None else ("normal", "mask")
        return names + (("smoothed_normals",) if self.source == "gbuffer" else ())

    def forward(self, *inputs: Any, light: LightLike | None = None, arm: torch.Tensor | None = None) -> torch.Tensor:
        fields = dict(zip(self.gbuffer_inputs, _unpack(inputs, self.gbuffer_inputs)))
        normal, mask = fields["normal"], fields["mask"]
        if self.source == "image":
            normal, mask, _ = _check_inputs(normal, mask)  # the non-finite policy before smoothing
            sn = image_space_smoothed_normals(normal, mask, self.num_scales, self.sigma0)
        else:
            sn = fields["smoothed_normals"]
            expected = 3 * (self.num_scales + 1)
            if not _tracing() and sn.shape[1] != expected:
                raise ShapeError(
                    f"smoothed_normals: expected {expected} channels for num_scales={self.num_scales}, "
                    f"got {sn.shape[1]}"
                )
        r = None
        if self.arm is not None:
            r = relief_from_tensors(
                normal, fields["convexity"], mask, self.arm if arm is None else arm, self.sigma, self.scale
            )
        return exaggerated_shading(
            sn, mask, r, self.light if light is None else light,
            contrast=self.contrast, lam=self.lam, ambient=self.ambient, background=self.background,
        )

    def extra_repr(self) -> str:
        return (
            f"num_scales={self.num_scales}, contrast={self.contrast}, lam={self.lam}, ambient={self.ambient}, "
            f"source={self.source!r}"
        )
