"""Principal curvatures cached on disk by the mesh's content hash.

libigl's fit takes 1-2 s per 100k vertices; batch renderers and training
data pipelines see the same meshes in many processes and many runs. The cache
file is ``<dir>/<sha256 of the geometry>-r<radius>-v<FORMAT>.npz`` holding
``k1, k2, bad``; it is written atomically, so concurrent workers and killed
runs never leave a corrupt entry (at worst two workers compute the same mesh
once each). A file that cannot be read is recomputed and replaced.

The folder is, in order: the ``cache_dir`` argument, ``$ARELIEF_CACHE``,
``$XDG_CACHE_HOME/torch_arelief``, ``~/.cache/torch_arelief``.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_write
from ..checks import check_int
from .curvature import PrincipalCurvatures, _as_mesh, principal_curvatures

__all__ = ["default_cache_dir", "cached_principal_curvatures", "curvature_cache_path"]

#: Bumped when the stored arrays or the backend's results change meaning.
FORMAT = 1


def default_cache_dir() -> Path:
    """The cache folder when none is given (see the module docstring)."""
    env = os.environ.get("ARELIEF_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "torch_arelief"


def curvature_cache_path(mesh: Any, cache_dir: str | os.PathLike[str] | None = None, *, radius: int = 5) -> Path:
    """Where the curvature of ``mesh`` at ``radius`` is (or would be) cached."""
    m = _as_mesh(mesh)
    radius = check_int(radius, "radius", minimum=2)
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return folder / "curvature" / f"{m.content_hash}-r{radius}-v{FORMAT}.npz"


def cached_principal_curvatures(
    mesh: Any, cache_dir: str | os.PathLike[str] | None = None, *, radius: int = 5
) -> tuple[PrincipalCurvatures, bool]:
    """:func:`~torch_arelief.geometry.curvature.principal_curvatures`, read from or written to disk.

    The result is also put in ``mesh.cache``, so the rasterizer uses it without
    recomputing.

    Args:
        mesh: a :class:`~torch_arelief.geometry.mesh.Mesh`.
        cache_dir: the cache folder (see the module docstring for the default).
        radius: k-ring size of libigl's fit, as in ``principal_curvatures``.

    Returns:
        ``(curvatures, hit)``: ``hit`` is True when they came from disk.

    Raises:
        The errors of ``principal_curvatures``; ``OSError`` when the folder
        cannot be created or written.
    """
    m = _as_mesh(mesh)
    path = curvature_cache_path(m, cache_dir, radius=radius)
    key = f"principal_curvatures:r{radius}"
    if key in m.cache:
        return m.cache[key], False
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                pc = PrincipalCurvatures(z["k1"], z["k2"], z["bad"])
            if pc.k1.shape == (m.num_vertices,) and pc.k2.shape == pc.k1.shape == pc.bad.shape:
                m.cache[key] = pc
                return pc, True
        except (OSError, KeyError, ValueError, zipfile.BadZipFile):
            pass  # unreadable or foreign: recompute and replace below
    pc = principal_curvatures(m, radius=radius)
    with atomic_write(path) as tmp:
        np.savez(tmp, k1=pc.k1, k2=pc.k2, bad=pc.bad)
    return pc, False
