"""Training through the Apparent Relief layers.

- :func:`fit_arm`: recover an ARM from example pictures (inverse shading).
- :class:`RenderedViews`: a ``torch.utils.data`` dataset of random views of
  meshes, rendered on the fly (one lazily made EGL rasterizer per worker);
  :class:`BatchViews`: the same items read from what ``arelief batch --gbuffers`` wrote.
- :func:`train_model`: a resumable, data-parallel training loop (atomic
  checkpoints, ``torchrun``), used by ``examples/train_stylization.py``.
- :class:`UNet`: a compact U-Net for G-buffer -> style (Deep Shading style).
- metrics: foreground PSNR and SSIM.

Everything imports lazily: ``import torch_arelief.train`` needs no OpenGL.
"""

from __future__ import annotations

from .._lazy import lazy_attributes

_LAZY = {
    "fit_arm": "fit",
    "FitResult": "fit",
    "arm_fit_loss": "fit",
    "FIT_STYLES": "fit",
    "foreground_psnr": "fit",
    "total_variation": "fit",
    "lookup_weight": "fit",
    "foreground_ssim": "metrics",
    "ssim_map": "metrics",
    "RenderedViews": "data",
    "BatchViews": "data",
    "StyleTarget": "data",
    "StepBatchSampler": "data",
    "mesh_free_inputs": "data",
    "train_model": "loop",
    "TrainResult": "loop",
    "save_checkpoint": "checkpoint",
    "load_checkpoint": "checkpoint",
    "config_hash": "checkpoint",
    "UNet": "models",
    "world": "distributed",
    "check_global_batch": "distributed",
    "init_distributed": "distributed",
}
__all__ = sorted(_LAZY)


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
