"""``arelief fit-arm``: recover an ARM from pictures of meshes or saved G-buffers.

Examples::

    arelief gbuffer bunny.obj -o bunny.npz
    arelief fit-arm bunny.npz --target bunny_painted.png --style cel --steps 400 -o arm.png
    arelief fit-arm bunny.obj spot.obj --target a.png b.png --style xtoon -o arm.png --coverage cov.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import torch

from .. import defaults, pipeline
from ..checks import MAX_ARM_SIZE, check_int, check_output_path
from ..cli_types import LIGHT_HELP, PITCH_HELP
from ..errors import ParameterError
from ..gbuffer import GBuffer
from ..imageio import load_image, save_image
from ..render.camera import Light
from ..styles.registry import style_names
from .fit import fit_arm

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "fit-arm",
        help="fit an Apparent Relief Map to example pictures (inverse shading)",
        description="Find the ARM with which a style reproduces the given pictures. Each input is a "
        "mesh (rendered with the default view at the picture's size, or --yaw/--pitch) or a G-buffer "
        ".npz from 'arelief gbuffer'; the pictures are PNGs of the same size, in the same order.",
    )
    p.add_argument("inputs", nargs="+", metavar="MESH_OR_GBUFFER", help="mesh files or .npz G-buffers")
    p.add_argument("--target", nargs="+", required=True, metavar="PICTURE.png", help="one picture per input")
    p.add_argument("-o", "--output", required=True, help="output ARM PNG")
    p.add_argument(
        "--style",
        choices=style_names(fit=True),
        default=defaults.STYLE,
        help="style of the pictures (default: %(default)s)",
    )
    p.add_argument("--steps", type=int, default=400, help="optimisation steps (default %(default)s)")
    p.add_argument("--lr", type=float, default=0.2, help="Adam learning rate (default %(default)s)")
    p.add_argument("--arm-size", type=int, default=64, help="texels per side of the fitted ARM")
    p.add_argument("--smoothness", type=float, default=1e-4, help="total-variation prior weight")
    p.add_argument("--init", default=None, metavar="PRESET|FILE.png", help="start from this ARM (default: 0.5)")
    p.add_argument(
        "--sigma",
        type=float,
        default=None,
        help=f"curvedness scale in pixels the pictures used (default: {defaults.SIGMA:g})",
    )
    p.add_argument(
        "--scale", type=float, default=None, help=f"curvedness L0 the pictures used (default: {defaults.SCALE:g})"
    )
    p.add_argument("--temperature", type=float, default=0.1, help="counter-shading soft threshold")
    p.add_argument(
        "--light",
        default=None,
        metavar="AZ,EL",
        help=f"light azimuth,elevation in degrees (xtoon, counter; default: {LIGHT_HELP})",
    )
    p.add_argument("--yaw", type=float, default=0.0, help="camera yaw for mesh inputs")
    p.add_argument("--pitch", type=float, default=None, help=f"for mesh inputs: {PITCH_HELP}")
    p.add_argument(
        "--coverage", default=None, metavar="FILE.png", help="also write the coverage mask (white: constrained)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    # Every name and bound before the first picture is read or the first step is taken.
    check_output_path(args.output, (".png",), "-o/--output")
    if args.coverage:
        check_output_path(args.coverage, (".png",), "--coverage")
        if Path(args.coverage).resolve() == Path(args.output).resolve():
            raise ParameterError(f"--coverage: expected another file than -o/--output, got {args.coverage!r} twice")
    for name, path in (("-o/--output", args.output), ("--coverage", args.coverage)):
        if path and not Path(path).resolve().parent.is_dir():
            raise ParameterError(f"{name}: the folder {Path(path).parent} does not exist")
    check_int(args.arm_size, "--arm-size", 2, MAX_ARM_SIZE)
    check_int(args.steps, "--steps", 1, 10**6)
    if len(args.inputs) != len(args.target):
        raise ParameterError(f"--target: expected one picture per input ({len(args.inputs)}), got {len(args.target)}")
    targets = []
    for path in args.target:
        t = load_image(path)
        if t.shape[0] == 4:
            t = t[:3] * t[3:] + (1 - t[3:])  # over the white background the styles use
        if args.style != "cel" and t.shape[0] == 3:
            t = t.mean(dim=0, keepdim=True)  # xtoon / counter: grey pictures
        targets.append(t[None])
    gbuffers = []
    for src, t in zip(args.inputs, targets):
        size = (int(t.shape[2]), int(t.shape[3]))
        if src.lower().endswith(".npz"):
            gbuffers.append(GBuffer.load(src))
        else:
            gbuffers.append(pipeline.rasterize(src, size, yaw=args.yaw, pitch=args.pitch))
    light = None
    if args.light is not None:
        try:
            az, el = (float(v) for v in args.light.split(","))
        except ValueError:
            raise ParameterError(f"--light: expected AZ,EL in degrees, got {args.light!r}") from None
        light = Light.from_angles(az, el)
    init = pipeline.load_arm(args.init) if args.init else None
    res = fit_arm(
        gbuffers,
        targets,
        style=args.style,
        steps=args.steps,
        lr=args.lr,
        init=init,
        size=args.arm_size,
        smoothness=args.smoothness,
        sigma=args.sigma,
        scale=args.scale,
        light=light,
        temperature=args.temperature,
        progress=not args.no_progress and sys.stderr.isatty(),
    )
    out = res.arm.save(Path(args.output))
    if args.coverage:
        save_image(res.coverage.to(torch.float32)[None], args.coverage)
    psnr = torch.tensor(res.psnr)
    frac = float(res.coverage.float().mean())
    print(
        f"fitted {out} ({res.arm.size[0]}x{res.arm.size[1]}, style {args.style}, {args.steps} steps): "
        f"final PSNR (foreground) mean {float(psnr.mean()):.2f} dB, min {float(psnr.min()):.2f} dB over "
        f"{len(psnr)} view(s); loss {res.losses[0]:.3g} -> {res.losses[-1]:.3g}; "
        f"{100 * frac:.0f} % of texels constrained"
    )
    return 0
