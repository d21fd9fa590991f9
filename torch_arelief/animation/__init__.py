"""Dynamic scenes: deforming meshes, per-frame curvature, animation to video, temporal coherence.

The paper's future work ("dynamic scenes on which principal curvatures need to
be recomputed at each frame") composed from the public primitives:
:class:`MeshSequence` frames with fixed faces ->
:class:`~torch_arelief.geometry.dynamic_curvature.CurvatureOperator` per frame ->
:meth:`GLRasterizer.render_frames <torch_arelief.render.rasterizer.GLRasterizer.render_frames>`
-> styles -> :mod:`~torch_arelief.animation.video`; and
:mod:`~torch_arelief.animation.coherence` measures what the paper claims
(no popping, no flicker) on float frames.
"""

from __future__ import annotations

from .sequence import MeshSequence, keyframe_weights

__all__ = ["MeshSequence", "keyframe_weights"]
