"""The outline: silhouettes and occluding contours that hold on any background.

A style whose colours meet the background's (a lit rim on white, counter-shading's
white half) loses its silhouette. The outline draws a band of ``width`` pixels,
centred on the coverage edge (the silhouette) and on the depth discontinuities
inside the shape (an ear in front of a head), in a colour, antialiased, over the
style's image. :class:`~torch_arelief.styles.base.StyleBase` applies it as the last
step of every style (``outline=WIDTH``, ``outline_colour=``); the registry holds each
style's default width (:data:`torch_arelief.styles.STYLES`).

**The formula** (the same in torch here, in the ONNX piece
:func:`outline_onnx` and in GLSL, ``styles/glsl/outline.glsl``). Inputs: the
coverage ``m`` in ``[0, 1]`` (fractional on antialiased edges), the depth ``z``
(positive, 0 on background; optional), the width ``w > 0`` in pixels, the colour
``c``. Images are read with clamp-to-edge borders (an object cut by the frame
gets no line along the frame).

1. The disc of radius ``rho = w / 2``: the integer offsets ``o`` with ``|o| < rho + 1``.
2. The coverage edge, from a distance to the edge estimated from the coverage: a
   neighbour ``q = p + o`` of coverage ``m(q)`` holds the shape up to about
   ``|o| + 1/2 - m(q)`` from ``p`` (exact for an edge across the pixel grid: the
   covered part of ``q`` begins ``1/2 - m(q)`` short of ``q``'s far side), so::

       D_in(p)  = min over o with m(q) > 0 of  |o| + 1/2 - m(q)          (distance to the shape)
       D_out(p) = min over o with m(q) < 1 of  |o| + 1/2 - (1 - m(q))    (distance to the background)
       E_c(p)   = clamp(rho + 1/2 - max(D_in(p), D_out(p)), 0, 1)

   (``D = rho + 2`` where no neighbour qualifies). ``max(D_in, D_out)`` is the
   distance from ``p``'s centre to the edge (one of the two is ``<= 0``), and
   ``clamp(rho + 1/2 - d, 0, 1)`` is the share of a one-pixel footprint under a
   band of half-width ``rho``: the band is ``w`` pixels wide, centred on the
   1/2-level of the coverage, its ends fractional (antialiased) and following the
   fractional coverage of the edge pixels. A sliver of coverage (``0 < m``) is a
   piece of shape and gets its band: ``E_c`` jumps when ``m`` leaves 0.
3. The depth edge (where ``z`` is given): the relative jump to a neighbour
   ``J(p, o) = |z(p+o) - z(p)| / max(min(z(p+o), z(p)), 1e-12)``, counted where both
   pixels are foreground (``m > 0``; an antialiased pixel's depth is the average of
   its covered samples, so it belongs to the surface), mapped through
   ``s(J) = smoothstep(tau, 2 tau, J)`` (``tau = depth_jump``, default
   :data:`torch_arelief.defaults.OUTLINE_DEPTH_JUMP` = 0.02: an ear 0.1 in front of a
   head seen from 3 units jumps 0.033; a plane seen at 80 degrees at 512² jumps
   about 0.008 per pixel)::

       E_z(p) = max_o k(o) [m(p) > 0] [m(p+o) > 0] s(J(p, o)),   k(o) = clamp(rho + 1 - |o|, 0, 1)

   (the jump lies between the two pixels, ``|o| - 1/2`` from ``p``: ``k`` is the same
   one-pixel footprint under the band). The torch and ONNX code compute ``J`` as
   ``exp(|ln z(p+o) - ln z(p)|) - 1`` (the same number) and, ``s`` being increasing, take one
   smoothstep per distinct ``k`` of the max of the jumps: one subtraction per offset, not
   a division; the GLSL loop computes it as written.

4. The ink ``E = max(E_c, E_z)``, over the style's image ``I`` (composited, or
   straight-alpha RGBA ``(C, alpha)`` when the background is ``None``):

       I' = I (1 - E) + c E
       RGBA: alpha' = E + alpha (1 - E),  C' = (c E + C alpha (1 - E)) / alpha'  (0 where alpha' = 0)

Two full-screen passes in WebGL2 hold it (or one: the disc is at most
``(2 floor(rho + 1) + 1)^2`` texel reads of coverage and depth). It is
differentiable almost everywhere in the image, the coverage and the depth (the
max picks one neighbour; the foreground tests are constants).

Example:
    >>> m = torch.zeros(1, 1, 16, 16); m[..., 4:12, 4:12] = 1
    >>> out = outline(torch.ones(1, 1, 16, 16), m, width=2.0)
    >>> [float(out[0, 0, 8, x]) for x in (2, 3, 4, 5, 8)]  # the edge lies between columns 3 and 4
    [1.0, 0.0, 0.0, 1.0, 1.0]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F

from .. import defaults
from ..checks import _as_float, check_pixels, check_unit_values, clean_pixels
from ..errors import DTypeError, ParameterError, ShapeError
from ..limits import MAX_OUTLINE_WIDTH

__all__ = ["outline", "outline_ink", "disc_offsets", "check_outline_width", "check_outline_colour", "MAX_OUTLINE_WIDTH"]


ColourLike = float | Sequence[float] | torch.Tensor


def check_outline_width(width: Any, name: str = "outline") -> float:
    """``None`` or 0 -> 0.0 (no outline); else a width in pixels in ``(0, MAX_OUTLINE_WIDTH]``.

    Raises:
        DTypeError: not a number. ParameterError: negative, NaN, infinite or too wide.
    """
    if width is None:
        return 0.0
    if isinstance(width, str) and width.strip().lower() in ("none", "off", "0"):
        return 0.0
    w = _as_float(width, name)
    if not (0.0 <= w <= MAX_OUTLINE_WIDTH):
        raise ParameterError(
            f"{name}: expected a width in pixels in [0, {MAX_OUTLINE_WIDTH:g}] (0 or None: no outline), got {w}"
        )
    return w


def check_outline_colour(value: ColourLike, name: str = "outline_colour") -> tuple[float, ...]:
    """A grey level or an RGB colour, each value in ``[0, 1]``, as a tuple of 1 or 3 floats."""
    if isinstance(value, torch.Tensor):
        vals = [float(v) for v in value.detach().flatten().tolist()]
    elif isinstance(value, (list, tuple)):
        vals = [_as_float(v, f"{name}[{i}]") for i, v in enumerate(value)]
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        vals = [float(value)]
    else:
        raise DTypeError(f"{name}: expected a grey level or 3 colour values, got {type(value).__name__}")
    if len(vals) not in (1, 3):
        raise ShapeError(f"{name}: expected a grey level or 3 colour values (R, G, B), got {len(vals)} values")
    check_unit_values(torch.tensor(vals, dtype=torch.float64), name)
    return tuple(vals)


def disc_offsets(width: float) -> list[tuple[int, int, float]]:
    """The disc of step 1: ``(dy, dx, k)`` for every integer offset with ``|o| < rho + 1``, ``k`` the
    footprint weight ``clamp(rho + 1 - |o|, 0, 1)`` of step 3 (``> 0`` there)."""
    rho = 0.5 * float(width)
    r = int(math.floor(rho + 1.0))
    out = []
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            k = min(max(rho + 1.0 - math.hypot(dx, dy), 0.0), 1.0)
            if k > 0.0:
                out.append((dy, dx, k))
    return out


def _shifts(x: torch.Tensor, offsets: list[tuple[int, int, float]]) -> Any:
    """``(x(p + o), |o|, k)`` for each offset, clamp-to-edge borders."""
    r = max(max(abs(dy), abs(dx)) for dy, dx, _ in offsets)
    h, w = x.shape[-2:]
    xp = F.pad(x, (r, r, r, r), mode="replicate") if r > 0 else x
    for dy, dx, k in offsets:
        yield xp[..., r + dy : r + dy + h, r + dx : r + dx + w], math.hypot(dy, dx), k


def _smoothstep(e0: float, e1: float, x: torch.Tensor) -> torch.Tensor:
    t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def outline_ink(
    mask: torch.Tensor,
    depth: torch.Tensor | None = None,
    width: float = defaults.OUTLINE_WIDTH,
    depth_jump: float = defaults.OUTLINE_DEPTH_JUMP,
) -> torch.Tensor:
    """The ink ``E (B, 1, H, W)`` in ``[0, 1]`` of the module docstring's formula (checked inputs).

    Args:
        mask: ``(B, 1, H, W)`` coverage in ``[0, 1]``.
        depth: ``(B, 1, H, W)`` positive depth, 0 on background, or ``None`` (coverage edges only).
        width: the band's width in pixels (> 0).
        depth_jump: ``tau``, the relative depth jump where the depth edge starts (full at ``2 tau``).
    """
    offsets = disc_offsets(width)
    rho = 0.5 * float(width)
    big = rho + 2.0
    # D_in = min_o |o| + a(q) with a = 1/2 - m where m > 0, and D_out likewise with b = m - 1/2 where
    # m < 1: a and b once per image, then one add and one min per offset (on both at once)
    ab = torch.cat(
        [
            torch.where(mask > 0, 0.5 - mask, mask.new_tensor(big)),
            torch.where(mask < 1, mask - 0.5, mask.new_tensor(big)),
        ],
        dim=1,
    )
    acc = None
    for so, dist, _ in _shifts(ab, offsets):
        t = so + dist
        acc = t if acc is None else torch.minimum(acc, t)
    d_edge = torch.maximum(acc[:, :1], acc[:, 1:]).clamp_max(big)  # type: ignore[index]
    ink = (rho + 0.5 - d_edge).clamp(0.0, 1.0)
    if depth is None:
        return ink
    # |z_q - z_p| / min(z_q, z_p) = exp(|ln z_q - ln z_p|) - 1, increasing in |ln z_q - ln z_p|, and the
    # smoothstep is increasing: per weight k, max_o s(J) = s(max_o J), so one smoothstep per distinct k
    fg = (mask > 0).to(mask.dtype)
    lz = torch.log(torch.where(fg > 0, depth, torch.ones_like(depth)).clamp_min(1e-12)) * fg
    both = torch.cat([lz, fg], dim=1)
    by_k: dict[float, torch.Tensor] = {}
    for so, _, k in _shifts(both, offsets):
        j = (so[:, :1] - lz).abs() * so[:, 1:]
        by_k[k] = j if k not in by_k else torch.maximum(by_k[k], j)
    ez = None
    for k, j in by_k.items():
        e = _smoothstep(depth_jump, 2.0 * depth_jump, torch.expm1(j)) * k
        ez = e if ez is None else torch.maximum(ez, e)
    return torch.maximum(ink, ez * fg)  # type: ignore[operator]


def apply_ink(image: torch.Tensor, ink: torch.Tensor, colour: Sequence[float], rgba: bool) -> torch.Tensor:
    """``I' = I (1 - E) + c E`` (or the straight-alpha "over" when ``rgba``) of step 4."""
    c = torch.tensor(list(colour), dtype=image.dtype, device=image.device).view(1, -1, 1, 1)
    if rgba:
        col, alpha = image[:, :-1], image[:, -1:]
        if c.shape[1] != col.shape[1]:
            if col.shape[1] == 1:
                col = col.expand(-1, c.shape[1], -1, -1)
            elif c.shape[1] != 1:
                raise ShapeError(f"outline_colour: expected 1 or {col.shape[1]} values, got {c.shape[1]}")
        a2 = ink + alpha * (1.0 - ink)
        num = c * ink + col * (alpha * (1.0 - ink))
        col2 = torch.where(a2 > 0, num / a2.clamp_min(1e-12), torch.zeros_like(num))
        return torch.cat([col2, a2], dim=1)
    if c.shape[1] != image.shape[1]:
        if image.shape[1] == 1:
            image = image.expand(-1, c.shape[1], -1, -1)
        elif c.shape[1] != 1:
            raise ShapeError(f"outline_colour: expected 1 or {image.shape[1]} values, got {c.shape[1]}")
    return image * (1.0 - ink) + c * ink


