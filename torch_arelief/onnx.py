"""ONNX export of the shading stack and onnxruntime inference.

Everything right of the :class:`~torch_arelief.GBuffer` exports: curvedness,
the descriptor, the ARM lookup and every style. An exported graph has

* inputs (float32, channels first, row 0 at the top; B, H and W dynamic):
  ``normal (B, 3, H, W)``, ``convexity (B, 2, H, W)``, ``mask (B, 1, H, W)``,
  ``smoothed_normals (B, 3 (b + 1), H, W)`` for exaggerated shading with
  object-space smoothing, ``light (3,)`` when exported with
  ``light_input=True`` (camera-space direction towards the light), and
  ``arm (C, h, w)`` when exported with ``arm_input=True`` (k1 along the width,
  left -1; k2 along the height, top +1);
* one output ``image (B, C, H, W)``: the composited picture (``relief`` for
  :class:`~torch_arelief.ApparentRelief`, ``curvedness`` for
  :class:`~torch_arelief.Curvedness`);
* metadata (``metadata_props``): ``torch_arelief.style``,
  ``torch_arelief.params`` (JSON), ``torch_arelief.version``,
  ``torch_arelief.conventions``.

Opset 18 by default (``GridSample`` needs >= 16; opset 20 renames its modes,
which some consumers mishandle).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from . import _onnx_graph
from ._version import __version__
from .atomic import atomic_write
from .checks import check_batch_pixels, check_input_file, require
from .errors import (
    AReliefError,
    DeviceError,
    DTypeError,
    ExportError,
    ModelMismatchError,
    ParameterError,
    ProviderError,
    ShapeError,
)
from .gbuffer import GBuffer
from .image.modules import ImageConvexity, ImageCurvatures
from .image.option import ImageConvexityModel
from .relief import ApparentRelief, Curvedness
from .styles.base import StyleBase
from .styles.registry import STYLES

__all__ = [
    "export_onnx",
    "OnnxShader",
    "ExportError",
    "graph_inputs",
    "session_options",
    "DEFAULT_OPSET",
    "CONTRACT",
    "OPT_LEVELS",
    "max_opset",
    "check_opset",
]

DEFAULT_OPSET = 18
#: Version of the graph contract (input / output names, layouts, conventions) a model records.
CONTRACT = 1
_CONVENTIONS = (
    "channels-first (B,C,H,W) float32, row 0 = top; camera space right-handed, camera looks down -Z, +Y up; "
    "normals unit on foreground, 0 on background, n_z > 0 front-facing; mask 1 foreground / 0 background; "
    "light points from the surface to the light, camera space; ARM (C,h,w): width = k1 (left -1 .. right +1), "
    "height = k2 (top +1 .. bottom -1)"
)


def max_opset() -> int:
    """The newest opset both torch's exporter and the installed ``onnx`` support."""
    try:
        from torch.onnx._constants import ONNX_MAX_OPSET as torch_max
    except ImportError:  # pragma: no cover - older / newer torch
        torch_max = 23
    try:
        import onnx.defs

        return int(min(torch_max, onnx.defs.onnx_opset_version()))
    except ImportError:  # pragma: no cover
        return int(torch_max)


def check_opset(opset: Any) -> int:
    """``16 <= opset <= max_opset()``; checked before anything is traced or written."""
    if isinstance(opset, bool) or not isinstance(opset, int):
        raise DTypeError(f"opset: expected an int, got {type(opset).__name__}")
    hi = max_opset()
    if not 16 <= opset <= hi:
        raise ParameterError(
            f"opset: expected an int in [16, {hi}] (GridSample needs 16; {hi} is the newest "
            f"this torch and onnx support), got {opset}"
        )
    return opset


def graph_inputs(module: nn.Module) -> tuple[str, ...]:
    """The G-buffer fields a module reads, in graph-input order."""
    names = getattr(module, "gbuffer_inputs", None)
    if names is None:
        names = ("normal", "mask") if isinstance(module, Curvedness) else ("normal", "convexity", "mask")
    if isinstance(module, StyleBase) and module.outline > 0 and "depth" not in names:
        names = (*names, "depth")  # the outline's interior lines (StyleBase.draw_outline)
    return tuple(names)


