"""Temporal coherence, measured on float frames (never on decoded video).

Three numbers, each a property a viewer sees:

- **continuity** (:func:`continuity_slope`): the log-log slope of the mean
  absolute frame difference against the step size, over small steps
  ``h, 2h, 4h``. A style that changes continuously with the animation
  parameter has a difference proportional to the step (slope 1); one that
  pops (a pixel switching class, a rescaled ``L0``) changes by a fixed amount
  however small the step (slope near 0). Averaged over several origins
  ``t0``; :func:`continuity_statistics` gives the slope with its bootstrap
  standard error over the origins, which matters for thresholded styles
  (cel, counter-shading): their difference counts pixels that switch, a few
  hundred at small steps, often whole regions at once, so one origin's slope
  is noisy (measured on the ogre blend: per-origin slopes of counter-shading
  from 0.5 to 1.2, Lambert's from 0.8 to 1.1).
- **pops** (:func:`pops_ratio`): the largest frame-to-frame change over the
  median at constant speed; 1 for an even animation, large when one frame
  jumps.
- **relative flicker** (:func:`relative_flicker`): a style's mean
  frame-to-frame change divided by Lambert's on the same frames, so the
  motion itself cancels out and what remains is how much the style amplifies
  it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..checks import check_tensor
from ..errors import ParameterError, ShapeError

__all__ = [
    "frame_differences",
    "mean_abs_difference",
    "continuity_slope",
    "pops_ratio",
    "relative_flicker",
    "measure_continuity",
    "Continuity",
    "continuity_statistics",
    "measure_continuity_statistics",
    "continuity_parameters",
    "step_differences",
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
        raise ParameterError(
            f"steps, differences: expected two 1-D sequences of the same length >= 2, got {h.shape} and {d.shape}"
        )
    if (h <= 0).any():
        raise ParameterError("steps: expected positive step sizes")
    # A style that does not change at all has no slope to speak of: 0 differences read as tiny ones.
    d = np.maximum(d, 1e-12)
    return float(np.polyfit(np.log(h), np.log(d), 1)[0])


@dataclass(frozen=True)
class Continuity:
    """A continuity slope with its uncertainty (:func:`continuity_statistics`).

    Attributes:
        slope: the slope of the differences averaged over the origins (what
            :func:`measure_continuity` returns).
        stderr: its bootstrap standard error over the origins (``nan`` for one origin).
        per_origin: each origin's own slope.
        differences: ``(origins, steps)`` mean absolute differences.
    """

    slope: float
    stderr: float
    per_origin: tuple[float, ...]
    differences: np.ndarray

    def __str__(self) -> str:
        return f"{self.slope:.2f} +- {self.stderr:.2f}"


def _difference_table(steps: Sequence[float], differences: Any) -> tuple[np.ndarray, np.ndarray]:
    h = np.asarray(steps, np.float64)
    try:
        d = np.asarray(differences, np.float64)
    except (TypeError, ValueError) as e:
        raise ParameterError(
            f"differences: expected an (origins, steps) array of numbers, got {type(differences).__name__}"
        ) from e
    if d.ndim != 2 or h.ndim != 1 or d.shape[1] != h.shape[0] or d.shape[0] < 1:
        raise ShapeError(
            f"differences: expected (origins, steps) = (O >= 1, {h.shape[0] if h.ndim == 1 else '?'}), "
            f"got shape {d.shape}"
        )
    if not np.isfinite(d).all() or (d < 0).any():
        raise ParameterError("differences: expected finite, non-negative mean absolute differences")
    return h, d


def continuity_statistics(
    steps: Sequence[float], differences: Any, *, resamples: int = 2000, seed: int = 0
) -> Continuity:
    """The pooled continuity slope of ``(origins, steps)`` differences and its bootstrap standard error.

    The slope is :func:`continuity_slope` of the differences averaged over the
    origins; the standard error is the standard deviation of the same slope
    over ``resamples`` resamplings of the origins with replacement (seeded:
    the same inputs give the same figure).

    Raises:
        ShapeError: ``differences`` is not ``(O, len(steps))``.
        ParameterError: negative or non-finite differences, bad steps, ``resamples < 1``.
    """
    h, d = _difference_table(steps, differences)
    if isinstance(resamples, bool) or not isinstance(resamples, int) or resamples < 1:
        raise ParameterError(f"resamples: expected an int >= 1, got {resamples!r}")
    slope = continuity_slope(h, d.mean(0))
    per = tuple(continuity_slope(h, row) for row in d)
    n = d.shape[0]
    if n < 2:
        return Continuity(slope, float("nan"), per, d)
    idx = np.random.default_rng(seed).integers(0, n, size=(resamples, n))
    pooled = np.maximum(d[idx].mean(1), 1e-12)  # (resamples, steps)
    x = np.log(h) - np.log(h).mean()
    y = np.log(pooled)
    boot = (y * x).sum(1) / (x * x).sum()  # least-squares slopes, all resamples at once
    return Continuity(slope, float(boot.std(ddof=1)) if resamples > 1 else 0.0, per, d)


def continuity_parameters(origins: Sequence[float], steps: Sequence[float]) -> list[float]:
    """The parameter values a continuity measurement renders: ``t0, t0 + h_1, ..., t0 + h_J`` per origin."""
    params: list[float] = []
    for t0 in origins:
        params += [t0] + [t0 + h for h in steps]
    return params


def step_differences(frames: torch.Tensor, origins: int, steps: int) -> np.ndarray:
    """``(origins, steps)`` mean absolute differences of frames rendered at :func:`continuity_parameters`:
    ``frames[o (steps + 1) + 1 + j]`` against ``frames[o (steps + 1)]``.

    Raises:
        ShapeError: ``frames`` is not ``(origins (steps + 1), C, H, W)``.
    """
    n = origins * (steps + 1)
    if not isinstance(frames, torch.Tensor) or frames.dim() != 4 or frames.shape[0] != n:
        got = tuple(frames.shape) if isinstance(frames, torch.Tensor) else type(frames).__name__
        raise ShapeError(f"render: expected ({n}, C, H, W) frames, got {got}")
    f = frames.reshape(origins, steps + 1, -1).double()
    return (f[:, 1:] - f[:, :1]).abs().mean(-1).numpy()


def _render_differences(
    render: Callable[[Sequence[float]], torch.Tensor], origins: Sequence[float], steps: Sequence[float]
) -> np.ndarray:
    return step_differences(render(continuity_parameters(origins, steps)), len(origins), len(steps))


def measure_continuity(
    render: Callable[[Sequence[float]], torch.Tensor], origins: Sequence[float], steps: Sequence[float]
) -> float:
    """Continuity slope of ``render`` (parameter values -> ``(N, C, H, W)`` float frames).

    For every origin ``t0`` it renders ``t0`` and ``t0 + h`` for each step
    ``h`` (one call), averages the differences over origins, and fits the slope.
    """
    return continuity_slope(steps, _render_differences(render, origins, steps).mean(0))


def measure_continuity_statistics(
    render: Callable[[Sequence[float]], torch.Tensor], origins: Sequence[float], steps: Sequence[float], **kwargs: Any
) -> Continuity:
    """:func:`measure_continuity` with the per-origin slopes and the standard error
    (:func:`continuity_statistics`; ``kwargs``: ``resamples``, ``seed``)."""
    return continuity_statistics(steps, _render_differences(render, origins, steps), **kwargs)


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
