"""``convexity="mesh" | "image" | "auto"`` on every style module: one resolver shared by all.

:func:`convexity_option` decorates a style module class (one line per style):
its constructor gains the keyword ``convexity`` and its ``forward`` gets D
from where that says:

- ``"mesh"``: the G-buffer's ``convexity`` field (interpolated per-vertex D
  from the rasterizer, or whatever the source put there), as before;
- ``"image"``: D from the normal image by :func:`~torch_arelief.image.image_convexity`
  (the G-buffer's depth, when non-zero, finds occlusions). The module then takes a
  G-buffer or its tensors *without* ``convexity`` (``normal, mask, ...``) and an
  optional ``depth=`` keyword;
- ``"auto"`` (the default): ``"mesh"`` when the inputs carry a convexity,
  ``"image"`` when they do not. Tensors carry one when the full list is given
  (``normal, convexity, mask, ...``) and not when it comes without
  ``convexity``; a G-buffer carries one (:func:`carries_convexity`) when it has
  ``extras["curvature"]`` (the rasterizer's, or ``GBuffer.from_images``'s) or a
  non-zero D on some foreground pixel, and not otherwise (e.g.
  ``GBuffer.from_images(..., curvature=False)`` or ``GBuffer.from_tensors(normal,
  mask=mask)``). While tracing / exporting a G-buffer always counts as carrying
  one (no data-dependent choice inside a graph).

``"mesh"`` on inputs that carry no convexity is a :class:`~torch_arelief.errors.ParameterError`
(it would silently shade with D = 0), as is an unknown value.

Pass an :class:`~torch_arelief.image.ImageConvexity` instead of the string to
choose the camera, pre-smoothing and thresholds of the image path (it implies
``"image"``). The module keeps it as ``self.image_convexity`` and the mode as
``self.convexity_source``; :func:`~torch_arelief.onnx.export_onnx` exports the
image variant of a module in ``"image"`` mode (inputs ``normal``, ``mask`` and
optionally ``depth``).
"""
from __future__ import annotations

import dataclasses
import functools
import inspect
from typing import Any, Callable, TypeVar

import torch
from torch import nn

from ..errors import DTypeError, ParameterError
from ..gbuffer import GBuffer
from .curvature import ImageConvexity

__all__ = ["convexity_option", "resolve_convexity", "carries_convexity", "CONVEXITY_SOURCES", "ImageConvexityModel"]

#: Accepted values of ``convexity=`` (or an :class:`ImageConvexity`).
CONVEXITY_SOURCES = ("auto", "mesh", "image")

T = TypeVar("T", bound=type)


def _check_source(convexity: Any) -> tuple[str, ImageConvexity]:
    if isinstance(convexity, ImageConvexity):
        return "image", convexity
    if convexity not in CONVEXITY_SOURCES:
        raise ParameterError(
            f"convexity: expected one of {', '.join(map(repr, CONVEXITY_SOURCES))} or an ImageConvexity, "
            f"got {convexity!r}"
        )
    return str(convexity), ImageConvexity()


def _has_depth(g: GBuffer) -> bool:
    from .curvature import _tracing

    return not _tracing() and bool(((g.depth > 0) & (g.mask > 0.5)).any())


def carries_convexity(g: GBuffer) -> bool:
    """Whether a G-buffer brings its own D: ``extras["curvature"]`` (what the rasterizer and
    ``GBuffer.from_images`` store next to D) or a non-zero ``convexity`` on some foreground
    pixel. Always True while tracing (the choice must not depend on the data in a graph)."""
    from .curvature import _tracing

    if "curvature" in g.extras or _tracing():
        return True

    def found(step: int) -> bool:
        d, m = g.convexity[..., ::step, ::step], g.mask[..., ::step, ::step]
        return bool(((d != 0).any(dim=1, keepdim=True) & (m > 0.5)).any())

    # Every 8th row and column first: a G-buffer that carries D shows it there at 1/64 of the
    # cost of the full test (which took 2.8 ms of the fused cel path's 8 ms at 1024²).
    return found(8) or found(1)


def resolve_convexity(module: nn.Module, inputs: tuple[Any, ...], depth: torch.Tensor | None) -> tuple[Any, ...]:
    """The inputs of ``module``'s own forward, with D filled in from the image where its mode says.

    Args:
        module: a style module decorated by :func:`convexity_option`.
        inputs: what its ``forward`` was called with (a G-buffer or tensors).
        depth: the ``depth=`` keyword (image mode only).

    Returns:
        A tuple to pass on: ``(gbuffer,)`` or the tensors named by ``module.gbuffer_inputs``.
    """
    mode = getattr(module, "convexity_source", "mesh")
    names = tuple(module.gbuffer_inputs)
    if "convexity" not in names:
        return inputs
    if len(inputs) == 1 and isinstance(inputs[0], GBuffer):
        g = inputs[0]
        if mode != "image":
            if carries_convexity(g):
                return inputs
            if mode == "mesh":
                raise ParameterError(
                    f"{type(module).__name__}(convexity='mesh'): expected a G-buffer that carries D "
                    "(extras['curvature'] or a non-zero convexity on the foreground), got one without; "
                    "use convexity='image' or 'auto' (D from its normals), or rasterise a mesh"
                )
        if depth is None and _has_depth(g):
            depth = g.depth
        d = module.image_convexity(g.normal, g.mask, depth=depth)
        return (dataclasses.replace(g, convexity=d.to(g.dtype)),)
    image_names = tuple(n for n in names if n != "convexity")
    if mode == "mesh" or (mode == "auto" and len(inputs) == len(names)):
        return inputs
    if len(inputs) != len(image_names):
        raise DTypeError(
            f"convexity='image': expected a GBuffer or {len(image_names)} tensors ({', '.join(image_names)}; "
            f"depth= as a keyword), got {len(inputs)} arguments"
        )
    named = dict(zip(image_names, inputs))
    named["convexity"] = module.image_convexity(named["normal"], named["mask"], depth=depth)
    return tuple(named[n] for n in names)


