"""Input validation helpers that name what they expected and what they got."""

from __future__ import annotations

import dataclasses
import errno
import functools
import importlib
import math
import os
import stat
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, ParamSpec, TypeVar

import torch

from .errors import AReliefError, DeviceError, DTypeError, MissingDependencyError, ParameterError, ShapeError
from .limits import MAX_ARM_SIZE, MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, MAX_NUM_SCALES, MAX_SIGMA, SIGMA_FLOOR  # noqa: F401 - re-exported

__all__ = [
    "check_tensor",
    "check_shape",
    "check_float",
    "check_same_device",
    "check_positive",
    "check_range",
    "check_int",
    "require",
    "tracing",
    "check_not_meta",
    "clean_mask",
    "clean_pixels",
    "clean_values",
    "check_unit_values",
    "check_sigma_for_image",
    "check_image_pixels",
    "check_output_path",
    "check_input_file",
    "check_pixels",
    "check_scale",
    "compute_dtype",
    "result_dtype",
    "full_precision",
    "check_choice",
    "check_backend",
    "check_normal_mask",
]

# The resource bounds (MAX_IMAGE_PIXELS, ...) live in limits.py, which imports nothing heavy (the
# command line checks its arguments against them before importing torch); re-exported here.

#: Smallest curvedness scale ``L0`` accepted: below it ``1 / L0`` overflows float32 and
#: ``0 / L0`` is NaN on flat pixels.
MIN_SCALE = 1e-6

# ------------------------------------------------------------------ eps constants
# One value each, shared by the torch paths, the fused CPU kernels, the ONNX graphs and the
# studio's shaders (which receive them from the server).

#: Clamp of every mask-normalised denominator ``G * m`` (curvedness, counter-shading at a scale);
#: only bites on background pixels, far from the silhouette.
MASS_EPS = 1e-4
#: ``|J|`` below it counts as exactly 0 (a plane): the double-``where`` form keeps gradients finite
#: where ``J = 0``, and unlike ``sqrt(x + eps^2)`` survives ONNX graph optimisation.
NORM_EPS = 1e-6
#: Guards the norm of a direction (a light, a projected light, a smoothed normal) in
#: ``x * rsqrt(max(|x|^2, DIRECTION_EPS^2))``; only bites on degenerate inputs.
DIRECTION_EPS = 1e-6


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
            f"{name}: expected a {len(dims)}-D tensor of shape {expected}, got {x.dim()}-D shape {tuple(x.shape)}"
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


def _check_same(what: str, tensors: dict[str, torch.Tensor | None]) -> None:
    """The first of ``tensors`` sets the ``what`` (``"device"`` or ``"dtype"``) every other must have."""
    items = [(k, v) for k, v in tensors.items() if v is not None]
    for k, v in items[1:]:
        k0, v0 = items[0]
        got, want = getattr(v, what), getattr(v0, what)
        if got != want:
            if what == "device":
                raise DeviceError(f"{k} is on {got} but {k0} is on {want}; move them to one device")
            raise DTypeError(f"{k} has dtype {got} but {k0} has dtype {want}")


def check_same_device(**tensors: torch.Tensor | None) -> None:
    """One device for every tensor given (``None`` skipped), else :class:`DeviceError` naming two."""
    _check_same("device", tensors)


def check_same_dtype(**tensors: torch.Tensor | None) -> None:
    """One dtype for every tensor given (``None`` skipped), else :class:`DTypeError` naming two."""
    _check_same("dtype", tensors)


def _as_float(value: Any, name: str) -> float:
    if isinstance(value, torch.Tensor):
        if value.numel() != 1:
            raise ParameterError(f"{name}: expected a scalar, got a tensor of shape {tuple(value.shape)}")
        check_not_meta(**{name: value})
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DTypeError(f"{name}: expected a number, got {type(value).__name__}")
    try:
        v = float(value)
    except OverflowError:
        raise ParameterError(f"{name}: expected a finite number, got an int too large for a float") from None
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


def check_bool(value: Any, name: str) -> bool:
    """``True`` or ``False`` itself (not a truthy number or string)."""
    if not isinstance(value, bool):
        raise DTypeError(f"{name}: expected True or False, got {type(value).__name__}")
    return value


