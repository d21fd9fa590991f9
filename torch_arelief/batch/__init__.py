"""Datasets at scale: render folders of meshes into PNGs, G-buffers and a manifest, resumably.

``arelief batch`` (:mod:`.cli`) and :func:`run_batch` turn mesh files into a
training set, in a local process pool or as Ray tasks; :class:`BatchDataset`
reads it back as tensors. The image-space core does not import this package,
and importing it is cheap (names load on first use, so ``arelief --help``
does not pay for torch).
"""
from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "BatchConfig": "config", "DEFAULT_STYLES": "config",
    "BatchDataset": "dataset", "read_manifest": "dataset",
    "MeshTask": "inputs", "discover_meshes": "inputs", "mesh_extensions": "inputs",
    "MANIFEST": "runner", "BatchSummary": "runner", "default_workers": "runner", "run_batch": "runner",
    "ViewSampler": "views", "ViewSpec": "views", "load_camera_file": "views", "parse_cameras": "views",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'torch_arelief.batch' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