class _Exportable(nn.Module):
    """Positional tensors in, the wrapped module's output out."""

    def __init__(self, module: nn.Module, fields: Sequence[str], arm_input: bool, light_input: bool) -> None:
        super().__init__()
        self.module = module
        self.fields = tuple(fields)
        self.arm_input = arm_input
        self.light_input = light_input

    def forward(self, *tensors: torch.Tensor) -> torch.Tensor:
        k = len(self.fields)
        named = dict(zip(self.fields, tensors[:k]))
        rest = list(tensors[k:])
        kwargs: dict[str, Any] = {}
        if self.light_input:
            kwargs["light"] = rest.pop(0)
        if self.arm_input:
            kwargs["arm"] = rest.pop(0)
        base = ("normal", "convexity", "mask", "depth")
        if all(f in base[:3] for f in self.fields) and not kwargs:
            return self.module(*[named[f] for f in self.fields])
        normal, mask = named["normal"], named["mask"]
        zeros = lambda c: normal.new_zeros(normal.shape[0], c, normal.shape[2], normal.shape[3])  # noqa: E731
        gb = GBuffer(
            normal=normal,
            convexity=named.get("convexity", zeros(2)),
            depth=named.get("depth", zeros(1)),
            position=zeros(3),
            mask=mask,
            extras={f: t for f, t in named.items() if f not in base},
        )
        return self.module(gb, **kwargs)


