"""Counter-shading driven by the relief value (the paper's Fig. 2b).

With the diffuse term ``d = clamp(n . l, 0, 1)`` and the relief value ``r`` in
``[0, 1]`` (clamped), the intensity is

    ``I = (1 - r) d + r (1 - d)``

so ``r = 0`` keeps the ordinary diffuse shading, ``r = 1`` inverts it (light
and shadow swap, which makes the marked shape features pop out against their
surroundings), and values in between blend. The displayed image is
thresholded at 0.5:

- ``temperature=None``: the hard threshold ``v = [I > 0.5]`` (black / white
  as in Fig. 2b). Its gradient is 0 almost everywhere: use it to display.
- ``temperature=t > 0``: the soft threshold ``v = sigmoid((I - 0.5) / t)``,
  differentiable for training; it tends to the hard one as ``t -> 0``
  (except exactly at ``I = 0.5``, where it stays 0.5).

The output is ``dark + (light - dark) * v`` with the two colours of
``colors=(dark, light)`` (default black and white).

**Speckle, and the scale of the formula.** ``I - 1/2 = (d - 1/2)(1 - 2r)``: the
picture flips wherever ``d`` crosses 1/2 (an isophote) or ``r`` does (the edge
of a painted region of the ARM). Per pixel, both cross at the scale of the
mesh's noise: the per-vertex convexity ``D`` of a scan flips between convex and
saddle from vertex to vertex, and so do ``r`` and the isophotes. Measured at
512² with the relief ARM, the armadillo breaks into 609 black and white
regions, 500 of them under 20 pixels (lucy: 699 and 599). The descriptor
itself is measured at the scale ``sigma`` (its Gaussian derivatives), so with
``smoothing = s > 0`` the formula is evaluated at a comparable scale: with the
mask-normalised Gaussian ``<x>_s = G_s * (m x) / G_s * m``,

    ``n_s = normalize(<n>_s)``, ``r_s = <r>_s``, ``I_s = < (1 - r_s) d_s + r_s (1 - d_s) >_s``

(``d_s = clamp(n_s . l, 0, 1)``), and ``I_s`` is thresholded at 0.5 as above
(hard or soft). The formula and the threshold are the paper's; only the
scale of their inputs and output changes, so large regions keep their black
and white and only the islands smaller than about ``s`` go.
:class:`CounterShading` uses ``s = 1.5 sigma`` by default
(``DEFAULT_SMOOTHING_FACTOR``); ``smoothing = 0`` is the per-pixel formula.

How the default was chosen (``examples/fidelity.py``; 512², no supersampling,
the default light, relief ARM, ``sigma`` = 2 px, ``L0`` fitted; regions under
20 px / all regions, black fraction against the per-pixel formula's), on the
front views of the armadillo and lucy:

============  ==================  ==================
``s``          armadillo           lucy
============  ==================  ==================
0 (per px)     500 / 609           599 / 699
sigma          14 / 66, -0.2 %     20 / 60, -2.2 %
1.5 sigma      15 / 58, -0.1 %     5 / 38, -1.4 %
2 sigma        6 / 36, -0.4 %      5 / 35, -2.3 %
============  ==================  ==================

Smoothing only ``r`` or only ``n`` left 190-330 small regions at 1-4 ``sigma``;
smoothing only ``I`` removed the speckle but moved the black fraction more. At
``2 sigma`` the back views lose thin black folds (lucy's back: -25 % black,
against -21 % at ``1.5 sigma``, and -13 % at ``sigma``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import kornia.filters as KF
import torch

from .. import _fast
from .. import _onnx_graph as og
from ..checks import MASS_EPS, _as_float, check_positive, full_precision
from ..compose import Background, composite
from ..errors import ParameterError, ShapeError
from ..filters import gaussian_kernels1d
from ..image.option import ConvexityLike
from ..relief import DEFAULT_SCALE, DEFAULT_SIGMA, DEFAULT_TRUNCATE
from .base import DEFAULT_LIGHT, ARMLike, LightLike, StyleBase, check_style_pixels, colour, light_tensor, n_dot_l

__all__ = [
    "counter_shading",
    "CounterShading",
    "counter_intensity",
    "counter_intensity_at_scale",
    "counter_onnx",
    "DEFAULT_SMOOTHING_FACTOR",
]

#: :class:`CounterShading`'s default ``smoothing`` in units of the descriptor's ``sigma`` (measured, module docstring).
DEFAULT_SMOOTHING_FACTOR = 1.5

Colour = float | Sequence[float] | torch.Tensor


def counter_intensity(nl: torch.Tensor, relief: torch.Tensor) -> torch.Tensor:
    """``I = (1 - r) d + r (1 - d)`` with ``d = clamp(n . l, 0, 1)`` and ``r`` clamped to [0, 1]."""
    d = nl.clamp(0.0, 1.0)
    r = relief.clamp(0.0, 1.0)
    return (1.0 - r) * d + r * (1.0 - d)


def _check_smoothing(smoothing: Any) -> float:
    s = _as_float(smoothing, "smoothing")
    if not s >= 0.0 or s == float("inf"):
        raise ParameterError(f"smoothing: expected a scale in pixels >= 0 (0: per pixel), got {s}")
    return s


def counter_intensity_at_scale(
    normal: torch.Tensor, mask: torch.Tensor, relief: torch.Tensor, light: torch.Tensor, smoothing: float
) -> torch.Tensor:
    """``I_s``: the counter-shading intensity with its inputs and output at the scale ``smoothing`` (pixels).

    See the module docstring: ``n`` and ``r`` are mask-normalised Gaussian
    averages at ``smoothing``, ``I`` is computed from them and averaged again
    (with the same mass). ``light`` is a unit ``(B | 1, 3, 1, 1)`` tensor.
    Differentiable, and pure torch (kornia's separable filters; exports to ONNX),
    except that for inference on CPU float32/float64 tensors (nothing needs a
    gradient, nothing is tracing) it runs as numba kernels
    (:func:`torch_arelief._fast.counter_intensity_fused`): the same sums up to rounding.
    """
    tensors = (normal, mask, relief, light)
    if (
        _fast.fast_applicable(normal, mask)
        and type(relief) is torch.Tensor
        and relief.device.type == "cpu"
        and not (torch.is_grad_enabled() and any(t.requires_grad for t in tensors))
    ):
        # inference on the CPU: the same sums in numba kernels (measured 10x the torch ops' speed)
        return _fast.counter_intensity_fused(normal, mask, relief, light, smoothing, DEFAULT_TRUNCATE)
    g, _ = gaussian_kernels1d(smoothing, DEFAULT_TRUNCATE, device=normal.device, dtype=normal.dtype)

    def blur(x: torch.Tensor) -> torch.Tensor:
        return KF.filter2d_separable(x, g[None], g[None], border_type="constant", normalized=False)

    m = mask
    y = blur(torch.cat([m, normal * m, relief.clamp(0.0, 1.0) * m], dim=1))
    mass = y[:, :1].clamp_min(MASS_EPS)
    ns = y[:, 1:4]
    ns = ns * torch.rsqrt((ns * ns).sum(dim=1, keepdim=True).clamp_min(1e-12))
    intensity = counter_intensity(n_dot_l(ns, light), y[:, 4:5] / mass)
    return blur(intensity * m) / mass


def _colours(colors: tuple[Colour, Colour] | None, ref: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    if colors is None:
        return ref.new_zeros(1, 1, 1, 1), ref.new_ones(1, 1, 1, 1)
    if not isinstance(colors, (tuple, list)) or len(colors) != 2:
        raise ShapeError(f"colors: expected two colours (dark, light), got {colors!r}")
    dark, light = colour(colors[0], "colors[0]", ref), colour(colors[1], "colors[1]", ref)
    if dark.shape[1] != light.shape[1] and 1 not in (dark.shape[1], light.shape[1]):
        raise ShapeError(f"colors: expected the same number of channels, got {dark.shape[1]} and {light.shape[1]}")
    return dark, light


@full_precision
def counter_shading(
    normal: torch.Tensor,
    mask: torch.Tensor,
    relief: torch.Tensor,
    light: LightLike = DEFAULT_LIGHT,
    *,
    temperature: float | None = None,
    colors: tuple[Colour, Colour] | None = None,
    background: Background = 1.0,
    smoothing: float = 0.0,
) -> torch.Tensor:
    """Counter-shading ``threshold((1 - r) d + r (1 - d))``, composited over the background.

    Args:
        normal: ``(B, 3, H, W)`` camera-space unit normals, 0 on background.
        mask: ``(B, 1, H, W)`` foreground coverage.
        relief: ``(B, 1, H, W)`` relief value ``r`` (clamped to [0, 1]).
        light: camera-space direction towards the light.
        temperature: ``None`` for the hard threshold at 0.5, or ``t > 0`` for
            ``sigmoid((I - 0.5) / t)``.
        colors: ``(dark, light)``, each a grey level or an RGB(A) colour; default
            ``(0, 1)``.
        background: see :func:`~torch_arelief.composite`.
        smoothing: ``0`` (default) for the per-pixel formula, or a scale ``s > 0`` in
            pixels at which the formula is evaluated (:func:`counter_intensity_at_scale`;
            removes the speckle of noisy meshes, see the module docstring).

    Returns:
        ``(B, C, H, W)``: ``C`` = 1 by default, the colours' channel count otherwise
        (one more, the mask, when ``background is None``).

    Example:
        >>> n = torch.zeros(1, 3, 4, 4); n[:, 2] = 1
        >>> out = counter_shading(n, torch.ones(1, 1, 4, 4), torch.ones(1, 1, 4, 4), (0, 0, 1))
        >>> out.shape, float(out.max())
        (torch.Size([1, 1, 4, 4]), 0.0)
    """
    if relief is None:
        raise ShapeError("relief: expected a (B, 1, H, W) tensor, got None")
    normal, mask, relief = check_style_pixels(normal, mask, relief)
    l = light_tensor(light, normal.device, normal.dtype, batch=normal.shape[0])
    s = _check_smoothing(smoothing)
    t = None if temperature is None else check_positive(temperature, "temperature")
    return _counter(normal, mask, relief, l, t, colors, background, s)


def _counter(
    normal: torch.Tensor,
    mask: torch.Tensor,
    relief: torch.Tensor,
    l: torch.Tensor,
    temperature: float | None,
    colors: tuple[Colour, Colour] | None,
    background: Background,
    s: float,
) -> torch.Tensor:
    """:func:`counter_shading` on checked inputs and a unit light."""
    if s > 0.0:
        intensity = counter_intensity_at_scale(normal, mask, relief, l, s)
    else:
        intensity = counter_intensity(n_dot_l(normal, l), relief)
    if temperature is None:
        v = (intensity > 0.5).to(normal.dtype)
    else:
        v = torch.sigmoid((intensity - 0.5) / temperature)
    dark, lit = _colours(colors, normal)
    return composite(dark + (lit - dark) * v, mask, background)


class CounterShading(StyleBase):
    """The full counter-shading pipeline on a G-buffer: descriptor -> ARM -> :func:`counter_shading`.

    Args:
        arm: an :class:`~torch_arelief.ARM` or a preset name (1 channel).
        sigma, scale: the descriptor's curvedness scale (pixels) and ``L0``.
        light: default light (overridable per call).
        temperature: ``None`` (hard threshold, display) or ``t > 0`` (soft, training).
        colors: ``(dark, light)`` colours.
        background: see :func:`~torch_arelief.composite`.
        smoothing: the scale in pixels at which the formula is evaluated
            (:func:`counter_shading`); ``None`` (default) is
            ``DEFAULT_SMOOTHING_FACTOR * sigma`` (1.5 times the descriptor's scale);
            ``0`` the per-pixel formula (speckles on scans).
        convexity, mode: see :class:`~torch_arelief.styles.base.StyleBase`.

    Shape:
        - Input: a :class:`~torch_arelief.GBuffer`, or ``normal (B, 3, H, W)``,
          ``convexity (B, 2, H, W)``, ``mask (B, 1, H, W)``; optionally ``light=`` and
          ``arm=`` (a ``(1, h, w)`` texture replacing the module's ARM for this call).
        - Output: ``(B, C, H, W)``, ``C`` = 1 or the colours' channel count (+1 with ``background=None``).

    Example:
        >>> from torch_arelief import GBuffer
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> CounterShading(temperature=0.05)(GBuffer.from_tensors(n)).shape
        torch.Size([1, 1, 8, 8])
    """

    light: torch.Tensor
    style_name = "counter"

    def __init__(
        self,
        arm: ARMLike = "relief",
        sigma: float = DEFAULT_SIGMA,
        scale: float = DEFAULT_SCALE,
        light: LightLike = DEFAULT_LIGHT,
        temperature: float | None = None,
        colors: tuple[Colour, Colour] | None = None,
        background: Background = 1.0,
        smoothing: float | None = None,
        *,
        convexity: ConvexityLike = "auto",
        mode: str = "bilinear",
        truncate: float = DEFAULT_TRUNCATE,
        backend: str = "auto",
        outline: float | None = None,
        outline_colour: float | Sequence[float] | None = None,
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
        self.temperature = None if temperature is None else check_positive(temperature, "temperature")
        _colours(colors, torch.zeros(1))
        self.colors = colors
        self.smoothing = DEFAULT_SMOOTHING_FACTOR * self.sigma if smoothing is None else _check_smoothing(smoothing)

    def shade_relief(
        self, fields: dict[str, torch.Tensor], relief: torch.Tensor | None, light: LightLike
    ) -> torch.Tensor:
        normal = fields["normal"]
        if relief is None or relief.shape[1] != 1:
            got = "none" if relief is None else f"shape {tuple(relief.shape)}"
            raise ShapeError(f"relief: expected shape (B, 1, H, W) (a 1-channel ARM), got {got}")
        return _counter(
            normal,
            fields["mask"],
            relief,
            self.light_for(light, normal),
            self.temperature,
            self.colors,
            self.background,
            self.smoothing,
        )

    def extra_repr(self) -> str:
        return f"sigma={self.sigma}, scale={self.scale}, temperature={self.temperature}, smoothing={self.smoothing}"


def counter_onnx(g: og.Graph, m: CounterShading, inputs: dict[str, str], light: str | None, arm: str | None) -> str:
    """The runtime-shaped ONNX graph of :class:`CounterShading`."""
    r = og.relief_in(g, m, inputs, arm, 0.0, 1.0)
    normal, mask = inputs["normal"], inputs["mask"]
    smoothing = float(getattr(m, "smoothing", 0.0) or 0.0)
    if smoothing > 0:
        # styles.counter.counter_intensity_at_scale: n and r as mask-normalised
        # averages at the scale, I from them, then I averaged with the same mass
        kernel = og.gaussian(smoothing, DEFAULT_TRUNCATE)
        mass = g.clip(og.blur(g, mask, kernel, 0), MASS_EPS, None)  # a Clip fuses into the Conv
        ns = g.op(
            "Concat",
            [og.blur(g, g.op("Mul", [c, mask]), kernel, 0) for c in g.split(normal, [1, 1, 1], axis=1)],
            axis=1,
        )
        # (ns / |ns|) . l as (ns . l) / |ns|: the unit normal is never written out
        ndl = g.op("Mul", [og.n_dot_l(g, ns, og.light_scalars(g, m, light)), og.rsqrt_norm(g, ns, 1e-12)])
        r = g.op("Div", [og.blur(g, g.op("Mul", [r, mask]), kernel, 0), mass])
    else:
        ndl = og.n_dot_l(g, normal, og.light_scalars(g, m, light))
    d = g.clip(ndl, 0.0, 1.0)
    # (1 - r) d + r (1 - d) = d + r (1 - 2 d): four passes, not five
    inten = g.op("Add", [d, g.op("Mul", [r, g.add(g.mul(d, -2.0), 1.0)])])
    if smoothing > 0:
        inten_m = og.blur(g, g.op("Mul", [inten, mask]), kernel, 0)
        if m.temperature is None:  # I / mass > 1/2 as I > mass / 2 (mass > 0): no division
            v = g.op("Cast", [g.op("Greater", [inten_m, g.mul(mass, 0.5)])], to=1)
        else:
            inten = g.op("Div", [inten_m, mass])
    if m.temperature is None:
        if smoothing <= 0:
            v = g.op("Cast", [g.op("Greater", [inten, g.const(0.5)])], to=1)
    else:
        v = g.op("Sigmoid", [g.op("Div", [g.sub_(inten, 0.5), g.const(float(m.temperature))])])
    dark, lit = _colours(m.colors, torch.zeros(1, dtype=torch.float64))
    dk, lt = dark.flatten().tolist(), lit.flatten().tolist()
    c = max(len(dk), len(lt))
    dk, lt = (dk * c if len(dk) == 1 else dk), (lt * c if len(lt) == 1 else lt)
    # dark + v (lit - dark), folded into the composite's multiply-add
    return og.composite(g, [v] * c, inputs["mask"], m.background, [(hi - lo, lo) for lo, hi in zip(dk, lt)])
