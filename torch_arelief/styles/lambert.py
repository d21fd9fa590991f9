"""Lambert shading: the plain reference every stylised shading is compared with.

Also holds the helpers the other styles share: turning a light (a
:class:`~torch_arelief.Light`, a ``(3,)`` direction or a ``(B, 3)`` batch of
directions) into a broadcastable ``(B | 1, 3, 1, 1)`` unit tensor, ``n . l``,
and the checks on ``normal``, ``mask`` and ``relief``.
"""
from __future__ import annotations

from typing import Any, Sequence

import torch
from torch import nn

from ..checks import (
    _as_float, check_float, check_not_meta, check_range, check_same_device, check_shape, check_tensor, check_unit_values,
    clean_pixels,
)
from .. import defaults
from ..compose import Background, check_background, composite
from ..errors import DTypeError, ParameterError, ShapeError
from ..gbuffer import GBuffer
from ..image.option import convexity_option

__all__ = ["lambert_shading", "LambertShading", "light_tensor", "n_dot_l", "LightLike", "DEFAULT_LIGHT", "as_arm",
           "relief_from_tensors", "ARMLike"]

#: Anything a style accepts as a light: a ``Light``, a ``(3,)`` direction, ``(B, 3)`` directions.
LightLike = Any
#: The default light: from the upper left, slightly in front (camera space, towards the light).
DEFAULT_LIGHT: tuple[float, float, float] = defaults.LIGHT

# Guards the norm of a light or a projected vector; only bites on degenerate inputs.
_EPS = 1e-12


def _tracing() -> bool:
    """True while exporting or compiling: value checks on tensors must not branch then."""
    return bool(torch.jit.is_tracing() or torch.compiler.is_compiling() or torch.compiler.is_exporting())


def light_tensor(light: LightLike, device: torch.device, dtype: torch.dtype, *, batch: int | None = None) -> torch.Tensor:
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
    if not _tracing() and not bool((torch.isfinite(norm) & (norm > 0)).all()):
        raise ParameterError(f"light: expected finite, non-zero directions, got {t.detach().cpu().tolist()}")
    t = t / norm.clamp_min(_EPS)
    if batch is not None and not _tracing() and t.shape[0] not in (1, batch):
        want = "1 direction for a batch of 1" if batch == 1 else f"1 direction (shared) or {batch} (one per image)"
        raise ShapeError(f"light: expected {want}, got {t.shape[0]} directions")
    return t.view(-1, 3, 1, 1)


def n_dot_l(normal: torch.Tensor, light: torch.Tensor) -> torch.Tensor:
    """``(B, 1, H, W)`` cosine between camera-space normals and a ``(B | 1, 3, 1, 1)`` light; 0 on background."""
    return (normal * light).sum(dim=1, keepdim=True)


