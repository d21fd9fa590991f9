"""ARM-controlled exaggerated shading (Rusinkiewicz, Burns, DeCarlo, SIGGRAPH 2006; the paper's Fig. 2c).

Given unit normals at scales ``n_0`` (finest) ... ``n_b`` (base coat), a light
``l`` and the relief value ``r >= 0`` per pixel:

    l_{i+1} = normalize(l - n_{i+1} (n_{i+1} . l))      light in the tangent plane of the next coarser scale
    c_i     = clamp(a * n_i . l_{i+1}, -1, 1)           i = 0 .. b - 1
    k_i     = sigma_i^lambda / sum_j sigma_j^lambda     i = 0 .. b
    E       = 1/2 + 1/2 clamp(n_b . l + r sum_{i<b} k_i c_i, -1, 1)
    out     = ambient + (1 - ambient) * E

``c_i`` shades each scale's detail *relative to* the next coarser surface, so
it measures how much scale ``i`` bends towards or away from a light that
grazes the coarser surface; the contrast ``a`` saturates it.

The relief value **adds** the detail terms to the conventional shading of the
base coat, the half-Lambert ``1/2 + 1/2 n_b . l`` at full contrast:

- ``r = 0`` (and every surface without detail, whatever ``r``) is the half-Lambert;
- ``r = 1`` adds Rusinkiewicz et al.'s detail terms with their weights ``k_i``;
  ``r > 1`` exaggerates more; ``r`` is clamped to ``>= 0``;
- ``E`` is continuous and piecewise linear in ``r``, with ``|dE/dr| <= 1/2 sum_{i<b} k_i < 1/2``,
  and the outer clamp is continuous: where ``r`` changes across the image, the picture changes
  by the detail it adds and no more.

Why not Rusinkiewicz's own sum ``1/2 + 1/2 (k_b n_b . l + sum k_i c_i)`` at ``r = 1``: it
gives the base coat the weight ``k_b`` (0.14 at the defaults), so with the relief ARM the
selected regions took a compressed, mid-grey base coat while the unselected ones kept the
half-Lambert: a brightness jump of up to ``(1 - k_b) / 2 = 0.43`` wherever ``r`` crossed from 0
to 1, even on a surface without detail. Measured at 512² on the bunny, those seams made 12x
Lambert's hard steps (neighbour differences above 0.2; ``docs/notes/2026-12-22-look-quality.md``);
this sum makes 4.4x (what is left is ``r`` switching within a few pixels times saturated detail),
and on the armadillo 2.5x becomes 1.2x, on lucy 1.05x becomes 0.6x.

The module reads ``r`` at the screen scale (``smooth_relief=True``, the default): the relief
value smoothed by :func:`~torch_arelief.styles.relief_filter.smooth_relief` (a 1.5-pixel
Gaussian over the foreground). ``D`` turns within a pixel where a principal curvature changes
sign, so ``r = ARM(S)`` switches in a step that the detail term turns into a seam; smoothed,
the switch spreads over a few pixels and the hard steps fall to 0.33x Lambert's on the bunny,
0.20x on the armadillo and 0.13x on lucy (same measurement). The function
:func:`exaggerated_shading` takes ``r`` as given. ``E`` is
the clamp of the base coat plus bounded detail, so ``out`` lies in ``[ambient, 1]``. An ARM that is
1 on convex and 0 elsewhere exaggerates only convex features and shades the rest conventionally.

Special cases (pinned by the tests):

- ``b = 0`` (only the base coat, 3 channels): the result is the half-Lambert
  ``1/2 + 1/2 n . l`` (with ``ambient = 0``), whatever ``a`` and ``r``.
- All scales equal (a surface without detail, e.g. a sphere's own normals):
  ``l_{i+1}`` is orthogonal to ``n_{i+1} = n_i``, so every ``c_i = 0``: the
  half-Lambert whatever ``r``.

Defaults: ``a = 30`` and ``lambda = -0.5`` over ``b = 4`` scales, with the
smoothing scales of :mod:`torch_arelief.geometry.smoothing` (``sigma_0`` = 2
mean edge lengths in object space, 3 pixels in image space). Measured with
``examples/fidelity.py`` at 512² (default light, ``L0`` fitted; foreground 5-95 %
spread) on the armadillo, bunny, lucy, spot and fandisk in their front views and
the armadillo, bunny and lucy from behind: exaggerated everywhere 0.78-0.86
(Lambert 0.69-0.87; the old ``a = 10``, ``sigma_0`` = 1 edge gave 0.39-0.68 on the
armadillo, lucy and bunny under the light of ``examples/fig2.py``), and
with the relief ARM 0.71-0.82, above the half-Lambert's 0.44-0.63 on every view: those figures
are of Rusinkiewicz's own sum, before issue #25. With the sum above (front views at 512², the same
``L0``): everywhere 0.71-0.73 and with the relief ARM 0.63-0.70 on the bunny, armadillo and lucy
(``docs/notes/2026-12-22-look-quality.md``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from .. import _onnx_graph as og
from ..checks import (
    DIRECTION_EPS,
    MAX_NUM_SCALES,
    _as_float,
    check_bool,
    check_choice,
    check_int,
    check_positive,
    check_range,
    full_precision,
    tracing,
)
from ..compose import Background, composite
from ..errors import ParameterError, ShapeError
from ..geometry.smoothing import DEFAULT_IMAGE_SIGMA0, DEFAULT_NUM_SCALES, image_space_smoothed_normals
from ..image.option import ConvexityLike
from ..relief import DEFAULT_SCALE, DEFAULT_SIGMA, DEFAULT_TRUNCATE
from .base import DEFAULT_LIGHT, ARMLike, LightLike, StyleBase, check_style_pixels, light_tensor
from .relief_filter import smooth_relief as _smooth_relief
from .relief_filter import smooth_relief_onnx

__all__ = [
    "exaggerated_shading",
    "exaggerated_terms",
    "ExaggeratedShading",
    "exaggerated_onnx",
    "scale_weights",
    "DEFAULT_CONTRAST",
    "DEFAULT_LAMBDA",
]

#: Default contrast ``a`` (measured on the shared meshes: 10 left the detail terms unsaturated, a grey
#: picture; 20 still did on the back of the armadillo, spread 0.70).
DEFAULT_CONTRAST = 30.0
#: Default ``lambda`` of ``k_i ∝ sigma_i^lambda``: negative favours finer scales.
DEFAULT_LAMBDA = -0.5

#: Where :class:`ExaggeratedShading` takes its smoothed normals: the G-buffer's
#: ``extras["smoothed_normals"]`` (object space) or the normal image smoothed in image space.
SOURCES = ("gbuffer", "image")


def _safe_normalize(x: torch.Tensor, dim: int) -> torch.Tensor:
    # Keeps normalize() finite (and differentiable) where a vector vanishes, e.g. the light projected
    # on a tangent plane it is orthogonal to. clamp, not `+ eps^2`: ONNX graph optimisation folds away
    # tiny additive constants, which turned 0/0 on background pixels into NaN in onnxruntime.
    return x * torch.rsqrt((x * x).sum(dim=dim, keepdim=True).clamp_min(DIRECTION_EPS * DIRECTION_EPS))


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


@full_precision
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
            ``r = 0`` is the base coat's half-Lambert. NaN/inf pixels (here or in the normals) are background.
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
    normals, mask, relief = check_style_pixels(smoothed_normals, mask, relief, normal_name="smoothed_normals")
    b = int(normals.shape[1]) // 3 - 1
    a = check_positive(contrast, "contrast")
    ambient = check_range(ambient, "ambient", 0.0, 1.0)
    k = scale_weights(b, lam, sigmas, device=normals.device, dtype=normals.dtype)
    l = light_tensor(light, normals.device, normals.dtype, batch=normals.shape[0])
    return _exaggerated(normals, mask, relief, l, a, k, ambient, background)


def exaggerated_terms(
    smoothed_normals: torch.Tensor, light: torch.Tensor, contrast: float, k: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The two terms of exaggerated shading, ``base = n_b . l`` and ``detail = sum_{i<b} k_i c_i``,
    each ``(B, 1, H, W)``, from checked smoothed normals, a unit ``(B | 1, 3, 1, 1)`` light and the
    weights ``k`` (:func:`scale_weights`). ``E = 1/2 + 1/2 clamp(base + r detail, -1, 1)``
    (:func:`exaggerated_shading`); the studio's page finishes that sum per stroke."""
    bsz, ch, h, w = smoothed_normals.shape
    b = ch // 3 - 1
    n = _safe_normalize(smoothed_normals.reshape(bsz, b + 1, 3, h, w), dim=2)
    l = light.unsqueeze(1)  # (B | 1, 1, 3, 1, 1)
    base = (n[:, b] * l[:, 0]).sum(dim=1, keepdim=True)
    if b == 0:
        return base, torch.zeros_like(base)
    coarse = n[:, 1:]
    lp = _safe_normalize(l - coarse * (coarse * l).sum(dim=2, keepdim=True), dim=2)
    c = (contrast * (n[:, :b] * lp).sum(dim=2)).clamp(-1.0, 1.0)  # (B, b, H, W)
    return base, (c * k[:b].view(1, b, 1, 1)).sum(dim=1, keepdim=True)