def _example_inputs(module: nn.Module, fields: Sequence[str], size: tuple[int, int], batch: int) -> list[torch.Tensor]:
    """Smooth, plausible G-buffer tensors (a sphere-like blob) for tracing."""
    H, W = size
    y, x = torch.meshgrid(torch.linspace(-1, 1, H), torch.linspace(-1, 1, W), indexing="ij")
    r2 = x**2 + y**2
    m = (r2 < 0.8).float()
    n = torch.stack([x, -y, torch.sqrt((1 - r2).clamp_min(0.05))])
    n = n / n.norm(dim=0, keepdim=True) * m
    out: list[torch.Tensor] = []
    for f in fields:
        if f == "normal":
            t = n
        elif f == "mask":
            t = m[None]
        elif f == "depth":
            t = (3.0 - n[2:3]) * m[None]  # a positive depth on the foreground, 0 behind
        elif f == "convexity":
            t = torch.stack([torch.full_like(x, 0.7071), torch.full_like(x, 0.7071)]) * m
        else:  # multi-scale normals: repeat the normal
            c = int(
                getattr(module, "num_channels", {}).get(f, 0)
                if isinstance(getattr(module, "num_channels", None), dict)
                else 0
            )
            c = c or 3 * (int(getattr(module, "num_scales", 2)) + 1)
            t = n.repeat(c // 3, 1, 1)
        out.append(t.unsqueeze(0).repeat(batch, 1, 1, 1).contiguous())
    return out


def _graph_builder(module: nn.Module) -> tuple[Any, bool]:
    """The runtime-shaped builder of ``module`` and whether its graph filters ``m n``: the registry's
    for a style (its ``onnx`` entry), the descriptor's and the curvedness's own; ``(None, False)``
    for any other module, and for the image-convexity variant (traced)."""
    inner = module
    if type(inner) is ApparentRelief:
        return _onnx_graph.relief_module, True
    if type(inner) is Curvedness:
        return _onnx_graph.curvedness_module, True
    spec = STYLES.get(getattr(inner, "style_name", ""))
    if not isinstance(inner, StyleBase) or spec is None or not isinstance(inner, spec.module_class()):
        return None, False
    return spec.onnx_builder(), inner.arm is not None


def _style_name(module: nn.Module) -> str:
    return getattr(module, "style_name", type(module).__name__)


def _style_params(module: nn.Module) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for k, v in vars(module).items():
        if k.startswith("_") or k == "training":
            continue
        if isinstance(v, (bool, int, float, str)) or v is None:
            params[k] = v
        elif isinstance(v, (tuple, list)) and all(isinstance(e, (int, float, str)) for e in v):
            params[k] = list(v)
    return params


def export_onnx(
    module: nn.Module,
    path: str | os.PathLike[str],
    *,
    opset: int = DEFAULT_OPSET,
    arm_input: bool = False,
    light_input: bool = False,
    example_size: tuple[int, int] = (64, 80),
    example_batch: int = 2,
    metadata: Mapping[str, str] | None = None,
    convexity: str | None = None,
    depth_input: bool = False,
    strips: bool = True,
) -> Path:
    """Export a shading module to one self-contained ``.onnx`` file.

    The library's modules (every style, ``ApparentRelief``, ``Curvedness``) are
    written as runtime-shaped graphs (:mod:`torch_arelief._onnx_graph`: the same
    math from the operators onnxruntime runs fast, 3-4x faster than the traced
    reference graph); any other module, and a configuration that builder does
    not write (a non-bilinear ARM lookup, say), is traced with
    ``torch.onnx.export`` from its reference backend.

    Args:
        module: a style module (``CelShading``, ``XToonShading``, ...),
            ``ApparentRelief`` or ``Curvedness``.
        path: output file.
        opset: ONNX opset (>= 16, since the traced graphs' ``GridSample`` needs it).
        arm_input: keep the ARM texture a graph input named ``arm`` (a painted
            ARM then needs no re-export) instead of a baked constant.
        light_input: keep the light direction a graph input named ``light``.
        example_size: ``(H, W)`` of the tracing example; H, W and B are dynamic.
        example_batch: batch of the tracing example (not 1: torch.export
            specialises size-1 dimensions, which would pin B to 1).
        metadata: extra ``metadata_props`` entries.
        convexity: ``"image"`` exports the image-convexity variant (D from the normals,
            :mod:`torch_arelief.image`): the graph's inputs are ``normal``, ``mask`` (and
            ``depth`` with ``depth_input=True``), no ``convexity``. ``None`` follows the
            module's own ``convexity=`` mode; ``"mesh"`` keeps the ``convexity`` input.
        depth_input: with the image variant, take ``depth (B, 1, H, W)`` too (occlusions).
        strips: write the curvedness on four row strips packed as 16 channels,
            which ``optimization="all"`` (onnxruntime's NCHWc kernels, the
            default of :class:`OnnxShader`) runs fastest; ``False`` writes
            one-channel convolutions, faster where there is no NCHWc
            (``"extended"``, onnxruntime-web). Recorded as the
            ``torch_arelief.strips`` metadata entry.

    Returns:
        The path written.

    Raises:
        ExportError: the exporter failed (the message carries the cause).
        MissingDependencyError: ``onnx``/``onnxscript`` missing (extra ``onnx``).
    """
    return _export(
        module,
        path,
        opset=opset,
        arm_input=arm_input,
        light_input=light_input,
        example_size=example_size,
        example_batch=example_batch,
        metadata=metadata,
        convexity=convexity,
        depth_input=depth_input,
        strips=strips,
    )


def _export(
    module: nn.Module,
    path: str | os.PathLike[str],
    *,
    opset: int = DEFAULT_OPSET,
    arm_input: bool = False,
    light_input: bool = False,
    example_size: tuple[int, int] = (64, 80),
    example_batch: int = 2,
    metadata: Mapping[str, str] | None = None,
    convexity: str | None = None,
    depth_input: bool = False,
    graph: str = "auto",
    strips: bool = True,
) -> Path:
    """:func:`export_onnx` with the graph chosen: ``"auto"``, ``"runtime"`` (or an error) or ``"traced"``."""
    require("onnx", "onnx", "ONNX export")
    import onnx

    check_opset(opset)
    if graph not in ("auto", "runtime", "traced"):
        raise ParameterError(f"graph: expected 'auto', 'runtime' or 'traced', got {graph!r}")
    if not isinstance(strips, bool):
        raise ParameterError(f"strips: expected True or False, got {strips!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    style_params = _style_params(module)
    if convexity not in (None, "mesh", "image"):
        raise ParameterError(f"convexity: expected None, 'mesh' or 'image', got {convexity!r}")
    if any(isinstance(m, (ImageConvexity, ImageCurvatures)) and m.method == "quadric" for m in module.modules()):
        # neither graph writes the quadric fit (its window would unroll): refuse rather than export another D
        raise ParameterError("method='quadric' image convexity cannot be exported; use method='derivative'")
    if convexity == "image" or (convexity is None and getattr(module, "convexity_source", None) == "image"):
        module = ImageConvexityModel(module, depth_input=depth_input)
        style_params["convexity"] = "image"
    fields = graph_inputs(module)
    wrapper = _Exportable(module, fields, arm_input, light_input).eval()
    inputs = _example_inputs(module, fields, example_size, example_batch)
    names = list(fields)
    if light_input:
        light = getattr(module, "light", None)
        lt = light.tensor() if hasattr(light, "tensor") else torch.tensor([0.3, 0.5, 0.81])
        inputs.append(torch.as_tensor(lt, dtype=torch.float32).reshape(3).clone())
        names.append("light")
    if arm_input:
        arm = getattr(module, "arm", None)
        if arm is None:
            raise ParameterError(f"arm_input=True but {type(module).__name__} holds no ARM")
        inputs.append(arm.texture.detach().float().clone())
        names.append("arm")
    output = {"ApparentRelief": "relief", "Curvedness": "curvedness"}.get(type(module).__name__, "image")
    model = None
    if graph != "traced":
        try:
            with torch.no_grad():
                out_channels = int(wrapper(*inputs).shape[1])
        except AReliefError:
            raise
        except Exception as exc:  # noqa: BLE001 - re-raised typed, with the cause attached
            raise ExportError(
                f"running {type(module).__name__} before export failed: {type(exc).__name__}: {exc}"
            ) from exc
        build, uses_l = _graph_builder(module)
        model = _onnx_graph.build_model(
            module,
            build,
            fields,
            output,
            opset=opset,
            arm_input=arm_input,
            light_input=light_input,
            out_channels=out_channels,
            uses_curvedness=uses_l,
            strips=bool(strips),
        )
        if model is None and graph == "runtime":
            raise ExportError(f"{type(module).__name__}: no runtime-shaped graph for this module or configuration")
    if model is None:
        _trace(wrapper, inputs, names, fields, path, opset, output, arm_input, light_input)
        model = onnx.load(str(path))
        written = next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), None)
        if written != opset:
            raise ExportError(
                f"exporting {type(module).__name__}: asked for opset {opset}, the exporter wrote {written}"
            )
        kind = "traced"
    else:
        kind = "runtime"
    props = {
        "torch_arelief.style": _style_name(module),
        "torch_arelief.params": json.dumps(style_params, sort_keys=True),
        "torch_arelief.version": __version__,
        "torch_arelief.contract": str(CONTRACT),
        "torch_arelief.graph": kind,
        "torch_arelief.conventions": _CONVENTIONS,
        "torch_arelief.arm_input": str(arm_input).lower(),
        "torch_arelief.light_input": str(light_input).lower(),
        "torch_arelief.strips": str(bool(strips) and kind == "runtime").lower(),
        **(metadata or {}),
    }
    onnx.helper.set_model_props(model, props)
    with atomic_write(path) as tmp:  # a failed or killed export leaves no half-written model, no stray file
        onnx.save(model, str(tmp))
    return path