def _check_inputs(
    normal: Any, mask: Any, relief: Any = None, *, normal_name: str = "normal", channels: str = "3"
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Shapes, dtypes and devices of the per-pixel inputs shared by every style, and the
    non-finite policy: a pixel whose normal or relief is NaN/inf is background (mask 0,
    values 0 there); the mask is clamped to [0, 1], its NaN/inf are background."""
    b = check_shape(normal, ["B", channels, "H", "W"], normal_name)
    check_float(normal, normal_name)
    dims = [str(b["B"]), "1", str(b["H"]), str(b["W"])]
    check_shape(mask, dims, "mask")
    check_same_device(**{normal_name: normal, "mask": mask})
    check_not_meta(**{normal_name: normal, "mask": mask})
    normal, mask = clean_pixels(normal, mask.to(normal.dtype))
    if relief is not None:
        check_shape(relief, dims, "relief")
        check_float(relief, "relief")
        check_same_device(**{normal_name: normal, "relief": relief})
        check_not_meta(relief=relief)
        relief, mask = clean_pixels(relief.to(normal.dtype), mask)
    return normal, mask, relief


def _colour(value: float | Sequence[float] | torch.Tensor, name: str, ref: torch.Tensor) -> torch.Tensor:
    """A grey level or a colour of C values, each in ``[0, 1]``, as a ``(1, C, 1, 1)`` tensor."""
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


def lambert_shading(
    normal: torch.Tensor,
    mask: torch.Tensor,
    light: LightLike = DEFAULT_LIGHT,
    ambient: float = 0.1,
    albedo: float | Sequence[float] | torch.Tensor = 1.0,
    background: Background = 1.0,
) -> torch.Tensor:
    """Diffuse shading ``albedo * (ambient + (1 - ambient) * max(n . l, 0))``.

    Args:
        normal: ``(B, 3, H, W)`` camera-space normals (renormalised here), 0 on background;
            NaN/inf pixels are background.
        mask: ``(B, 1, H, W)`` foreground coverage (clamped to ``[0, 1]``).
        light: camera-space direction towards the light (see :func:`light_tensor`).
        ambient: the light level of pixels facing away from the light, in ``[0, 1]``.
        albedo: a grey level, or an RGB(A) colour (the output then has that many channels);
            values in ``[0, 1]``.
        background: see :func:`~torch_arelief.composite` (``None``: RGBA-style output
            with the mask as the last channel).

    Returns:
        ``(B, C, H, W)``, ``C`` = 1 for a grey albedo, 3/4 for a colour; plus one alpha
        channel when ``background is None``.

    Example:
        >>> n = torch.zeros(1, 3, 4, 4); n[:, 2] = 1
        >>> lambert_shading(n, torch.ones(1, 1, 4, 4), light=(0, 0, 1)).shape
        torch.Size([1, 1, 4, 4])
    """
    normal, mask, _ = _check_inputs(normal, mask)
    ambient = check_range(ambient, "ambient", 0.0, 1.0)
    l = light_tensor(light, normal.device, normal.dtype, batch=normal.shape[0])
    # Renormalised, so a normal of the wrong length (unnormalised data, 100 n) still
    # shades as its direction and the output stays in [0, albedo].
    normal = normal * torch.rsqrt((normal * normal).sum(dim=1, keepdim=True).clamp_min(_EPS))
    diffuse = n_dot_l(normal, l).clamp(0.0, 1.0)
    image = (ambient + (1.0 - ambient) * diffuse) * _colour(albedo, "albedo", normal)
    return composite(image, mask, background)


def _light_buffer(light: LightLike) -> torch.Tensor:
    """A module's default light, validated once, as a ``(1, 3)`` float32 buffer."""
    return light_tensor(light, torch.device("cpu"), torch.float32).view(-1, 3)


@convexity_option
class LambertShading(nn.Module):
    """Module twin of :func:`lambert_shading`.

    Shape:
        - Input: a :class:`~torch_arelief.GBuffer`, or ``normal (B, 3, H, W)`` and
          ``mask (B, 1, H, W)``; optionally ``light=`` to override the module's light.
        - Output: ``(B, C, H, W)`` (``C`` = 1, or 3/4 for a colour albedo; one more
          with ``background=None``).

    Example:
        >>> n = torch.zeros(2, 3, 8, 8); n[:, 2] = 1
        >>> LambertShading(light=(0, 0, 1))(n, torch.ones(2, 1, 8, 8)).shape
        torch.Size([2, 1, 8, 8])
    """

    light: torch.Tensor
    #: The G-buffer fields :meth:`forward` reads, in order (used by the ONNX export).
    gbuffer_inputs = ("normal", "mask")
    style_name = "lambert"

    def __init__(
        self,
        light: LightLike = DEFAULT_LIGHT,
        ambient: float = 0.1,
        albedo: float | Sequence[float] = 1.0,
        background: Background = 1.0,
    ) -> None:
        super().__init__()
        self.register_buffer("light", _light_buffer(light))
        self.ambient = check_range(ambient, "ambient", 0.0, 1.0)
        _colour(albedo, "albedo", torch.zeros(1))  # fail at construction, not at the first frame
        self.albedo = albedo
        self.background = check_background(background)

    def forward(self, *inputs: Any, light: LightLike | None = None) -> torch.Tensor:
        normal, mask = _unpack(inputs, ("normal", "mask"))
        return lambert_shading(
            normal, mask, self.light if light is None else light, self.ambient, self.albedo, self.background
        )

    def extra_repr(self) -> str:
        return f"ambient={self.ambient}, albedo={self.albedo}, background={self.background}"


# ------------------------------------------------- shared by the pipeline modules
#: An ARM, a ``(C, h, w)`` ARM texture, or the name of an ARM preset.
ARMLike = Any


def as_arm(arm: ARMLike) -> nn.Module:
    """An :class:`~torch_arelief.ARM` from an ARM, a texture ``(C, h, w)`` or a preset name."""
    from ..arm import ARM

    if isinstance(arm, ARM):
        return arm
    if isinstance(arm, str):
        return ARM.preset(arm)
    if isinstance(arm, torch.Tensor):
        return ARM(arm)
    raise DTypeError(f"arm: expected an ARM, a (C, h, w) texture or a preset name, got {type(arm).__name__}")


def relief_from_tensors(
    normal: torch.Tensor, convexity: torch.Tensor, mask: torch.Tensor, arm: Any, sigma: float, scale: float
) -> torch.Tensor:
    """``r = ARM(S)``, ``(B, C, H, W)`` with the ARM's channel count (``arm``: an ARM or a texture)."""
    from ..arm import relief_value

    return relief_value(normal, convexity, mask, arm, sigma, scale)


def _unpack(inputs: tuple[Any, ...], names: tuple[str, ...]) -> tuple[Any, ...]:
    """Accept ``(gbuffer,)`` or exactly the tensors named in ``names``."""
    if len(inputs) == 1 and isinstance(inputs[0], GBuffer):
        g = inputs[0]
        missing = [n for n in names if not hasattr(g, n) and n not in g.extras]
        if missing:
            raise ParameterError(
                f"gbuffer: expected the fields {list(names)}, but extras has no {missing} "
                f"(it has {sorted(g.extras)})"
            )
        return tuple(getattr(g, n) if hasattr(g, n) else g.extras[n] for n in names)
    if len(inputs) != len(names):
        raise DTypeError(
            f"expected a GBuffer or {len(names)} tensors ({', '.join(names)}), got {len(inputs)} arguments"
        )
    for n, t in zip(names, inputs):
        check_tensor(t, n)
    return inputs
