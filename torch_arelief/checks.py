"""Input validation helpers that name what they expected and what they got."""
from __future__ import annotations

import errno
import importlib
import math
import os
from pathlib import Path
from types import ModuleType
from typing import Any, Sequence

import torch

from .errors import AReliefError, DeviceError, DTypeError, MissingDependencyError, ParameterError, ShapeError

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
]

# ------------------------------------------------------------------ resource bounds
# Each bound is checked before any work starts, so a hostile or mistyped number is a
# typed error in microseconds instead of minutes of work or an allocator crash.
# The README's "Reliability" section states them and the memory they allow.

#: Most pixels of one image (H * W), and of one render target including supersampling.
MAX_IMAGE_PIXELS = 4096 * 4096
#: Longest side of an image, in pixels.
MAX_IMAGE_SIDE = 16384
#: Largest ARM (and toon texture) side a preset builds, in texels.
MAX_ARM_SIZE = 2048
#: Most smoothed scales ``b`` for exaggerated shading (the incremental object-space
#: smoothing costs ``2^b`` sparse products, and the coarsest scale is ``2^(b/2)`` times the finest).
MAX_NUM_SCALES = 8
#: Largest Gaussian scale of the curvedness and of the image-space smoothing, in pixels.
MAX_SIGMA = 256.0
#: A sigma is also at most the image's longer side, or this many pixels on smaller images:
#: a Gaussian much wider than the image smooths it to a constant (L = 0 everywhere).
SIGMA_FLOOR = 32.0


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
    """True while tracing, exporting or compiling: value checks must not branch on data then."""
    return bool(torch.jit.is_tracing() or torch.compiler.is_compiling() or torch.compiler.is_exporting())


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
    return (torch.where(finite, x, torch.zeros_like(x)),
            torch.where(finite, mask, torch.zeros_like(mask)))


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


def check_output_path(path: Any, suffixes: Sequence[str], name: str = "output",
                      error: type[AReliefError] = ParameterError) -> Path:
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
    import stat as _stat

    if _stat.S_ISDIR(st.st_mode):
        raise error(f"{p}: is a directory, expected a {what} (no such file)")
    if not _stat.S_ISREG(st.st_mode):
        raise error(f"{p}: not a regular file, expected a {what}")
    return p


#: Most pixels a batch may hold in total (``B * H * W``): the layers keep a few tens of
#: float32 channels per pixel alive, so 2^28 pixels is already tens of GB. An ``expand()``-ed
#: input (no memory of its own) must get this error up front, not an allocator failure later.
MAX_BATCH_PIXELS = 2**28


def check_batch_pixels(batch: int, height: int, width: int, name: str = "input") -> None:
    """A batch of ``batch`` images ``height x width``: non-empty, at most :data:`MAX_BATCH_PIXELS` pixels."""
    if batch < 1 or height < 1 or width < 1:
        raise ShapeError(f"{name}: expected a non-empty batch (B, C, H, W) with B, H, W >= 1, "
                         f"got B={batch}, H={height}, W={width}")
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
            raise DeviceError(f"{name}: expected an available device, got {device!r}: this torch "
                              f"({torch.__version__}) sees no CUDA GPU")
        if dev.index is not None and dev.index >= n:
            raise DeviceError(f"{name}: expected a CUDA index below {n}, got {device!r}")
        return dev
    if dev.type == "mps" and torch.backends.mps.is_available():
        return dev
    raise DeviceError(f"{name}: expected 'cpu' or an available 'cuda[:N]', got {device!r}")
