"""A full G-buffer from what another renderer gives: normal and/or depth images (``GBuffer.from_images``)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import DTypeError, ParameterError, ShapeError
from .curvature import (
    DEFAULT_DEPTH_JUMP, DEFAULT_GRAZING, DEFAULT_PLANAR_THRESHOLD, DEFAULT_UNIT_TOLERANCE, _check_inputs, _check_options,
    _prepare,
    _core, _direction, _to_units, normals_from_depth,
)
from .intrinsics import CameraLike, as_intrinsics
from .io import read_image_array

__all__ = ["gbuffer_fields_from_images", "NORMAL_SPACES", "CONVENTIONS"]

NORMAL_SPACES = ("camera", "world")
#: ``"gl"``: green = +Y up (OpenGL, Blender, this library); ``"dx"``: green = +Y down (DirectX, Unreal).
CONVENTIONS = ("gl", "dx")


def _load(value: Any, name: str) -> tuple[torch.Tensor, str]:
    """``(B, C, H, W)`` float tensor and how it was stored (``uint8``/``uint16``: unsigned encoding)."""
    if isinstance(value, (str, Path)):
        a, stored = read_image_array(value)
        return torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)))[None], stored
    if isinstance(value, np.ndarray):
        stored = {np.dtype(np.uint8): "uint8", np.dtype(np.uint16): "uint16"}.get(value.dtype, "float")
        a = value.astype(np.float32)
        if stored != "float":
            a = a / (255.0 if stored == "uint8" else 65535.0)
        if a.ndim == 2:
            a = a[None, None]
        elif a.ndim == 3:  # numpy images are channels-last (H, W, C), as files and imageio give them
            a = a.transpose(2, 0, 1)[None] if a.shape[-1] <= 4 else a[None]
        value = torch.from_numpy(np.ascontiguousarray(a))
        return value, stored
    if isinstance(value, torch.Tensor):
        if value.dim() == 2:
            value = value[None, None]
        elif value.dim() == 3:
            value = value[None]
        if value.dim() != 4:
            raise ShapeError(f"{name}: expected (B, C, H, W), (C, H, W) or (H, W), got shape {tuple(value.shape)}")
        if value.dtype == torch.uint8:
            return value.float() / 255.0, "uint8"
        if not value.is_floating_point():
            raise DTypeError(f"{name}: expected a float or uint8 tensor, got {value.dtype}")
        return value, "float"
    raise DTypeError(f"{name}: expected a file path, a numpy array or a tensor, got {type(value).__name__}")


def _view_rotation(view_matrix: Any, camera: Any) -> torch.Tensor:
    if view_matrix is None and camera is not None and hasattr(camera, "view_matrix"):
        view_matrix = camera.view_matrix()
    if view_matrix is None:
        raise ParameterError(
            "normal_space='world': expected a view matrix (world -> camera, 4x4 or 3x3) or a Camera, got neither"
        )
    v = torch.as_tensor(np.asarray(view_matrix, dtype=np.float64))
    if v.shape not in ((4, 4), (3, 3)):
        raise ShapeError(f"view_matrix: expected a 4x4 or 3x3 matrix, got shape {tuple(v.shape)}")
    r = v[:3, :3]
    if not torch.isfinite(r).all() or (r @ r.T - torch.eye(3, dtype=r.dtype)).abs().max() > 1e-3:
        raise ParameterError("view_matrix: expected a rigid world -> camera transform (orthonormal rotation)")
    return r


def gbuffer_fields_from_images(
    normal: Any = None,
    depth: Any = None,
    mask: Any = None,
    camera: CameraLike = None,
    *,
    normal_space: str = "camera",
    view_matrix: Any = None,
    convention: str = "gl",
    encoding: str = "auto",
    depth_scale: float = 1.0,
    normalize: bool = False,
    tolerance: float = DEFAULT_UNIT_TOLERANCE,
    sigma: float | None = None,
    planar_threshold: float = DEFAULT_PLANAR_THRESHOLD,
    grazing: float = DEFAULT_GRAZING,
    depth_jump: float = DEFAULT_DEPTH_JUMP,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
    curvature: bool = True,
) -> dict[str, Any]:
    """The fields of :meth:`torch_arelief.GBuffer.from_images` (which builds the G-buffer from them).

    With ``curvature=False`` no curvature is computed: ``convexity`` is 0 and there is no
    ``extras["curvature"]``, so the G-buffer carries no D and every style module's
    ``convexity="auto"`` computes D from its normals with the module's own settings
    (``"mesh"`` is then an error; see :mod:`torch_arelief.image.option`)."""
    if not isinstance(curvature, bool):
        raise DTypeError(f"curvature: expected a bool, got {type(curvature).__name__}")
    if normal is None and depth is None:
        raise ParameterError("from_images: expected a normal map, a depth map or both, got neither")
    if normal_space not in NORMAL_SPACES:
        raise ParameterError(f"normal_space: expected one of {NORMAL_SPACES}, got {normal_space!r}")
    if convention not in CONVENTIONS:
        raise ParameterError(f"convention: expected one of {CONVENTIONS}, got {convention!r}")
    if encoding not in ("auto", "unit", "signed"):
        raise ParameterError(f"encoding: expected 'auto', 'unit' or 'signed', got {encoding!r}")
    if not (isinstance(depth_scale, (int, float)) and math.isfinite(depth_scale) and depth_scale > 0):
        raise ParameterError(f"depth_scale: expected a number > 0, got {depth_scale!r}")
    intr = as_intrinsics(camera)
    s, g, j = _check_options(sigma, grazing, depth_jump)
    alpha = None
    n = d = m = None
    if normal is not None:
        n, stored = _load(normal, "normal")
        if n.shape[1] == 4:
            n, alpha = n[:, :3], n[:, 3:]
        if n.shape[1] != 3:
            raise ShapeError(f"normal: expected 3 channels (or 4 with alpha), got {n.shape[1]}")
        if (encoding == "unit") or (encoding == "auto" and stored != "float"):
            n = 2.0 * n - 1.0
        n = n.to(torch.float64)
    if depth is not None:
        d, _ = _load(depth, "depth")
        if d.shape[1] != 1:
            raise ShapeError(f"depth: expected 1 channel, got {d.shape[1]}")
        d = d.to(torch.float64) * depth_scale
        if torch.isnan(d).any() or (d < 0).any():
            raise ParameterError(
                f"depth: expected values >= 0 without NaN, got {int(torch.isnan(d).sum())} NaN and "
                f"{int((d < 0).sum())} negative pixels"
            )
    if mask is not None:
        m, _ = _load(mask, "mask")
        if m.shape[1] in (2, 4):  # grey/colour + alpha: the alpha is the coverage
            m = m[:, -1:]
        elif m.shape[1] == 3:
            m = m.mean(1, keepdim=True)
        m = m.to(torch.float64)
    elif alpha is not None:
        m = alpha.to(torch.float64)
    ref = n if n is not None else d
    assert ref is not None
    for name, t in (("depth", d), ("mask", m)):
        if t is not None and (t.shape[0] != ref.shape[0] or t.shape[2:] != ref.shape[2:]):
            raise ShapeError(
                f"{name}: expected batch and size {ref.shape[0]} x {tuple(ref.shape[2:])} (as the "
                f"{'normal' if n is not None else 'depth'} map), got shape {tuple(t.shape)}"
            )
    if m is None:
        m = torch.ones_like(ref[:, :1])
        if n is not None:  # background: pixels whose normal is nowhere near unit length (0, or (0,0,0) in 8-bit)
            m = m * ((n.norm(dim=1, keepdim=True) - 1).abs() < 0.5)
        if d is not None:
            m = m * ((d > 0) & torch.isfinite(d))
    fg = m > 0.5
    if d is not None:
        d = torch.where(fg, d, torch.zeros_like(d))
    if n is not None:
        if convention == "dx":
            n = n * torch.tensor([1.0, -1.0, 1.0], dtype=n.dtype).reshape(1, 3, 1, 1)
        if normal_space == "world":
            r = _view_rotation(view_matrix, camera)
            n = torch.einsum("ij,bjhw->bihw", r, n)
        n = torch.where(fg, n, torch.zeros_like(n))
    else:
        n = normals_from_depth(d, m, intr, depth_jump=j)  # type: ignore[arg-type]
    extras: dict[str, torch.Tensor] = {}
    if curvature:
        n, m, d, fast = _prepare(n, m, d, normalize, tolerance, "auto")
        k, ok = _core(n, m, d, intr, s, g, j, fast, tolerance)
        conv = _direction(k, ok, intr, d, float(planar_threshold), "pixel")
        extras["curvature"] = _to_units(k, intr, d, ok)
    else:  # the same input checks, no curvature
        n, m, d = _check_inputs(n, m, d, normalize, tolerance)
        conv = torch.zeros_like(n[:, :2])
    H, W = n.shape[2], n.shape[3]
    pos = torch.zeros_like(n)
    if d is not None:
        p = intr.resolve(H, W)
        u = (torch.arange(W, dtype=n.dtype) + 0.5).reshape(1, 1, 1, -1)
        v = (torch.arange(H, dtype=n.dtype) + 0.5).reshape(1, 1, -1, 1)
        if intr.is_orthographic:
            x, y = ((u - W / 2) * p["sx"]).expand_as(d), ((H / 2 - v) * p["sy"]).expand_as(d)
        else:
            x, y = d * (u - p["cx"]) / p["fx"], d * (p["cy"] - v) / p["fy"]
        pos = torch.where(fg, torch.cat([x, y, -d], dim=1), torch.zeros_like(pos))
    else:
        d = torch.zeros_like(m)
    mask_out = torch.where(fg, m, torch.zeros_like(m))
    fields: dict[str, Any] = {k: v.to(device=device, dtype=dtype) for k, v in
                              dict(normal=n, convexity=conv, depth=d, position=pos, mask=mask_out).items()}
    fields["extras"] = {k: v.to(device=device, dtype=dtype) for k, v in extras.items()}
    return fields
