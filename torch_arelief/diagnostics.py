"""Picture-quality figures: hard steps (seams) and speckle (issue #25, items 3 and 4).

Two numbers an artist's eye reads at a glance, measured on a rendered image and
its coverage mask, so a change to a style can be judged without looking:

- :func:`hard_steps`: the share of neighbouring interior pixel pairs whose values
  differ by more than ``threshold`` (0.2 by default). A smooth shading of a smooth
  surface has almost none; seams, sticker edges and salt-and-pepper noise add
  them. Pairs within ``margin`` pixels of the silhouette are left out: the
  silhouette is a real discontinuity of every style.
- :func:`speckle`: the number of 8-connected regions of one tone smaller than
  ``max_area`` pixels (20 by default), counted over every tone of a picture
  quantised at ``edges`` (for cel shading's black / grey / white, ``(0.25, 0.75)``).
  Scan noise turns cel and X-Toon pictures into many such islands; a feature a
  viewer reads (a crease, an eye) is larger at 512².

Both work on ``(B, C, H, W)`` images (a colour image is judged on its mean over
channels) and ``(B, 1, H, W)`` masks, and return one value per image.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from .checks import (
    _as_float,
    check_float,
    check_int,
    check_positive,
    check_shape,
    check_tensor,
)
from .errors import ParameterError

__all__ = ["CEL_TONE_EDGES", "DEFAULT_SPECKLE_AREA", "DEFAULT_STEP", "hard_steps", "interior", "speckle", "speckle_map"]

#: A neighbour difference above this is a hard step (the issue's measure: 0.2 of the full range).
DEFAULT_STEP = 0.2
#: Regions of one tone smaller than this many pixels are speckle (at 512²).
DEFAULT_SPECKLE_AREA = 20
#: Tone edges of cel shading with the convexity ARM: black (< 1/4), the grey of saddles and planes, white (> 3/4).
CEL_TONE_EDGES = (0.25, 0.75)


def _check(image: Any, mask: Any) -> tuple[torch.Tensor, torch.Tensor]:
    check_tensor(image, "image")
    dims = check_shape(image, ["B", "C", "H", "W"], "image")
    check_float(image, "image")
    check_tensor(mask, "mask")
    check_shape(mask, [str(dims["B"]), "1", str(dims["H"]), str(dims["W"])], "mask")
    check_float(mask, "mask")
    return image.detach().float().mean(dim=1).cpu(), mask.detach().float()[:, 0].cpu()


def interior(mask: torch.Tensor, margin: int = 2) -> np.ndarray:
    """``(B, H, W)`` bool: full-coverage pixels at least ``margin`` pixels (8-connected) from any
    pixel that is not fully covered, or from the image border."""
    from scipy import ndimage

    margin = check_int(margin, "margin", 0, 64)
    m = mask.detach().float().cpu().numpy()
    if m.ndim == 4:
        m = m[:, 0]
    full = np.nan_to_num(m, nan=0.0) >= 0.999
    if margin == 0:
        return full
    st = np.ones((1, 3, 3), dtype=bool)
    return ndimage.binary_erosion(full, structure=st, iterations=margin, border_value=0)


def hard_steps(
    image: torch.Tensor, mask: torch.Tensor, threshold: float = DEFAULT_STEP, *, margin: int = 2
) -> torch.Tensor:
    """Share of horizontal and vertical neighbour pairs inside the silhouette that differ by more
    than ``threshold``.

    Args:
        image: ``(B, C, H, W)`` picture (values in ``[0, 1]``; colour is judged on its channel mean).
        mask: ``(B, 1, H, W)`` coverage.
        threshold: the step, > 0.
        margin: pairs with a pixel within this many pixels of the silhouette are left out.

    Returns:
        ``(B,)`` float64 in ``[0, 1]`` (0 where no interior pair exists).

    Raises:
        ShapeError, DTypeError: bad shapes or dtypes. ParameterError: ``threshold <= 0``, a bad ``margin``.

    Example:
        >>> img = torch.zeros(1, 1, 16, 16); img[..., 8:] = 1.0
        >>> # one step per row: 16 steps among 16 * 15 horizontal + 15 * 16 vertical pairs = 1/30
        >>> round(float(hard_steps(img, torch.ones(1, 1, 16, 16), margin=0)), 4)
        0.0333
    """
    grey, m = _check(image, mask)
    threshold = check_positive(threshold, "threshold")
    inside = torch.from_numpy(interior(m[:, None], margin))
    g = grey.numpy()
    out = []
    for b in range(g.shape[0]):
        ins = inside[b].numpy()
        steps = pairs = 0
        for a0, a1 in (
            ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
            ((slice(1, None), slice(None)), (slice(None, -1), slice(None))),
        ):
            both = ins[a0] & ins[a1]
            diff = np.abs(g[b][a0] - g[b][a1])
            steps += int((both & (diff > threshold)).sum())
            pairs += int(both.sum())
        out.append(steps / pairs if pairs else 0.0)
    return torch.tensor(out, dtype=torch.float64)


def speckle(
    image: torch.Tensor,
    mask: torch.Tensor,
    edges: Sequence[float] = CEL_TONE_EDGES,
    *,
    max_area: int = DEFAULT_SPECKLE_AREA,
    margin: int = 2,
) -> torch.Tensor:
    """Number of 8-connected one-tone regions under ``max_area`` pixels, over every tone.

    The picture (its channel mean) is quantised into ``len(edges) + 1`` tones at the
    increasing ``edges``; each tone's full-coverage pixels are labelled 8-connected, and every
    region smaller than ``max_area`` pixels that is enclosed by one other tone counts. Left out:
    regions that reach within ``margin`` pixels of the silhouette (thin lit or shaded rims along
    the outline are the outline's), and regions between two other tones (the one-pixel strip of
    intermediate values a filtered step between two tones leaves, e.g. X-Toon's terminator).

    Args:
        image: ``(B, C, H, W)`` picture.
        mask: ``(B, 1, H, W)`` coverage.
        edges: increasing tone edges (at least one), e.g. :data:`CEL_TONE_EDGES`.
        max_area: regions of fewer pixels are speckle (>= 1).
        margin: the silhouette band, in pixels (:func:`interior`).

    Returns:
        ``(B,)`` int64 counts.

    Raises:
        ShapeError, DTypeError: bad shapes or dtypes. ParameterError: ``edges`` empty, not finite or
        not increasing; a bad ``max_area`` or ``margin``.

    Example:
        >>> img = torch.ones(1, 1, 32, 32); img[..., 10, 10] = 0.0  # one black pixel on white
        >>> int(speckle(img, torch.ones(1, 1, 32, 32)))
        1
    """
    return torch.tensor([c for c, _ in _specks(image, mask, edges, max_area, margin)], dtype=torch.int64)


def speckle_map(
    image: torch.Tensor,
    mask: torch.Tensor,
    edges: Sequence[float] = CEL_TONE_EDGES,
    *,
    max_area: int = DEFAULT_SPECKLE_AREA,
    margin: int = 2,
) -> torch.Tensor:
    """``(B, 1, H, W)`` bool: the pixels of the regions :func:`speckle` counts (to draw them)."""
    return torch.from_numpy(np.stack([m for _, m in _specks(image, mask, edges, max_area, margin)]))[:, None]


def _island(lab: np.ndarray, i: int, tones: np.ndarray, full: np.ndarray, st: np.ndarray) -> bool:
    """Whether region ``i`` of ``lab`` is enclosed by pixels of one other tone (a speck), rather
    than lying between two tones (the one-pixel strip a sharp, filtered edge leaves)."""
    from scipy import ndimage

    ys, xs = np.nonzero(lab == i)
    y0, y1 = max(ys.min() - 1, 0), ys.max() + 2
    x0, x1 = max(xs.min() - 1, 0), xs.max() + 2
    reg = lab[y0:y1, x0:x1] == i
    ring = ndimage.binary_dilation(reg, structure=st) & ~reg & full[y0:y1, x0:x1]
    return len(np.unique(tones[y0:y1, x0:x1][ring])) == 1


def _specks(image: Any, mask: Any, edges: Sequence[float], max_area: int, margin: int) -> list[tuple[int, np.ndarray]]:
    from scipy import ndimage

    grey, m = _check(image, mask)
    if isinstance(edges, (str, bytes)) or not hasattr(edges, "__len__") or len(edges) == 0:
        raise ParameterError(f"edges: expected a non-empty sequence of increasing tone edges, got {edges!r}")
    e = [_as_float(x, f"edges[{i}]") for i, x in enumerate(edges)]
    if any(not b > a for a, b in zip(e, e[1:])) or not all(np.isfinite(e)):
        raise ParameterError(f"edges: expected finite, increasing values, got {e}")
    max_area = check_int(max_area, "max_area", 1)
    full = interior(m[:, None], 0)
    inside = interior(m[:, None], margin)
    tones = np.digitize(grey.numpy(), np.asarray(e))
    st = np.ones((3, 3), dtype=bool)
    out = []
    for b in range(tones.shape[0]):
        count, where = 0, np.zeros(tones.shape[1:], dtype=bool)
        for t in range(len(e) + 1):
            lab, num = ndimage.label(full[b] & (tones[b] == t), structure=st)
            if num:
                area = np.bincount(lab.ravel(), minlength=num + 1)
                # a region reaching into the silhouette band is a rim, not a speck
                rim = np.zeros(num + 1, dtype=bool)
                rim[np.unique(lab[full[b] & ~inside[b]])] = True
                small = (area < max_area) & ~rim
                small[0] = False
                for i in np.flatnonzero(small):
                    if not _island(lab, int(i), tones[b], full[b], st):
                        small[i] = False
                count += int(small.sum())
                where |= small[lab]
        out.append((count, where))
    return out