def outline(
    image: torch.Tensor,
    mask: torch.Tensor,
    depth: torch.Tensor | None = None,
    *,
    width: float = defaults.OUTLINE_WIDTH,
    colour: ColourLike = defaults.OUTLINE_COLOUR,
    depth_jump: float = defaults.OUTLINE_DEPTH_JUMP,
    rgba: bool = False,
) -> torch.Tensor:
    """Draw the outline of ``mask`` (and of ``depth``'s discontinuities) over ``image``.

    Args:
        image: ``(B, C, H, W)`` a style's output, composited over its background
            (or straight-alpha RGBA with ``rgba=True``: the last channel is alpha).
        mask: ``(B, 1, H, W)`` coverage in ``[0, 1]`` (clamped; NaN/inf count as 0).
        depth: ``(B, 1, H, W)`` positive depth along the view axis, 0 on background, or
            ``None`` for the silhouette alone.
        width: the line's width in pixels, ``(0, MAX_OUTLINE_WIDTH]``; 0 returns ``image``.
        colour: a grey level or an RGB colour in ``[0, 1]`` (a grey image becomes RGB).
        depth_jump: the relative depth jump ``tau`` where an interior line starts (> 0).
        rgba: ``image``'s last channel is alpha (a style's ``background=None`` output).

    Returns:
        ``(B, C', H, W)``: ``C' = C``, or 3 (+ alpha) for an RGB colour over a grey image.

    Raises:
        ShapeError, DTypeError, DeviceError: bad tensors. ParameterError: a bad width, colour or jump.
    """
    w = check_outline_width(width, "width")
    col = check_outline_colour(colour, "colour")
    tau = _as_float(depth_jump, "depth_jump")
    if not (tau > 0.0 and math.isfinite(tau)):
        raise ParameterError(f"depth_jump: expected a relative jump > 0, got {tau}")
    check_pixels(image=image, mask=mask, depth=depth)
    if rgba and image.shape[1] < 2:
        raise ShapeError(
            f"image: expected colour channels and an alpha channel with rgba=True, got {image.shape[1]} channel(s)"
        )
    if w == 0.0:
        return image
    _, mask = clean_pixels(image, mask.to(image.dtype))
    if depth is not None:
        depth = torch.nan_to_num(depth.to(image.dtype), nan=0.0, posinf=0.0, neginf=0.0).clamp_min(0.0)
    return apply_ink(image, outline_ink(mask, depth, w, tau), col, rgba)
