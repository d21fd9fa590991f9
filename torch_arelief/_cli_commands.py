"""The work behind each ``arelief`` sub-command (imported only when one runs)."""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import kornia
import numpy as np
import torch

from . import defaults, pipeline
from ._version import __version__
from .arm import ARM, PRESETS
from .checks import (
    MAX_NUM_SCALES,
    check_image_pixels,
    check_int,
    check_output_path,
    check_positive,
    check_samples,
    check_sigma_for_image,
)
from .errors import ParameterError
from .gbuffer import GBuffer
from .geometry.mesh import load_mesh, renderable
from .geometry.smoothing import DEFAULT_NUM_SCALES
from .image import Intrinsics
from .image.io import PASS_KINDS, read_camera
from .imageio import save_image
from .onnx import OnnxShader, check_opset, export_onnx
from .progress import Progress
from .relief import DEFAULT_SIGMA, auto_scale
from .render.camera import Light
from .render.context import create_context
from .styles.registry import STYLES
from .styles.xtoon import TOON_PRESETS, load_toon


def _light(args: argparse.Namespace) -> Any:
    if args.light is None:
        return None

    return Light.from_angles(*args.light)


def _view_matrix(text: str | None) -> Any:
    if text is None:
        return None
    if Path(text).is_file():
        if Path(text).stat().st_size > 1 << 20:  # 16 numbers take a few hundred bytes
            raise ParameterError(
                f"--view-matrix: {text}: expected a small file of 16 numbers, got {Path(text).stat().st_size} bytes"
            )
        try:
            if text.lower().endswith(".npy"):
                a = np.load(text, allow_pickle=False)  # an object array would run a pickle: refused
            else:
                a = np.loadtxt(text, dtype=np.float64, ndmin=1, encoding="utf-8")
        except (ValueError, OSError, UnicodeDecodeError, EOFError) as exc:
            raise ParameterError(
                f"--view-matrix: {text}: expected a .npy array or a text file of 16 numbers "
                f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
            ) from None
        if not isinstance(a, np.ndarray) or a.dtype.kind not in "iuf":
            got = type(a).__name__ if not isinstance(a, np.ndarray) else f"an array of dtype {a.dtype}"
            raise ParameterError(f"--view-matrix: {text}: expected 16 numbers (4x4), got {got}")
        vals = [float(v) for v in np.asarray(a, dtype=np.float64).reshape(-1)]
    else:
        try:
            vals = [float(v) for v in text.replace(",", " ").split()]
        except ValueError:
            raise ParameterError(f"--view-matrix: expected a .npy file or 16 numbers, got {text!r}") from None
    if len(vals) != 16:
        raise ParameterError(f"--view-matrix: expected 16 numbers (4x4, row-major), got {len(vals)}")
    if not all(np.isfinite(vals)):
        raise ParameterError(f"--view-matrix: expected 16 finite numbers, got {vals}")
    return np.asarray(vals).reshape(4, 4)


def _passes(specs: list[str] | None) -> dict[str, str] | None:
    """``--pass [KIND=]NAME`` (repeatable) -> ``{"normal": ..., "depth": ..., "alpha": ...}``."""
    if not specs:
        return None
    out: dict[str, str] = {}
    for spec in specs:
        kind, sep, name = spec.partition("=")
        if not sep:
            kind, name = "normal", spec
        if kind not in PASS_KINDS or not name:
            raise ParameterError(
                f"--pass: expected NAME or KIND=NAME with KIND one of {', '.join(PASS_KINDS)}, got {spec!r}"
            )
        if kind in out:
            raise ParameterError(f"--pass: the {kind} pass given twice ({out[kind]!r} and {name!r})")
        out[kind] = name
    return out


