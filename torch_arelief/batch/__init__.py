"""Datasets at scale: render folders of meshes into PNGs, G-buffers and a manifest, resumably.

``arelief batch`` (:mod:`.cli`) and :func:`run_batch` turn mesh files into a
training set, in a local process pool or as Ray tasks; :class:`BatchDataset`
reads it back as tensors. The image-space core does not import this package,
and importing it is cheap (names load on first use, so ``arelief --help``
does not pay for torch).
"""

from __future__ import annotations

from .._lazy import lazy_attributes

_LAZY = {
    "BatchConfig": "config",
    "DEFAULT_STYLES": "config",
    "BatchDataset": "dataset",
    "read_manifest": "dataset",
    "MeshTask": "inputs",
    "discover_meshes": "inputs",
    "mesh_extensions": "inputs",
    "MANIFEST": "runner",
    "BatchSummary": "runner",
    "default_workers": "runner",
    "run_batch": "runner",
    "ViewSampler": "views",
    "ViewSpec": "views",
    "load_camera_file": "views",
    "parse_cameras": "views",
}

__all__ = sorted(_LAZY)


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