def _exaggerated(
    normals: torch.Tensor,
    mask: torch.Tensor,
    relief: torch.Tensor | None,
    l: torch.Tensor,
    contrast: float,
    k: torch.Tensor,
    ambient: float,
    background: Background,
) -> torch.Tensor:
    """:func:`exaggerated_shading` on checked inputs, a unit light and the scale weights."""
    base, detail = exaggerated_terms(normals, l, contrast, k)
    # the detail added to the conventional base coat: continuous in r, no re-weighting of the base
    total = base + (detail if relief is None else relief.clamp_min(0.0) * detail)
    image = ambient + (1.0 - ambient) * (0.5 + 0.5 * total.clamp(-1.0, 1.0))
    return composite(image, mask, background)


class ExaggeratedShading(StyleBase):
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
        convexity, mode: see :class:`~torch_arelief.styles.base.StyleBase` (``convexity`` only
            matters with an ARM: without one no D is read).
        smooth_relief: read ``r`` at the screen scale (module docstring; ``False``: the raw
            ``ARM(S)`` per pixel, as before 0.2.0).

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
        convexity: ConvexityLike = "auto",
        mode: str = "bilinear",
        truncate: float = DEFAULT_TRUNCATE,
        backend: str = "auto",
        outline: float | None = None,
        outline_colour: float | Sequence[float] | None = None,
        smooth_relief: bool = True,
    ) -> None:
        super().__init__(
            arm=arm,
            light=light,
            background=background,
            sigma=sigma,
            scale=scale,
            convexity=convexity,
            mode=mode,
            truncate=truncate,
            backend=backend,
            outline=outline,
            outline_colour=outline_colour,
        )
        self.num_scales = check_int(num_scales, "num_scales", 0, MAX_NUM_SCALES)
        self.contrast = check_positive(contrast, "contrast")
        self.lam = _as_float(lam, "lam")
        self.ambient = check_range(ambient, "ambient", 0.0, 1.0)
        self.source = check_choice(source, "source", SOURCES)
        self.sigma0 = check_positive(sigma0, "sigma0")
        self.smooth_relief = check_bool(smooth_relief, "smooth_relief")

    @property
    def gbuffer_inputs(self) -> tuple[str, ...]:  # type: ignore[override]
        """The G-buffer fields :meth:`forward` reads, in order (used by the ONNX export)."""
        names = ("normal", "convexity", "mask") if self.arm is not None else ("normal", "mask")
        return names + (("smoothed_normals",) if self.source == "gbuffer" else ())

    def shade_relief(
        self, fields: dict[str, torch.Tensor], relief: torch.Tensor | None, light: LightLike
    ) -> torch.Tensor:
        normal, mask = fields["normal"], fields["mask"]
        if self.source == "image":
            sn = image_space_smoothed_normals(normal, mask, self.num_scales, self.sigma0)
        else:
            sn = fields["smoothed_normals"]
            expected = 3 * (self.num_scales + 1)
            if not tracing() and sn.shape[1] != expected:
                raise ShapeError(
                    f"smoothed_normals: expected {expected} channels for num_scales={self.num_scales}, "
                    f"got {sn.shape[1]}"
                )
            sn, mask = check_style_pixels(sn, mask, normal_name="smoothed_normals")[:2]
        if relief is not None and relief.shape[1] != 1:
            raise ShapeError(
                f"relief: expected shape (B, 1, H, W), got {tuple(relief.shape)} (a {relief.shape[1]}-channel ARM)"
            )
        if relief is not None and self.smooth_relief:
            relief = _smooth_relief(relief.clamp_min(0.0), mask)  # r at the screen scale (styles.relief_filter)
        k = scale_weights(self.num_scales, self.lam, device=sn.device, dtype=sn.dtype)
        return _exaggerated(
            sn, mask, relief, self.light_for(light, sn), self.contrast, k, self.ambient, self.background
        )

    def extra_repr(self) -> str:
        return (
            f"num_scales={self.num_scales}, contrast={self.contrast}, lam={self.lam}, ambient={self.ambient}, "
            f"source={self.source!r}, smooth_relief={self.smooth_relief}"
        )


