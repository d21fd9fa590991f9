"""A blend-shape sequence in the studio: keyframe meshes, per-frame curvature, one bounded payload.

``arelief studio --blend A.obj B.obj C.obj`` plays ``A -> B -> C`` in the page. The sequence is
``arelief animate A.obj B.obj C.obj --blend 0,0:1,0:0,1 --frames T``'s: keyframe ``i`` is mesh ``i``
(base ``B0 = A``, blend shapes ``B1..`` the others, weights linear between evenly spaced keyframes,
:func:`~torch_arelief.animation.keyframe_weights`), with ``T = (K - 1) steps + 1`` sampled frames
so that every keyframe is a sample. Each sample's vertex normals and principal curvatures are the
library's per-frame operator's (:meth:`MeshSequence.curvatures
<torch_arelief.animation.MeshSequence.curvatures>` with ``with_normals=True``, what ``Animator``
hands the rasteriser), so the page draws a sample exactly as ``arelief animate`` renders it.

Between two samples the page interpolates: positions linearly (exact: a linear blend between two
samples of one keyframe segment), normals and ``(k1, k2)`` linearly (normals renormalised), which
approximates the operator's per-frame curvature (measured in the studio guide). The multi-scale
smoothed normals (exaggerated shading) are computed per keyframe only (about 4 s a frame for the
20k-vertex ogre here) and interpolated between keyframes the same way.

Payload (:func:`pack_blend`, the studio framing of :func:`~torch_arelief.studio.views.pack_mesh`):
first exactly ``pack_mesh``'s layout for frame 0 (positions, normals, curvature, smoothed normals,
faces), so the page's ``decodeMesh`` reads it unchanged; then for frames ``1 .. T-1`` positions
``(V, 3)``, normals ``(V, 3)`` and curvature ``(V, 2)`` float32; then the smoothed normals
``(V, 3 (b + 1))`` of keyframes ``1 .. K-1``. The header says ``frames``, ``keyframes``, ``steps``.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..animation.sequence import MeshSequence, keyframe_weights
from ..checks import check_bool, check_int
from ..errors import MeshError, ParameterError, RequestError
from ..geometry.curvature import planar_threshold
from ..geometry.mesh import Mesh, renderable
from ..geometry.refine import display_frames, display_levels, display_mesh
from ..geometry.smoothing import DEFAULT_NUM_SCALES, smoothed_normals
from ..pipeline import view_camera
from ..render.camera import side_yaw
from .views import DISPLAY_VIEW, frame, mesh_bounds, payload_bytes

__all__ = [
    "BlendSequence",
    "pack_blend",
    "DEFAULT_STEPS",
    "MAX_KEYFRAMES",
    "MAX_STEPS",
    "MAX_FILE_BYTES",
    "MAX_PAYLOAD_BYTES",
]

#: Sampled frames per keyframe segment (each with the operator's own curvature).
DEFAULT_STEPS = 8
#: Keyframe meshes a sequence may have.
MAX_KEYFRAMES = 16
#: Largest ``steps``.
MAX_STEPS = 64
#: Largest keyframe file read (bytes).
MAX_FILE_BYTES = 256 * 2**20
#: Largest payload the server builds and the page downloads (bytes), at 8 smoothing scales.
MAX_PAYLOAD_BYTES = 256 * 2**20


def _frame_bytes(vertices: int) -> int:
    return vertices * (3 + 3 + 2) * 4


def _payload(frames: int, keyframes: int, vertices: int, faces: int) -> int:
    """The payload's bytes for these counts, at 8 smoothing scales (the bound's worst case)."""
    return frames * _frame_bytes(vertices) + keyframes * _smoothed_bytes(vertices, 8) + 4 * 3 * faces + 65536


def _smoothed_bytes(vertices: int, num_scales: int) -> int:
    return vertices * 3 * (num_scales + 1) * 4


class BlendSequence:
    """Keyframe meshes with identical connectivity, sampled and their curvature computed per frame.

    Args:
        paths: ``K >= 2`` mesh files (at most :data:`MAX_KEYFRAMES`), read as stored
            (:meth:`MeshSequence.from_files`: no vertex merging).
        steps: sampled frames per keyframe segment (``1 .. MAX_STEPS``).
        max_bytes: the payload bound (at the largest number of smoothing scales, 8).
        refine: a low-poly sequence is drawn refined for display (every sample on the subdivision
            surface of its own vertices, :func:`~torch_arelief.geometry.refine.display_mesh`, as
            ``Animator`` draws it) at the levels the first 512² view needs, fewer where the refined
            payload would pass ``max_bytes``; ``False``: the meshes' own triangles.

    Attributes:
        sequence: the sampled :class:`~torch_arelief.animation.MeshSequence` (``T`` frames).
        curvature: ``(T, V, 2)`` float32 ``(k1, k2)``; ``normals``: ``(T, V, 3)`` float32.
        name: what the page's mesh list calls it (``"blend:" + first stem + ...``).

    Raises:
        ParameterError: fewer than two or more than :data:`MAX_KEYFRAMES` files, a path that is not
            a file, a file over :data:`MAX_FILE_BYTES`, a bad ``steps``, a payload over ``max_bytes``.
        MeshError: a file cannot be read, or its vertex count or faces differ from the first's, or
            the sequence is too small or large to rasterise (``renderable``).
    """

    def __init__(
        self,
        paths: Sequence[Any],
        steps: int = DEFAULT_STEPS,
        *,
        max_bytes: int = MAX_PAYLOAD_BYTES,
        refine: bool = True,
    ) -> None:
        if isinstance(paths, (str, Path)):
            paths = [paths]
        paths = [Path(p) for p in paths]
        if not 2 <= len(paths) <= MAX_KEYFRAMES:
            raise ParameterError(
                f"--blend: expected 2 to {MAX_KEYFRAMES} keyframe meshes with identical connectivity, got {len(paths)}"
            )
        for p in paths:
            if not p.is_file():
                raise ParameterError(f"--blend: {p} is not a file")
            size = p.stat().st_size
            if size > MAX_FILE_BYTES:
                raise ParameterError(f"--blend: {p} is {size} bytes, more than the limit of {MAX_FILE_BYTES} bytes")
        self.steps = check_int(steps, "--blend-steps", minimum=1)
        if self.steps > MAX_STEPS:
            raise ParameterError(f"--blend-steps: expected an int in [1, {MAX_STEPS}], got {self.steps}")
        keys = MeshSequence.from_files(paths)  # MeshError: unreadable, other vertex count or faces
        k = len(paths)
        v = keys.num_vertices
        t = (k - 1) * self.steps + 1
        hull0 = Mesh(keys.frames.reshape(-1, 3), keys.faces, name="all keyframes")
        renderable(hull0, rescale=False)  # MeshError when it cannot be rasterised precisely
        rest = Mesh(keys.frames[0], keys.faces, name=paths[0].stem)
        # a low-poly sequence is drawn refined for display (every sample on the subdivision surface of
        # its own vertices, as Animator draws it), at the levels its first view needs, fewer when the
        # refined payload would pass the bound
        cam = view_camera(hull0, DISPLAY_VIEW, side_yaw(hull0, "y"), None)
        self.levels = display_levels(rest, cam, DISPLAY_VIEW) if check_bool(refine, "refine") else 0
        while self.levels and _payload(t, k, 4**self.levels * v, 4**self.levels * len(keys.faces)) > max_bytes:
            self.levels -= 1
        if self.levels:
            v = display_mesh(rest, None, self.levels)[0].num_vertices
        need = _payload(t, k, v, 4**self.levels * len(keys.faces))
        if need > max_bytes:
            raise ParameterError(
                f"--blend: {k} keyframes of {v} vertices at {self.steps} steps ({t} frames) make a payload of "
                f"{need} bytes, more than the limit of {max_bytes}; pass a smaller --blend-steps"
            )
        self.paths = paths
        self.keyframes = k
        self.name = "blend:" + "+".join(p.stem for p in paths)
        weights = keyframe_weights(np.eye(k)[:, 1:], t)  # keyframe i = mesh i
        self.weights = weights
        self.sequence = MeshSequence.from_blend(keys.frames[0], list(keys.frames[1:]), weights, keys.faces, self.name)
        # every sample's curvature and normals by the per-frame operator (arelief animate's)
        self.curvature, self.normals = self.sequence.curvatures(with_normals=True)
        self.display: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        if self.levels:
            # (positions, normals, curvature, faces) of every sample through the rest shape's operator
            shown, p_d, k_d, n_d = display_frames(rest, self.levels, self.sequence.frames, self.curvature, self.normals)
            assert n_d is not None
            self.display = (p_d, n_d, k_d, np.asarray(shown.faces))
        frames = self.sequence.frames
        self.hull = Mesh(frames.reshape(-1, 3), keys.faces, name=self.name)
        self.threshold = float(planar_threshold(self.sequence.base))
        self._packed: dict[int, bytes] = {}
        self._lock = threading.Lock()

    @property
    def num_frames(self) -> int:
        return len(self.sequence)

    def keyframe_index(self, i: int) -> int:
        """The sample index of keyframe ``i``."""
        return i * self.steps

    def camera_mesh(self) -> Any:
        """The mesh the camera frames: every sample's vertices (``Animator.default_camera``'s hull)."""
        return self.hull

    def pack(self, num_scales: int = DEFAULT_NUM_SCALES) -> bytes:
        """The framed payload at ``num_scales`` smoothing scales (built once per value)."""
        with self._lock:
            if num_scales not in self._packed:
                self._packed[num_scales] = pack_blend(self, num_scales)
            return self._packed[num_scales]


def pack_blend(blend: BlendSequence, num_scales: int = DEFAULT_NUM_SCALES) -> bytes:
    """The sequence in the studio's framing (module docstring); ``pack_mesh``'s header and layout first."""
    if isinstance(num_scales, bool) or not isinstance(num_scales, int) or not 0 <= num_scales <= 8:
        raise RequestError(f"num_scales: expected an int in [0, 8], got {num_scales!r}")
    seq = blend.sequence
    faces, frames, normals, curvature = seq.faces, seq.frames, blend.normals, blend.curvature
    if blend.display is not None:
        frames, normals, curvature, faces = blend.display
    smoothed = [
        np.asarray(smoothed_normals(Mesh(frames[blend.keyframe_index(i)], faces), num_scales), np.float32)
        for i in range(blend.keyframes)
    ]
    pos = frames.astype(np.float32)
    arrays = [pos[0], normals[0], curvature[0], smoothed[0], np.asarray(faces, np.uint32)]
    for t in range(1, blend.num_frames):
        arrays += [pos[t], normals[t], curvature[t]]
    arrays += smoothed[1:]
    center, radius = mesh_bounds(blend.hull)
    lo, hi = blend.hull.vertices.min(axis=0), blend.hull.vertices.max(axis=0)
    header = {
        "name": blend.name,
        "vertices": int(len(pos[0])),
        "faces": int(len(faces)),
        "source_vertices": int(seq.num_vertices),
        "source_faces": int(len(seq.faces)),
        "smoothed_channels": int(smoothed[0].shape[1]),
        "num_scales": num_scales,
        "center": center,
        "radius": radius,
        "bbox": [[float(v) for v in lo], [float(v) for v in hi]],
        "planar_threshold": blend.threshold,
        "builtin": False,
        "scale": None,
        "yaw": float(side_yaw(blend.hull, "y")),
        "frames": blend.num_frames,
        "keyframes": blend.keyframes,
        "steps": blend.steps,
        "keyframe_names": [p.name for p in blend.paths],
        "layout": [
            "frame 0: positions f32 (V,3), normals f32 (V,3), curvature f32 (V,2), smoothed_normals f32 (V,3(b+1))",
            "faces u32 (F,3)",
            "frames 1..T-1: positions f32 (V,3), normals f32 (V,3), curvature f32 (V,2)",
            "keyframes 1..K-1: smoothed_normals f32 (V,3(b+1))",
        ],
    }
    data = frame(header, payload_bytes(arrays))
    if len(data) > MAX_PAYLOAD_BYTES:  # the constructor's bound, at any num_scales
        raise MeshError(f"{blend.name}: a payload of {len(data)} bytes is over {MAX_PAYLOAD_BYTES}")
    return data
