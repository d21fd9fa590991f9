"""Temporal coherence, measured on float frames (never on decoded video).

Three numbers, each a property a viewer sees:

- **continuity** (:func:`continuity_slope`): the log-log slope of the mean
  absolute frame difference against the step size, over small steps
  ``h, 2h, 4h``. A style that changes continuously with the animation
  parameter has a difference proportional to the step (slope 1); one that
  pops (a pixel switching class, a rescaled ``L0``) changes by a fixed amount
  however small the step (slope near 0).
- **pops** (:func:`pops_ratio`): the largest frame-to-frame change over the
  median at constant speed; 1 for an even animation, large when one frame
  jumps.
- **relative flicker** (:func:`relative_flicker`): a style's mean
  frame-to-frame change divided by Lambert's on the same frames, so the
  motion itself cancels out and what remains is how much the style amplifies
  it.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
import torch

from .._checks import check_tensor
from ..errors import ParameterError, ShapeError

__all__ = [
    "frame_differences",
    "mean_abs_difference",
    "continuity_slope",
    "pops_ratio",
    "relative_flicker",
    "measure_continuity",
]


def _frames(x: Any, name: str) -> torch.Tensor:
    check_tensor(x, name)
    if x.dim() != 4 or x.shape[0] < 2:
        raise ShapeError(f"{name}: expected float frames (T, C, H, W) with T >= 2, got shape {tuple(x.shape)}")
    if not x.is_floating_point():
        raise ShapeError(f"{name}: expected float frames (measure before quantising), got dtype {x.dtype}")
    return x


def mean_abs_difference(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean absolute difference of two images (or batches), per batch item when 4-D."""
    if a.shape != b.shape:
        raise ShapeError(f"images: expected equal shapes, got {tuple(a.shape)} and {tuple(b.shape)}")
    d = (a.double() - b.double()).abs()
    return d.flatten(1).mean(1) if d.dim() == 4 else d.mean()


def frame_differences(frames: torch.Tensor) -> torch.Tensor:
    """``(T - 1,)`` mean absolute difference between consecutive frames of ``(T, C, H, W)``."""
    f = _frames(frames, "frames")
    return mean_abs_difference(f[1:], f[:-1])


def continuity_slope(steps: Sequence[float], differences: Sequence[float]) -> float:
    """Least-squares slope of ``log(difference)`` against ``log(step)``.

    Raises:
        ParameterError: fewer than two steps, non-positive steps, or lengths differ.
    """
    h = np.asarray(steps, np.float64)
    d = np.asarray(differences, np.float64)
    if h.shape != d.shape or h.ndim != 1 or len(h) < 2:
        raise ParameterError(f"steps, differences: expected two 1-D sequences of the same length >= 2, got {h.shape} and {d.shape}")
    if (h <= 0).any():
        raise ParameterError("steps: expected positive step sizes")
    # A style that does not change at all has no slope to speak of: 0 differences read as tiny ones.
    d = np.maximum(d, 1e-12)
    return float(np.polyfit(np.log(h), np.log(d), 1)[0])


def measure_continuity(render: Callable[[Sequence[float]], torch.Tensor], origins: Sequence[float],
                       steps: Sequence[float]) -> float:
    """Continuity slope of ``render`` (parameter values -> ``(N, C, H, W)`` float frames).

    For every origin ``t0`` it renders ``t0`` and ``t0 + h`` for each step
    ``h`` (one call), averages the differences over origins, and fits the slope.
    """
    params: list[float] = []
    for t0 in origins:
        params += [t0] + [t0 + h for h in steps]
    img = render(params)
    k = len(steps) + 1
    if img.dim() != 4 or img.shape[0] != len(params):
        raise ShapeError(f"render: expected ({len(params)}, C, H, W) frames, got {tuple(img.shape)}")
    d = np.zeros(len(steps))
    for o in range(len(origins)):
        base = img[o * k]
        for j in range(len(steps)):
            d[j] += float(mean_abs_difference(img[o * k + 1 + j], base))
    return continuity_slope(steps, d / len(origins))


def pops_ratio(frames: torch.Tensor) -> float:
    """Largest frame-to-frame change over the median (>= 1; inf if the median is 0 and a frame changes)."""
    d = frame_differences(frames).numpy()
    med = float(np.median(d))
    top = float(d.max())
    if med <= 0:
        return 1.0 if top <= 0 else float("inf")
    return top / med


def relative_flicker(style_frames: torch.Tensor, lambert_frames: torch.Tensor) -> float:
    """Mean frame-to-frame change of a style over Lambert's, for the same animation."""
    a = frame_differences(style_frames)
    b = frame_differences(lambert_frames)
    if a.shape != b.shape:
        raise ShapeError(f"frames: expected the same number of frames, got {a.shape[0] + 1} and {b.shape[0] + 1}")
    den = float(b.mean())
    if den <= 0:
        raise ParameterError("lambert_frames: Lambert does not change between frames; flicker is undefined")
    return float(a.mean()) / den
