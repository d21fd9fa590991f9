"""What every style module shares: :class:`StyleBase` (as pytorch3d's shaders share ``ShaderBase``).

A style module is a thin holder of configuration on top of its functional form
(``cel_shading``, ``xtoon_shading``, ...). The base class owns everything that is
the same for all of them, once:

- **the inputs**: a :class:`~torch_arelief.GBuffer`, or the tensors named by
  :attr:`StyleBase.gbuffer_inputs` in that order, unpacked and checked once at
  this edge (:func:`torch_arelief.checks.check_pixels`; the non-finite policy:
  a pixel with a NaN/inf normal is background); the internals trust them;
- **the convexity source** (``convexity="auto" | "mesh" | "image"`` or an
  :class:`~torch_arelief.image.ImageConvexity`): a
  :class:`~torch_arelief.image.option.ConvexitySource` submodule, ``self.convexity``;
- **the ARM** (an :class:`~torch_arelief.ARM`, a preset name, a ``(C, h, w)``
  texture, or a PNG path, through :func:`as_arm`) and the descriptor's
  ``sigma``, ``scale`` (``L0``), ``truncate`` and ``backend``;
- **the light** (a buffer, overridable per call with ``light=``) and the **background**;
- **the outline** (``outline=WIDTH`` in pixels, ``None``/0 for none; ``outline_colour=``),
  drawn as the last step of every style from the coverage and, where the inputs carry it,
  the depth (:mod:`torch_arelief.styles.outline`); the registry holds each style's default;
- **per-call overrides**: ``light=``, ``arm=`` (a painted ARM for this call) and
  ``depth=`` (occlusions for the image convexity);
- **the precision policy** (:func:`torch_arelief.checks.full_precision`):
  float16 / bfloat16 inputs and autocast regions are computed in float32
  (mixed dtypes accepted), gradients reach every input, and the output has the
  promoted dtype of the per-pixel inputs (a bfloat16 network gets bfloat16 back).

A subclass sets :attr:`StyleBase.style_name`, :attr:`StyleBase.gbuffer_inputs`
and implements :meth:`StyleBase.shade_relief` (the style's math given ``r``) on
checked, full-precision inputs.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import torch
from torch import nn

from .. import defaults
from ..arm import ARM, PRESETS, arm_lookup, check_mode
from ..checks import (
    DIRECTION_EPS,
    _as_float,
    check_backend,
    check_float,
    check_not_meta,
    check_pixels,
    check_positive,
    check_scale,
    check_unit_values,
    clean_pixels,
    full_precision,
    tracing,
)
from ..compose import Background, check_background
from ..errors import ARMError, DTypeError, ParameterError, ShapeError
from ..gbuffer import GBuffer
from ..image.option import ConvexityLike, ConvexitySource
from ..relief import _apparent_relief, _check_sigma
from . import outline as _outline

__all__ = [
    "StyleBase",
    "reads_light",
    "as_arm",
    "light_tensor",
    "light_buffer",
    "n_dot_l",
    "colour",
    "check_style_pixels",
    "LightLike",
    "ARMLike",
    "DEFAULT_LIGHT",
]

#: Anything a style accepts as a light: a ``Light``, a ``(3,)`` direction, ``(B, 3)`` directions.
LightLike = Any
#: An :class:`~torch_arelief.ARM`, a ``(C, h, w)`` ARM texture, the name of an ARM preset, or a PNG path.
ARMLike = Any
#: The default light (:data:`torch_arelief.defaults.LIGHT`): from the upper left, slightly in front.
DEFAULT_LIGHT: tuple[float, float, float] = defaults.LIGHT


# ------------------------------------------------------------------ shared helpers
def as_arm(arm: ARMLike) -> ARM:
    """An :class:`~torch_arelief.ARM` from an ARM, a texture ``(C, h, w)``, a preset name or a PNG path.

    Raises:
        DTypeError: none of these. ARMError / ParameterError: a bad texture, an unknown name, an unreadable file.
    """
    if isinstance(arm, ARM):
        return arm
    if isinstance(arm, torch.Tensor):
        return ARM(arm)
    if isinstance(arm, str) and arm in PRESETS:
        return ARM.preset(arm)
    if isinstance(arm, (str, os.PathLike)):
        text = str(arm)
        if text.lower().endswith(".png") or Path(text).exists():
            return ARM.load(text)
        raise ParameterError(f"arm: expected a preset ({', '.join(PRESETS)}) or a PNG file, got {text!r}")
    raise DTypeError(
        f"arm: expected an ARM, a (C, h, w) texture, a preset name or a PNG path, got {type(arm).__name__}"
    )


def light_tensor(
    light: LightLike, device: torch.device, dtype: torch.dtype, *, batch: int | None = None
) -> torch.Tensor:
    """A light as a unit ``(B | 1, 3, 1, 1)`` tensor that broadcasts against ``(B, 3, H, W)``.

    Args:
        light: a :class:`~torch_arelief.Light` (anything with ``.tensor(device, dtype)``),
            a ``(3,)`` tensor or sequence, or a ``(B, 3)`` tensor of per-image
            directions. Camera space, pointing from the surface to the light.
            It is normalised here, so its length does not matter.

    Raises:
        ShapeError: not 3 numbers / ``(B, 3)``.
        ParameterError: a zero, NaN or infinite direction (eager mode).
    """
    if hasattr(light, "tensor") and callable(light.tensor) and not isinstance(light, torch.Tensor):
        t = light.tensor(device, dtype)
    elif isinstance(light, torch.Tensor):
        check_float(light, "light")
        t = light.to(device=device, dtype=dtype)
    elif isinstance(light, (list, tuple)):
        vals = [_as_float(v, f"light[{i}]") for i, v in enumerate(light)]
        t = torch.tensor(vals, device=device, dtype=dtype)
    else:
        raise DTypeError(
            f"light: expected a Light, a (3,) sequence/tensor or a (B, 3) tensor, got {type(light).__name__}"
        )
    if t.dim() == 1:
        if t.shape[0] != 3:
            raise ShapeError(f"light: expected 3 numbers (x, y, z), got shape {tuple(t.shape)}")
        t = t.view(1, 3)
    elif t.dim() == 4 and t.shape[1:] == (3, 1, 1):
        t = t.flatten(1)
    elif t.dim() != 2 or t.shape[1] != 3:
        raise ShapeError(f"light: expected shape (3,) or (B, 3), got {tuple(t.shape)}")
    norm = torch.sqrt((t * t).sum(dim=1, keepdim=True))
    if not tracing() and not bool((torch.isfinite(norm) & (norm > 0)).all()):
        raise ParameterError(f"light: expected finite, non-zero directions, got {t.detach().cpu().tolist()}")
    t = t / norm.clamp_min(DIRECTION_EPS * DIRECTION_EPS)
    if batch is not None and not tracing() and t.shape[0] not in (1, batch):
        want = "1 direction for a batch of 1" if batch == 1 else f"1 direction (shared) or {batch} (one per image)"
        raise ShapeError(f"light: expected {want}, got {t.shape[0]} directions")
    return t.view(-1, 3, 1, 1)


def light_buffer(light: LightLike) -> torch.Tensor:
    """A module's default light, validated once, as a ``(1, 3)`` float32 buffer."""
    return light_tensor(light, torch.device("cpu"), torch.float32).view(-1, 3)


