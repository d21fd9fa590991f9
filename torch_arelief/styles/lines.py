"""Line drawing driven by the ARM: the outline plus iso-contours of the relief value ``r``.

The paper contrasts shading cues with line drawings; here the lines come from the
same descriptor. With ``r = ARM(S)`` per pixel, a line is drawn wherever ``r``
crosses one of the ``levels``: painting the ARM chooses which features get lines.
The default ARM, ``ARM.preset("cylinders")``, is a value per *shape type*: 0 on ridges
(convex cylinders), 1 on valleys (concave cylinders), 1/2 on caps, saddles, cups and
wherever the surface is flat at the screen scale (``|S| < 0.1``), through the shape
index of ``S`` (``1/2 - 1/2 sin(pi si)``, gated in by ``|S|``); so the levels 1/4 and
3/4 draw the borders of the cylinder-like regions, where the shape type changes: a
capsule's cylinder meeting its caps, a fillet meeting its planes and its corners, a
tube's outer ridge turning into the saddle of its inner side. A shape of one type
(a sphere) gets only its outline. (The ``convexity`` ARM, whose levels draw where the
mean curvature's sign changes, leaves a convex shape with none.) And ``S`` carries the level of detail of the curvedness ``L`` (measured on screen: a
shape that shrinks on screen gains lines where its features become strongly curved,
with no per-frame bookkeeping, hence no popping).

**The formula.** ``r`` is first smoothed at the screen scale, a normalised Gaussian over
the foreground (``m > 0``) of :data:`SMOOTHING` = 1.5 pixels truncated at
:data:`SMOOTHING_RADIUS` = 4 (zero outside the image),

    ``r_s(p) = sum_q w(q - p) [m(q) > 0] r(q) / sum_q w(q - p) [m(q) > 0]``,
    ``w(o) = exp(-|o|^2 / (2 SMOOTHING^2))`` for ``|o_x|, |o_y| <= SMOOTHING_RADIUS``,

so a feature narrower than about 3 pixels on screen (a scan's noise in the shape type) gets
no line of its own: the lines have the resolution of a drawing at that size, and keep the
curvedness' level of detail. The distance from a pixel to the level set ``r_s = l`` is then
estimated to first order from image-space differences,

    ``d_l = |r_s - l| / max(|grad r_s|, g_min)``,   ``grad r_s`` = the mean of the available
    one-sided differences along x and along y (a neighbour counts where it is foreground),

in pixels (``g_min = 1e-3`` per pixel keeps a plateau near a level from flooding);
each level's line is the one-pixel footprint of a band of ``width`` pixels,
``E_l = clamp(width / 2 + 1/2 - d_l, 0, 1)`` (antialiased, as the outline's,
:mod:`torch_arelief.styles.outline`), the interior ink is ``E = max_l E_l``, and the
foreground is ``paper (1 - E) + ink E`` composited over the background. The
outline (the silhouette and the depth edges) is :class:`~torch_arelief.styles.base.StyleBase`'s
last step, on by default for this style (its registry entry). Borders are clamp-to-edge.

Example:
    >>> r = torch.linspace(0, 1, 16).view(1, 1, 1, 16).expand(1, 1, 8, 16)
    >>> img = line_drawing(r, torch.ones(1, 1, 8, 16), levels=(0.5,), width=1.0)
    >>> [round(float(v), 2) for v in img[0, 0, 4, 6:10]]  # r = 0.5 lies between columns 7 and 8
    [1.0, 0.5, 0.5, 1.0]
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F

from .. import _onnx_graph as og
from .. import defaults
from ..checks import _as_float, check_pixels, clean_pixels, full_precision
from ..compose import Background, composite
from ..errors import DTypeError, ParameterError, ShapeError
from ..image.option import ConvexityLike
from ..limits import MAX_OUTLINE_WIDTH
from ..relief import DEFAULT_SCALE, DEFAULT_SIGMA, DEFAULT_TRUNCATE
from .base import ARMLike, StyleBase
from .relief_filter import SMOOTHING, SMOOTHING_RADIUS, smooth_relief, smooth_relief_onnx  # noqa: F401 (re-exported)

__all__ = [
    "line_drawing",
    "line_ink",
    "LineShading",
    "lines_onnx",
    "check_levels",
    "MAX_LEVELS",
    "GRAD_MIN",
    "SMOOTHING",
    "SMOOTHING_RADIUS",
]

#: The most iso-levels one drawing takes (the studio's shader holds them in a vec4).
MAX_LEVELS = 4
#: The smallest gradient of ``r`` per pixel in the distance estimate (a plateau near a level).
GRAD_MIN = 1e-3


def check_levels(levels: Any) -> tuple[float, ...]:
    """1 to :data:`MAX_LEVELS` relief levels, each a finite number in ``[0, 1]``."""
    if isinstance(levels, (int, float)) and not isinstance(levels, bool):
        levels = (levels,)
    if isinstance(levels, torch.Tensor):
        levels = levels.detach().flatten().tolist()
    if not isinstance(levels, (tuple, list)):
        raise DTypeError(f"levels: expected a number or a sequence of numbers in [0, 1], got {type(levels).__name__}")
    vals = tuple(_as_float(v, f"levels[{i}]") for i, v in enumerate(levels))
    if not 1 <= len(vals) <= MAX_LEVELS:
        raise ShapeError(f"levels: expected 1 to {MAX_LEVELS} levels, got {len(vals)}")
    bad = [v for v in vals if not 0.0 <= v <= 1.0]
    if bad:
        raise ParameterError(f"levels: expected relief values in [0, 1], got {bad[0]}")
    return vals


def _check_width(width: Any) -> float:
    w = _as_float(width, "line_width")
    if not 0.0 < w <= MAX_OUTLINE_WIDTH:
        raise ParameterError(f"line_width: expected a width in pixels in (0, {MAX_OUTLINE_WIDTH:g}], got {w}")
    return w


def _grad_norm(r: torch.Tensor, fg: torch.Tensor) -> torch.Tensor:
    """``|grad r|`` per pixel: the mean of the available one-sided differences per axis."""
    rp = F.pad(torch.cat([r, fg], dim=1), (1, 1, 1, 1), mode="replicate")
    rr, ff = rp[:, :1], rp[:, 1:]
    c = rr[..., 1:-1, 1:-1]

    def axis(fwd: tuple[slice, slice], back: tuple[slice, slice]) -> torch.Tensor:
        fa, fb = ff[(Ellipsis,) + fwd], ff[(Ellipsis,) + back]
        diff = fa * (rr[(Ellipsis,) + fwd] - c) + fb * (c - rr[(Ellipsis,) + back])
        return diff / (fa + fb).clamp_min(1.0)

    gx = axis((slice(1, -1), slice(2, None)), (slice(1, -1), slice(0, -2)))
    gy = axis((slice(2, None), slice(1, -1)), (slice(0, -2), slice(1, -1)))
    return torch.sqrt(gx * gx + gy * gy)


def line_ink(
    relief: torch.Tensor,
    mask: torch.Tensor,
    levels: Sequence[float] = defaults.LINE_LEVELS,
    width: float = defaults.LINE_WIDTH,
) -> torch.Tensor:
    """The interior ink ``E (B, 1, H, W)`` of the module docstring (checked inputs), 0 on background."""
    fg = (mask > 0).to(relief.dtype)
    r = smooth_relief(relief * fg, fg)
    g = _grad_norm(r, fg).clamp_min(GRAD_MIN)
    ink = None
    for lv in levels:
        e = (0.5 * width + 0.5 - (r - lv).abs() / g).clamp(0.0, 1.0)
        ink = e if ink is None else torch.maximum(ink, e)
    return ink * fg  # type: ignore[operator]


@full_precision
def line_drawing(
    relief: torch.Tensor,
    mask: torch.Tensor,
    levels: Sequence[float] = defaults.LINE_LEVELS,
    width: float = defaults.LINE_WIDTH,
    *,
    ink: float = 0.0,
    paper: float = 1.0,
    background: Background = 1.0,
) -> torch.Tensor:
    """Lines where the relief value crosses ``levels``, ``width`` pixels wide, over paper.

    Args:
        relief: ``(B, 1, H, W)`` relief value ``r`` (clamped to ``[0, 1]``; NaN/inf pixels are background).
        mask: ``(B, 1, H, W)`` coverage.
        levels: 1 to :data:`MAX_LEVELS` values of ``r`` in ``[0, 1]`` where lines are drawn.
        width: the lines' width in pixels.
        ink, paper: grey levels of the lines and of the rest of the shape.
        background: see :func:`~torch_arelief.composite`.

    Returns:
        ``(B, 1, H, W)`` (``(B, 2, H, W)`` with ``background=None``).
    """
    check_pixels(relief=relief, mask=mask)
    if relief.shape[1] != 1:
        raise ShapeError(f"relief: expected shape (B, 1, H, W) (a 1-channel ARM), got {tuple(relief.shape)}")
    relief, mask = clean_pixels(relief, mask.to(relief.dtype))
    lv, w = check_levels(levels), _check_width(width)
    return _lines(relief.clamp(0.0, 1.0), mask, lv, w, _grey(ink, "ink"), _grey(paper, "paper"), background)


def _grey(v: Any, name: str) -> float:
    x = _as_float(v, name)
    if not 0.0 <= x <= 1.0:
        raise ParameterError(f"{name}: expected a grey level in [0, 1], got {x}")
    return x


def _lines(
    relief: torch.Tensor,
    mask: torch.Tensor,
    levels: Sequence[float],
    width: float,
    ink: float,
    paper: float,
    background: Background,
) -> torch.Tensor:
    e = line_ink(relief, mask, levels, width)
    return composite(paper + (ink - paper) * e, mask, background)


class LineShading(StyleBase):
    """G-buffer -> ``S`` -> ARM -> iso-contours of ``r`` (plus the outline, StyleBase's last step).

    Args:
        arm: a 1-channel ARM (default ``ARM.preset("cylinders")``, the registry's: painting it
            chooses the lines).
        sigma, scale: the descriptor's curvedness scale (pixels) and ``L0``.
        levels: the values of ``r`` where lines are drawn (default
            :data:`torch_arelief.defaults.LINE_LEVELS`: the borders of ridges and of valleys).
        line_width: their width in pixels (default :data:`torch_arelief.defaults.LINE_WIDTH`).
        ink, paper: grey levels of the lines and of the shape.
        background: see :func:`~torch_arelief.composite`.
        outline, outline_colour: the silhouette's line (:class:`~torch_arelief.styles.base.StyleBase`).
        convexity, mode, truncate, backend: see :class:`~torch_arelief.styles.base.StyleBase`.

    Shape:
        - Input: a :class:`~torch_arelief.GBuffer`, or ``normal (B, 3, H, W)``,
          ``convexity (B, 2, H, W)``, ``mask (B, 1, H, W)``.
        - Output: ``(B, 1, H, W)`` (``(B, 2, H, W)`` with ``background=None``).

    Example:
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> LineShading()(n, torch.zeros(1, 2, 8, 8), torch.ones(1, 1, 8, 8)).shape
        torch.Size([1, 1, 8, 8])
    """

    style_name = "lines"

    def __init__(
        self,
        arm: ARMLike = "cylinders",
        sigma: float = DEFAULT_SIGMA,
        scale: float = DEFAULT_SCALE,
        levels: Sequence[float] = defaults.LINE_LEVELS,
        line_width: float = defaults.LINE_WIDTH,
        background: Background = 1.0,
        *,
        ink: float = 0.0,
        paper: float = 1.0,
        convexity: ConvexityLike = "auto",
        mode: str = "bilinear",
        truncate: float = DEFAULT_TRUNCATE,
        backend: str = "auto",
        outline: float | None = None,
        outline_colour: float | Sequence[float] | None = None,
    ) -> None:
        super().__init__(
            arm=arm,
            light=None,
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
        if int(self.arm.texture.shape[0]) != 1:  # type: ignore[union-attr]
            raise ShapeError(
                f"arm: expected a 1-channel ARM for lines, got {int(self.arm.texture.shape[0])} "  # type: ignore[union-attr]
                "channels"
            )
        self.levels = check_levels(levels)
        self.line_width = _check_width(line_width)
        self.ink = _grey(ink, "ink")
        self.paper = _grey(paper, "paper")

    def shade_relief(self, fields: dict[str, torch.Tensor], relief: torch.Tensor | None, light: Any) -> torch.Tensor:
        if relief is None or relief.shape[1] != 1:
            got = "none" if relief is None else f"shape {tuple(relief.shape)}"
            raise ShapeError(f"relief: expected shape (B, 1, H, W) (a 1-channel ARM), got {got}")
        return _lines(
            relief.clamp(0.0, 1.0), fields["mask"], self.levels, self.line_width, self.ink, self.paper, self.background
        )

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, levels={self.levels}, line_width={self.line_width:g}"


def lines_onnx(g: og.Graph, m: LineShading, inputs: dict[str, str], light: str | None, arm: str | None) -> str:
    """The runtime-shaped ONNX graph of :class:`LineShading` (the outline is :func:`og.outline`, after it)."""
    r = og.relief_in(g, m, inputs, arm, 0.0, 1.0)
    mask = inputs["mask"]
    fg = g.op("Cast", [g.op("Greater", [mask, g.const(0.0)])], to=1)
    r = smooth_relief_onnx(g, r, mask)  # r_s: the foreground-normalised Gaussian
    # the four neighbours, clamp-to-edge (as F.pad(mode="replicate"))
    offs = [(0, 1, 1.0), (0, -1, 1.0), (1, 0, 1.0), (-1, 0, 1.0)]
    rs = og.edge_shifts(g, r, offs)
    fs = og.edge_shifts(g, fg, offs)

    def axis(i: int, j: int) -> str:
        fa, fb = fs[i], fs[j]
        diff = g.op("Add", [g.op("Mul", [fa, g.op("Sub", [rs[i], r])]), g.op("Mul", [fb, g.op("Sub", [r, rs[j]])])])
        return g.op("Div", [diff, g.clip(g.op("Add", [fa, fb]), 1.0, None)])

    gx, gy = axis(0, 1), axis(2, 3)
    grad = g.clip(g.op("Sqrt", [g.op("Add", [g.op("Mul", [gx, gx]), g.op("Mul", [gy, gy])])]), GRAD_MIN, None)
    inv = g.op("Reciprocal", [grad])
    inks = [
        g.clip(g.sub_(0.5 * m.line_width + 0.5, g.op("Mul", [g.op("Abs", [g.add(r, -float(lv))]), inv])), 0.0, 1.0)
        for lv in m.levels
    ]
    e = g.op("Mul", [g.op("Max", inks) if len(inks) > 1 else inks[0], fg])
    shade = g.add(g.mul(e, float(m.ink - m.paper)), float(m.paper))
    return og.composite(g, [shade], mask, m.background)
