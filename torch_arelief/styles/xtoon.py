"""X-Toon shading (Barla, Barla, Thollot, Markosian, NPAR 2006) with detail = the relief value.

A 2D toon texture ``T`` of shape ``(C, h, w)`` is looked up per pixel at

- **tone** along its width: left column = tone 0 (unlit), right column = tone 1
  (fully lit). With ``tone="unit"`` (default) ``tone = clamp(n . l, 0, 1)``, so
  everything facing away from the light takes the left column; with
  ``tone="signed"`` ``tone = (n . l + 1) / 2`` uses the whole width for
  ``n . l`` in ``[-1, 1]`` (half-Lambert style wrap-around).
- **detail** along its height: **row 0 (the top of the texture, as saved to
  PNG) is detail 1 = full detail**, the bottom row is detail 0 = fully
  abstracted. Detail is the ARM's relief value ``r`` in ``[0, 1]`` (clamped), so
  the painted ARM decides where the toon shading keeps its detail.

The lookup is bilinear with ``align_corners=True`` (the first / last texel
centres are exactly tone or detail 0 and 1) and border clamping, through
``torch.nn.functional.grid_sample``.

:class:`XToonShading` reads the detail at the screen scale (``smooth_relief=True``, the
default): ``detail = r_s``, the clamped relief value smoothed by
:func:`~torch_arelief.styles.relief_filter.smooth_relief`,

    ``r_s(p) = sum_q w(q - p) [m(q) > 0] r(q) / sum_q w(q - p) [m(q) > 0]``,  ``r = clamp(ARM(S), 0, 1)``,

``w`` a Gaussian of 1.5 pixels truncated at 4, ``r_s = 0`` on the background. ``D`` turns within
a pixel where a principal curvature changes sign, so ``r = ARM(S)`` switches inside a pixel and
the toon lookup jumps between its rows there: one-pixel specks of the other tone. Read at the
screen scale, a feature narrower than about three pixels no longer switches the detail on its
own (one switched pixel keeps 0.071 of its step), a constant ``r`` is unchanged, and X-Toon's
small regions (connected regions under 20 px at 512², ``benchmarks/bench_speckle.py``) fall on
the bunny, lucy and armadillo (``docs/notes/2026-12-22-look-quality.md``). ``smooth_relief=False``
is the raw ``ARM(S)`` per pixel, as before 0.2.0. The function :func:`xtoon_shading` takes ``r`` as
given.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from .. import _onnx_graph as og
from ..checks import (
    MAX_ARM_SIZE,
    check_bool,
    check_choice,
    check_device,
    check_float,
    check_int,
    check_not_meta,
    check_tensor,
    check_unit_values,
    full_precision,
    tracing,
)
from ..compose import Background, composite
from ..errors import ARMError, DeviceError, ParameterError, ShapeError
from ..image.option import ConvexityLike
from ..imageio import load_image
from ..relief import DEFAULT_SCALE, DEFAULT_SIGMA, DEFAULT_TRUNCATE
from .base import DEFAULT_LIGHT, ARMLike, LightLike, StyleBase, check_style_pixels, light_tensor, n_dot_l
from .relief_filter import smooth_relief as _smooth_relief
from .relief_filter import smooth_relief_onnx

__all__ = ["xtoon_shading", "XToonShading", "toon_texture", "load_toon", "xtoon_onnx", "TOON_PRESETS", "TONES"]

#: What ``tone=`` accepts: ``clamp(n . l, 0, 1)`` or ``(n . l + 1) / 2``.
TONES = ("unit", "signed")

#: Names accepted by :func:`toon_texture`.
TOON_PRESETS = ("two-tone", "smooth", "warm-cool", "detail")

# Grey levels of the two-tone presets: shadow and lit.
_DARK, _LIGHT = 0.35, 1.0
# Gooch-like cool (unlit) and warm (lit) colours.
_COOL, _WARM = (0.20, 0.30, 0.70), (1.00, 0.85, 0.45)


def toon_texture(
    name: str = "detail",
    size: int | tuple[int, int] = (32, 256),
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """A procedural toon texture ``(C, h, w)``: tone along the width, detail along the height.

    Presets (tone ``t`` = column / (w - 1), detail ``d`` = 1 - row / (h - 1)):

    - ``"two-tone"`` (C = 1): 0.35 for ``t < 0.5``, 1 otherwise; constant in ``d``.
    - ``"smooth"`` (C = 1): the linear ramp ``t``; constant in ``d`` (with
      ``tone="unit"`` this is Lambert shading without ambient).
    - ``"warm-cool"`` (C = 3): Gooch-style ``(1 - t) cool + t warm``; constant in ``d``.
    - ``"detail"`` (C = 1): the sharp two-tone at full detail (top row) blending
      linearly into a flat grey (the two tones' mean) at detail 0 (bottom row):
      ``d * two_tone(t) + (1 - d) * 0.675``.

    Args:
        name: one of :data:`TOON_PRESETS`.
        size: ``(h, w)``, or one int for a square texture; each >= 2.

    Example:
        >>> toon_texture("warm-cool", (8, 16)).shape
        torch.Size([3, 8, 16])
    """
    if isinstance(size, int):
        size = (size, size)
    if not isinstance(size, (tuple, list)) or len(size) != 2:
        raise ParameterError(f"size: expected an int or (h, w), got {size!r}")
    h = check_int(size[0], "size[0] (h)", 2, MAX_ARM_SIZE)
    w = check_int(size[1], "size[1] (w)", 2, MAX_ARM_SIZE)
    if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
        raise ParameterError(f"dtype: expected a floating torch.dtype, got {dtype!r}")
    t = torch.linspace(0.0, 1.0, w, dtype=torch.float64).view(1, 1, w).expand(1, h, w)
    d = torch.linspace(1.0, 0.0, h, dtype=torch.float64).view(1, h, 1).expand(1, h, w)
    two = torch.where(t < 0.5, torch.full_like(t, _DARK), torch.full_like(t, _LIGHT))
    if name == "two-tone":
        tex = two
    elif name == "smooth":
        tex = t
    elif name == "warm-cool":
        cool = torch.tensor(_COOL, dtype=torch.float64).view(3, 1, 1)
        warm = torch.tensor(_WARM, dtype=torch.float64).view(3, 1, 1)
        tex = (1 - t) * cool + t * warm
    elif name == "detail":
        tex = d * two + (1 - d) * (0.5 * (_DARK + _LIGHT))
    else:
        raise ParameterError(f"toon texture: expected one of {', '.join(TOON_PRESETS)}, got {name!r}")
    if device is not None:
        device = check_device(device)  # 'cuda' without a GPU: a DeviceError, not torch's AssertionError
    return tex.contiguous().to(device=device, dtype=dtype)


def load_toon(path: str | Path) -> torch.Tensor:
    """Read any image file (PNG, ...) as a toon texture ``(C, h, w)`` float32 in ``[0, 1]``.

    Its top row is full detail and its left column tone 0, as it reads on screen.

    Raises:
        ParameterError: the file is missing or not a readable image.
    """
    try:
        return load_image(path)
    except ARMError as exc:
        raise ParameterError(f"toon texture: {exc}") from None


def _check_toon(toon: Any) -> torch.Tensor:
    if isinstance(toon, str) and toon in TOON_PRESETS:
        return toon_texture(toon)
    if isinstance(toon, (str, Path)):
        if str(toon).lower().endswith(".png") or Path(toon).exists():
            return load_toon(toon)
        return toon_texture(str(toon))  # the unknown-name error
    check_tensor(toon, "toon")
    if toon.dim() != 3:
        raise ShapeError(
            f"toon: expected a 3-D texture of shape (C, h, w), got {toon.dim()}-D shape {tuple(toon.shape)}"
        )
    if toon.shape[0] not in (1, 3, 4):
        raise ShapeError(f"toon: expected C = 1, 3 or 4 channels in (C, h, w), got shape {tuple(toon.shape)}")
    check_float(toon, "toon")
    if toon.shape[1] < 1 or toon.shape[2] < 1:
        raise ShapeError(f"toon: expected a non-empty texture (C, h, w), got shape {tuple(toon.shape)}")
    check_not_meta(toon=toon)
    if not tracing():
        if toon.requires_grad:  # a learnable texture may leave [0, 1] while training, never become NaN
            if not bool(torch.isfinite(toon.detach()).all()):
                raise ParameterError("toon: expected finite values, got NaN or infinity")
        else:
            check_unit_values(toon, "toon", "texture values")
    return toon


def _tone(nl: torch.Tensor, tone: str) -> torch.Tensor:
    if tone == "unit":
        return nl.clamp(0.0, 1.0)
    return (0.5 * (nl + 1.0)).clamp(0.0, 1.0)


@full_precision
def xtoon_shading(
    normal: torch.Tensor,
    mask: torch.Tensor,
    relief: torch.Tensor | None,
    light: LightLike = DEFAULT_LIGHT,
    toon: torch.Tensor | str = "detail",
    background: Background = 1.0,
    *,
    tone: str = "unit",
) -> torch.Tensor:
    """X-Toon shading: ``T(tone(n . l), detail = r)``, composited over the background.

    Args:
        normal: ``(B, 3, H, W)`` camera-space unit normals, 0 on background.
        mask: ``(B, 1, H, W)`` foreground coverage.
        relief: ``(B, 1, H, W)`` detail ``r`` (the ARM value), clamped to ``[0, 1]``;
            ``None`` means full detail everywhere (``r = 1``).
        light: camera-space direction towards the light.
        toon: ``(C, h, w)`` toon texture (C = 1, 3, 4), row 0 = full detail, column
            0 = tone 0; or a preset name for :func:`toon_texture`.
        background: see :func:`~torch_arelief.composite`.
        tone: ``"unit"`` (``clamp(n . l, 0, 1)``) or ``"signed"`` (``(n . l + 1) / 2``).

    Returns:
        ``(B, C, H, W)`` (one more channel, the mask, when ``background is None``).

    Example:
        >>> n = torch.zeros(1, 3, 4, 4); n[:, 2] = 1
        >>> xtoon_shading(n, torch.ones(1, 1, 4, 4), None, (0, 0, 1), "warm-cool").shape
        torch.Size([1, 3, 4, 4])
    """
    normal, mask, relief = check_style_pixels(normal, mask, relief)
    tex = _check_toon(toon)
    if tex.device != normal.device:
        raise DeviceError(f"toon is on {tex.device} but normal is on {normal.device}; move them to one device")
    tone = check_choice(tone, "tone", TONES)
    l = light_tensor(light, normal.device, normal.dtype, batch=normal.shape[0])
    return _xtoon(normal, mask, relief, l, tex, background, tone)


def _xtoon(
    normal: torch.Tensor,
    mask: torch.Tensor,
    relief: torch.Tensor | None,
    l: torch.Tensor,
    tex: torch.Tensor,
    background: Background,
    tone: str,
) -> torch.Tensor:
    """:func:`xtoon_shading` on checked inputs, a unit light and a checked toon texture."""
    tex = tex.to(normal.dtype)
    t = _tone(n_dot_l(normal, l), tone)
    r = torch.ones_like(t) if relief is None else relief.clamp(0.0, 1.0)
    # grid_sample: x = -1 is the left column, y = -1 the top row (= detail 1).
    grid = torch.cat([2.0 * t - 1.0, 1.0 - 2.0 * r], dim=1).permute(0, 2, 3, 1)
    batch = normal.shape[0]
    image = F.grid_sample(
        tex.unsqueeze(0).expand(batch, -1, -1, -1), grid, mode="bilinear", padding_mode="border", align_corners=True
    )
    return composite(image, mask, background)


class XToonShading(StyleBase):
    """The full X-Toon pipeline on a G-buffer: descriptor -> ARM -> detail -> toon lookup.

    ``r = ARM(S)`` with ``S = apparent_relief(normal, convexity, mask, sigma, scale)``,
    read at the screen scale (``r_s``, the module docstring), then :func:`xtoon_shading`
    with detail ``r_s``.

    Args:
        arm: the ARM (an :class:`~torch_arelief.ARM`, a preset name, a texture or a PNG path;
            1 channel: its value is the detail).
        toon: ``(C, h, w)`` texture, preset name or PNG path. Stored as a buffer; pass an
            ``nn.Parameter`` to learn it.
        sigma, scale: the descriptor's curvedness scale (pixels) and ``L0``.
        light: default light (overridable per call).
        background: see :func:`~torch_arelief.composite`.
        tone: ``"unit"`` or ``"signed"`` (see :func:`xtoon_shading`).
        convexity, mode: see :class:`~torch_arelief.styles.base.StyleBase`.
        smooth_relief: read ``r`` at the screen scale (module docstring; ``False``: the raw
            ``ARM(S)`` per pixel, as before 0.2.0).

    Shape:
        - Input: a :class:`~torch_arelief.GBuffer`, or ``normal (B, 3, H, W)``,
          ``convexity (B, 2, H, W)``, ``mask (B, 1, H, W)``; optionally ``light=`` and
          ``arm=`` (a ``(1, h, w)`` texture replacing the module's ARM for this call).
        - Output: ``(B, C, H, W)`` with the toon texture's ``C`` (+1 with ``background=None``).

    Example:
        >>> from torch_arelief import GBuffer
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> XToonShading(toon="two-tone")(GBuffer.from_tensors(n)).shape
        torch.Size([1, 1, 8, 8])
    """

    light: torch.Tensor
    toon: torch.Tensor
    style_name = "xtoon"

    def __init__(
        self,
        arm: ARMLike = "relief",
        toon: torch.Tensor | str = "detail",
        sigma: float = DEFAULT_SIGMA,
        scale: float = DEFAULT_SCALE,
        light: LightLike = DEFAULT_LIGHT,
        background: Background = 1.0,
        *,
        tone: str = "unit",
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
        tex = _check_toon(toon)
        if isinstance(toon, nn.Parameter):
            self.toon = toon
        else:
            self.register_buffer("toon", tex.detach().clone())
        self.tone = check_choice(tone, "tone", TONES)
        self.smooth_relief = check_bool(smooth_relief, "smooth_relief")

    def shade_relief(
        self, fields: dict[str, torch.Tensor], relief: torch.Tensor | None, light: LightLike
    ) -> torch.Tensor:
        normal = fields["normal"]
        if relief is not None and relief.shape[1] != 1:
            raise ShapeError(
                f"relief: expected shape (B, 1, H, W), got {tuple(relief.shape)} "
                f"(a {relief.shape[1]}-channel ARM; X-Toon's detail is one value)"
            )
        if relief is not None and self.smooth_relief:
            # r at the screen scale (styles.relief_filter), clamped first as the lookup and the page clamp it
            relief = _smooth_relief(relief.clamp(0.0, 1.0), fields["mask"])
        # the toon is checked per call: a learnable one may leave [0, 1] while training, never become NaN
        return _xtoon(
            normal,
            fields["mask"],
            relief,
            self.light_for(light, normal),
            _check_toon(self.toon),
            self.background,
            self.tone,
        )

    def extra_repr(self) -> str:
        return (
            f"sigma={self.sigma}, scale={self.scale}, tone={self.tone!r}, background={self.background}, "
            f"smooth_relief={self.smooth_relief}"
        )


def xtoon_onnx(g: og.Graph, m: XToonShading, inputs: dict[str, str], light: str | None, arm: str | None) -> str:
    """The runtime-shaped ONNX graph of :class:`XToonShading`."""
    r = og.relief_in(g, m, inputs, arm, 0.0, 1.0)
    if m.smooth_relief:
        r = smooth_relief_onnx(g, r, inputs["mask"])
    nl = og.n_dot_l(g, inputs["normal"], og.light_scalars(g, m, light))
    t = g.clip(nl, 0.0, 1.0) if m.tone == "unit" else g.clip(g.mul(g.add(nl, 1.0), 0.5), 0.0, 1.0)
    # grid (2t - 1, 1 - 2r), as xtoon_shading writes it
    gx = g.sub_(g.mul(t, 2.0), 1.0)
    gy = g.sub_(1.0, g.mul(r, 2.0))
    c = int(m.toon.shape[0])
    bg = og.bg_values(m.background)
    if bg is not None and len(bg) in (1, c):
        # the background folded into the table (it holds v - bg): out = m (v - bg) + bg
        bg = bg * c if len(bg) == 1 else bg
        chans = og.lookup(g, og.baked_table(g, m.toon, offset=bg), gx, gy)
        return og.composite(g, chans, inputs["mask"], m.background, [(1.0, v) for v in bg])
    chans = og.lookup(g, og.baked_table(g, m.toon), gx, gy)
    return og.composite(g, chans, inputs["mask"], m.background)