def _trace(
    wrapper: nn.Module,
    inputs: list[torch.Tensor],
    names: list[str],
    fields: Sequence[str],
    path: Path,
    opset: int,
    output: str,
    arm_input: bool,
    light_input: bool,
) -> None:
    """``torch.onnx.export`` (dynamo) of the reference graph, B, H and W dynamic."""
    require("onnxscript", "onnx", "ONNX export")
    import warnings

    batch = torch.export.Dim("batch", min=1, max=1024)
    height = torch.export.Dim("height", min=8, max=16384)
    width = torch.export.Dim("width", min=8, max=16384)
    dynamic: dict[str, Any] = {f: {0: batch, 2: height, 3: width} for f in fields}
    if light_input:
        dynamic["light"] = None
    if arm_input:
        dynamic["arm"] = {
            1: torch.export.Dim("arm_height", min=2, max=8192),
            2: torch.export.Dim("arm_width", min=2, max=8192),
        }
    import logging

    # The exporter logs unrelated notes on every run (e.g. "torchvision is not installed");
    # they are not the user's concern. Errors still raise below.
    onnx_logger = logging.getLogger("torch.onnx")
    level = onnx_logger.level
    onnx_logger.setLevel(logging.ERROR)
    try:
        with torch.no_grad(), warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            torch.onnx.export(
                wrapper,
                tuple(inputs),
                str(path),
                dynamo=True,
                opset_version=opset,
                input_names=names,
                output_names=[output],
                dynamic_shapes={"tensors": tuple(dynamic[n] for n in names)},
                external_data=False,
                verbose=False,
            )
    except Exception as exc:  # noqa: BLE001 - re-raised typed, with the cause attached
        raise ExportError(
            f"exporting {type(wrapper.module).__name__} to ONNX failed: {type(exc).__name__}: {exc}"
        ) from exc
    finally:
        onnx_logger.setLevel(level)