def convexity_option(cls: T) -> T:
    """Class decorator: add ``convexity=`` to a style module (see the module docstring)."""
    init: Callable[..., None] = cls.__init__  # type: ignore[misc]
    forward: Callable[..., Any] = cls.forward  # type: ignore[attr-defined]

    @functools.wraps(init)
    def __init__(self: nn.Module, *args: Any, convexity: Any = "auto", **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        self.convexity_source, self.image_convexity = _check_source(convexity)

    @functools.wraps(forward)
    def wrapped_forward(self: nn.Module, *inputs: Any, depth: torch.Tensor | None = None, **kwargs: Any) -> Any:
        if depth is not None and getattr(self, "convexity_source", "mesh") == "mesh":
            raise ParameterError("depth= is read only with convexity='image' or 'auto' (D from the normal image)")
        return forward(self, *resolve_convexity(self, inputs, depth), **kwargs)

    sig = inspect.signature(init)
    params = list(sig.parameters.values())
    extra = inspect.Parameter("convexity", inspect.Parameter.KEYWORD_ONLY, default="auto")
    if params and params[-1].kind == inspect.Parameter.VAR_KEYWORD:
        params.insert(len(params) - 1, extra)
    else:
        params.append(extra)
    __init__.__signature__ = sig.replace(parameters=params)  # type: ignore[attr-defined]
    cls.__init__ = __init__  # type: ignore[misc]
    cls.forward = wrapped_forward  # type: ignore[attr-defined]
    cls.__doc__ = (cls.__doc__ or "") + (
        "\n    Every style module also takes ``convexity=\"auto\" | \"mesh\" | \"image\"`` (or an\n"
        "    :class:`~torch_arelief.image.ImageConvexity`): where D comes from; see\n"
        "    :mod:`torch_arelief.image.option`.\n"
    )
    return cls


class ImageConvexityModel(nn.Module):
    """A style module fed by normals alone: ``(normal, mask[, depth]) -> D -> style``; what
    :func:`~torch_arelief.onnx.export_onnx` traces for the image-convexity variant.

    Args:
        module: a style module whose ``gbuffer_inputs`` include ``convexity``.
        image_convexity: the image path's settings (default: the module's own).
        depth_input: take ``depth`` as a third input (occlusion boundaries).
    """

    def __init__(self, module: nn.Module, image_convexity: ImageConvexity | None = None, depth_input: bool = False) -> None:
        super().__init__()
        names = tuple(getattr(module, "gbuffer_inputs", ("normal", "convexity", "mask")))
        if "convexity" not in names:
            raise ParameterError(f"{type(module).__name__} reads no convexity; it has no image-convexity variant")
        self.module = module
        self.image_convexity = image_convexity or getattr(module, "image_convexity", None) or ImageConvexity()
        self.depth_input = bool(depth_input)
        self._names = names
        self.style_name = getattr(module, "style_name", type(module).__name__)

    def __getattr__(self, name: str) -> Any:
        # The export reads the style's ARM, light, ... from the module it is given.
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(super().__getattr__("module"), name)

    @property
    def gbuffer_inputs(self) -> tuple[str, ...]:
        return tuple(n for n in self._names if n != "convexity") + (("depth",) if self.depth_input else ())

    def forward(self, *inputs: Any, **kwargs: Any) -> torch.Tensor:
        if len(inputs) == 1 and isinstance(inputs[0], GBuffer):
            g = inputs[0]
            named = {n: (getattr(g, n) if hasattr(g, n) else g.extras[n]) for n in self.gbuffer_inputs
                     if n != "depth"}
            if self.depth_input:
                named["depth"] = g.extras.get("depth", g.depth)
        else:
            named = dict(zip(self.gbuffer_inputs, inputs))
        depth = named.pop("depth", None)
        named["convexity"] = self.image_convexity(named["normal"], named["mask"], depth=depth)
        args = [named[n] for n in self._names]
        inner = self.module
        if getattr(inner, "convexity_source", None) is not None:
            return type(inner).forward.__wrapped__(inner, *args, **kwargs)  # type: ignore[attr-defined]
        return inner(*args, **kwargs)