def _gbuffer_from_images(args: argparse.Namespace) -> GBuffer:
    """``--normal-map`` / ``--depth``: a G-buffer from image files (no mesh, no GL)."""

    if args.mesh or args.gbuffer:
        raise ParameterError("--normal-map/--depth replace the mesh: give either a mesh (or --gbuffer) or image files")
    view, fov = _view_matrix(args.view_matrix), args.fov
    if getattr(args, "camera", None):
        if args.view_matrix is not None:
            raise ParameterError("--camera gives the view matrix: give --camera or --view-matrix, not both")
        cam = read_camera(args.camera)
        view = cam["view_matrix"]
        if fov is None and not args.ortho:
            if cam["fov"] is None:
                args.ortho = True
            fov = cam["fov"]
    if args.ortho:
        camera = Intrinsics.orthographic()
    else:
        camera = Intrinsics.perspective(defaults.FOV if fov is None else fov)
    return GBuffer.from_images(
        args.normal_map,
        args.depth,
        args.mask,
        camera,
        normal_space=args.normal_space,
        view_matrix=view,
        convention=args.convention,
        sigma=args.normal_sigma,
        normalize=args.normalize,
        origin=getattr(args, "origin", "top"),
        far=getattr(args, "far", defaults.FAR_DEPTH),
        passes=_passes(getattr(args, "passes", None)),
        facing_check=not getattr(args, "no_facing_check", False),
        messages="cli",
    )


def _mesh_in_range(path: Any, rescale: bool) -> Any:
    """The mesh to rasterise (:func:`~torch_arelief.geometry.mesh.renderable`), or ``None`` for the built-in scene."""
    return None if path is None else renderable(load_mesh(path), rescale=rescale)


def _gbuffer_for(
    args: argparse.Namespace, num_scales: int | None, *, rescale: bool = True, progress: Progress | None = None
) -> GBuffer:
    progress = progress or Progress()
    if getattr(args, "normal_map", None) or getattr(args, "depth", None):
        with progress.step("loading the images"):
            return _gbuffer_from_images(args)
    if getattr(args, "gbuffer", None):
        with progress.step(f"loading {args.gbuffer}"):
            return GBuffer.load(args.gbuffer)
    with progress.step(f"loading {args.mesh}"):
        mesh = _mesh_in_range(args.mesh, rescale)
    return pipeline.rasterize(
        mesh,
        args.size,
        yaw=args.yaw,
        pitch=args.pitch,
        projection=args.projection,
        samples=args.samples,
        num_scales=num_scales,
        up=getattr(args, "up", "y"),
        zoom=getattr(args, "zoom", 1.0),
        refine=getattr(args, "refine", True),
        progress=progress,
        name=args.mesh,
    )


def _check_render_args(args: argparse.Namespace) -> None:
    """Every bound of ``arelief render`` / ``gbuffer`` checked before any mesh is read or rasterised."""
    ss = check_samples(args.samples, "--samples")
    h, w = args.size
    check_image_pixels(h, w, "--size", supersampling=ss)
    if getattr(args, "scales", None) is not None:
        check_int(args.scales, "--scales (num_scales)", 0, MAX_NUM_SCALES)
    if getattr(args, "sigma", None) is not None:
        sigma = check_positive(args.sigma, "--sigma")
        if not getattr(args, "gbuffer", None):
            check_sigma_for_image(sigma, h, w, "--sigma")
    if getattr(args, "scale", None) is not None:
        check_positive(args.scale, "--scale")
    for name in ("yaw", "pitch"):
        v = getattr(args, name, None)
        if v is not None and not np.isfinite(v):
            raise ParameterError(f"--{name}: expected a finite angle in degrees, got {v}")
    if getattr(args, "light", None) is not None and not all(np.isfinite(args.light)):
        raise ParameterError(f"--light: expected finite angles AZ,EL in degrees, got {args.light}")


def _toon(spec: Any) -> Any:
    """``--toon``: a preset name, or an image file (read through the size-checked image reader)."""
    if spec is None or spec in TOON_PRESETS:
        return spec
    p = Path(spec)
    if p.suffix or p.exists():
        return load_toon(p)
    raise ParameterError(f"--toon: expected one of {', '.join(TOON_PRESETS)} or an image file, got {spec!r}")


