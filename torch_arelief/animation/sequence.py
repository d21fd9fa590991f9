"""Animated meshes: frames with shared faces.

A :class:`MeshSequence` holds ``T`` frames of ``V`` vertices over one fixed
face list, from a ``(T, V, 3)`` array, from files with identical connectivity
(:meth:`MeshSequence.from_files`) or from linear blend shapes
``V(w) = B0 + sum_k w_k (B_k - B0)`` with keyframed weights
(:meth:`MeshSequence.from_blend`). Every frame is checked on construction, so
a bad frame is reported (with its index and the offending vertex) before any
rendering starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..checks import check_int
from ..errors import DTypeError, MeshError, ParameterError, ShapeError
from ..geometry.dynamic_curvature import CurvatureOperator
from ..geometry.mesh import Mesh, _read

__all__ = ["MeshSequence", "keyframe_weights"]


def _as_frames(frames: Any, name: str) -> np.ndarray:
    if isinstance(frames, torch.Tensor):
        frames = frames.detach().cpu().numpy()
    try:
        a = np.asarray(frames, dtype=np.float64)
    except (TypeError, ValueError):
        raise DTypeError(f"{name}: expected a numeric (T, V, 3) array, got {type(frames).__name__}") from None
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ShapeError(f"{name}: expected a non-empty (T, V, 3) array of frames, got shape {a.shape}")
    bad = ~np.isfinite(a).all(axis=2)
    if bad.any():
        t, v = (int(i) for i in np.argwhere(bad)[0])
        raise ParameterError(
            f"{name}: frame {t}, vertex {v} has a non-finite coordinate {a[t, v].tolist()} "
            f"({int(bad.sum())} non-finite vertices in all)"
        )
    return a


def keyframe_weights(keys: Any, num_frames: int) -> np.ndarray:
    """Blend weights for ``num_frames`` frames, linear between evenly spaced keyframes.

    Args:
        keys: ``(N, K)`` weights of ``N >= 1`` keyframes for ``K`` targets
            (``(N,)`` is read as one target).
        num_frames: ``T >= 1``; the first frame is the first key, the last
            frame the last key.

    Returns:
        ``(T, K)`` float64 weights.

    Raises:
        ShapeError: ``keys`` is not 1-D or 2-D, or empty.
        ParameterError: non-finite weights.

    Example:
        >>> keyframe_weights([[0.0], [1.0]], 3).ravel().tolist()
        [0.0, 0.5, 1.0]
    """
    k = np.asarray(keys, dtype=np.float64)
    if k.ndim == 1:
        k = k[:, None]
    if k.ndim != 2 or k.shape[0] == 0 or k.shape[1] == 0:
        raise ShapeError(f"keys: expected (N, K) keyframe weights, got shape {np.shape(keys)}")
    if not np.isfinite(k).all():
        raise ParameterError("keys: expected finite weights, got NaN or infinity")
    t = check_int(num_frames, "num_frames", minimum=1)
    if k.shape[0] == 1 or t == 1:
        return np.repeat(k[:1], t, axis=0)
    pos = np.linspace(0.0, k.shape[0] - 1, t)
    i0 = np.minimum(np.floor(pos).astype(int), k.shape[0] - 2)
    a = (pos - i0)[:, None]
    return (1 - a) * k[i0] + a * k[i0 + 1]


class MeshSequence:
    """``T`` frames of one triangle mesh (fixed faces): the input of dynamic rendering.

    Args:
        frames: ``(T, V, 3)`` vertex positions (numpy or torch).
        faces: ``(F, 3)`` triangle indices shared by every frame.
        name: what error messages and progress bars call it.

    Attributes:
        frames: ``(T, V, 3)`` float64 numpy array (read-only by convention).
        faces: ``(F, 3)`` int64.
        base: a :class:`~torch_arelief.Mesh` of frame 0: the carrier of the
            faces (and the rasterizer's GL buffers, which frames overwrite in
            place).

    Raises:
        ShapeError, DTypeError: ``frames`` not ``(T, V, 3)`` numbers.
        ParameterError: a non-finite coordinate (names the frame and vertex).
        MeshError: faces not ``(F, 3)`` or indices out of range.

    Example:
        >>> import trimesh
        >>> s = trimesh.creation.icosphere(subdivisions=2)
        >>> seq = MeshSequence(np.stack([s.vertices, 2 * s.vertices]), s.faces)
        >>> len(seq), seq.num_vertices
        (2, 162)
    """

    def __init__(self, frames: Any, faces: Any, name: str = "<sequence>") -> None:

        a = _as_frames(frames, f"{name}: frames")
        self.name = name
        self.base = Mesh(a[0], faces, name=name)
        self.frames: np.ndarray = a
        self.faces: np.ndarray = self.base.faces
        self._operator: Any = None
        self._operator_key: Any = None

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    def __repr__(self) -> str:
        return f"MeshSequence({self.name!r}, frames={len(self)}, vertices={self.num_vertices}, faces={len(self.faces)})"

    @property
    def num_vertices(self) -> int:
        return int(self.frames.shape[1])

    @property
    def num_frames(self) -> int:
        return len(self)

    @property
    def is_static(self) -> bool:
        """Whether every frame equals the first (curvature then needs computing once)."""
        return bool(np.all(self.frames == self.frames[:1]))

    def mesh(self, t: int) -> Any:
        """Frame ``t`` as a :class:`~torch_arelief.Mesh` (a new object: its own cache)."""

        t = check_int(t, "t")
        if not -len(self) <= t < len(self):
            raise ParameterError(f"t: expected a frame index in [0, {len(self) - 1}], got {t}")
        return Mesh(self.frames[t], self.faces, name=f"{self.name}[{t}]")

    def curvature_operator(self, **kwargs: Any) -> Any:
        """The :class:`~torch_arelief.geometry.dynamic_curvature.CurvatureOperator` of these faces (kept)."""

        key = tuple(sorted(kwargs.items()))
        if self._operator is None or self._operator_key != key:
            self._operator = CurvatureOperator(self.faces, self.num_vertices, **kwargs)
            self._operator_key = key
        return self._operator

    def curvatures(self, frames: Any = None, *, batch: int = 8, with_normals: bool = False, **kwargs: Any) -> Any:
        """``(T, V, 2)`` float32 ``(k1, k2)`` of every frame by ``CurvatureOperator`` (batched).

        Args:
            frames: indices of the frames (default all).
            batch: frames per operator call.
            with_normals: also return the ``(T, V, 3)`` float32 vertex normals
                the fit computed (what the rasterizer needs per frame).
            kwargs: passed to :meth:`curvature_operator` (``rings``, ``smoothing``, ``device``).
        """
        op = self.curvature_operator(**kwargs)
        idx = np.arange(len(self)) if frames is None else np.asarray(frames, dtype=np.int64)
        out = np.empty((len(idx), self.num_vertices, 2), np.float32)
        nrm = np.empty((len(idx), self.num_vertices, 3), np.float32) if with_normals else None
        for i0 in range(0, len(idx), batch):
            sel = idx[i0 : i0 + batch]
            pc = op(torch.from_numpy(self.frames[sel]))
            out[i0 : i0 + len(sel), :, 0] = pc.k1.cpu().numpy()
            out[i0 : i0 + len(sel), :, 1] = pc.k2.cpu().numpy()
            if nrm is not None:
                nrm[i0 : i0 + len(sel)] = pc.normals.cpu().numpy()
        return (out, nrm) if with_normals else out

    # ---------------------------------------------------------- constructors
    @classmethod
    def from_files(cls, paths: Sequence[Any]) -> MeshSequence:
        """Frames from mesh files with identical connectivity (e.g. exported blend shapes).

        Files are read as stored (no vertex merging, which could merge
        differently per frame); every file must have the first file's vertex
        count and exactly its faces.

        Raises:
            MeshError: a file cannot be read, or its vertex count or faces
                differ from the first file's (the message names both files).
            ParameterError: no paths; a non-finite vertex (names file and vertex).
        """

        paths = [Path(p) for p in paths]
        if not paths:
            raise ParameterError("paths: expected at least one mesh file, got none")
        v0, f0 = _read(paths[0])
        frames = [np.asarray(v0, np.float64)]
        for p in paths[1:]:
            v, f = _read(p)
            if len(v) != len(v0):
                raise MeshError(
                    f"{p}: {len(v)} vertices, but {paths[0]} has {len(v0)}: frames of a sequence need "
                    "identical connectivity"
                )
            if f.shape != f0.shape or not np.array_equal(f, f0):
                what = (
                    f"{len(f)} faces against {len(f0)}"
                    if f.shape != f0.shape
                    else f"face {int(np.argwhere((f != f0).any(axis=1))[0, 0])} differs"
                )
                raise MeshError(
                    f"{p}: faces differ from {paths[0]} ({what}): frames of a sequence need identical faces"
                )
            frames.append(np.asarray(v, np.float64))
        a = np.stack(frames)
        bad = ~np.isfinite(a).all(axis=2)
        if bad.any():
            t, v = (int(i) for i in np.argwhere(bad)[0])
            raise ParameterError(f"{paths[t]}: vertex {v} (frame {t}) has a non-finite coordinate {a[t, v].tolist()}")
        name = paths[0].stem if len(paths) == 1 else f"{paths[0].stem}+{len(paths) - 1}"
        return cls(a, f0, name=name)

    @classmethod
    def from_blend(
        cls, base: Any, targets: Sequence[Any], weights: Any, faces: Any = None, name: str = "<blend>"
    ) -> MeshSequence:
        """Linear blend shapes ``V(w) = B0 + sum_k w_k (B_k - B0)``, one frame per row of ``weights``.

        Args:
            base: ``B0``, ``(V, 3)`` positions or a :class:`~torch_arelief.Mesh`.
            targets: ``K`` shapes ``B_k`` (``(V, 3)`` arrays or Meshes with the base's faces).
            weights: ``(T, K)`` weights per frame (see :func:`keyframe_weights`).
            faces: ``(F, 3)``, needed when ``base`` is an array.

        Raises:
            ShapeError: ``weights`` is not ``(T, K)`` with ``K = len(targets)``,
                or a target's vertex count differs from the base's.
            MeshError: a target Mesh has other faces.
            ParameterError: no targets, non-finite weights or positions.
        """

        if isinstance(base, Mesh):
            faces = base.faces if faces is None else faces
            b0 = base.vertices
        else:
            b0 = np.asarray(base, np.float64)
        if faces is None:
            raise ParameterError("faces: needed when the base shape is an array")
        if len(targets) == 0:
            raise ParameterError("targets: expected at least one blend shape, got none")
        shapes = []
        for i, t in enumerate(targets):
            if isinstance(t, Mesh):
                if t.faces.shape != np.shape(faces) or not np.array_equal(t.faces, faces):
                    raise MeshError(f"targets[{i}] ({t.name}): faces differ from the base's")
                t = t.vertices
            t = np.asarray(t, np.float64)
            if t.shape != b0.shape:
                raise ShapeError(f"targets[{i}]: expected shape {b0.shape} like the base, got {t.shape}")
            shapes.append(t)
        w = np.asarray(weights, np.float64)
        if w.ndim == 1 and len(shapes) == 1:
            w = w[:, None]
        if w.ndim != 2 or w.shape[1] != len(shapes) or w.shape[0] == 0:
            raise ShapeError(
                f"weights: expected (T, {len(shapes)}) (one weight per blend shape and frame), got shape {w.shape}"
            )
        if not np.isfinite(w).all():
            raise ParameterError("weights: expected finite numbers, got NaN or infinity")
        delta = np.stack([s - b0 for s in shapes])  # (K, V, 3)
        frames = b0[None] + np.einsum("tk,kvc->tvc", w, delta)
        seq = cls(frames, faces, name=name)
        seq.weights = w
        return seq