#: onnxruntime's graph optimisation levels by the names OnnxShader takes.
OPT_LEVELS = {
    "none": "ORT_DISABLE_ALL",
    "basic": "ORT_ENABLE_BASIC",
    "extended": "ORT_ENABLE_EXTENDED",
    "all": "ORT_ENABLE_ALL",
}
#: ONNX element types of the graph inputs, as onnxruntime names them, and their numpy twins.
_ORT_TYPES = {"tensor(float)": np.float32}


def session_options(
    *,
    threads: int | None = None,
    optimization: str = "all",
    spinning: bool = False,
    arena: bool = True,
    save_optimized: str | os.PathLike[str] | None = None,
) -> Any:
    """The ``onnxruntime.SessionOptions`` this project recommends (and :class:`OnnxShader` uses).

    Args:
        threads: intra-op threads (default: the cores this process may use).
        optimization: one of :data:`OPT_LEVELS`. ``"all"`` is the default:
            onnxruntime's NCHWc kernels (CPU only) run the 16-channel strip
            convolutions of the curvedness (``export_onnx(strips=True)``),
            measured 0.91-0.97x the wall time (0.90-0.96x the CPU time) of
            the one-channel graphs at ``"extended"`` (1024^2, 2 threads), and
            no slower on the other graphs; the strip graphs take 1.03-1.10x
            the CPU time at ``"extended"`` (onnxruntime-web has only the
            levels up to extended: export with ``strips=False`` for it).
        spinning: let idle intra-op threads spin. Off by default: spinning
            helps only when nothing else runs between frames, and measured
            costs up to 60 % when onnxruntime alternates with torch or numba
            on a 2-core machine.
        arena: onnxruntime's CPU memory arena (keeps frame buffers between runs).
        save_optimized: write the optimised graph there (load it later with
            ``optimization="none"`` for a faster start-up on the same machine).
    """
    ort = require("onnxruntime", "onnx", "ONNX inference")
    if optimization not in OPT_LEVELS:
        raise ParameterError(f"optimization: expected one of {sorted(OPT_LEVELS)}, got {optimization!r}")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ParameterError(f"threads: expected an int >= 1 or None, got {threads!r}")
    if threads is None:
        try:
            threads = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            threads = os.cpu_count() or 1
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = getattr(ort.GraphOptimizationLevel, OPT_LEVELS[optimization])
    opts.enable_cpu_mem_arena = bool(arena)
    opts.log_severity_level = 3
    opts.add_session_config_entry("session.intra_op.allow_spinning", "1" if spinning else "0")
    if save_optimized is not None:
        opts.optimized_model_filepath = str(save_optimized)
    return opts