def n_dot_l(normal: torch.Tensor, light: torch.Tensor) -> torch.Tensor:
    """``(B, 1, H, W)`` cosine between camera-space normals and a ``(B | 1, 3, 1, 1)`` light; 0 on background."""
    return (normal * light).sum(dim=1, keepdim=True)


def colour(value: float | Sequence[float] | torch.Tensor, name: str, ref: torch.Tensor) -> torch.Tensor:
    """A grey level or a colour of C values, each in ``[0, 1]``, as a ``(1, C, 1, 1)`` tensor like ``ref``."""
    if isinstance(value, torch.Tensor):
        check_float(value, name)
        check_not_meta(**{name: value})
        t = value.to(device=ref.device, dtype=ref.dtype).flatten()
    else:
        vals = [value] if not isinstance(value, (list, tuple)) else list(value)
        t = torch.tensor([_as_float(v, name) for v in vals], device=ref.device, dtype=ref.dtype)
    if t.numel() not in (1, 3, 4):
        raise ShapeError(f"{name}: expected a grey level or 3/4 colour values, got {t.numel()} values")
    check_unit_values(t, name)
    return t.view(1, -1, 1, 1)


def check_style_pixels(
    normal: Any,
    mask: Any,
    relief: Any = None,
    *,
    normal_name: str = "normal",
    relief_channels: int | None = 1,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """The per-pixel inputs of a style function, checked together (shapes, dtypes, devices), under the
    non-finite policy: a pixel whose normal or relief is NaN/inf is background (mask 0, values 0 there);
    the mask is clamped to ``[0, 1]``, its NaN/inf are background. ``relief`` has ``relief_channels``
    channels (``None``: 1, 3 or 4)."""
    check_pixels(**{normal_name: normal, "mask": mask, "relief": relief})
    if relief is not None and relief_channels is not None and relief.shape[1] != relief_channels:
        raise ShapeError(f"relief: expected shape (B, {relief_channels}, H, W), got {tuple(relief.shape)}")
    normal, mask = clean_pixels(normal, mask.to(normal.dtype))
    if relief is not None:
        relief, mask = clean_pixels(relief.to(normal.dtype), mask, mask_clean=True)
    return normal, mask, relief


def reads_light(module: nn.Module) -> bool:
    """Whether ``module(..., light=...)`` is accepted: a style holding a light, or any other module
    whose ``forward`` has a ``light`` parameter (a user's own style)."""
    if isinstance(module, StyleBase):
        return module.light is not None
    try:
        return "light" in inspect.signature(module.forward).parameters
    except (TypeError, ValueError):  # pragma: no cover - a forward without a signature
        return False


# ------------------------------------------------------------------ the base class
class StyleBase(nn.Module):
    """The shared part of every style module (module docstring).

    Args:
        arm: the ARM (anything :func:`as_arm` reads), or ``None`` for a style without one.
        light: the default light (anything :func:`light_tensor` reads), or ``None`` for a style without one.
        background: a grey level, a colour, or ``None`` for RGBA output (:func:`~torch_arelief.composite`).
        sigma: the descriptor's curvedness scale in pixels.
        scale: the descriptor's curvedness normalisation ``L0`` (``>= checks.MIN_SCALE``).
        convexity: where D comes from (:class:`~torch_arelief.image.option.ConvexitySource`).
        mode: the ARM lookup's interpolation (``"bilinear"``, ``"nearest"``, ``"bicubic"``).
        truncate: Gaussian truncation of the curvedness, in sigmas.
        backend: ``"auto"``, ``"fast"`` or ``"reference"`` (:func:`~torch_arelief.curvedness`).
        outline: the outline's width in pixels (:mod:`~torch_arelief.styles.outline`), ``None`` or
            0 for none (a module's default; the registry's entries, and so ``build_shader`` and the
            command line, give each style its own, ``STYLES[name].outline``).
        outline_colour: its colour, a grey level or RGB in ``[0, 1]``; ``None``: black
            (:data:`~torch_arelief.defaults.OUTLINE_COLOUR`).

    Attributes:
        style_name: the style's name in :data:`torch_arelief.styles.STYLES`.
        gbuffer_inputs: the G-buffer fields :meth:`forward` reads, in order (the ONNX graph's inputs).
    """

    style_name: ClassVar[str] = ""
    gbuffer_inputs: tuple[str, ...] = ("normal", "convexity", "mask")
    light: torch.Tensor | None

    def __init__(
        self,
        *,
        arm: ARMLike | None,
        light: LightLike | None,
        background: Background,
        sigma: float = defaults.SIGMA,
        scale: float = defaults.SCALE,
        convexity: ConvexityLike = "auto",
        mode: str = "bilinear",
        truncate: float = defaults.TRUNCATE,
        backend: str = "auto",
        outline: float | None = None,
        outline_colour: Any = None,
    ) -> None:
        super().__init__()
        self.outline = _outline.check_outline_width(outline)
        self.outline_colour = _outline.check_outline_colour(
            defaults.OUTLINE_COLOUR if outline_colour is None else outline_colour
        )
        self.arm = None if arm is None else as_arm(arm)
        self.sigma = check_positive(sigma, "sigma")
        self.scale = check_scale(scale)
        self.truncate = check_positive(truncate, "truncate")
        self.backend = check_backend(backend)
        self.mode = check_mode(mode)
        self.register_buffer("light", None if light is None else light_buffer(light))
        self.background = check_background(background)
        self.convexity = ConvexitySource(convexity)

    # -------------------------------------------------------------- convexity
    @property
    def convexity_source(self) -> str:
        """``"auto"``, ``"mesh"`` or ``"image"``: the mode of the ``convexity`` submodule."""
        return self.convexity.mode

    @property
    def image_convexity(self) -> nn.Module:
        """The :class:`~torch_arelief.image.ImageConvexity` the image path runs."""
        return self.convexity.image

    # -------------------------------------------------------------- forward
    def forward(
        self,
        *inputs: GBuffer | torch.Tensor,
        light: LightLike | None = None,
        arm: ARMLike | None = None,
        depth: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Shade a G-buffer (or the tensors named by :attr:`gbuffer_inputs`).

        Args:
            inputs: a :class:`~torch_arelief.GBuffer`, or the tensors of :attr:`gbuffer_inputs`
                in that order (without ``convexity`` where D comes from the image).
            light: a light for this call (styles that read one).
            arm: an ARM or texture for this call (a painted one; styles that read one).
            depth: ``(B, 1, H, W)`` depth for the image convexity's occlusions and the outline's
                interior lines (a G-buffer's own depth is read without it).

        Returns:
            ``(B, C, H, W)``, in the promoted dtype of the per-pixel inputs.
        """
        return self._run(inputs, None, light, arm, depth)

    def forward_fields(
        self,
        fields: Mapping[str, torch.Tensor],
        *,
        light: LightLike | None = None,
        arm: ARMLike | None = None,
    ) -> torch.Tensor:
        """Shade named per-pixel tensors whose D is resolved (``normal``, ``convexity``, ``mask``, ...)."""
        return self._run((), dict(fields), light, arm, None)

    @full_precision
    def _run(
        self,
        inputs: tuple[Any, ...],
        fields: dict[str, torch.Tensor] | None,
        light: LightLike | None,
        arm: ARMLike | None,
        depth: torch.Tensor | None,
    ) -> torch.Tensor:
        # Inside the precision policy: the image convexity, the checks and the style all run in
        # float32 (float64 for float64 inputs), whatever the inputs' dtypes or an autocast region.
        if light is not None and self.light is None:
            raise ParameterError(f"light: {type(self).__name__} reads no light")
        if arm is not None and self.arm is None:
            raise ParameterError(f"arm: {type(self).__name__} holds no ARM to override")
        if fields is None:
            outline_depth = depth
            if depth is None and len(inputs) == 1 and isinstance(inputs[0], GBuffer) and self.outline > 0:
                outline_depth = inputs[0].depth
            # the mesh convexity reads no depth; the outline still does
            read = None if (self.convexity.mode == "mesh" and self.outline > 0) else depth
            fields = self.convexity.resolve(inputs, tuple(self.gbuffer_inputs), read, type(self).__name__)
            if outline_depth is not None and self.outline > 0:
                fields["depth"] = outline_depth
        checked = self.check_fields(fields)
        out = self.shade(checked, self.light if light is None else light, self.arm if arm is None else arm)
        return self.draw_outline(out, checked)

    def draw_outline(self, image: torch.Tensor, fields: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The last step: the outline (:func:`~torch_arelief.styles.outline.outline`) over the style's
        image, from ``fields["mask"]`` and, where present, ``fields["depth"]``; ``image`` without one."""
        if self.outline <= 0:
            return image
        depth = fields.get("depth")
        if depth is not None:
            depth = torch.nan_to_num(depth.to(image.dtype), nan=0.0, posinf=0.0, neginf=0.0).clamp_min(0.0)
        ink = _outline.outline_ink(fields["mask"].to(image.dtype), depth, self.outline)
        return _outline.apply_ink(image, ink, self.outline_colour, self.background is None)

    def check_fields(self, fields: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The edge's checks: shapes, dtypes and devices together, the non-finite policy on
        ``normal`` and ``mask``; the mask in the normal's dtype."""
        check_pixels(**fields)
        out = dict(fields)
        normal, mask = out["normal"], out["mask"]
        out["normal"], out["mask"] = clean_pixels(normal, mask if mask.dtype == normal.dtype else mask.to(normal.dtype))
        return out

    def shade(self, fields: dict[str, torch.Tensor], light: LightLike | None, arm: ARMLike | None) -> torch.Tensor:
        """The style on checked, full-precision inputs; ``light`` and ``arm`` are this call's:
        the relief value ``r = ARM(S)`` (none without an ARM), then :meth:`shade_relief`."""
        r = None if arm is None else self.relief_value(fields, arm)
        return self.shade_relief(fields, r, light)

    def shade_relief(
        self, fields: dict[str, torch.Tensor], relief: torch.Tensor | None, light: LightLike | None
    ) -> torch.Tensor:
        """The style's own math, given the relief value ``relief (B, C, H, W)`` (``None`` for a style
        without an ARM): what :func:`~torch_arelief.train.fit_arm` differentiates through a fixed ``S``."""
        raise NotImplementedError(f"{type(self).__name__} does not implement shade_relief()")

    # -------------------------------------------------------------- shared steps
    def descriptor(self, fields: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """``S (B, 2, H, W)`` of checked inputs (the internal, unchecked path of
        :func:`~torch_arelief.apparent_relief`)."""
        normal = fields["normal"]
        return _apparent_relief(
            normal,
            fields["convexity"],
            fields["mask"],
            _check_sigma(self.sigma, normal),
            self.scale,
            self.truncate,
            self.backend,
        )

    def relief_value(self, fields: Mapping[str, torch.Tensor], arm: ARMLike) -> torch.Tensor:
        """``r = ARM(S)``, ``(B, C, H, W)`` with the ARM's channel count."""
        if isinstance(arm, (str, os.PathLike)):
            arm = as_arm(arm)
        try:
            return arm_lookup(self.descriptor(fields), arm, mode=self.mode)
        except ARMError:
            raise
        except DTypeError as exc:  # a per-call texture of the wrong kind: name the keyword
            raise DTypeError(f"arm=: {exc}") from None

    def light_for(self, light: LightLike, ref: torch.Tensor) -> torch.Tensor:
        """The light as a unit ``(B | 1, 3, 1, 1)`` tensor in ``ref``'s dtype and device."""
        return light_tensor(light, ref.device, ref.dtype, batch=ref.shape[0])

    def extra_repr(self) -> str:
        parts = [f"convexity={self.convexity_source!r}"]
        if self.arm is not None:
            parts = [f"sigma={self.sigma}", f"scale={self.scale}"] + parts
        parts.append(f"background={self.background!r}")
        if self.outline > 0:
            parts.append(f"outline={self.outline:g}")
        return ", ".join(parts)
