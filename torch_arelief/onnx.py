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
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from torch import nn

from ._checks import check_input_file, check_not_meta, require
from .errors import AReliefError, DTypeError, ParameterError, ShapeError
from .gbuffer import GBuffer

__all__ = ["export_onnx", "OnnxShader", "ExportError", "graph_inputs", "DEFAULT_OPSET", "max_opset", "check_opset"]

DEFAULT_OPSET = 18
_CONVENTIONS = (
    "channels-first (B,C,H,W) float32, row 0 = top; camera space right-handed, camera looks down -Z, +Y up; "
    "normals unit on foreground, 0 on background, n_z > 0 front-facing; mask 1 foreground / 0 background; "
    "light points from the surface to the light, camera space; ARM (C,h,w): width = k1 (left -1 .. right +1), "
    "height = k2 (top +1 .. bottom -1)"
)


class ExportError(AReliefError, RuntimeError):
    """``torch.onnx.export`` failed or produced a graph that does not match torch."""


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
        raise ParameterError(f"opset: expected an int in [16, {hi}] (GridSample needs 16; {hi} is the newest "
                             f"this torch and onnx support), got {opset}")
    return opset


def graph_inputs(module: nn.Module) -> tuple[str, ...]:
    """The G-buffer fields a module reads, in graph-input order."""
    names = getattr(module, "gbuffer_inputs", None)
    if names is None:
        from .relief import Curvedness

        names = ("normal", "mask") if isinstance(module, Curvedness) else ("normal", "convexity", "mask")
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
        base = ("normal", "convexity", "mask")
        if all(f in base for f in self.fields) and not kwargs:
            return self.module(*[named[f] for f in self.fields])
        normal, mask = named["normal"], named["mask"]
        zeros = lambda c: normal.new_zeros(normal.shape[0], c, normal.shape[2], normal.shape[3])  # noqa: E731
        gb = GBuffer(
            normal=normal,
            convexity=named.get("convexity", zeros(2)),
            depth=zeros(1),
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
        elif f == "convexity":
            t = torch.stack([torch.full_like(x, 0.7071), torch.full_like(x, 0.7071)]) * m
        else:  # multi-scale normals: repeat the normal
            c = int(getattr(module, "num_channels", {}).get(f, 0) if isinstance(getattr(module, "num_channels", None), dict) else 0)
            c = c or 3 * (int(getattr(module, "num_scales", 2)) + 1)
            t = n.repeat(c // 3, 1, 1)
        out.append(t.unsqueeze(0).repeat(batch, 1, 1, 1).contiguous())
    return out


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
) -> Path:
    """Export a shading module to one self-contained ``.onnx`` file.

    Args:
        module: a style module (``CelShading``, ``XToonShading``, ...),
            ``ApparentRelief`` or ``Curvedness``.
        path: output file.
        opset: ONNX opset (>= 16, since ``GridSample`` needs it).
        arm_input: keep the ARM texture a graph input named ``arm`` (a painted
            ARM then needs no re-export) instead of a baked constant.
        light_input: keep the light direction a graph input named ``light``.
        example_size: ``(H, W)`` of the tracing example; H, W and B are dynamic.
        example_batch: batch of the tracing example (not 1: torch.export
            specialises size-1 dimensions, which would pin B to 1).
        metadata: extra ``metadata_props`` entries.

    Returns:
        The path written.

    Raises:
        ExportError: the exporter failed (the message carries the cause).
        MissingDependencyError: ``onnx``/``onnxscript`` missing (extra ``onnx``).
    """
    require("onnx", "onnx", "ONNX export")
    require("onnxscript", "onnx", "ONNX export")
    import onnx

    check_opset(opset)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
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
    batch = torch.export.Dim("batch", min=1, max=1024)
    height = torch.export.Dim("height", min=8, max=16384)
    width = torch.export.Dim("width", min=8, max=16384)
    dynamic: dict[str, Any] = {f: {0: batch, 2: height, 3: width} for f in fields}
    if light_input:
        dynamic["light"] = None
    if arm_input:
        dynamic["arm"] = {1: torch.export.Dim("arm_height", min=2, max=8192),
                          2: torch.export.Dim("arm_width", min=2, max=8192)}
    output = {"ApparentRelief": "relief", "Curvedness": "curvedness"}.get(type(module).__name__, "image")
    import logging
    import warnings

    # The exporter logs unrelated notes on every run (e.g. "torchvision is not installed");
    # they are not the user's concern. Errors still raise below.
    onnx_logger = logging.getLogger("torch.onnx")
    level = onnx_logger.level
    onnx_logger.setLevel(logging.ERROR)
    try:
        with torch.no_grad(), warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            torch.onnx.export(
                wrapper, tuple(inputs), str(path), dynamo=True, opset_version=opset,
                input_names=names, output_names=[output],
                dynamic_shapes={"tensors": tuple(dynamic[n] for n in names)},
                external_data=False, verbose=False,
            )
    except Exception as exc:  # noqa: BLE001 - re-raised typed, with the cause attached
        raise ExportError(f"exporting {type(module).__name__} to ONNX failed: {type(exc).__name__}: {exc}") from exc
    finally:
        onnx_logger.setLevel(level)
    model = onnx.load(str(path))
    written = next((o.version for o in model.opset_import if o.domain in ("", "ai.onnx")), None)
    if written != opset:
        raise ExportError(f"exporting {type(module).__name__}: asked for opset {opset}, the exporter wrote {written}")
    props = {
        "torch_arelief.style": _style_name(module),
        "torch_arelief.params": json.dumps(_style_params(module), sort_keys=True),
        "torch_arelief.version": __import__("torch_arelief").__version__,
        "torch_arelief.conventions": _CONVENTIONS,
        "torch_arelief.arm_input": str(arm_input).lower(),
        "torch_arelief.light_input": str(light_input).lower(),
        **(metadata or {}),
    }
    onnx.helper.set_model_props(model, props)
    onnx.save(model, str(path))
    return path


class OnnxShader:
    """Run an exported graph in onnxruntime with the project's input checks.

    Args:
        path: the ``.onnx`` file.
        threads: intra-op threads (default: the machine's cores).
        optimization: ``"extended"`` (default; measured fastest here for
            these depthwise-filter graphs), ``"basic"``, ``"all"`` or ``"none"``.
        output: ``"torch"`` or ``"numpy"``.

    Call it with a :class:`GBuffer` or with keyword arrays named like the
    graph inputs (numpy or torch, float32): ``shader(normal=..., convexity=..., mask=...)``.
    """

    _LEVELS = {"none": "ORT_DISABLE_ALL", "basic": "ORT_ENABLE_BASIC",
               "extended": "ORT_ENABLE_EXTENDED", "all": "ORT_ENABLE_ALL"}

    def __init__(self, path: str | os.PathLike[str], *, threads: int | None = None,
                 optimization: str = "extended", output: str = "torch",
                 providers: Sequence[str] | None = None) -> None:
        ort = require("onnxruntime", "onnx", "ONNX inference")
        if optimization not in self._LEVELS:
            raise ParameterError(f"optimization: expected one of {sorted(self._LEVELS)}, got {optimization!r}")
        if output not in ("torch", "numpy"):
            raise ParameterError(f"output: expected 'torch' or 'numpy', got {output!r}")
        path = check_input_file(path, "ONNX file", ParameterError)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads or os.cpu_count() or 1)
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = getattr(ort.GraphOptimizationLevel, self._LEVELS[optimization])
        opts.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=list(providers or ["CPUExecutionProvider"]))
        except Exception as exc:  # noqa: BLE001
            raise ParameterError(f"{path}: onnxruntime cannot load it: {exc}") from None
        self.path = path
        self.output = output
        self.inputs = {i.name: i.shape for i in self.session.get_inputs()}
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)

    @property
    def style(self) -> str | None:
        return self.metadata.get("torch_arelief.style")

    def _check(self, name: str, value: Any) -> np.ndarray:
        if isinstance(value, torch.Tensor):
            check_not_meta(**{name: value})
            if value.dtype != torch.float32:
                raise DTypeError(f"{name}: expected float32, got {value.dtype}")
            value = value.detach().cpu().numpy()
        if not isinstance(value, np.ndarray):
            raise DTypeError(f"{name}: expected a numpy array or torch tensor, got {type(value).__name__}")
        if value.dtype != np.float32:
            raise DTypeError(f"{name}: expected float32, got {value.dtype}")
        shape = self.inputs[name]
        if value.ndim != len(shape):
            raise ShapeError(f"{name}: expected a {len(shape)}-D array of shape {tuple(shape)}, got shape {value.shape}")
        for want, got in zip(shape, value.shape):
            if isinstance(want, int) and want != got:
                raise ShapeError(f"{name}: expected shape {tuple(shape)}, got {value.shape}")
        return np.ascontiguousarray(value)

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
        unknown = sorted(set(feed) - set(self.inputs))
        if unknown:
            raise ParameterError(f"unknown inputs {unknown}; the graph takes {list(self.inputs)}")
        missing = [n for n in self.inputs if n not in feed]
        if missing:
            raise ParameterError(f"missing inputs {missing}; the graph takes {list(self.inputs)}")
        checked = {n: self._check(n, v) for n, v in feed.items()}
        ref = checked[next(iter(checked))]
        for n, v in checked.items():
            if v.ndim == 4 and ref.ndim == 4 and (v.shape[0] != ref.shape[0] or v.shape[2:] != ref.shape[2:]):
                raise ShapeError(f"{n}: expected batch and size {ref.shape[0]}x{ref.shape[2:]}, got {v.shape}")
        out = self.session.run(None, checked)[0]
        return torch.from_numpy(out) if self.output == "torch" else out