class OnnxShader:
    """Run an exported graph in onnxruntime with the project's input checks.

    Args:
        path: the ``.onnx`` file.
        threads: intra-op threads (default: the cores this process may use).
        optimization: graph optimisation level, see :func:`session_options`.
        output: ``"torch"`` or ``"numpy"``.
        providers: onnxruntime execution providers (default CPU); asking for
            one this onnxruntime lacks (CUDA without ``onnxruntime-gpu``) is a
            :class:`~torch_arelief.errors.ProviderError`, not a silent fallback.
        style: the style the caller expects (``"cel"``, ...): a model of another
            style is a :class:`~torch_arelief.errors.ModelMismatchError`.
        spinning, arena, save_optimized: see :func:`session_options`.

    Call it with a :class:`GBuffer` or with keyword arrays named like the
    graph inputs (numpy or torch, float32, on the CPU):
    ``shader(normal=..., convexity=..., mask=...)``.

    Raises:
        ModelMismatchError: not a torch_arelief model, another contract
            version (:data:`CONTRACT`), or not the ``style`` asked for.
    """

    _LEVELS = OPT_LEVELS

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        threads: int | None = None,
        optimization: str = "all",
        output: str = "torch",
        providers: Sequence[str] | None = None,
        style: str | None = None,
        spinning: bool = False,
        arena: bool = True,
        save_optimized: str | os.PathLike[str] | None = None,
    ) -> None:
        ort = require("onnxruntime", "onnx", "ONNX inference")
        if output not in ("torch", "numpy"):
            raise ParameterError(f"output: expected 'torch' or 'numpy', got {output!r}")
        opts = session_options(
            threads=threads, optimization=optimization, spinning=spinning, arena=arena, save_optimized=save_optimized
        )
        providers = list(providers or ["CPUExecutionProvider"])
        available = list(ort.get_available_providers())
        missing = [p for p in providers if p not in available]
        if missing:
            raise ProviderError(
                f"providers: expected ones this onnxruntime {ort.__version__} has ({available}), got {missing} "
                "(CUDA needs the onnxruntime-gpu package and a CUDA driver)"
            )
        path = check_input_file(path, "ONNX file", ParameterError)
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=providers)
        except Exception as exc:  # noqa: BLE001
            raise ParameterError(f"{path}: onnxruntime cannot load it: {exc}") from None
        self.path = path
        self.output = output
        self.providers = providers
        self.inputs = {i.name: i.shape for i in self.session.get_inputs()}
        self._types = {i.name: i.type for i in self.session.get_inputs()}
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        _check_model(path, self.metadata, style)

    @property
    def style(self) -> str | None:
        return self.metadata.get("torch_arelief.style")

    def _check(self, name: str, value: Any) -> np.ndarray:
        return _validate_input(name, value, self.inputs[name], self._types.get(name, "tensor(float)"))

    def __call__(self, gbuffer: GBuffer | None = None, **arrays: Any) -> Any:
        feed: dict[str, Any] = {}
        if gbuffer is not None:
            if not isinstance(gbuffer, GBuffer):
                raise DTypeError(f"expected a GBuffer or keyword arrays, got {type(gbuffer).__name__}")
            for name in self.inputs:
                if hasattr(gbuffer, name) and name not in ("extras",):
                    feed[name] = getattr(gbuffer, name)
                elif name in gbuffer.extras:
                    feed[name] = gbuffer.extras[name]
        feed.update(arrays)
        checked = _validate_feed(feed, self.inputs, self._types)
        if "mask" in checked:
            checked["mask"] = _clean_mask(checked["mask"])
        out = self.session.run(None, checked)[0]
        return torch.from_numpy(out) if self.output == "torch" else out


def _clean_mask(mask: np.ndarray) -> np.ndarray:
    """The torch layers' non-finite policy for coverage (``checks.clean_mask``): NaN/inf -> 0, clamped to [0, 1]."""
    if mask.size and np.all(mask >= 0) and np.all(mask <= 1):  # False for NaN
        return mask
    return np.clip(np.where(np.isfinite(mask), mask, 0.0), 0.0, 1.0).astype(mask.dtype)


