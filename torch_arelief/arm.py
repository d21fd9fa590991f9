"""The Apparent Relief Map (ARM): a texture indexed by the descriptor ``S``.

The ARM is an image ``(C, h, w)`` with values in ``[0, 1]``; ``C`` = 1 (a
relief value ``r``) or 3 / 4 (a colour, RGB / RGBA). It is indexed by the
descriptor ``S = (s1, s2)`` (``k1``, ``k2`` order, unit disk):

- the horizontal axis is ``k1``: column 0 is ``s1 = -1``, the last column ``s1 = +1``;
- the vertical axis is ``k2``: row 0 is ``s2 = +1``, the last row ``s2 = -1``;

so the texture saved as a PNG (row 0 at the top) reads like the paper's
Figure 1a: caps top right, saddles bottom right, cups bottom left. Texel
*centres* sit exactly on ``-1`` and ``+1`` (``align_corners=True``), so the
centre of the disk, ``S = 0``, is the centre of the image and the corner
texels are reached exactly by ``|s| = 1``. The conversion between ``S`` and
``grid_sample`` coordinates exists once, in :func:`_descriptor_to_grid`, and
its inverse in :func:`_grid_to_descriptor` (used by :meth:`ARM.coords`, the
presets and the painting tools).

Only the half ``s1 >= s2`` of the disk is reachable (``k1 >= k2``); the
presets mirror the other half across the diagonal so that bilinear lookups
near the diagonal never blend in unrelated values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from .atomic import atomic_write
from .checks import (
    MAX_ARM_SIZE,
    check_device,
    check_float,
    check_not_meta,
    check_output_path,
    check_positive,
    check_range,
    check_shape,
    check_tensor,
    check_unit_values,
    clean_values,
    full_precision,
    tracing,
)
from .errors import ARMError, DeviceError, DTypeError, ParameterError, ShapeError
from .imageio import load_image
from .relief import DEFAULT_SCALE, DEFAULT_SIGMA, apparent_relief

__all__ = [
    "ARM",
    "ARMLookup",
    "arm_lookup",
    "relief_value",
    "PRESETS",
    "COLORCODE_ANCHORS",
    "shape_index",
]

_MODES = ("bilinear", "nearest", "bicubic")

#: Fig. 1a anchors: (direction angle of S in degrees, RGB colour).
COLORCODE_ANCHORS: tuple[tuple[float, tuple[float, float, float]], ...] = (
    (45.0, (1.0, 1.0, 0.0)),  # cap (1, 1)/sqrt2: yellow
    (0.0, (0.0, 0.8, 0.0)),  # convex cylinder (1, 0): green
    (-45.0, (0.0, 0.2, 1.0)),  # saddle (1, -1)/sqrt2: blue
    (-90.0, (1.0, 0.0, 0.0)),  # concave cylinder (0, -1): red
    (-135.0, (1.0, 0.4, 0.7)),  # cup (-1, -1)/sqrt2: pink
)

#: Names accepted by :meth:`ARM.preset`.
PRESETS = ("colorcode", "features", "convexity", "relief", "cylinders")

# Mean-curvature-like coordinate c = (s1 + s2)/sqrt2 at which the "convexity"
# preset reaches full black / white and the "relief" preset reaches 1.
_CONVEXITY_FULL = 0.4
_RELIEF_START, _RELIEF_FULL = 0.05, 0.4
# "features": |S| below _FEATURE_START is planar (white), above _FEATURE_FULL black.
_FEATURE_START, _FEATURE_FULL = 0.2, 0.7
# "cylinders": the shape-type value is gated in by |S| between these (flat at the screen scale: 1/2).
_CYLINDER_START, _CYLINDER_FULL = 0.1, 0.3


def shape_index(s1: torch.Tensor, s2: torch.Tensor) -> torch.Tensor:
    """Koenderink's shape index of ``S`` (on the reachable half ``s1 >= s2``), in ``[-1, 1]``:
    ``(2 / pi) atan((k1 + k2) / (k1 - k2))`` = ``(theta + 45 deg) / 90 deg`` with ``theta`` the angle of
    ``S``: cup -1, valley (concave cylinder) -1/2, symmetric saddle 0, ridge (convex cylinder) 1/2, cap 1."""
    theta = torch.rad2deg(torch.atan2(s2, s1)).clamp(-135.0, 45.0)
    return (theta + 45.0) / 90.0


# --------------------------------------------------------------- axis mapping
def _descriptor_to_grid(s: torch.Tensor) -> torch.Tensor:
    """``S (B, 2, H, W)`` -> ``grid_sample`` grid ``(B, H, W, 2)``; the one place of the mapping.

    ``grid_sample``'s x runs along texture columns and y along rows (y = -1 is
    row 0). Columns are k1 increasing, rows are k2 *decreasing*, hence
    ``(x, y) = (s1, -s2)``. Used with ``align_corners=True`` (texel centres at
    +-1) and ``padding_mode="border"`` (any ``S`` outside ``[-1, 1]^2`` reads
    the edge texel rather than zeros). No size-dependent ops, so ONNX export
    keeps H and W dynamic.
    """
    return torch.stack((s[:, 0], -s[:, 1]), dim=-1)


def _grid_to_descriptor(gx: torch.Tensor, gy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Inverse of :func:`_descriptor_to_grid`: grid ``(x, y)`` -> ``(s1, s2)``."""
    return gx, -gy


