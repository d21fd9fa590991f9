"""Shading styles driven by the relief value ``r = ARM(S)`` (the paper's section 2).

Each style is a function (the math, given tensors and ``r``) plus a thin module,
a :class:`~torch_arelief.styles.base.StyleBase`, that runs the whole pipeline from a
:class:`~torch_arelief.GBuffer`: descriptor, ARM lookup, style, compositing.
:data:`STYLES` (:mod:`torch_arelief.styles.registry`) lists them by name.
"""

from __future__ import annotations

from .._lazy import lazy_attributes
from .registry import STYLES, StyleSpec, style_names, style_spec

_LAZY = {
    "StyleBase": "base",
    "cel_shading": "cel",
    "CelShading": "cel",
    "lambert_shading": "lambert",
    "LambertShading": "lambert",
    "xtoon_shading": "xtoon",
    "XToonShading": "xtoon",
    "counter_shading": "counter",
    "CounterShading": "counter",
    "exaggerated_shading": "exaggerated",
    "ExaggeratedShading": "exaggerated",
    "line_drawing": "lines",
    "LineShading": "lines",
}
__all__ = sorted(_LAZY) + ["STYLES", "StyleSpec", "style_names", "style_spec"]


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
