"""torch_arelief: Shading with Apparent Relief (Vergne, Barla, Granier, Schlick 2008) in PyTorch.

Public names are imported lazily, so ``import torch_arelief`` stays cheap and
optional back-ends (moderngl, onnxruntime, numba) load only when used.
"""

from __future__ import annotations

from ._lazy import lazy_attributes
from ._version import __version__

_LAZY = {
    # data
    "GBuffer": "gbuffer",
    "Mesh": "geometry.mesh",
    "load_mesh": "geometry.mesh",
    "principal_curvatures": "geometry.curvature",
    "convexity_direction": "geometry.curvature",
    "builtin_scene": "geometry.scene",
    "CurvatureOperator": "geometry.dynamic_curvature",
    # dynamic scenes
    "MeshSequence": "animation.sequence",
    "Animator": "animation.render",
    # rendering
    "Camera": "render.camera",
    "Light": "render.camera",
    "GLRasterizer": "render.rasterizer",
    # the painting interface (needs the studio extra when used)
    "StudioServer": "studio.server",
    "StudioState": "studio.server",
    # descriptor
    "curvedness": "relief",
    "Curvedness": "relief",
    "apparent_relief": "relief",
    "ApparentRelief": "relief",
    "ARM": "arm",
    "arm_lookup": "arm",
    "ARMLookup": "arm",
    "composite": "compose",
    # without a mesh: curvatures and D from normal / depth images
    "image_curvatures": "image",
    "image_convexity": "image",
    "normals_from_depth": "image",
    "ImageCurvatures": "image",
    "ImageConvexity": "image",
    "NormalsFromDepth": "image",
    "Intrinsics": "image",
    # styles
    "cel_shading": "styles.cel",
    "CelShading": "styles.cel",
    "lambert_shading": "styles.lambert",
    "LambertShading": "styles.lambert",
    "xtoon_shading": "styles.xtoon",
    "XToonShading": "styles.xtoon",
    "counter_shading": "styles.counter",
    "CounterShading": "styles.counter",
    "exaggerated_shading": "styles.exaggerated",
    "ExaggeratedShading": "styles.exaggerated",
    "StyleBase": "styles.base",
    "STYLES": "styles.registry",
    "StyleSpec": "styles.registry",
    # datasets
    "BatchDataset": "batch.dataset",
    # training
    "fit_arm": "train.fit",
    # errors
    "AReliefError": "errors",
    "ShapeError": "errors",
    "DTypeError": "errors",
    "DeviceError": "errors",
    "ParameterError": "errors",
    "MeshError": "errors",
    "ARMError": "errors",
    "GLContextError": "errors",
    "ShaderError": "errors",
    "MissingDependencyError": "errors",
    "VideoError": "errors",
    "CheckpointError": "errors",
    "ModelMismatchError": "errors",
    "ProviderError": "errors",
    "ExportError": "errors",
    "RequestError": "errors",
    "GBufferFileError": "errors",
    "InputWarning": "errors",
}

__all__ = sorted(_LAZY) + ["__version__"]


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
