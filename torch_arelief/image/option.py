"""Where a style's convexity direction D comes from: ``convexity="mesh" | "image" | "auto"``.

Every module that reads D (:class:`~torch_arelief.ApparentRelief` and every style of
:data:`torch_arelief.styles.STYLES` that looks up an ARM) holds one
:class:`ConvexitySource` as its ``convexity`` submodule:

- ``"mesh"``: the G-buffer's ``convexity`` field (interpolated per-vertex D
  from the rasterizer, or whatever the source put there);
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
``"image"``). :func:`~torch_arelief.onnx.export_onnx` exports the image variant of
a module in ``"image"`` mode (inputs ``normal``, ``mask`` and optionally ``depth``).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from ..checks import tracing
from ..errors import DTypeError, ParameterError
from ..gbuffer import GBuffer, unpack
from .modules import ImageConvexity

__all__ = ["ConvexitySource", "carries_convexity", "CONVEXITY_SOURCES", "ImageConvexityModel", "ConvexityLike"]

#: Accepted values of ``convexity=`` (or an :class:`ImageConvexity`).
CONVEXITY_SOURCES = ("auto", "mesh", "image")
#: What ``convexity=`` accepts: one of :data:`CONVEXITY_SOURCES`, an :class:`ImageConvexity`
#: (implies ``"image"``) or a :class:`ConvexitySource`.
ConvexityLike = Any


def carries_convexity(g: GBuffer) -> bool:
    """Whether a G-buffer brings its own D: ``extras["curvature"]`` (what the rasterizer and
    ``GBuffer.from_images`` store next to D) or a non-zero ``convexity`` on some foreground
    pixel. Always True while tracing (the choice must not depend on the data in a graph)."""
    if "curvature" in g.extras or tracing():
        return True

    def found(step: int) -> bool:
        d, m = g.convexity[..., ::step, ::step], g.mask[..., ::step, ::step]
        return bool(((d != 0).any(dim=1, keepdim=True) & (m > 0.5)).any())

    # Every 8th row and column first: a G-buffer that carries D shows it there at 1/64 of the
    # cost of the full test (which took 2.8 ms of the fused cel path's 8 ms at 1024²).
    return found(8) or found(1)


def _has_depth(g: GBuffer) -> bool:
    return not tracing() and bool(((g.depth > 0) & (g.mask > 0.5)).any())


class ConvexitySource(nn.Module):
    """Resolves a module's inputs to named tensors with D filled in where its mode says.

    Args:
        source: ``"auto"`` (default), ``"mesh"``, ``"image"``, or an
            :class:`~torch_arelief.image.ImageConvexity` (implies ``"image"``; holds the
            camera, pre-smoothing and thresholds of the image path).

    Attributes:
        mode: ``"auto"``, ``"mesh"`` or ``"image"``.
        image: the :class:`~torch_arelief.image.ImageConvexity` the image path runs
            (orthographic, no pre-smoothing, unless given).

    Example:
        >>> src = ConvexitySource("image")
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> sorted(src.resolve((n, torch.ones(1, 1, 8, 8)), ("normal", "convexity", "mask"), None))
        ['convexity', 'mask', 'normal']
    """

    def __init__(self, source: ConvexityLike = "auto") -> None:
        super().__init__()
        if isinstance(source, ConvexitySource):
            source = source.image if source.mode == "image" else source.mode
        if isinstance(source, ImageConvexity):
            self.mode, self.image = "image", source
        elif isinstance(source, str) and source in CONVEXITY_SOURCES:
            self.mode, self.image = source, ImageConvexity()
        else:
            raise ParameterError(
                f"convexity: expected one of {', '.join(map(repr, CONVEXITY_SOURCES))} or an ImageConvexity, "
                f"got {source!r}"
            )

    def resolve(
        self, inputs: tuple[Any, ...], names: tuple[str, ...], depth: torch.Tensor | None, owner: str = "module"
    ) -> dict[str, Any]:
        """The fields ``names`` of ``inputs`` (a G-buffer, or tensors in the order of ``names``,
        without ``convexity`` when it comes from the image), D included where ``names`` has it.

        Raises:
            DTypeError: neither a G-buffer nor the expected number of tensors.
            ParameterError: ``"mesh"`` on inputs without D; ``depth=`` with ``"mesh"``; a G-buffer
                without an extra field that ``names`` asks for.
        """
        if depth is not None and self.mode == "mesh":
            raise ParameterError("depth= is read only with convexity='image' or 'auto' (D from the normal image)")
        wants_d = "convexity" in names
        if len(inputs) == 1 and isinstance(inputs[0], GBuffer):
            g = inputs[0]
            fields = dict(zip(names, unpack(inputs, names)))
            if not wants_d or (self.mode != "image" and carries_convexity(g)):
                return fields
            if self.mode == "mesh":
                raise ParameterError(
                    f"{owner}(convexity='mesh'): expected a G-buffer that carries D "
                    "(extras['curvature'] or a non-zero convexity on the foreground), got one without; "
                    "use convexity='image' or 'auto' (D from its normals), or rasterise a mesh"
                )
            if depth is None and _has_depth(g):
                depth = g.depth
            fields["convexity"] = self.image(g.normal, g.mask, depth=depth).to(g.dtype)
            return fields
        image_names = tuple(n for n in names if n != "convexity")
        if wants_d and (self.mode == "mesh" or (self.mode == "auto" and len(inputs) == len(names))):
            expected: tuple[str, ...] = names
        elif wants_d:
            expected = image_names
        else:
            expected = names
        if len(inputs) != len(expected):
            extra = "; depth= as a keyword" if expected is image_names and wants_d else ""
            raise DTypeError(
                f"expected a GBuffer or {len(expected)} tensors ({', '.join(expected)}{extra}), "
                f"got {len(inputs)} arguments"
            )
        fields = dict(zip(expected, inputs))
        if wants_d and "convexity" not in fields:
            fields["convexity"] = self.image(fields["normal"], fields["mask"], depth=depth)
        return fields

    def extra_repr(self) -> str:
        return f"mode={self.mode!r}"


class ImageConvexityModel(nn.Module):
    """A module fed by normals alone: ``(normal, mask[, depth]) -> D -> module``; what
    :func:`~torch_arelief.onnx.export_onnx` traces for the image-convexity variant.

    Args:
        module: a module whose ``gbuffer_inputs`` include ``convexity`` (a style, or
            :class:`~torch_arelief.ApparentRelief`).
        image_convexity: the image path's settings (default: the module's own).
        depth_input: take ``depth`` as a third input (occlusion boundaries).
    """

    def __init__(
        self, module: nn.Module, image_convexity: ImageConvexity | None = None, depth_input: bool = False
    ) -> None:
        super().__init__()
        names = tuple(getattr(module, "gbuffer_inputs", ("normal", "convexity", "mask")))
        if "convexity" not in names:
            raise ParameterError(f"{type(module).__name__} reads no convexity; it has no image-convexity variant")
        self.module = module
        source = getattr(module, "convexity", None)
        own = source.image if isinstance(source, ConvexitySource) else ImageConvexity()
        self.image_convexity = image_convexity or own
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
            named = {n: (getattr(g, n) if hasattr(g, n) else g.extras[n]) for n in self.gbuffer_inputs if n != "depth"}
            if self.depth_input:
                named["depth"] = g.extras.get("depth", g.depth)
        else:
            named = dict(zip(self.gbuffer_inputs, inputs))
        depth = named.pop("depth", None)
        named["convexity"] = self.image_convexity(named["normal"], named["mask"], depth=depth)
        return self.module.forward_fields(named, **kwargs)
