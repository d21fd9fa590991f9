"""The planar ramp shared by every path that turns curvatures into D.

``D = K / |K|`` is undefined where the surface is flat. A hard cut at
``|K| < t`` switches pixels on and off as a deforming surface passes through
flatness, so both the mesh path and the image path weight D by a smooth ramp of
``x = |K| / t``:

    w(x) = smoothstep(RAMP_LOW, RAMP_HIGH, x),   D = w(|K| / t) * K / |K|

``w`` is 0 below ``RAMP_LOW * t``, 1 above ``RAMP_HIGH * t`` and C1 in between
(the width of the transition is ``(RAMP_HIGH - RAMP_LOW) * t = t``, centred on
the threshold itself, so ``t`` keeps its meaning: half weight at ``|K| = t``).
``t = 0`` means "no planar region": ``w = 1`` wherever ``|K| > 0``.

Works on numpy arrays and torch tensors alike (same formula, same dtype out).
"""

from __future__ import annotations

from typing import Any

__all__ = ["RAMP_LOW", "RAMP_HIGH", "planar_ramp"]

RAMP_LOW = 0.5
RAMP_HIGH = 1.5


def planar_ramp(norm: Any, threshold: float) -> Any:
    """Weight in ``[0, 1]`` of D for curvature magnitudes ``norm = |K|`` (see the module docstring).

    Args:
        norm: ``|K|``, a numpy array or torch tensor (>= 0; non-finite entries give 0).
        threshold: the planar threshold ``t`` (>= 0), in the units of ``norm``.

    Returns:
        An array or tensor like ``norm`` with the weight.

    Example:
        >>> import numpy as np
        >>> planar_ramp(np.array([0.0, 0.5, 1.0, 1.5, 3.0]), 1.0).tolist()
        [0.0, 0.0, 0.5, 1.0, 1.0]
    """
    if threshold <= 0:
        w = (norm > 0) * 1.0
    else:
        x = (norm / threshold - RAMP_LOW) / (RAMP_HIGH - RAMP_LOW)
        x = x.clip(0.0, 1.0)
        w = x * x * (3.0 - 2.0 * x)
    finite = (norm == norm) & (norm < float("inf"))
    if hasattr(w, "masked_fill"):
        return w.masked_fill(~finite, 0.0)
    import numpy as np

    return np.where(finite, w, 0.0)
