"""Typed errors. Every check on user input raises one of these.

Each derives from the builtin a caller would expect (``ValueError`` for bad
values and shapes, ``TypeError`` for bad types, ``ImportError`` for missing
optional packages), and from :class:`AReliefError`, so callers can catch the
library's errors as one family.
"""

from __future__ import annotations

__all__ = [
    "AReliefError",
    "ShapeError",
    "DTypeError",
    "DeviceError",
    "ParameterError",
    "MeshError",
    "ARMError",
    "GLContextError",
    "ShaderError",
    "MissingDependencyError",
    "VideoError",
    "CheckpointError",
]


class AReliefError(Exception):
    """Base class of every error torch_arelief raises on purpose."""


class ShapeError(AReliefError, ValueError):
    """A tensor has the wrong rank, channel count or size."""


class DTypeError(AReliefError, TypeError):
    """A tensor has the wrong dtype (or an argument the wrong type)."""


class DeviceError(AReliefError, ValueError):
    """Tensors that must share a device do not."""


class ParameterError(AReliefError, ValueError):
    """A scalar parameter is out of its valid range."""


class MeshError(AReliefError, ValueError):
    """A mesh file or array cannot be used; the message names the file and the reason."""


class ARMError(AReliefError, ValueError):
    """An Apparent Relief Map has the wrong shape, range or file content."""


class GLContextError(AReliefError, RuntimeError):
    """No headless OpenGL context could be created; the message says what to install."""


class ShaderError(AReliefError, RuntimeError):
    """A GLSL shader failed to compile or link; the message names the file and line."""


class VideoError(AReliefError, ValueError):
    """An animation output cannot be written: unknown format, unwritable path, encoder failure."""


class MissingDependencyError(AReliefError, ImportError):
    """An optional package is missing; the message names the extra that installs it."""

    def __init__(self, package: str, extra: str, feature: str) -> None:
        self.package = package
        self.extra = extra
        super().__init__(
            f"{feature} needs the optional package '{package}', which is not installed. "
            f"Install it with: pip install 'torch_arelief[{extra}]'"
        )


class ModelMismatchError(AReliefError, ValueError):
    """An ONNX model is not the one expected: another style, contract version, or not a torch_arelief model."""


class ProviderError(AReliefError, RuntimeError):
    """An onnxruntime execution provider was asked for but this onnxruntime build does not have it."""


class CheckpointError(AReliefError, ValueError):
    """A training checkpoint cannot be resumed: unreadable, or written by another config or library version."""


class ExportError(AReliefError, RuntimeError):
    """``torch.onnx.export`` failed or produced a graph that does not match torch."""


class RequestError(ParameterError):
    """A request the studio server refuses; ``status`` is the HTTP status it answers with."""

    def __init__(self, message: str, status: int = 400) -> None:
        super().__init__(message)
        self.status = status


class GBufferFileError(ParameterError):
    """A G-buffer file (``.npz``) cannot be read or written: not an archive, missing or bad arrays, too large."""


__all__ += ["ModelMismatchError", "ProviderError", "ExportError", "RequestError", "GBufferFileError"]


class InputWarning(AReliefError, UserWarning):
    """Warned (``warnings.warn``), not raised: an input that is accepted but probably not what was meant
    (a normal map that looks flat-shaded or partly back-facing); the message names the fix. Under
    ``-W error`` it is raised and caught as any :class:`AReliefError`."""


__all__ += ["InputWarning"]
