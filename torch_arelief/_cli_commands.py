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
from .checks import (
    MAX_IMAGE_PIXELS, MAX_NUM_SCALES, check_image_pixels, check_input_file, check_int, check_output_path,
    check_positive, check_sigma_for_image, clean_pixels,
)
from .errors import MeshError, ParameterError
from .gbuffer import GBuffer
from .geometry.mesh import Mesh, load_mesh
from .imageio import save_image
from .styles.xtoon import TOON_PRESETS, load_toon

# Most bytes a G-buffer file may unpack to (its arrays' total): a small .npz must not
# inflate into many GB before anything is checked.
MAX_GBUFFER_BYTES = 2 * 1024**3

_GB_FIELDS = ("normal", "convexity", "depth", "position", "mask")

#: Bounding-box diagonals the rasteriser resolves as they are (float32 GL buffers and
#: depth): below (1e-6 renders a handful of pixels) or above, a render is made of the
#: mesh rescaled to a unit diagonal, which its shading does not depend on (D is
#: scale-free, curvedness is measured on screen); a G-buffer, whose depth and
#: positions are in mesh units, is refused instead.
RENDER_DIAGONAL = (1e-5, 1e12)


def save_gbuffer(gb: GBuffer, path: str | Path) -> Path:
    """Write a G-buffer to ``.npz`` (float32 arrays named like the fields; extras prefixed ``extra_``)."""
    path = check_output_path(path, (".npz",), "output")
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f: getattr(gb, f).detach().cpu().float().numpy() for f in _GB_FIELDS}
    arrays.update({f"extra_{k}": v.detach().cpu().float().numpy() for k, v in gb.extras.items()})
    np.savez_compressed(path, **arrays)
    return path


def load_gbuffer(path: str | Path) -> GBuffer:
    """Read a G-buffer written by :func:`save_gbuffer` (``arelief gbuffer``)."""
    path = check_input_file(path, "G-buffer file (.npz)", ParameterError)
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001
        raise ParameterError(f"{path}: not a readable .npz G-buffer ({type(exc).__name__}: {exc})") from None
    if not hasattr(data, "files"):  # a bare .npy
        raise ParameterError(f"{path}: not a G-buffer: expected an .npz archive of named arrays, got one array")
    missing = [f for f in ("normal", "mask") if f not in data]
    if missing:
        raise ParameterError(f"{path}: not a G-buffer: missing arrays {missing} (has {sorted(data.files)})")
    total = sum(i.file_size for i in data.zip.infolist())
    if total > MAX_GBUFFER_BYTES:
        raise ParameterError(f"{path}: expected at most {MAX_GBUFFER_BYTES} bytes of arrays, the file unpacks to {total}")
    try:
        arrays = {k: data[k] for k in data.files}
    except Exception as exc:  # noqa: BLE001 - a corrupt member, an object array, ...
        raise ParameterError(f"{path}: not a readable .npz G-buffer ({type(exc).__name__}: {exc})") from None
    for k, a in arrays.items():
        if a.dtype.kind != "f":
            raise ParameterError(f"{path}: array {k!r}: expected floating-point values, got dtype {a.dtype}")
    t = {k: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)) for k, a in arrays.items()}
    extras = {k[len("extra_"):]: v for k, v in t.items() if k.startswith("extra_")}
    try:
        gb = GBuffer.from_tensors(
            t["normal"], convexity=t.get("convexity"), mask=t.get("mask"), depth=t.get("depth"),
            position=t.get("position"), **extras,
        )
    except ParameterError:
        raise
    except Exception as exc:  # typed errors from the checks; name the file in front of them
        from .errors import AReliefError

        if isinstance(exc, AReliefError):
            raise type(exc)(f"{path}: {exc}") from None
        raise
    h, w = gb.size
    check_image_pixels(h, w, f"{path}: size")
    # A G-buffer with no usable pixel would shade to a uniform background: say so instead.
    normal, mask = clean_pixels(gb.normal, gb.mask)
    if not bool((mask > 0).any()):
        bad = int((~torch.isfinite(gb.normal)).any(dim=1).sum())
        why = f" ({bad} pixels have NaN/inf normals, which count as background)" if bad else ""
        raise ParameterError(f"{path}: the G-buffer has no foreground pixel (mask > 0 with a finite normal){why}")
    return gb


