"""``arelief animate``: render a turntable, a zoom or a blend-shape animation to MP4, GIF or PNG frames."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .. import defaults
from ..checks import check_device, check_int, check_positive, check_samples
from ..cli_types import (
    LIGHT_HELP,
    OUTLINE_HELP,
    PITCH_HELP,
    SAMPLES_HELP,
    background_type,
    floats,
    image_size,
    outline_type,
)
from ..errors import ParameterError
from ..geometry.mesh import load_mesh
from ..render.camera import Light
from ..styles.registry import style_names
from .render import DEFAULT_PITCH, Animator, turntable_cameras, zoom_cameras
from .sequence import MeshSequence, keyframe_weights
from .video import VideoWriter, check_output

__all__ = ["add_parser", "run", "parse_blend", "parse_zoom"]


def parse_blend(text: str) -> list[list[float]]:
    """``W0:W1:...`` keyframes, each ``w1,w2,...`` (one weight per target mesh)."""
    try:
        keys = [[float(v) for v in part.split(",")] for part in text.split(":") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected keyframes W0:W1:... of comma-separated weights such as 0,0:1,0:0,1, got {text!r}"
        ) from None
    if not keys:
        raise argparse.ArgumentTypeError(f"expected at least one keyframe, got {text!r}")
    if len({len(k) for k in keys}) != 1:
        raise argparse.ArgumentTypeError(f"every keyframe needs the same number of weights, got {text!r}")
    return keys


def parse_zoom(text: str) -> tuple[float, float]:
    """``FROM:TO`` distance factors (1 = the fitted view)."""
    try:
        a, b = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected FROM:TO distance factors such as 1:0.5, got {text!r}") from None
    if not (a > 0 and b > 0):
        raise argparse.ArgumentTypeError(f"expected positive distance factors, got {text!r}")
    return a, b


def add_parser(subparsers: Any) -> argparse.ArgumentParser:

    p = subparsers.add_parser(
        "animate",
        help="render an animation (turntable, zoom, blend shapes) to MP4, GIF or PNG frames",
        description=(
            "Render an animation of MESH with curvature recomputed per frame where the shape changes "
            "(libigl's 5-ring fit, vectorised, topology tables built once; a turntable or zoom of one mesh "
            "computes it once, with libigl as 'arelief render' does, unless --rings/--smoothing ask for another fit). Exactly one of --turntable, --zoom or --blend. "
            "With --blend, the first MESH is the base B0 and the others are blend shapes B1..BK with the "
            "same connectivity: V(w) = B0 + sum_k w_k (B_k - B0). "
            "The curvedness scale L0 is fitted once on the first frame and kept for the whole animation "
            "(re-fitting it per frame would rescale the descriptor every frame and bring back popping); "
            "pass --scale to set it yourself."
        ),
        epilog="examples:\n"
        "  arelief animate bunny.obj --turntable 360 --frames 72 -o bunny.mp4\n"
        "  arelief animate ogre/bs_rest.obj ogre/bs_smile.obj ogre/bs_angry.obj "
        "--blend 0,0:1,0:0,1:0,0 --frames 48 --style xtoon -o ogre.gif\n"
        "  arelief animate lucy.obj --zoom 1:0.4 --frames 60 -o frames/",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("mesh", nargs="+", help="mesh file(s); several only with --blend")
    motion = p.add_mutually_exclusive_group(required=True)
    motion.add_argument("--turntable", type=float, metavar="DEG", help="orbit the camera by DEG degrees in all")
    motion.add_argument(
        "--zoom",
        type=parse_zoom,
        metavar="FROM:TO",
        help="camera distance from FROM to TO times the fitted view's (geometric steps)",
    )
    motion.add_argument(
        "--blend",
        type=parse_blend,
        metavar="W0:W1:...",
        help="blend-shape keyframes, evenly spaced, each one comma-separated weight per target",
    )
    p.add_argument("--frames", type=int, required=True, help="number of frames")
    p.add_argument("--fps", type=float, default=24.0, help="frames per second (default: %(default)s)")
    p.add_argument(
        "--style", choices=style_names(), default=defaults.STYLE, help="shading style (default: %(default)s)"
    )
    p.add_argument(
        "-o",
        "--output",
        required=True,
        help="out.mp4, out.gif, or a folder ending in '/' for PNG frames (resumes: existing frames are kept)",
    )
    p.add_argument(
        "--size",
        type=image_size,
        default=defaults.SIZE,
        metavar="WxH",
        help=f"image size (default: {defaults.SIZE[1]}x{defaults.SIZE[0]})",
    )
    p.add_argument(
        "--yaw",
        type=float,
        default=None,
        help="start yaw in degrees (default: the default view of 'arelief render': 0, or 90 for a mesh "
        "deeper than wide)",
    )
    p.add_argument("--pitch", type=float, default=None, help=PITCH_HELP)
    p.add_argument("--samples", type=int, default=defaults.SAMPLES, help=SAMPLES_HELP)
    p.add_argument("--outline", type=outline_type, default=None, metavar="WIDTH|none", help=OUTLINE_HELP)
    p.add_argument("--arm", default=None, metavar="PRESET|FILE.png", help="Apparent Relief Map")
    p.add_argument(
        "--sigma", type=float, default=None, help=f"curvedness filter scale in pixels (default: {defaults.SIGMA:g})"
    )
    p.add_argument(
        "--scale",
        type=float,
        default=None,
        help="curvedness normalisation L0 (default: fitted on the first frame, then kept)",
    )
    p.add_argument(
        "--light",
        type=floats(2),
        default=None,
        metavar="AZ,EL",
        help=f"light azimuth, elevation in degrees (default: {LIGHT_HELP})",
    )
    p.add_argument(
        "--background",
        type=background_type,
        default=defaults.BACKGROUND,
        metavar="GREY|R,G,B",
        help="background colour (default: %(default)s, white)",
    )
    p.add_argument(
        "--rings",
        type=int,
        default=None,
        help="curvature fit rings (default 5, libigl's default radius; 1 for coarse meshes)",
    )
    p.add_argument("--smoothing", type=int, default=None, help="curvature tensor smoothing passes (default 0)")
    p.add_argument("--batch", type=int, default=4, help="frames per curvature / raster batch")
    p.add_argument("--device", default=None, help="where curvature runs (cpu, cuda)")
    p.add_argument(
        "--compile",
        action="store_true",
        help="run the per-frame curvature through the torch backend under torch.compile (for CUDA; "
        "on the CPU the default numba kernel is faster; a one-off compile of a minute or more)",
    )
    return p


def _sequence(args: argparse.Namespace) -> Any:

    if args.blend is not None:
        if len(args.mesh) < 2:
            raise ParameterError("--blend: needs a base mesh and at least one blend shape (two or more MESH files)")
        shapes = MeshSequence.from_files(args.mesh)
        k = len(args.mesh) - 1
        if len(args.blend[0]) != k:
            raise ParameterError(
                f"--blend: each keyframe needs {k} weight(s), one per blend shape "
                f"({', '.join(args.mesh[1:])}), got {len(args.blend[0])}"
            )
        w = keyframe_weights(args.blend, args.frames)
        return MeshSequence.from_blend(shapes.frames[0], list(shapes.frames[1:]), w, shapes.faces, name=shapes.name)
    if len(args.mesh) != 1:
        raise ParameterError(f"MESH: --turntable and --zoom take one mesh, got {len(args.mesh)} (several need --blend)")
    m = load_mesh(args.mesh[0])
    return MeshSequence(m.vertices[None], m.faces, name=args.mesh[0])


def run(args: argparse.Namespace) -> int:

    check_int(args.frames, "--frames", minimum=1)
    check_positive(args.fps, "--fps")
    check_samples(args.samples, "--samples")
    path, kind = check_output(args.output)  # before any work: a typed error, not a late crash
    if args.device is not None:
        dev = check_device(args.device, "--device")
        if dev.type != "cpu" and args.blend is None:
            # A static mesh's curvature is computed once, on the CPU (libigl / the quadric fit):
            # --device would be ignored, so it is refused rather than silently dropped.
            raise ParameterError(
                f"--device {args.device}: only a --blend sequence's per-frame curvature runs on "
                "a device; --turntable and --zoom compute it once on the CPU"
            )
    seq = _sequence(args)
    light = Light.from_angles(*args.light) if args.light is not None else None
    anim = Animator(
        args.style,
        args.size,
        arm=args.arm,
        sigma=args.sigma,
        scale=args.scale,
        light=light,
        background=args.background,
        samples=args.samples,
        rings=args.rings,
        outline=args.outline,
        smoothing=args.smoothing,
        batch=args.batch,
        device=args.device,
        compile=args.compile,
        static_method="quadric" if (args.rings or args.smoothing is not None) else "libigl",
    )
    pitch = DEFAULT_PITCH if args.pitch is None else args.pitch
    with anim:
        cam = anim.default_camera(seq, yaw=args.yaw, pitch=pitch)
        if args.turntable is not None:
            cams: Any = turntable_cameras(cam, args.turntable, args.frames)
        elif args.zoom is not None:
            cams = zoom_cameras(cam, args.zoom[0], args.zoom[1], args.frames)
        else:
            cams = cam
        writer = VideoWriter(path, fps=args.fps)
        skip = [i for i in range(args.frames) if kind == "frames" and writer.frame_path(i).exists()]
        from tqdm import tqdm

        bar = tqdm(
            total=args.frames,
            initial=len([i for i in skip if i != 0]),
            unit="frame",
            desc=f"animate {kind}",
            disable=not sys.stderr.isatty(),
        )
        with writer:
            for i, image in anim.frames(seq, cams, skip=skip):
                if kind == "frames" and i in skip:
                    continue  # frame 0 re-rendered only to fit L0
                writer.append(image, index=i)
                bar.update(1)
        bar.close()
        print(
            f"L0 = {anim.scale:.6g} (fitted on the first frame)" if args.scale is None else f"L0 = {anim.scale:.6g}",
            file=sys.stderr,
        )
    print(path.resolve())
    return 0
