"""Rendering: cameras and lights, the headless EGL context, the GL G-buffer rasterizer.

``Camera`` and ``Light`` are pure numpy/torch; the context and the rasterizer
import moderngl lazily (extra ``gl``), so ``import torch_arelief.render``
works without it.
"""
from __future__ import annotations

import importlib
from typing import Any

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


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'torch_arelief.render' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