def _light(args: argparse.Namespace) -> Any:
    if args.light is None:
        return None
    from .render.camera import Light

    return Light.from_angles(*args.light)


def _view_matrix(text: str | None) -> Any:
    if text is None:
        return None
    if Path(text).is_file():
        if Path(text).stat().st_size > 1 << 20:  # 16 numbers take a few hundred bytes
            raise ParameterError(f"--view-matrix: {text}: expected a small file of 16 numbers, got "
                                 f"{Path(text).stat().st_size} bytes")
        try:
            if text.lower().endswith(".npy"):
                a = np.load(text, allow_pickle=False)  # an object array would run a pickle: refused
            else:
                a = np.loadtxt(text, dtype=np.float64, ndmin=1, encoding="utf-8")
        except (ValueError, OSError, UnicodeDecodeError, EOFError) as exc:
            raise ParameterError(f"--view-matrix: {text}: expected a .npy array or a text file of 16 numbers "
                                 f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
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


def _mesh_in_range(path: Any, rescale: bool) -> Any:
    """The mesh to rasterise: as loaded, rescaled to a unit diagonal, or a MeshError (see RENDER_DIAGONAL)."""
    if path is None:
        return None
    mesh = load_mesh(path)
    lo, hi = RENDER_DIAGONAL
    d = mesh.diagonal
    if lo <= d <= hi:
        return mesh
    if not rescale:
        raise MeshError(
            f"{path}: expected a mesh whose bounding-box diagonal is in [{lo:g}, {hi:g}] mesh units, got {d:.3g}: "
            "its G-buffer (depth, positions, in mesh units) cannot be rasterised precisely; rescale the mesh"
        )
    rescaled = Mesh((mesh.vertices - mesh.center) / d, mesh.faces, name=mesh.name)
    rescaled.repairs = getattr(mesh, "repairs", {})
    return rescaled


def _gbuffer_for(args: argparse.Namespace, num_scales: int | None, *, rescale: bool = True) -> GBuffer:
    if getattr(args, "normal_map", None) or getattr(args, "depth", None):
        return _gbuffer_from_images(args)
    if getattr(args, "gbuffer", None):
        return load_gbuffer(args.gbuffer)
    return pipeline.rasterize(
        _mesh_in_range(args.mesh, rescale), args.size, yaw=args.yaw, pitch=args.pitch, projection=args.projection,
        samples=args.samples, num_scales=num_scales, up=getattr(args, "up", "y"),
    )


def _check_render_args(args: argparse.Namespace) -> None:
    """Every bound of ``arelief render`` / ``gbuffer`` checked before any mesh is read or rasterised."""
    samples = check_int(args.samples, "--samples", 0)
    ss = max(1, int(round(samples ** 0.5)))
    if samples > 1 and (ss * ss != samples or ss > 8):
        raise ParameterError(f"--samples: expected 1 (off) or a square number of sub-samples per pixel "
                             f"(4, 9, ..., 64), got {samples}")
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
    if args.style not in ("normals", "curvature"):
        # Build the shader once up front so a bad --arm, --toon, --contrast, ... fails before rasterising.
        pipeline.build_shader(
            args.style, arm=args.arm, sigma=args.sigma, scale=args.scale, light=_light(args),
            background=args.background, toon=args.toon, contrast=args.contrast,
            num_scales=args.scales, temperature=args.temperature,
        )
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
    check_output_path(args.output, (".png",), "-o/--output")
    out = ARM.preset(args.preset, size=args.size).save(args.output)
    print(Path(out).resolve())
    return 0


def cmd_gbuffer(args: argparse.Namespace) -> int:
    check_output_path(args.output, (".npz",), "-o/--output")
    _check_render_args(args)
    gb = _gbuffer_for(args, args.scales, rescale=False)
    out = save_gbuffer(gb, args.output)
    print(out.resolve())
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from .onnx import check_opset, export_onnx

    check_opset(args.opset)
    styles = pipeline.SHADING_STYLES if not args.styles else tuple(s.strip() for s in args.styles.split(","))
    unknown = [s for s in styles if s not in pipeline.SHADING_STYLES]
    if unknown or not styles:
        raise ParameterError(f"--styles: expected a comma-separated subset of {', '.join(pipeline.SHADING_STYLES)}, "
                             f"got {args.styles!r}")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"-o/--output: {out} is a file; expected a folder for the .onnx files")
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
