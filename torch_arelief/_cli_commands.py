"""The work behind each ``arelief`` sub-command (imported only when one runs)."""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from . import pipeline
from .errors import ParameterError
from .gbuffer import GBuffer
from .imageio import save_image

_GB_FIELDS = ("normal", "convexity", "depth", "position", "mask")


def save_gbuffer(gb: GBuffer, path: str | Path) -> Path:
    """Write a G-buffer to ``.npz`` (float32 arrays named like the fields; extras prefixed ``extra_``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f: getattr(gb, f).detach().cpu().float().numpy() for f in _GB_FIELDS}
    arrays.update({f"extra_{k}": v.detach().cpu().float().numpy() for k, v in gb.extras.items()})
    np.savez_compressed(path, **arrays)
    return path


def load_gbuffer(path: str | Path) -> GBuffer:
    """Read a G-buffer written by :func:`save_gbuffer` (``arelief gbuffer``)."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"{path}: no such G-buffer file")
    try:
        data = np.load(path)
    except Exception as exc:  # noqa: BLE001
        raise ParameterError(f"{path}: not a readable .npz G-buffer ({exc})") from None
    missing = [f for f in ("normal", "mask") if f not in data]
    if missing:
        raise ParameterError(f"{path}: not a G-buffer: missing arrays {missing} (has {sorted(data.files)})")
    t = {k: torch.from_numpy(np.ascontiguousarray(data[k])) for k in data.files}
    extras = {k[len("extra_"):]: v for k, v in t.items() if k.startswith("extra_")}
    return GBuffer.from_tensors(
        t["normal"], convexity=t.get("convexity"), mask=t.get("mask"), depth=t.get("depth"),
        position=t.get("position"), **extras,
    )


def _light(args: argparse.Namespace) -> Any:
    if args.light is None:
        return None
    from .render.camera import Light

    return Light.from_angles(*args.light)


def _view_matrix(text: str | None) -> Any:
    if text is None:
        return None
    if Path(text).is_file():
        return np.load(text) if text.endswith(".npy") else np.loadtxt(text)
    try:
        vals = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise ParameterError(f"--view-matrix: expected a .npy file or 16 numbers, got {text!r}") from None
    if len(vals) != 16:
        raise ParameterError(f"--view-matrix: expected 16 numbers (4x4, row-major), got {len(vals)}")
    return np.asarray(vals).reshape(4, 4)


def _gbuffer_from_images(args: argparse.Namespace) -> GBuffer:
    """``--normal-map`` / ``--depth``: a G-buffer from image files (no mesh, no GL)."""
    from .image import Intrinsics

    if args.mesh or args.gbuffer:
        raise ParameterError("--normal-map/--depth replace the mesh: give either a mesh (or --gbuffer) or image files")
    camera = Intrinsics.orthographic() if args.ortho else Intrinsics.perspective(40.0 if args.fov is None else args.fov)
    return GBuffer.from_images(
        args.normal_map, args.depth, args.mask, camera, normal_space=args.normal_space,
        view_matrix=_view_matrix(args.view_matrix), convention=args.convention, sigma=args.normal_sigma,
        normalize=args.normalize,
    )


def _gbuffer_for(args: argparse.Namespace, num_scales: int | None) -> GBuffer:
    if getattr(args, "normal_map", None) or getattr(args, "depth", None):
        return _gbuffer_from_images(args)
    if getattr(args, "gbuffer", None):
        return load_gbuffer(args.gbuffer)
    return pipeline.rasterize(
        args.mesh, args.size, yaw=args.yaw, pitch=args.pitch, projection=args.projection,
        samples=args.samples, num_scales=num_scales, up=getattr(args, "up", "y"),
    )


def cmd_render(args: argparse.Namespace) -> int:
    if args.style in ("normals", "curvature"):
        if args.backend != "torch":
            raise ParameterError(f"--style {args.style} is a G-buffer view; it has no ONNX backend")
        image = pipeline.visualize(_gbuffer_for(args, None), args.style, args.background)
    else:
        num_scales = None
        if args.style == "exaggerated":
            from .geometry.smoothing import DEFAULT_NUM_SCALES

            num_scales = args.scales if args.scales is not None else DEFAULT_NUM_SCALES
        gb = _gbuffer_for(args, num_scales)
        source = "gbuffer"
        if args.style == "exaggerated" and "smoothed_normals" not in gb.extras:
            source = "image"  # a saved G-buffer without smoothed normals
        scale = args.scale
        if scale is None and (args.mesh or args.gbuffer or getattr(args, "normal_map", None) or getattr(args, "depth", None)):
            # Real meshes vary widely in detail: fit L0 to this view (once, not per frame).
            from .relief import DEFAULT_SIGMA, auto_scale

            scale = auto_scale(gb.normal, gb.mask, args.sigma or DEFAULT_SIGMA)
        shader = pipeline.build_shader(
            args.style, arm=args.arm, sigma=args.sigma, scale=scale, light=_light(args),
            background=args.background, toon=args.toon, contrast=args.contrast, num_scales=num_scales,
            temperature=args.temperature, source=source,
        )
        if args.backend == "onnxruntime":
            from .onnx import OnnxShader, export_onnx

            with tempfile.TemporaryDirectory() as tmp:
                path = export_onnx(shader, Path(tmp) / f"{args.style}.onnx")
                image = OnnxShader(path)(gb)
        else:
            with torch.no_grad():
                image = shader(gb)
    out = save_image(image[:1], args.output)
    print(out.resolve())
    return 0


def cmd_arm(args: argparse.Namespace) -> int:
    from .arm import ARM, PRESETS

    if args.preset not in PRESETS:
        raise ParameterError(f"preset: expected one of {', '.join(PRESETS)}, got {args.preset!r}")
    out = ARM.preset(args.preset, size=args.size).save(args.output)
    print(Path(out).resolve())
    return 0


def cmd_gbuffer(args: argparse.Namespace) -> int:
    gb = _gbuffer_for(args, args.scales)
    out = save_gbuffer(gb, args.output)
    print(out.resolve())
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from .onnx import export_onnx

    styles = pipeline.SHADING_STYLES if not args.styles else tuple(s.strip() for s in args.styles.split(","))
    out = Path(args.output)
    for style in styles:
        shader = pipeline.build_shader(style)
        path = export_onnx(shader, out / f"{style}.onnx", opset=args.opset,
                           arm_input=args.arm_input and style != "lambert", light_input=args.light_input
                           and style not in ("cel", "descriptor"))
        print(path.resolve())
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    import kornia

    import torch_arelief

    print(f"torch_arelief {torch_arelief.__version__}")
    print(f"torch {torch.__version__} (threads: {torch.get_num_threads()}, cuda: {torch.cuda.is_available()})")
    print(f"kornia {kornia.__version__}")
    try:
        from .render.context import create_context

        ctx = create_context()
        print(f"OpenGL: {ctx.info['GL_RENDERER']} ({ctx.info['GL_VERSION']})")
        ctx.release()
    except Exception as exc:  # noqa: BLE001 - info reports, it does not fail
        print(f"OpenGL: unavailable ({exc})", file=sys.stderr)
    return 0