def check_int(value: Any, name: str, minimum: int | None = None, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise DTypeError(f"{name}: expected an int, got {type(value).__name__}")
    if minimum is not None and value < minimum:
        if maximum is not None:
            raise ParameterError(f"{name}: expected an int in [{minimum}, {maximum}], got {value}")
        raise ParameterError(f"{name}: expected an int >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        lo = f"in [{minimum}, {maximum}]" if minimum is not None else f"<= {maximum}"
        raise ParameterError(f"{name}: expected an int {lo}, got {value}")
    return value


def require(module: str, extra: str, feature: str) -> ModuleType:
    """Import an optional dependency or raise :class:`MissingDependencyError`."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - exercised by monkeypatching in tests
        raise MissingDependencyError(module.split(".")[0], extra, feature) from exc


# ------------------------------------------------------------ limits and non-finite policy
def tracing() -> bool:
    """True while tracing, scripting, exporting (ONNX or ``torch.export``) or compiling.

    The one test of the library: value checks must not branch on data then, and the fused
    CPU kernels (numba) must not run inside a graph.
    """
    return bool(
        torch.jit.is_tracing()
        or torch.jit.is_scripting()
        or torch.onnx.is_in_onnx_export()
        or torch.compiler.is_compiling()
        or torch.compiler.is_exporting()
    )


def check_not_meta(**tensors: Any) -> None:
    """Computing functions need data: a ``meta`` tensor is a :class:`DeviceError`, before any ``.item()``."""
    for k, v in tensors.items():
        if isinstance(v, torch.Tensor) and v.device.type == "meta":
            raise DeviceError(
                f"{k}: expected a tensor with data (cpu, cuda, ...), got a tensor on the meta device; "
                "move it with .to(device) first"
            )


def _eager_cpu(x: torch.Tensor) -> bool:
    # Only plain CPU tensors are screened with a cheap reduction first: on CUDA the
    # host sync would cost more than the elementwise clean-up, and while tracing
    # the clean-up must be in the graph.
    return type(x) is torch.Tensor and x.device.type == "cpu" and not tracing()


def clean_mask(mask: torch.Tensor) -> torch.Tensor:
    """The non-finite policy for coverage: NaN/inf count as background (0); the rest is clamped to [0, 1].

    Returns ``mask`` itself (no copy) when it is already finite and in range.
    """
    if mask.numel() == 0:
        return mask
    if _eager_cpu(mask):
        lo, hi = torch.aminmax(mask.detach())
        if bool(lo >= 0) and bool(hi <= 1):  # False for NaN
            return mask
    return torch.where(torch.isfinite(mask), mask, torch.zeros_like(mask)).clamp(0.0, 1.0)


def clean_pixels(x: torch.Tensor, mask: torch.Tensor, *, mask_clean: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """The non-finite policy for per-pixel inputs ``x (B, C, H, W)``: a pixel with any
    non-finite channel is background (``x = 0`` there, ``mask = 0``); the mask is :func:`clean_mask`-ed.

    Returns the inputs themselves (no copy) when nothing needs cleaning; ``mask_clean``
    skips the mask's pass when the caller has just cleaned it.
    """
    if not mask_clean:
        mask = clean_mask(mask)
    if x.numel() == 0:
        return x, mask
    # A finite sum proves every element finite (NaN poisons a sum, inf stays inf or
    # becomes NaN); an overflowing sum just takes the exact path below.
    if _eager_cpu(x) and bool(torch.isfinite(x.detach().sum())):
        return x, mask
    finite = torch.isfinite(x).all(dim=1, keepdim=True)
    return (torch.where(finite, x, torch.zeros_like(x)), torch.where(finite, mask, torch.zeros_like(mask)))


def clean_values(x: torch.Tensor, lo: float | None = None, hi: float | None = None) -> torch.Tensor:
    """Non-finite entries -> 0, then clamped to ``[lo, hi]`` (either may be None)."""
    if x.numel() == 0:
        return x
    if not (_eager_cpu(x) and bool(torch.isfinite(x.detach().sum()))):
        x = torch.where(torch.isfinite(x), x, torch.zeros_like(x))
    if lo is not None or hi is not None:
        x = x.clamp(lo, hi)
    return x


def check_unit_values(values: torch.Tensor, name: str, what: str = "values") -> None:
    """Colours, grey levels, textures: finite and in [0, 1] (eager mode), else :class:`ParameterError`."""
    if tracing() or values.device.type == "meta" or values.numel() == 0:
        return
    v = values.detach()
    lo, hi = torch.aminmax(v.float())
    if not (bool(lo >= 0) and bool(hi <= 1)):
        shown = v.flatten()[:8].tolist() if v.numel() <= 8 else f"range [{float(lo):.4g}, {float(hi):.4g}]"
        raise ParameterError(f"{name}: expected finite {what} in [0, 1], got {shown}")


def check_sigma_for_image(sigma: float, height: Any, width: Any, name: str = "sigma") -> float:
    """``sigma <= min(MAX_SIGMA, max(H, W, SIGMA_FLOOR))``: checked before the kernels are built.

    Symbolic sizes (while exporting) skip the image-relative part.
    """
    if sigma > MAX_SIGMA:
        raise ParameterError(f"{name}: expected at most {MAX_SIGMA:g} pixels, got {sigma:g}")
    if isinstance(height, int) and isinstance(width, int):
        limit = max(height, width, SIGMA_FLOOR)
        if sigma > limit:
            raise ParameterError(
                f"{name}: expected at most {limit:g} pixels for a {height}x{width} image "
                f"(the larger of its longer side and {SIGMA_FLOOR:g}), got {sigma:g}"
            )
    return sigma


def check_image_pixels(height: int, width: int, name: str = "size", *, supersampling: int = 1) -> None:
    """An image (or a supersampled render target) of at most :data:`MAX_IMAGE_PIXELS` pixels."""
    h, w = height * supersampling, width * supersampling
    if max(h, w) > MAX_IMAGE_SIDE or h * w > MAX_IMAGE_PIXELS:
        extra = f" ({height}x{width} at {supersampling}x{supersampling} supersampling)" if supersampling > 1 else ""
        raise ParameterError(
            f"{name}: expected at most {MAX_IMAGE_PIXELS} pixels ({int(math.isqrt(MAX_IMAGE_PIXELS))}^2) and "
            f"sides up to {MAX_IMAGE_SIDE}, got {h}x{w}{extra}"
        )


def check_output_path(
    path: Any, suffixes: Sequence[str], name: str = "output", error: type[AReliefError] = ParameterError
) -> Path:
    """An output file name: not a folder, ending in one of ``suffixes`` (lower case, with the dot)."""
    if not isinstance(path, (str, os.PathLike)):
        raise DTypeError(f"{name}: expected a file path, got {type(path).__name__}")
    p = Path(path)
    want = " or ".join(suffixes)
    if str(path).endswith(("/", os.sep)) or p.is_dir():
        raise error(f"{name}: {p} is a folder; expected a file name ending in {want}")
    if p.suffix.lower() not in suffixes:
        got = f"'{p.suffix}'" if p.suffix else "no extension"
        raise error(f"{name}: expected a file name ending in {want}, got {p.name!r} ({got})")
    return p


def check_input_file(path: Any, what: str = "file", error: type[AReliefError] = ParameterError) -> Path:
    """An existing, readable regular file; names missing files, folders, broken links and link loops."""
    if not isinstance(path, (str, os.PathLike)):
        raise DTypeError(f"{what}: expected a file path, got {type(path).__name__}")
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise error(f"{p}: a symbolic link loop (the link resolves to itself), expected a {what}") from None
        if p.is_symlink():
            raise error(f"{p}: a broken symbolic link (its target does not exist), expected a {what}") from None
        if exc.errno == errno.EACCES:
            raise error(f"{p}: permission denied") from None
        raise error(f"{p}: file not found (no such {what})") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{p}: is a directory, expected a {what} (no such file)")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{p}: not a regular file, expected a {what}")
    return p


# ------------------------------------------------------------------ per-pixel inputs
#: The channel count of each per-pixel field, as :func:`check_pixels` checks it: a number, ``"C"``
#: (1, 3 or 4: a relief value or a colour) or ``"3k"`` (a positive multiple of 3: normals at
#: ``k`` scales, finest first).
PIXEL_CHANNELS: dict[str, str] = {
    "normal": "3",
    "convexity": "2",
    "mask": "1",
    "depth": "1",
    "relief": "C",
    "S": "2",
    "smoothed_normals": "3k",
}


def check_pixels(**tensors: Any) -> dict[str, Any]:
    """Check per-pixel tensors together, once, at the public edge.

    Each one is a 4-D ``(B, C, H, W)`` tensor with its field's channel count
    (:data:`PIXEL_CHANNELS`; unknown names take any ``C``), the same ``B``, ``H`` and
    ``W`` across all of them, on one device, not ``meta``; every field but ``mask``
    is floating point (a mask may be bool or an integer type: it is coverage).
    ``None`` values are skipped. Returns the bindings ``{"B": ..., "H": ..., "W": ...}``.

    Example:
        >>> check_pixels(normal=torch.zeros(2, 3, 4, 5), mask=torch.ones(2, 1, 4, 5))
        {'B': 2, 'H': 4, 'W': 5}
    """
    binds: dict[str, Any] = {}
    first: tuple[str, torch.Tensor] | None = None
    for name, t in tensors.items():
        if t is None:
            continue
        want = PIXEL_CHANNELS.get(name, "C*")
        shown = ["B", want.replace("C*", "C"), "H", "W"]
        check_tensor(t, name)
        if t.dim() != 4:
            raise ShapeError(
                f"{name}: expected a 4-D tensor of shape {_fmt_shape(shown)}, got {t.dim()}-D shape {tuple(t.shape)}"
            )
        for key, size in zip(("B", "H", "W"), (t.shape[0], t.shape[2], t.shape[3])):
            if key in binds and isinstance(binds[key], int) and isinstance(size, int) and binds[key] != size:
                assert first is not None
                raise ShapeError(
                    f"{name}: expected shape {_fmt_shape(shown)} with {key} = {binds[key]} as "
                    f"{first[0]} {tuple(first[1].shape)}, got {tuple(t.shape)}"
                )
            binds.setdefault(key, size)
        c = t.shape[1]
        if isinstance(c, int):
            ok = (
                want == "C*"
                or (want == "C" and c in (1, 3, 4))
                or (want == "3k" and c >= 3 and c % 3 == 0)
                or (want.isdigit() and c == int(want))
            )
            if not ok:
                what = {"C": "C = 1, 3 or 4 channels", "3k": "C = 3 (b + 1) channels (a positive multiple of 3)"}.get(
                    want, f"{want} channels"
                )
                raise ShapeError(f"{name}: expected shape {_fmt_shape(shown)} with {what}, got {tuple(t.shape)}")
        if name != "mask" and not t.is_floating_point():
            raise DTypeError(f"{name}: expected a floating-point tensor, got dtype {t.dtype}")
        if t.is_complex():
            raise DTypeError(f"{name}: expected a real tensor, got dtype {t.dtype}")
        if first is None:
            first = (name, t)
        elif t.device != first[1].device:
            raise DeviceError(
                f"{name} is on {t.device} but {first[0]} is on {first[1].device}; move them to one device"
            )
        if t.device.type == "meta":
            check_not_meta(**{name: t})
    if all(isinstance(binds.get(k), int) for k in ("B", "H", "W")):
        # an expand()-ed (2000, 3, 512, 512) view costs nothing until the first op copies it
        if binds["B"] * binds["H"] * binds["W"] > MAX_BATCH_PIXELS:
            raise ShapeError(
                f"{next(iter(tensors))}: expected at most {MAX_BATCH_PIXELS} pixels in a batch (B*H*W), "
                f"got {binds['B']}x{binds['H']}x{binds['W']}; split the batch"
            )
    return binds


def check_scale(scale: Any, name: str = "scale") -> float:
    """The curvedness normalisation ``L0``: a finite number ``>= MIN_SCALE``."""
    v = check_positive(scale, name)
    if v < MIN_SCALE:
        raise ParameterError(f"{name}: expected a number >= {MIN_SCALE:g} (normal change per pixel), got {v:g}")
    return v


# ------------------------------------------------------------------ precision policy
#: Floating dtypes the library never computes in: inputs in them are computed in float32.
LOW_PRECISION = (torch.float16, torch.bfloat16)

P = ParamSpec("P")
R = TypeVar("R")


def _is_gbuffer(v: Any) -> bool:
    return dataclasses.is_dataclass(v) and not isinstance(v, type) and hasattr(v, "extras")


def _tensors_of(values: Any) -> Iterator[torch.Tensor]:
    """The tensors among ``values``: bare, in a G-buffer, or in a tuple, list or dict of them."""
    for v in values:
        if isinstance(v, torch.Tensor):
            yield v
        elif _is_gbuffer(v):
            for f in dataclasses.fields(v):
                x = getattr(v, f.name)
                if isinstance(x, torch.Tensor):
                    yield x
            yield from (x for x in v.extras.values() if isinstance(x, torch.Tensor))
        elif isinstance(v, (tuple, list)):
            yield from _tensors_of(v)
        elif isinstance(v, dict):
            yield from _tensors_of(v.values())


def compute_dtype(*tensors: torch.Tensor) -> torch.dtype:
    """The dtype the library computes in for these inputs: float64 when any is float64, else float32."""
    return torch.float64 if any(t.dtype == torch.float64 for t in tensors) else torch.float32


def result_dtype(*tensors: torch.Tensor) -> torch.dtype:
    """The dtype returned for these inputs: torch's type promotion over the floating ones
    (bfloat16 alone stays bfloat16; bfloat16 beside float32 is float32); float32 when none is floating."""
    out: torch.dtype | None = None
    for t in tensors:
        if t.is_floating_point():
            out = t.dtype if out is None else torch.promote_types(out, t.dtype)
    return torch.float32 if out is None else out


def _cast(value: Any, dtype: torch.dtype) -> Any:
    if isinstance(value, torch.Tensor):
        return value.to(dtype) if value.is_floating_point() and value.dtype != dtype else value
    if _is_gbuffer(value):
        return value.to(dtype) if value.dtype != dtype else value  # type: ignore[attr-defined]
    if isinstance(value, (tuple, list)) and not hasattr(value, "_fields"):
        return type(value)(_cast(v, dtype) for v in value)
    if isinstance(value, dict):
        return {k: _cast(v, dtype) for k, v in value.items()}
    return value


def _cast_out(value: Any, dtype: torch.dtype) -> Any:
    if isinstance(value, torch.Tensor):
        return value.to(dtype) if value.is_floating_point() and value.dtype != dtype else value
    if isinstance(value, tuple):
        return (
            type(value)(*(_cast_out(v, dtype) for v in value))
            if hasattr(value, "_fields")
            else tuple(_cast_out(v, dtype) for v in value)
        )
    return value


def _autocast_on() -> bool:
    return torch.is_autocast_enabled("cpu") or torch.is_autocast_enabled("cuda")


def full_precision(fn: Callable[P, R]) -> Callable[P, R]:
    """The precision policy of the public edge, as a decorator that keeps ``fn``'s signature.

    - float16 / bfloat16 inputs are computed in float32 (float64 when any input is float64;
      mixed dtypes are accepted), with autocast disabled inside, so curvedness, thresholds and
      ``grid_sample`` (torch 2.13's CPU ``grid_sample`` in half precision is wrong on 34-45 % of
      samples) never run in half precision;
    - the result has the dtype torch's type promotion gives the floating per-pixel inputs, the
      ``(B, C, H, W)`` tensors (:func:`result_dtype`; all floating inputs where there are none): a
      bfloat16 network gets bfloat16 back, float32 G-buffers float32, whatever the light's or the ARM's;
    - the casts are differentiable, so gradients reach low-precision inputs (in their dtype);
    - float32 / float64 inputs outside autocast, and anything while tracing, pass through untouched
      (the test is a scan of the arguments: no copy, no context switch).
    """

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        tensors = list(_tensors_of(args)) + list(_tensors_of(kwargs.values()))
        low = any(t.dtype in LOW_PRECISION for t in tensors)
        mixed = len({t.dtype for t in tensors if t.is_floating_point()}) > 1
        if not (low or mixed or _autocast_on()) or tracing():
            return fn(*args, **kwargs)
        ct = compute_dtype(*tensors)
        # the per-pixel (B, C, H, W) inputs decide the result's dtype, not a light, a texture or a scalar
        images = [t for t in tensors if t.dim() == 4]
        out_dtype = result_dtype(*(images or tensors))
        args2 = tuple(_cast(a, ct) for a in args)
        kwargs2 = {k: _cast(v, ct) for k, v in kwargs.items()}
        with torch.autocast("cpu", enabled=False), torch.autocast("cuda", enabled=False):
            out = fn(*args2, **kwargs2)  # type: ignore[arg-type]
        return _cast_out(out, out_dtype)

    return wrapper


#: Implementations of the same math that ``backend=`` chooses between, everywhere.
BACKENDS = ("auto", "fast", "reference")


def check_choice(value: Any, name: str, choices: Sequence[str]) -> str:
    """One of ``choices`` (compared exactly), else :class:`ParameterError` naming them."""
    if not isinstance(value, str) or value not in choices:
        names = [repr(c) for c in choices]
        listed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]
        raise ParameterError(f"{name}: expected {listed}, got {value!r}")
    return value


def check_backend(backend: Any) -> str:
    """``backend=``: ``"auto"`` (the fastest that applies), ``"fast"`` (the fused CPU kernels, or an
    error where they cannot run) or ``"reference"`` (the pure-torch reference)."""
    return check_choice(backend, "backend", BACKENDS)


def check_normal_mask(normal: Any, mask: Any, *, clean: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """``normal (B, 3, H, W)`` floating and ``mask (B, 1, H, W)`` checked together; the mask in the
    normal's dtype and, with ``clean``, under the non-finite policy (:func:`clean_mask`)."""
    check_pixels(normal=normal, mask=mask)
    if mask.dtype != normal.dtype:
        mask = mask.to(normal.dtype)
    return normal, clean_mask(mask) if clean else mask


#: Largest supersampling factor per axis: ``samples`` at most ``8 * 8 = 64``.
MAX_SUPERSAMPLING = 8
__all__ += ["check_samples"]


def check_samples(samples: Any, name: str = "samples") -> int:
    """The supersampling factor per axis ``s`` of ``samples = s * s`` sub-samples per pixel.

    One meaning everywhere (:data:`torch_arelief.defaults.SAMPLES`): ``1`` is no
    supersampling, a square ``4, 9, ..., 64`` supersamples. ``0`` is refused, not
    read as "off".

    Raises:
        DTypeError: not an int.
        ParameterError: 0, negative, not a square, or above 64 (the message names ``name``).

    Example:
        >>> check_samples(1), check_samples(16)
        (1, 4)
    """
    n = check_int(samples, name)
    s = math.isqrt(n) if n > 0 else 0
    if s < 1 or s * s != n or s > MAX_SUPERSAMPLING:
        squares = ", ".join(str(k * k) for k in range(2, MAX_SUPERSAMPLING + 1))
        hint = " (0 does not mean off: no supersampling is 1)" if n == 0 else ""
        raise ParameterError(
            f"{name}: expected 1 (no supersampling) or a square number of sub-samples per pixel "
            f"({squares}), got {n}{hint}"
        )
    return s


#: Most pixels a batch may hold in total (``B * H * W``): the layers keep a few tens of
#: float32 channels per pixel alive, so 2^28 pixels is already tens of GB. An ``expand()``-ed
#: input (no memory of its own) must get this error up front, not an allocator failure later.
MAX_BATCH_PIXELS = 2**28


def check_batch_pixels(batch: int, height: int, width: int, name: str = "input") -> None:
    """A batch of ``batch`` images ``height x width``: non-empty, at most :data:`MAX_BATCH_PIXELS` pixels."""
    if batch < 1 or height < 1 or width < 1:
        raise ShapeError(
            f"{name}: expected a non-empty batch (B, C, H, W) with B, H, W >= 1, got B={batch}, H={height}, W={width}"
        )
    if batch * height * width > MAX_BATCH_PIXELS:
        raise ShapeError(
            f"{name}: expected at most {MAX_BATCH_PIXELS} pixels in a batch (B*H*W), got {batch}x{height}x{width} = "
            f"{batch * height * width}; split the batch"
        )


def check_device(device: Any, name: str = "device") -> torch.device:
    """A device this process can use: parsed (``"cpu"``, ``"cuda:0"``), present, index in range.

    Raises:
        DeviceError: an unknown device type, ``cuda`` without a CUDA build or GPU, an index
            past the devices present.
    """
    if isinstance(device, bool) or not isinstance(device, (str, torch.device)):
        raise DTypeError(f"{name}: expected a device name such as 'cpu' or 'cuda:0', got {type(device).__name__}")
    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError) as exc:
        raise DeviceError(f"{name}: expected a device such as 'cpu' or 'cuda:0', got {device!r} ({exc})") from None
    if dev.type == "cpu":
        return dev
    if dev.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if n == 0:
            raise DeviceError(
                f"{name}: expected an available device, got {device!r}: this torch "
                f"({torch.__version__}) sees no CUDA GPU"
            )
        if dev.index is not None and dev.index >= n:
            raise DeviceError(f"{name}: expected a CUDA index below {n}, got {device!r}")
        return dev
    if dev.type == "mps" and torch.backends.mps.is_available():
        return dev
    raise DeviceError(f"{name}: expected 'cpu' or an available 'cuda[:N]', got {device!r}")