def _check_model(path: Path, metadata: Mapping[str, str], style: str | None) -> None:
    """The model is a torch_arelief model of this contract (and of ``style`` when given)."""
    if "torch_arelief.style" not in metadata:
        raise ModelMismatchError(
            f"{path}: expected a model exported by torch_arelief (metadata 'torch_arelief.style'), "
            f"got one without it (metadata keys: {sorted(metadata)})"
        )
    # Models written before the contract was recorded (0.1.0) have the same interface: contract 1.
    contract = metadata.get("torch_arelief.contract", "1")
    if contract != str(CONTRACT):
        raise ModelMismatchError(
            f"{path}: expected graph contract {CONTRACT} (torch_arelief {__version__}), "
            f"got contract {contract!r} (exported by torch_arelief {metadata.get('torch_arelief.version', '?')}); "
            "re-export it with this version"
        )
    if style is not None and metadata["torch_arelief.style"] != style:
        raise ModelMismatchError(
            f"{path}: expected a model of style {style!r}, got style {metadata['torch_arelief.style']!r}"
        )


def _validate_input(name: str, value: Any, shape: Sequence[Any], kind: str = "tensor(float)") -> np.ndarray:
    """One graph input: a CPU float32 array or tensor of the graph's rank and fixed sizes."""
    want = _ORT_TYPES.get(kind, np.float32)
    if isinstance(value, torch.Tensor):
        if value.device.type != "cpu":
            raise DeviceError(
                f"{name}: expected a CPU tensor (onnxruntime reads host memory), got one on {value.device}"
            )
        if value.dtype != torch.float32:
            raise DTypeError(f"{name}: expected float32, got {value.dtype}")
        value = value.detach().numpy()
    if not isinstance(value, np.ndarray):
        raise DTypeError(f"{name}: expected a numpy array or torch tensor, got {type(value).__name__}")
    if value.dtype != want:
        raise DTypeError(f"{name}: expected {np.dtype(want).name}, got {value.dtype}")
    if value.ndim != len(shape):
        raise ShapeError(f"{name}: expected a {len(shape)}-D array of shape {tuple(shape)}, got shape {value.shape}")
    for w, got in zip(shape, value.shape):
        if isinstance(w, int) and w != got:
            raise ShapeError(f"{name}: expected shape {tuple(shape)}, got {value.shape}")
    if value.ndim == 4:
        # Before the copy below: an expand()-ed input holds no memory until it is made contiguous,
        # and onnxruntime's own errors on empty inputs are not typed.
        check_batch_pixels(value.shape[0], value.shape[2], value.shape[3], name)
    return np.ascontiguousarray(value)


def _validate_feed(
    feed: Mapping[str, Any], inputs: Mapping[str, Sequence[Any]], types: Mapping[str, str] | None = None
) -> dict[str, np.ndarray]:
    """Every check on what is fed to a session, in one place: names, then each input, then agreement."""
    unknown = sorted(set(feed) - set(inputs))
    if unknown:
        raise ParameterError(f"unknown inputs {unknown}; the graph takes {list(inputs)}")
    missing = [n for n in inputs if n not in feed]
    if missing:
        raise ParameterError(f"missing inputs {missing}; the graph takes {list(inputs)}")
    types = types or {}
    checked = {n: _validate_input(n, v, inputs[n], types.get(n, "tensor(float)")) for n, v in feed.items()}
    ref_name = next(iter(checked))
    ref = checked[ref_name]
    for n, v in checked.items():
        if v.ndim == 4 and ref.ndim == 4 and (v.shape[0] != ref.shape[0] or v.shape[2:] != ref.shape[2:]):
            raise ShapeError(
                f"{n}: expected batch and size {ref.shape[0]}x{ref.shape[2:]} (those of {ref_name}), got {v.shape}"
            )
    return checked