def exaggerated_onnx(
    g: og.Graph, m: ExaggeratedShading, inputs: dict[str, str], light: str | None, arm: str | None
) -> str:
    """The runtime-shaped ONNX graph of :class:`ExaggeratedShading`."""
    b = int(m.num_scales)
    if m.source == "image":
        scales = og.image_smoothed(g, inputs["normal"], inputs["mask"], b, m.sigma0, DEFAULT_TRUNCATE)
    else:
        scales = g.split(inputs["smoothed_normals"], [3] * (b + 1), axis=1) if b > 0 else [inputs["smoothed_normals"]]
    eps2 = DIRECTION_EPS * DIRECTION_EPS
    # n_s = x_s r_s with r_s = rsqrt(max(|x_s|^2, eps^2)) is never written out: every use of n_s is
    # linear in it (n.l, n (n.l), n_i . proj), so the one-channel r_s scales the one-channel results
    inv = [og.rsqrt_norm(g, x, eps2) for x in scales]
    lt = og.light_scalars(g, m, light)
    k = scale_weights(b, m.lam).double().tolist()
    ndl = {b: g.op("Mul", [og.n_dot_l(g, scales[b], lt), inv[b]])}
    total = ndl[b]
    if b > 0:
        lw = og.light_weight(g, lt)
        detail = None
        for i in range(b):
            j = i + 1  # the coarser scale
            if j not in ndl:
                ndl[j] = g.op("Mul", [og.n_dot_l(g, scales[j], lt), inv[j]])
            proj = g.op("Sub", [lw, g.op("Mul", [scales[j], g.op("Mul", [ndl[j], inv[j]])])])
            # n_i . (proj / |proj|) as (x_i . proj) r_i / |proj|: no unit vector written out
            rp = og.rsqrt_norm(g, proj, eps2)
            # k_i clamp(a dot, -1, 1) = clamp(a k_i dot, -k_i, k_i) for k_i > 0, a k_i in the sum's weights
            ak = float(m.contrast) * k[i] if k[i] > 0 else float(m.contrast)
            dot = og.sum_channels(g, g.op("Mul", [scales[i], proj]), weight=ak)
            dot = g.op("Mul", [g.op("Mul", [dot, inv[i]]), rp])
            term = g.clip(dot, -k[i], k[i]) if k[i] > 0 else g.mul(g.clip(dot, -1.0, 1.0), k[i])
            detail = term if detail is None else g.op("Add", [detail, term])
        assert detail is not None
        if m.arm is not None:  # styles.exaggerated: r scales the detail added to the base coat
            r = og.relief_in(g, m, inputs, arm, 0.0, None)
            if m.smooth_relief:
                r = smooth_relief_onnx(g, r, inputs["mask"])
            detail = g.op("Mul", [r, detail])
        total = g.clip(g.op("Add", [total, detail]), -1.0, 1.0)
    a = float(m.ambient)
    # a + (1 - a) (total / 2 + 1 / 2), folded into the composite's multiply-add
    return og.composite(g, [total], inputs["mask"], m.background, [(0.5 * (1.0 - a), 0.5 * (1.0 - a) + a)])
