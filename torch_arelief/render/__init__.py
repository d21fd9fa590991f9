"""Rendering: cameras and lights, the headless EGL context, the GL G-buffer rasterizer.

``Camera`` and ``Light`` are pure numpy/torch; the context and the rasterizer
import moderngl lazily (extra ``gl``), so ``import torch_arelief.render``
works without it.
"""

from __future__ import annotations

from .._lazy import lazy_attributes

_LAZY = {
    "Camera": "camera",
    "Light": "camera",
    "GLRasterizer": "rasterizer",
    "rasterize": "rasterizer",
    "create_context": "context",
    "context_info": "context",
    "load_shader": "context",
    "build_program": "context",
}
__all__ = sorted(_LAZY)


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