def _texel_coords(h: int, w: int, device: Any = None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``(2, h, w)``: the ``(k1, k2)`` of every texel centre (``align_corners=True`` grid)."""
    gx = torch.linspace(-1.0, 1.0, w, device=device, dtype=dtype).view(1, w).expand(h, w)
    gy = torch.linspace(-1.0, 1.0, h, device=device, dtype=dtype).view(h, 1).expand(h, w)
    s1, s2 = _grid_to_descriptor(gx, gy)
    return torch.stack((s1, s2))


# ----------------------------------------------------------------- validation
def _check_texture(texture: Any, name: str = "texture") -> torch.Tensor:
    check_tensor(texture, name)
    if texture.dim() != 3:
        raise ARMError(f"{name}: expected a 3-D ARM texture of shape (C, h, w), got shape {tuple(texture.shape)}")
    if texture.shape[0] not in (1, 3, 4):
        raise ARMError(f"{name}: expected C = 1, 3 or 4 channels in (C, h, w), got C = {texture.shape[0]}")
    if texture.shape[1] < 2 or texture.shape[2] < 2:
        raise ARMError(f"{name}: expected h, w >= 2 in (C, h, w), got shape {tuple(texture.shape)}")
    if not texture.is_floating_point():
        raise DTypeError(f"{name}: expected a floating-point texture, got dtype {texture.dtype}")
    if texture.device.type != "meta":
        t = texture.detach()
        if not torch.isfinite(t).all() or t.min() < 0 or t.max() > 1:
            raise ARMError(f"{name}: expected values in [0, 1], got range [{float(t.min()):.4g}, {float(t.max()):.4g}]")
    return texture


def check_mode(mode: Any) -> str:
    """An ARM lookup interpolation: ``"bilinear"``, ``"nearest"`` or ``"bicubic"`` (``grid_sample``'s modes)."""
    if mode not in _MODES:
        raise ParameterError(f"mode: expected one of {_MODES}, got {mode!r}")
    return mode


def _lookup_texture(s: torch.Tensor, arm: Any) -> torch.Tensor:
    """Validate ``S`` and the ARM; return the texture batched as ``(B or 1, C, h, w)``.

    Checks use only the rank and the channel/batch sizes, never ``int(H)``, so
    an ONNX export does not specialise the image size.
    """
    check_tensor(s, "S")
    if s.dim() != 4:
        raise ShapeError(f"S: expected a 4-D tensor of shape (B, 2, H, W), got {s.dim()}-D shape {tuple(s.shape)}")
    if s.shape[1] != 2:
        raise ShapeError(f"S: expected shape (B, 2, H, W) with 2 channels (k1, k2), got {tuple(s.shape)}")
    check_float(s, "S")
    tex = arm.texture if isinstance(arm, ARM) else arm
    check_tensor(tex, "arm")
    if tex.dim() == 3:
        tex = tex.unsqueeze(0)
    elif tex.dim() != 4:
        raise ShapeError(
            f"arm: expected an ARM or a texture of shape (C, h, w) or (B, C, h, w), got shape {tuple(tex.shape)}"
        )
    if tex.shape[1] not in (1, 3, 4):
        raise ShapeError(f"arm: expected C = 1, 3 or 4 channels, got shape {tuple(tex.shape)}")
    if not tracing() and (tex.shape[2] < 2 or tex.shape[3] < 2):
        raise ShapeError(f"arm: expected a texture of at least 2x2 texels, got shape {tuple(tex.shape)}")
    if tex.shape[0] != 1 and tex.shape[0] != s.shape[0]:
        raise ShapeError(f"arm: expected a batch of 1 or {s.shape[0]} textures to match S, got {tex.shape[0]}")
    if not tex.is_floating_point():
        raise DTypeError(f"arm: expected a floating-point texture, got dtype {tex.dtype}")
    if tex.device != s.device:
        raise DeviceError(f"arm is on {tex.device} but S is on {s.device}; move them to one device")
    check_not_meta(S=s, arm=tex)
    if not tracing():
        # What ARM() checks at construction, checked here for bare textures too. A
        # learnable texture may leave [0, 1] while training, but never become NaN.
        if tex.requires_grad or isinstance(arm, ARM):
            if not bool(torch.isfinite(tex.detach()).all()):
                raise ARMError("arm: expected finite texture values, got NaN or infinity")
        else:
            try:
                check_unit_values(tex, "arm", "texture values")
            except ParameterError as exc:
                raise ARMError(str(exc)) from None
    return tex


# ------------------------------------------------------------------ functions
@full_precision
def arm_lookup(s: torch.Tensor, arm: ARM | torch.Tensor, *, mode: str = "bilinear") -> torch.Tensor:
    """Look the descriptor up in an ARM: ``r = ARM(S)``.

    Args:
        s: ``(B, 2, H, W)`` descriptor ``S`` in the unit disk, ``(k1, k2)`` order.
            Values outside ``[-1, 1]^2`` read the border texels; NaN/inf read
            the centre (``S = 0``, what background pixels hold).
        arm: an :class:`ARM`, or a texture ``(C, h, w)`` shared by the batch, or
            ``(B, C, h, w)`` one per item; ``C`` in {1, 3, 4}; on ``s``'s device (any
            floating dtype: the lookup runs in float32, or float64 when either is).
        mode: ``"bilinear"`` (default), ``"nearest"`` or ``"bicubic"``
            (``grid_sample`` modes).

    Returns:
        ``(B, C, H, W)``, within the texture's range; differentiable w.r.t. ``s`` and the texture.

    Raises:
        ARMError: a texture with NaN/inf (or, for a bare texture tensor, values outside ``[0, 1]``).

    Example:
        >>> arm = ARM.preset("convexity", size=32)
        >>> arm_lookup(torch.zeros(2, 2, 5, 7), arm).shape
        torch.Size([2, 1, 5, 7])
    """
    mode = check_mode(mode)
    tex = _lookup_texture(s, arm)
    if tex.dtype != s.dtype:  # the precision policy: both in the compute dtype (float64 when either is)
        dtype = torch.promote_types(tex.dtype, s.dtype)
        s, tex = s.to(dtype), tex.to(dtype)
    if tex.shape[0] == 1 and s.shape[0] != 1:
        tex = tex.expand(s.shape[0], -1, -1, -1)
    grid = _descriptor_to_grid(clean_values(s))
    return F.grid_sample(tex, grid, mode=mode, padding_mode="border", align_corners=True)


@full_precision
def relief_value(
    normal: torch.Tensor,
    convexity: torch.Tensor,
    mask: torch.Tensor,
    arm: ARM | torch.Tensor,
    sigma: float | None = None,
    scale: float | None = None,
    *,
    mode: str = "bilinear",
) -> torch.Tensor:
    """The per-pixel relief value ``r = ARM(apparent_relief(normal, convexity, mask))``.

    The helper every style calls. Background pixels have ``S = 0`` and so read
    the ARM's centre; composite with the mask to hide them.

    Args:
        normal: ``(B, 3, H, W)`` camera-space unit normals, 0 on background.
        convexity: ``(B, 2, H, W)`` convexity direction ``D``.
        mask: ``(B, 1, H, W)`` coverage.
        arm: an :class:`ARM` or texture (see :func:`arm_lookup`).
        sigma: curvedness scale in pixels (default ``relief.DEFAULT_SIGMA``).
        scale: curvedness normalisation ``L0`` (default ``relief.DEFAULT_SCALE``).
        mode: lookup interpolation.

    Returns:
        ``(B, C, H, W)`` with ``C`` the ARM's channel count.

    Example:
        >>> n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1
        >>> relief_value(n, torch.zeros(1, 2, 8, 8), torch.ones(1, 1, 8, 8), ARM.preset("relief", 16)).shape
        torch.Size([1, 1, 8, 8])
    """
    s = apparent_relief(
        normal,
        convexity,
        mask,
        DEFAULT_SIGMA if sigma is None else sigma,
        DEFAULT_SCALE if scale is None else scale,
    )
    return arm_lookup(s, arm, mode=mode)


# -------------------------------------------------------------------- presets
def _smoothstep(e0: float, e1: float, x: torch.Tensor) -> torch.Tensor:
    t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _mirror_reachable(s1: torch.Tensor, s2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reflect the unreachable half ``s2 > s1`` across the diagonal onto ``s1 >= s2``."""
    upper = s2 > s1
    return torch.where(upper, s2, s1), torch.where(upper, s1, s2)


def _preset_texture(name: str, coords: torch.Tensor) -> torch.Tensor:
    s1, s2 = _mirror_reachable(coords[0], coords[1])
    rho = torch.sqrt(s1 * s1 + s2 * s2).clamp(max=1.0)
    if name == "colorcode":
        # Piecewise-linear RGB between the Fig. 1a anchors by the angle of S;
        # after mirroring the angle lies in [-135, 45] degrees.
        theta = torch.rad2deg(torch.atan2(s2, s1)).clamp(-135.0, 45.0)
        angles = [a for a, _ in COLORCODE_ANCHORS][::-1]  # increasing
        colours = [c for _, c in COLORCODE_ANCHORS][::-1]
        hue = torch.zeros((3,) + theta.shape, dtype=coords.dtype, device=coords.device)
        for i in range(len(angles) - 1):
            a0, a1 = angles[i], angles[i + 1]
            t = ((theta - a0) / (a1 - a0)).clamp(0.0, 1.0)
            inside = (theta >= a0) & (theta <= a1) if i == 0 else (theta > a0) & (theta <= a1)
            c0 = torch.tensor(colours[i], dtype=coords.dtype, device=coords.device).view(3, 1, 1)
            c1 = torch.tensor(colours[i + 1], dtype=coords.dtype, device=coords.device).view(3, 1, 1)
            hue = torch.where(inside, c0 * (1 - t) + c1 * t, hue)
        # Saturation grows with |S|: white at the centre, the pure anchor colour on the rim.
        sat = rho
        return 1.0 * (1 - sat) + hue * sat
    if name == "features":
        return (1.0 - _smoothstep(_FEATURE_START, _FEATURE_FULL, rho))[None]
    c = (s1 + s2) / math.sqrt(2.0)  # mean-curvature-like: +|S| caps, 0 saddles, -|S| cups
    if name == "convexity":
        v = 0.5 - 0.5 * torch.sign(c) * _smoothstep(0.0, _CONVEXITY_FULL, c.abs())
        return v[None]
    if name == "relief":
        return _smoothstep(_RELIEF_START, _RELIEF_FULL, c)[None]
    if name == "cylinders":
        cyl = torch.sin(math.pi * shape_index(s1, s2))  # ridge +1, valley -1; cap, saddle, cup 0
        return (0.5 - 0.5 * cyl * _smoothstep(_CYLINDER_START, _CYLINDER_FULL, rho))[None]
    raise ParameterError(f"preset: expected one of {PRESETS}, got {name!r}")


def _as_value(value: Any, channels: int, name: str = "value") -> torch.Tensor:
    """A float or a colour -> a ``(C,)`` float64 tensor in [0, 1]."""
    if isinstance(value, torch.Tensor):
        vals = [float(v) for v in value.detach().flatten().tolist()]
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        vals = [float(value)]
    elif isinstance(value, Sequence) and not isinstance(value, str):
        try:
            vals = [float(v) for v in value]
        except (TypeError, ValueError):
            raise DTypeError(f"{name}: expected numbers, got {value!r}") from None
    else:
        raise DTypeError(f"{name}: expected a float or a sequence of {channels} floats, got {type(value).__name__}")
    if len(vals) == 1:
        vals = vals * channels
    elif len(vals) == 3 and channels == 4:
        vals = vals + [1.0]  # an RGB colour painted into an RGBA map is opaque
    if len(vals) != channels:
        want = {
            1: "1 value",
            3: "1 value (a grey level) or 3 (RGB)",
            4: "1 value (a grey level), 3 (RGB) or 4 (RGBA)",
        }.get(channels, f"1 or {channels} values")
        raise ParameterError(f"{name}: expected {want} for a {channels}-channel ARM, got {len(vals)} values")
    if not all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in vals):
        raise ParameterError(f"{name}: expected values in [0, 1], got {vals}")
    return torch.tensor(vals, dtype=torch.float64)


def _as_center(center: Any) -> tuple[float, float]:
    if isinstance(center, torch.Tensor):
        center = center.detach().flatten().tolist()
    if not isinstance(center, Sequence) or isinstance(center, str) or len(center) != 2:
        raise ParameterError(f"center: expected a pair (s1, s2), got {center!r}")
    s1 = check_range(center[0], "center[0] (s1)", -1.0, 1.0)
    s2 = check_range(center[1], "center[1] (s2)", -1.0, 1.0)
    return s1, s2


# ---------------------------------------------------------------------- ARM
class ARM(nn.Module):
    """An Apparent Relief Map: a ``(C, h, w)`` texture in ``[0, 1]`` looked up by ``S``.

    The texture is a registered buffer, or an ``nn.Parameter`` when
    ``learnable=True`` or when an ``nn.Parameter`` is passed (then it is used
    as is, so an optimiser can hold it). A learnable texture may leave
    ``[0, 1]`` during training; only construction checks the range.

    A tensor that requires grad and is not a parameter (the output of a
    network that predicts ARMs) is kept *as is*, graph included: nothing is
    copied or detached, so ``CelShading(ARM(net(x)))(g).backward()`` reaches
    the network. ``(B, C, h, w)`` textures are per-sample ARMs, one per batch
    item of the G-buffer (``B`` must match it, or be 1); the painting tools
    work on 3-D textures only.

    Args:
        texture: ``(C, h, w)`` or ``(B, C, h, w)``, ``C`` in {1, 3, 4},
            ``h, w >= 2``; row 0 is ``k2 = +1``, column 0 is ``k1 = -1`` (see
            the module docstring).
        learnable: store the texture as an ``nn.Parameter`` (a detached copy).
        mode: lookup interpolation used by :meth:`forward`.

    Shape:
        - Input: ``S (B, 2, H, W)``.
        - Output: ``(B, C, H, W)``.

    Example:
        >>> arm = ARM.preset("colorcode", size=64)
        >>> arm(torch.zeros(1, 2, 4, 4)).shape
        torch.Size([1, 3, 4, 4])
    """

    texture: torch.Tensor
    initial: torch.Tensor

    def __init__(self, texture: torch.Tensor, learnable: bool = False, *, mode: str = "bilinear") -> None:
        super().__init__()
        if isinstance(texture, torch.Tensor) and texture.dim() == 4:
            for i in range(texture.shape[0]):  # per-sample ARMs: each one a valid texture
                _check_texture(texture[i], f"texture[{i}]")
        else:
            _check_texture(texture)
        self.mode = check_mode(mode)
        if isinstance(texture, nn.Parameter):
            self.texture = texture
        elif learnable:
            self.texture = nn.Parameter(texture.detach().clone())
        elif texture.requires_grad:
            # A network's output: a detached copy would silently train nothing.
            self.register_buffer("texture", texture, persistent=False)
        else:
            self.register_buffer("texture", texture.detach().clone())
        # What erase() restores; not part of the state dict (it is an editing aid).
        self.register_buffer("initial", texture.detach().clone(), persistent=False)

    # --------------------------------------------------------------- factories
    @classmethod
    def preset(
        cls,
        name: str,
        size: int = 256,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
        *,
        learnable: bool = False,
    ) -> ARM:
        """A preset reproducing the paper's figures, ``size x size`` texels.

        - ``"colorcode"`` (Fig. 1a, RGB): white at the centre (planes); the hue
          follows the direction of ``S`` through the anchors of
          :data:`COLORCODE_ANCHORS` (caps yellow, convex cylinders green,
          saddles blue, concave cylinders red, cups pink), linearly in RGB
          between neighbouring anchors; the saturation is ``|S|``.
        - ``"features"`` (Fig. 1c, grey): ``1 - smoothstep(0.2, 0.7, |S|)``:
          planar regions white, strongly curved features (convex or concave)
          black.
        - ``"convexity"`` (Fig. 1d, grey): with ``c = (s1 + s2)/sqrt2`` (the
          component of ``S`` along the cap direction, i.e. the sign and
          strength of the mean curvature), ``0.5 - 0.5 sign(c) smoothstep(0, 0.4, |c|)``:
          convex (``c >= 0.4``) black, concave (``c <= -0.4``) white; planar
          (``|S|`` small, so ``c`` small) and saddle-like (``S`` near the
          ``(1, -1)`` diagonal, where ``k1 = -k2`` and ``c = 0``) mid grey 0.5.
        - ``"relief"`` (grey): ``smoothstep(0.05, 0.4, c)``: 1 on convex
          directions, 0 on planar, saddle and concave ones (Fig. 2c).
        - ``"cylinders"`` (grey, the ``lines`` style's default): by shape type,
          ``0.5 - 0.5 sin(pi si) smoothstep(0.1, 0.3, |S|)`` with ``si`` the shape
          index of ``S`` (:func:`shape_index`): ridges (convex cylinders) black,
          valleys (concave cylinders) white, caps, saddles, cups and whatever is
          flat at the screen scale (``|S| < 0.1``) mid grey 0.5. Its 1/4- and
          3/4-levels are the borders of the cylinder-like regions: where a ridge
          meets a cap (a capsule's cylinder and its caps), a saddle or a plane (a
          fillet's tangent edges), and likewise for valleys.

        The unreachable half ``s2 > s1`` mirrors the reachable one across the diagonal.

        Example:
            >>> ARM.preset("features", size=32).texture.shape
            torch.Size([1, 32, 32])
        """
        if name not in PRESETS:
            raise ParameterError(f"preset: expected one of {PRESETS}, got {name!r}")
        size = _check_size(size)
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
            raise DTypeError(f"dtype: expected a floating torch.dtype, got {dtype!r}")
        if device is not None:
            device = check_device(device)  # 'cuda' without a GPU: a DeviceError, not torch's AssertionError
        coords = _texel_coords(size, size, device=device, dtype=torch.float64)
        tex = _preset_texture(name, coords).clamp(0.0, 1.0).to(dtype)
        return cls(tex, learnable=learnable)

    @classmethod
    def constant(
        cls,
        value: float | Sequence[float] = 0.5,
        size: int = 256,
        channels: int = 1,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
        learnable: bool = False,
    ) -> ARM:
        """An ARM filled with one value or colour.

        Example:
            >>> ARM.constant(0.25, size=8).texture.unique()
            tensor([0.2500])
        """
        size = _check_size(size)
        if channels not in (1, 3, 4):
            raise ParameterError(f"channels: expected 1, 3 or 4, got {channels!r}")
        v = _as_value(value, channels).to(device=device, dtype=dtype)
        return cls(v.view(-1, 1, 1).expand(channels, size, size).clone(), learnable=learnable)

    @classmethod
    def load(
        cls,
        path: str | Path,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
        learnable: bool = False,
    ) -> ARM:
        """Load a PNG (or any image Pillow reads): grey -> C=1, RGB -> C=3, RGBA -> C=4.

        Row 0 of the image (its top) is ``k2 = +1``. 8-bit values map to
        ``v / 255``, 16-bit grey to ``v / 65535``.
        """

        p = Path(path)
        # The size is checked from the PNG header before decoding: a small file may claim 16000^2 texels.
        tex = load_image(p, max_side=MAX_ARM_SIZE).to(device=device, dtype=dtype)
        if tex.shape[1] < 2 or tex.shape[2] < 2:
            raise ARMError(f"{p}: expected an image of at least 2x2 pixels, got {tex.shape[2]}x{tex.shape[1]}")
        return cls(tex, learnable=learnable)

    def save(self, path: str | Path) -> Path:
        """Save as an 8-bit PNG (grey, RGB or RGBA); row 0 (top) is ``k2 = +1``. Returns the path."""
        from PIL import Image

        p = check_output_path(path, (".png",), "path", ARMError)
        if not p.parent.is_dir():
            raise ARMError(f"{p}: the folder {p.parent} does not exist")
        if self.texture.dim() != 3:
            raise ARMError(f"{p}: expected a single (C, h, w) ARM to save, got a batch {tuple(self.texture.shape)}")
        arr = (self.texture.detach().float().clamp(0, 1) * 255.0).round().to(torch.uint8).cpu()
        arr = arr.permute(1, 2, 0).numpy()
        mode = {1: "L", 3: "RGB", 4: "RGBA"}[arr.shape[2]]
        with atomic_write(p) as tmp:  # the old file or the whole new one, never a truncated PNG
            Image.fromarray(arr[..., 0] if mode == "L" else arr, mode=mode).save(tmp, format="PNG")
        return p

    # -------------------------------------------------------------- properties
    @property
    def channels(self) -> int:
        return int(self.texture.shape[-3])

    @property
    def size(self) -> tuple[int, int]:
        """``(h, w)`` in texels."""
        return int(self.texture.shape[-2]), int(self.texture.shape[-1])

    @property
    def learnable(self) -> bool:
        return isinstance(self.texture, nn.Parameter)

    def coords(self) -> torch.Tensor:
        """``(2, h, w)``: the descriptor ``(k1, k2)`` at every texel centre.

        Example:
            >>> c = ARM.constant(0.0, size=3).coords()
            >>> c[:, 0, 0].tolist(), c[:, 2, 2].tolist()   # top-left, bottom-right
            ([-1.0, 1.0], [1.0, -1.0])
        """
        h, w = self.size
        return _texel_coords(h, w, device=self.texture.device, dtype=self.texture.dtype)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return arm_lookup(s, self, mode=self.mode)

    def extra_repr(self) -> str:
        h, w = self.size
        return f"channels={self.channels}, size=({h}, {w}), learnable={self.learnable}, mode={self.mode!r}"

    # ---------------------------------------------------------------- painting
    def _brush(self, center: Any, radius: Any, opacity: Any, hardness: Any) -> torch.Tensor:
        """``(1, h, w)`` brush weight: ``opacity * (1 - smoothstep(hardness * radius, radius, d))``.

        ``d`` is the distance in descriptor units from ``center`` to each texel
        centre: full strength inside ``hardness * radius``, a smooth (C1)
        falloff to 0 at ``radius``; ``hardness = 1`` is a hard-edged disk.
        """
        c1, c2 = _as_center(center)
        radius = check_positive(radius, "radius")
        opacity = check_range(opacity, "opacity", 0.0, 1.0)
        hardness = check_range(hardness, "hardness", 0.0, 1.0)
        co = self.coords().to(torch.float64)
        d = torch.sqrt((co[0] - c1) ** 2 + (co[1] - c2) ** 2)
        inner = hardness * radius
        if inner >= radius:
            fall = (d <= radius).to(torch.float64)
        else:
            fall = 1.0 - _smoothstep(inner, radius, d)
        return (opacity * fall)[None]

    def _editable(self, what: str) -> None:
        if self.texture.dim() != 3:
            raise ARMError(
                f"{what}: expected a single (C, h, w) ARM, this one holds a batch "
                f"{tuple(self.texture.shape)}; index the texture first"
            )
        if self.texture.grad_fn is not None:
            raise ARMError(
                f"{what}: this ARM is a network's output (it has a graph); editing it in place "
                "would corrupt the gradient: edit ARM(texture.detach().clone()) instead"
            )

    def _blend(self, target: torch.Tensor, weight: torch.Tensor) -> ARM:
        self._editable("painting")
        with torch.no_grad():
            tex = self.texture
            w = weight.to(device=tex.device, dtype=tex.dtype)
            tex.copy_(tex * (1 - w) + target.to(device=tex.device, dtype=tex.dtype) * w)
        return self

    def paint(
        self,
        center: Sequence[float] | torch.Tensor,
        radius: float,
        value: float | Sequence[float],
        opacity: float = 1.0,
        hardness: float = 0.5,
    ) -> ARM:
        """Paint a soft round brush stroke into the texture, in place; returns ``self``.

        Args:
            center: ``(s1, s2)`` in ``[-1, 1]^2``, descriptor coordinates.
            radius: brush radius in descriptor units (> 0; the whole map is 2 wide).
            value: a level in ``[0, 1]`` (all channels) or a colour of C values
                (RGB accepted for an RGBA map, painted opaque).
            opacity: blend weight at the brush centre, in ``[0, 1]``.
            hardness: fraction of the radius painted at full opacity; beyond
                it the weight falls to 0 at ``radius`` with a smoothstep.

        Example:
            >>> arm = ARM.constant(0.0, size=9).paint((0.0, 0.0), 0.1, 1.0)
            >>> float(arm.texture[0, 4, 4])
            1.0
        """
        w = self._brush(center, radius, opacity, hardness)
        v = _as_value(value, self.channels).view(-1, 1, 1)
        return self._blend(v, w)

    def erase(
        self,
        center: Sequence[float] | torch.Tensor,
        radius: float,
        opacity: float = 1.0,
        hardness: float = 0.5,
        background: float | Sequence[float] | torch.Tensor | None = None,
    ) -> ARM:
        """Brush back the texture the ARM was created / loaded with (or ``background``); returns ``self``.

        ``background`` may be a value, a colour, or a ``(C, h, w)`` texture.
        """
        w = self._brush(center, radius, opacity, hardness)
        if background is None:
            target = self.initial
        elif isinstance(background, torch.Tensor) and background.dim() == 3:
            _check_texture(background, "background")
            if tuple(background.shape) != tuple(self.texture.shape):
                raise ARMError(
                    f"background: expected a texture of shape {tuple(self.texture.shape)}, got {tuple(background.shape)}"
                )
            target = background
        else:
            target = _as_value(background, self.channels, "background").view(-1, 1, 1)
        return self._blend(target, w)

    def fill(self, value: float | Sequence[float]) -> ARM:
        """Set every texel to ``value`` (a level or a colour); returns ``self``."""
        v = _as_value(value, self.channels).view(-1, 1, 1)
        return self._blend(v, torch.ones(1, 1, 1, dtype=torch.float64))

    def pick(
        self,
        s_image: torch.Tensor,
        pixel: tuple[int, int],
        value: float | Sequence[float],
        radius: float = 0.1,
        opacity: float = 1.0,
        batch: int = 0,
        hardness: float = 0.5,
    ) -> ARM:
        """The paper's inverse tool: read ``S`` at an image pixel and paint the ARM there.

        Args:
            s_image: ``(B, 2, H, W)`` descriptor image (from :func:`apparent_relief`).
            pixel: ``(row, col)``, row 0 at the top.
            value, radius, opacity, hardness: as in :meth:`paint`.
            batch: which item of ``s_image``.

        Returns:
            ``self``; the descriptor picked is stored in ``self.last_pick``.
        """
        b = check_shape(s_image, ["B", "2", "H", "W"], "s_image")
        check_float(s_image, "s_image")
        if isinstance(batch, bool) or not isinstance(batch, int) or not 0 <= batch < b["B"]:
            raise ParameterError(f"batch: expected an int in [0, {b['B'] - 1}], got {batch!r}")
        if (
            not isinstance(pixel, Sequence)
            or len(pixel) != 2
            or not all(isinstance(p, int) and not isinstance(p, bool) for p in pixel)
        ):
            raise ParameterError(f"pixel: expected (row, col) ints, got {pixel!r}")
        row, col = pixel
        if not (0 <= row < b["H"] and 0 <= col < b["W"]):
            raise ParameterError(
                f"pixel: expected row in [0, {b['H'] - 1}] and col in [0, {b['W'] - 1}], got {tuple(pixel)}"
            )
        s = s_image[batch, :, row, col].detach().to(torch.float64)
        if not torch.isfinite(s).all():
            raise ParameterError(f"pixel {tuple(pixel)}: the descriptor there is not finite ({s.tolist()})")
        s = s.clamp(-1.0, 1.0)
        self.last_pick = (float(s[0]), float(s[1]))
        return self.paint(self.last_pick, radius, value, opacity, hardness)


def _check_size(size: Any) -> int:
    if isinstance(size, bool) or not isinstance(size, int):
        raise DTypeError(f"size: expected an int, got {type(size).__name__}")
    if not 2 <= size <= MAX_ARM_SIZE:
        raise ParameterError(f"size: expected an int in [2, {MAX_ARM_SIZE}], got {size}")
    return size


class ARMLookup(nn.Module):
    """Module twin of :func:`arm_lookup`; holds an :class:`ARM` (or nothing).

    Args:
        arm: an :class:`ARM`, a texture ``(C, h, w)`` (wrapped in an ARM), or
            ``None`` to pass the ARM to every call.
        mode: lookup interpolation.

    Shape:
        - Input: ``S (B, 2, H, W)``; optionally ``arm`` overriding the held one.
        - Output: ``(B, C, H, W)``.

    Example:
        >>> ARMLookup(ARM.preset("relief", 16))(torch.zeros(1, 2, 3, 3)).shape
        torch.Size([1, 1, 3, 3])
    """

    def __init__(self, arm: ARM | torch.Tensor | None = None, *, mode: str = "bilinear") -> None:
        super().__init__()
        self.mode = check_mode(mode)
        if arm is not None and not isinstance(arm, ARM):
            arm = ARM(arm)
        self.arm = arm

    def forward(self, s: torch.Tensor, arm: ARM | torch.Tensor | None = None) -> torch.Tensor:
        use = arm if arm is not None else self.arm
        if use is None:
            raise ARMError("ARMLookup: no ARM held and none passed to forward(S, arm)")
        return arm_lookup(s, use, mode=self.mode)

    def extra_repr(self) -> str:
        return f"mode={self.mode!r}"
