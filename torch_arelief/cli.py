"""The ``arelief`` command line.

Examples::

    arelief render -o demo.png                      # the built-in scene, cel-shaded
    arelief render bunny.obj --style xtoon --size 800x600 --yaw 30 -o bunny.png
    arelief render --style descriptor --arm colorcode -o descriptor.png
    arelief arm convexity -o arm.png                # write an ARM to edit in any paint program
    arelief gbuffer bunny.obj -o bunny.npz          # rasterise once, shade anywhere (no GL needed)
    arelief render --gbuffer bunny.npz --runtime onnxruntime -o bunny.png
    arelief export -o models/                       # one .onnx per style
    arelief batch meshes/ -o out/ --views 4         # a dataset: meshes x views x styles, resumable
    arelief fit-arm bunny.npz --target painted.png -o arm.png   # recover an ARM from a picture
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import Any

from . import _cli_commands, defaults
from .cli_types import (
    LIGHT_HELP,
    OUTLINE_HELP,
    PITCH_HELP,
    REFINE_HELP,
    SAMPLES_HELP,
    YAW_HELP,
    ZOOM_HELP,
    background_type,
    floats,
    image_size,
    outline_type,
    refine_type,
    up_axis,
    zoom_type,
)
from .errors import AReliefError
from .styles.registry import style_names

__all__ = ["main", "build_parser"]

# Subcommands that live in their own subpackages. Each module defines
# ``add_parser(subparsers)`` (cheap: no heavy import at module level) and
# ``run(args) -> int``; add one line here to plug a new command in.
COMMAND_MODULES: tuple[str, ...] = (".studio.cli", ".batch.cli", ".animation.cli", ".train.cli")

#: ``render --style``: the registry's styles, then the G-buffer views (``pipeline.VIEWS``).
STYLES = style_names() + ("normals", "curvature")


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (exit 2), like the library's own errors, instead of the whole usage."""

    def error(self, message: str) -> Any:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="arelief",
        description="Shading with Apparent Relief: render meshes with shape-revealing styles.",
        epilog="Run 'arelief COMMAND --help' for the options of each command.",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    r = sub.add_parser(
        "render",
        help="render a mesh (default: the built-in scene) in a style",
        description="Rasterise a mesh (or load a saved G-buffer) and shade it. Without MESH the "
        "procedural built-in scene is drawn (caps, cups, saddles, ridges, valleys, a plane).",
    )
    r.add_argument("mesh", nargs="?", help="mesh file (OBJ, PLY, STL, OFF, GLB, ...); default: built-in scene")
    r.add_argument("-o", "--output", default="arelief.png", help="output PNG (default: %(default)s)")
    r.add_argument(
        "--size",
        type=image_size,
        default=defaults.SIZE,
        metavar="WxH",
        help=f"image size (default: {defaults.SIZE[1]}x{defaults.SIZE[0]})",
    )
    r.add_argument("--style", choices=STYLES, default=defaults.STYLE, help="shading style (default: %(default)s)")
    r.add_argument(
        "--arm",
        default=None,
        metavar="PRESET|FILE.png",
        help="Apparent Relief Map: a preset name (see 'arelief arm --help') or a PNG",
    )
    r.add_argument(
        "--sigma", type=float, default=None, help=f"curvedness filter scale in pixels (default: {defaults.SIGMA:g})"
    )
    r.add_argument(
        "--scale",
        type=float,
        default=None,
        help=f"curvedness normalisation L0 (default: {defaults.SCALE:g} for the built-in scene; for a mesh "
        "or G-buffer file, twice the median curvedness of the view)",
    )
    r.add_argument("--yaw", type=float, default=None, help=YAW_HELP)
    r.add_argument("--pitch", type=float, default=None, help=PITCH_HELP)
    r.add_argument("--zoom", type=zoom_type, default=defaults.ZOOM, help=ZOOM_HELP)
    r.add_argument("--outline", type=outline_type, default=None, metavar="WIDTH|none", help=OUTLINE_HELP)
    r.add_argument(
        "--up",
        type=up_axis,
        default="y",
        metavar="AXIS",
        help="the mesh's up axis: x, y, z, -x, -y or -z, a negative one written --up=-z "
        "(default: y; z for Z-up scans and CAD files, whose front view then looks from -Y)",
    )
    r.add_argument("--projection", choices=("perspective", "orthographic"), default="perspective")
    r.add_argument("--samples", type=int, default=defaults.SAMPLES, help=SAMPLES_HELP)
    r.add_argument("--refine", type=refine_type, default=True, metavar="auto|none|N", help=REFINE_HELP)
    r.add_argument(
        "--light",
        type=floats(2),
        default=None,
        metavar="AZ,EL",
        help=f"light azimuth and elevation in degrees, camera space (default: {LIGHT_HELP})",
    )
    r.add_argument(
        "--background",
        type=background_type,
        default=defaults.BACKGROUND,
        metavar="GREY|R,G,B|none",
        help="background colour, or 'none' for RGBA (default: %(default)s, white)",
    )
    r.add_argument("--toon", default=None, metavar="NAME|FILE.png", help="X-Toon texture (xtoon style)")
    r.add_argument("--contrast", type=float, default=None, help="exaggerated shading contrast a")
    r.add_argument("--scales", type=int, default=None, help="exaggerated shading number of scales b")
    r.add_argument(
        "--temperature",
        type=float,
        default=None,
        help="counter-shading soft threshold temperature (default: hard threshold)",
    )
    r.add_argument(
        "--gbuffer",
        default=None,
        metavar="FILE.npz",
        help="shade a G-buffer saved by 'arelief gbuffer' instead of rasterising",
    )
    r.add_argument(
        "--runtime",
        choices=("torch", "onnxruntime"),
        default="torch",
        help="run the shading in torch or through an exported ONNX graph in onnxruntime",
    )
    # Without a mesh: another renderer's (or a network's) passes; D from the normal image.
    im = r.add_argument_group("from images (no mesh; D from image-space curvatures)")
    im.add_argument(
        "--normal-map",
        default=None,
        metavar="FILE",
        help="normal map (.png 8/16-bit, .exr, .npy/.npz) to shade instead of a mesh",
    )
    im.add_argument(
        "--depth",
        "--depth-map",
        dest="depth",
        default=None,
        metavar="FILE",
        help="depth map (distance along the view axis; finds occlusions; alone: normals from depth; "
        "default: the depth pass of a multilayer --normal-map EXR)",
    )
    im.add_argument(
        "--mask",
        default=None,
        metavar="FILE",
        help="coverage mask (default: the alpha of the normal map or of its EXR's Combined pass, else valid normals)",
    )
    im.add_argument(
        "--pass",
        dest="passes",
        action="append",
        default=None,
        metavar="[KIND=]NAME",
        help="the EXR pass to read: NAME (the normal pass, e.g. ViewLayer.Normal), depth=NAME or "
        "alpha=NAME (a channel, e.g. ViewLayer.Combined.A); repeatable (default: the usual names: "
        "Normal/N, Depth/Z, Combined.A)",
    )
    im.add_argument(
        "--normal-space",
        choices=("camera", "world"),
        default="camera",
        help="frame of the normal map (world needs --view-matrix or --camera; Blender's Normal pass is "
        "world; default: %(default)s)",
    )
    im.add_argument(
        "--view-matrix",
        default=None,
        metavar="FILE.npy|16 NUMBERS",
        help="world -> camera 4x4 matrix (row-major) for --normal-space world (Blender: "
        "camera.matrix_world.inverted())",
    )
    im.add_argument(
        "--camera",
        default=None,
        metavar="FILE.json",
        help="the renderer's camera: JSON with eye, target, up and fov (vertical, degrees), or "
        "view_matrix (16 numbers, world -> camera) and fov; gives --view-matrix and --fov",
    )
    im.add_argument(
        "--origin",
        choices=("top", "bottom"),
        default="top",
        help="where row 0 of the maps is: bottom for an OpenGL read-back (default: %(default)s)",
    )
    im.add_argument(
        "--far",
        type=float,
        default=defaults.FAR_DEPTH,
        metavar="DEPTH",
        help="depths at or beyond this, or not finite, are background (default: %(default)g; Blender writes 1e10)",
    )
    im.add_argument(
        "--no-facing-check",
        action="store_true",
        help="accept a camera-space normal map although much of it faces away from the camera",
    )
    im.add_argument(
        "--convention",
        choices=("gl", "dx"),
        default="gl",
        help="normal-map green channel: gl = +Y up, dx = +Y down (default: %(default)s)",
    )
    proj = im.add_mutually_exclusive_group()
    proj.add_argument(
        "--fov",
        type=float,
        default=None,
        metavar="DEG",
        help="perspective vertical field of view of the image (default: 40, the library's camera)",
    )
    proj.add_argument("--ortho", action="store_true", help="the image is an orthographic view")
    im.add_argument(
        "--normal-sigma",
        type=float,
        default=None,
        metavar="PX",
        help="pre-smooth the normals before curvature (noisy or 8-bit maps, e.g. 1.5)",
    )
    im.add_argument("--normalize", action="store_true", help="renormalise normals that are not unit length")

    a = sub.add_parser(
        "arm",
        help="write an Apparent Relief Map preset as PNG",
        description="Write an ARM preset as a PNG (k1 to the right, k2 up, as the paper's "
        "Fig. 1a) to edit in any paint program and pass back with --arm.",
    )
    a.add_argument("preset", help="preset name")
    a.add_argument("-o", "--output", required=True, help="output PNG")
    a.add_argument("--size", type=int, default=256, help="ARM resolution (default: %(default)s)")

    g = sub.add_parser("gbuffer", help="rasterise a mesh to a G-buffer .npz (for ONNX inference without GL)")
    g.add_argument("mesh", nargs="?", help="mesh file; default: the built-in scene")
    g.add_argument("-o", "--output", required=True, help="output .npz")
    g.add_argument(
        "--size",
        type=image_size,
        default=defaults.SIZE,
        metavar="WxH",
        help=f"image size (default: {defaults.SIZE[1]}x{defaults.SIZE[0]})",
    )
    g.add_argument("--yaw", type=float, default=None, help=YAW_HELP)
    g.add_argument("--pitch", type=float, default=None, help=PITCH_HELP)
    g.add_argument("--zoom", type=zoom_type, default=defaults.ZOOM, help=ZOOM_HELP)
    g.add_argument("--up", type=up_axis, default="y", metavar="AXIS", help="the mesh's up axis (as for render)")
    g.add_argument("--projection", choices=("perspective", "orthographic"), default="perspective")
    g.add_argument("--samples", type=int, default=defaults.SAMPLES, help=SAMPLES_HELP)
    g.add_argument("--refine", type=refine_type, default=True, metavar="auto|none|N", help=REFINE_HELP)
    g.add_argument(
        "--scales", type=int, default=None, help="also rasterise multi-scale smoothed normals (for exaggerated shading)"
    )

    e = sub.add_parser("export", help="export every style to ONNX, one .onnx per style")
    e.add_argument("-o", "--output", required=True, help="output folder")
    e.add_argument("--opset", type=int, default=18, help="ONNX opset (default: %(default)s)")
    e.add_argument("--arm-input", action="store_true", help="keep the ARM a graph input (no re-export after painting)")
    e.add_argument("--light-input", action="store_true", help="keep the light direction a graph input")
    e.add_argument(
        "--styles", default=None, help=f"comma-separated subset of styles (default: all: {','.join(style_names())})"
    )

    sub.add_parser("info", help="print versions and the OpenGL renderer")

    for name in COMMAND_MODULES:
        module = importlib.import_module(name, __package__)
        module.add_parser(sub).set_defaults(_module=module.__name__)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        if getattr(args, "_module", None):
            return int(importlib.import_module(args._module).run(args) or 0)
        return int(getattr(_cli_commands, f"cmd_{args.command}")(args) or 0)
    except AReliefError as exc:
        print(f"arelief {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:  # the limits should make this unreachable; still one line, not a traceback
        print(f"arelief {args.command}: error: out of memory (try a smaller --size or --samples)", file=sys.stderr)
        return 2
    except OSError as exc:  # unwritable output, full disk, ...: a user's problem, not a traceback
        name = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"arelief {args.command}: error: {name}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # pragma: no cover
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