def cmd_render(args: argparse.Namespace) -> int:
    check_output_path(args.output, (".png",), "-o/--output")
    _check_render_args(args)
    args.toon = _toon(getattr(args, "toon", None))
    spec = STYLES.get(args.style)  # None: a G-buffer view (pipeline.VIEWS)
    if spec is not None:
        # Build the shader once up front so a bad --arm, --toon, --contrast, ... fails before rasterising.
        pipeline.build_shader(
            args.style,
            arm=args.arm,
            sigma=args.sigma,
            scale=args.scale,
            light=_light(args),
            background=args.background,
            toon=args.toon,
            contrast=args.contrast,
            num_scales=args.scales,
            temperature=args.temperature,
            outline=args.outline,
        )
    if spec is None:
        if args.runtime != "torch":
            raise ParameterError(f"--style {args.style} is a G-buffer view; it has no ONNX runtime (--runtime torch)")
        image = pipeline.visualize(_gbuffer_for(args, None), args.style, args.background)
    else:
        smoothed = "smoothed_normals" in spec.reads
        num_scales = (args.scales if args.scales is not None else DEFAULT_NUM_SCALES) if smoothed else None
        progress = Progress()
        gb = _gbuffer_for(args, num_scales, progress=progress)
        source = "gbuffer"
        if smoothed and "smoothed_normals" not in gb.extras:
            source = "image"  # a saved G-buffer without smoothed normals
        scale = args.scale
        if scale is None and (
            args.mesh or args.gbuffer or getattr(args, "normal_map", None) or getattr(args, "depth", None)
        ):
            # Real meshes vary widely in detail: fit L0 to this view (once, not per frame).

            scale = auto_scale(gb.normal, gb.mask, args.sigma or DEFAULT_SIGMA)
        shader = pipeline.build_shader(
            args.style,
            arm=args.arm,
            sigma=args.sigma,
            scale=scale,
            light=_light(args),
            background=args.background,
            toon=args.toon,
            contrast=args.contrast,
            num_scales=num_scales,
            temperature=args.temperature,
            source=source,
            outline=args.outline,
        )
        with progress.step(f"shading ({args.style})"):
            if args.runtime == "onnxruntime":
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

    if args.preset not in PRESETS:
        raise ParameterError(f"preset: expected one of {', '.join(PRESETS)}, got {args.preset!r}")
    check_output_path(args.output, (".png",), "-o/--output")
    out = ARM.preset(args.preset, size=args.size).save(args.output)
    print(Path(out).resolve())
    return 0


def cmd_gbuffer(args: argparse.Namespace) -> int:
    check_output_path(args.output, (".npz",), "-o/--output")
    _check_render_args(args)
    gb = _gbuffer_for(args, args.scales, rescale=False)
    out = gb.save(args.output)
    print(out.resolve())
    return 0


def cmd_export(args: argparse.Namespace) -> int:

    check_opset(args.opset)
    styles = tuple(STYLES) if not args.styles else tuple(s.strip() for s in args.styles.split(","))
    unknown = [s for s in styles if s not in STYLES]
    if unknown or not styles:
        raise ParameterError(f"--styles: expected a comma-separated subset of {', '.join(STYLES)}, got {args.styles!r}")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"-o/--output: {out} is a file; expected a folder for the .onnx files")
    for style in styles:
        shader = pipeline.build_shader(style)
        spec = STYLES[style]
        path = export_onnx(
            shader,
            out / f"{style}.onnx",
            opset=args.opset,
            arm_input=args.arm_input and spec.arm is not None,
            light_input=args.light_input and spec.light,
        )
        print(path.resolve())
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    print(f"torch_arelief {__version__}")
    print(f"torch {torch.__version__} (threads: {torch.get_num_threads()}, cuda: {torch.cuda.is_available()})")
    print(f"kornia {kornia.__version__}")
    try:
        ctx = create_context()
        print(f"OpenGL: {ctx.info['GL_RENDERER']} ({ctx.info['GL_VERSION']})")
        ctx.release()
    except Exception as exc:  # noqa: BLE001 - info reports, it does not fail
        print(f"OpenGL: unavailable ({exc})", file=sys.stderr)
    return 0
