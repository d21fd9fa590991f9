"""Input validation helpers that name what they expected and what they got."""
from __future__ import annotations

import importlib
import math
from types import ModuleType
from typing import Any, Sequence

import torch

from .errors import DeviceError, DTypeError, MissingDependencyError, ParameterError, ShapeError

__all__ = [
    "check_tensor",
    "check_shape",
    "check_float",
    "check_same_device",
    "check_positive",
    "check_range",
    "check_int",
    "require",
]


def _fmt_shape(shape: Sequence[Any]) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ")"


def check_tensor(x: Any, name: str) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        raise DTypeError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    return x


def check_shape(x: Any, dims: Sequence[str], name: str) -> dict[str, int]:
    """Check ``x`` against symbolic dims such as ``["B", "3", "H", "W"]``.

    Numeric entries must match exactly; a symbolic entry binds to the size it
    meets, and the same symbol must bind to the same size everywhere in the
    call. Returns the bindings, e.g. ``{"B": 2, "H": 64, "W": 48}``.
    """
    check_tensor(x, name)
    expected = _fmt_shape(dims)
    if x.dim() != len(dims):
        raise ShapeError(
            f"{name}: expected a {len(dims)}-D tensor of shape {expected}, "
            f"got {x.dim()}-D shape {tuple(x.shape)}"
        )
    binds: dict[str, Any] = {}
    for d, s in zip(dims, x.shape):
        d = str(d)
        if d.isdigit():
            if int(d) != s:
                raise ShapeError(f"{name}: expected shape {expected}, got {tuple(x.shape)}")
        elif d in binds:
            if binds[d] != s:
                raise ShapeError(f"{name}: expected shape {expected}, got {tuple(x.shape)}")
        else:
            # Keep the size as it is (no int()): under torch.export a symbolic size must
            # not be specialised to the example's value. Symbolic sizes format as
            # non-digit names, so cross-tensor checks built with str() become no-ops
            # while exporting and stay exact in eager mode.
            binds[d] = s
    return binds


def check_float(x: torch.Tensor, name: str) -> None:
    if not x.is_floating_point():
        raise DTypeError(f"{name}: expected a floating-point tensor, got dtype {x.dtype}")


def check_same_device(**tensors: torch.Tensor | None) -> None:
    items = [(k, v) for k, v in tensors.items() if v is not None]
    if not items:
        return
    k0, v0 = items[0]
    for k, v in items[1:]:
        if v.device != v0.device:
            raise DeviceError(
                f"{k} is on {v.device} but {k0} is on {v0.device}; move them to one device"
            )


def check_same_dtype(**tensors: torch.Tensor | None) -> None:
    items = [(k, v) for k, v in tensors.items() if v is not None]
    if not items:
        return
    k0, v0 = items[0]
    for k, v in items[1:]:
        if v.dtype != v0.dtype:
            raise DTypeError(f"{k} has dtype {v.dtype} but {k0} has dtype {v0.dtype}")


def _as_float(value: Any, name: str) -> float:
    if isinstance(value, torch.Tensor):
        if value.numel() != 1:
            raise ParameterError(f"{name}: expected a scalar, got a tensor of shape {tuple(value.shape)}")
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DTypeError(f"{name}: expected a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{name}: expected a finite number, got {v}")
    return v


def check_positive(value: Any, name: str) -> float:
    v = _as_float(value, name)
    if v <= 0:
        raise ParameterError(f"{name}: expected a number > 0, got {v}")
    return v


def check_range(value: Any, name: str, lo: float, hi: float) -> float:
    v = _as_float(value, name)
    if not lo <= v <= hi:
        raise ParameterError(f"{name}: expected a number in [{lo}, {hi}], got {v}")
    return v


def check_int(value: Any, name: str, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise DTypeError(f"{name}: expected an int, got {type(value).__name__}")
    if minimum is not None and value < minimum:
        raise ParameterError(f"{name}: expected an int >= {minimum}, got {value}")
    return value


def require(module: str, extra: str, feature: str) -> ModuleType:
    """Import an optional dependency or raise :class:`MissingDependencyError`."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - exercised by monkeypatching in tests
        raise MissingDependencyError(module.split(".")[0], extra, feature) from exc
