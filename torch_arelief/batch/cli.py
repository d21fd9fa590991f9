"""``arelief batch``: render folders of meshes into a dataset (PNG per style, G-buffers, manifest)."""

from __future__ import annotations

import argparse
from typing import Any

from .. import defaults
from ..cli_types import OUTLINE_HELP, SAMPLES_HELP, background_type, image_size, outline_type
from ..styles.registry import style_names
from .config import DEFAULT_STYLES, BatchConfig, parse_arms
from .runner import run_batch
from .views import load_camera_file

__all__ = ["add_parser", "run"]

EPILOG = """\
examples:
  arelief batch meshes/ -o out/ --styles cel,descriptor,xtoon --views 4 --size 256
  arelief batch list.txt more.obj -o out/ --gbuffers --seed 7 --workers 2
  arelief batch meshes/ -o out/ --cameras cams.json --ray              # a local Ray
  arelief batch meshes/ -o out/ --ray ray://head:10001                 # join a cluster

Run it again with the same arguments to finish a killed run; --overwrite redoes everything;
--extend adds other meshes to OUT; --retry-failed renders the failed meshes again.
"""


def add_parser(subparsers: Any) -> argparse.ArgumentParser:

    p = subparsers.add_parser(
        "batch",
        help="render many meshes x views x styles into a dataset (resumable, local or Ray)",
        description="Render every mesh of INPUT (mesh files, folders searched for mesh formats, text files "
        "of paths) from several views in several styles: one PNG per (mesh, view, style), optionally the "
        "G-buffers, and OUT/manifest.jsonl describing every item (read it back with "
        "torch_arelief.batch.BatchDataset).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("inputs", nargs="*", metavar="INPUT", help="mesh files, folders, or .txt/.lst lists of paths")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output folder")
    p.add_argument(
        "--styles",
        default=",".join(DEFAULT_STYLES),
        help=f"comma-separated styles ({', '.join(style_names())}; default: %(default)s)",
    )
    p.add_argument("--views", type=int, default=4, help="views per mesh drawn from --seed (default: %(default)s)")
    p.add_argument(
        "--cameras",
        default=None,
        metavar="FILE.json",
        help="JSON list of cameras ({yaw, pitch, distance, light} or {eye, target, ...}) instead of drawn views",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the drawn views and lights (default: %(default)s)")
    p.add_argument("--size", type=image_size, default=(256, 256), metavar="WxH", help="image size (default: 256x256)")
    p.add_argument(
        "--gbuffers", action="store_true", help="also write each view's G-buffer .npz (as 'arelief gbuffer')"
    )
    p.add_argument(
        "--sigma", type=float, default=None, help=f"curvedness filter scale in pixels (default: {defaults.SIGMA:g})"
    )
    p.add_argument(
        "--scale",
        type=float,
        default=None,
        help="curvedness normalisation L0 (default: fitted per view, as 'arelief render')",
    )
    p.add_argument(
        "--arm",
        default=None,
        metavar="SPEC|STYLE=SPEC,...",
        help="ARM preset or PNG for every style, or per style (default: each style's own)",
    )
    p.add_argument(
        "--background",
        type=background_type,
        default=defaults.BACKGROUND,
        metavar="GREY|R,G,B|none",
        help="background colour, or 'none' for RGBA (default: %(default)s, white)",
    )
    p.add_argument("--samples", type=int, default=defaults.SAMPLES, help=SAMPLES_HELP)
    p.add_argument("--outline", type=outline_type, default=None, metavar="WIDTH|none", help=OUTLINE_HELP)
    p.add_argument("--projection", choices=("perspective", "orthographic"), default="perspective")
    p.add_argument("--scales", type=int, default=None, help="smoothed-normal scales of the exaggerated style")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes (default: the cores here) or Ray tasks in flight (default: the cluster's CPUs)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads per worker (default: %(default)s)")
    p.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="run as Ray tasks: alone, a local Ray; with ADDRESS, join that cluster",
    )
    p.add_argument(
        "--cache-dir", default=None, help="curvature cache folder (default: $ARELIEF_CACHE or ~/.cache/torch_arelief)"
    )
    p.add_argument("--overwrite", action="store_true", help="redo every item (default: resume)")
    p.add_argument(
        "--extend",
        action="store_true",
        help="add these inputs to the batch already in OUT (without it, other inputs are refused)",
    )
    p.add_argument(
        "--retry-failed",
        action="store_true",
        help="render the meshes that failed last time again (a changed mesh file is re-rendered anyway)",
    )
    p.add_argument("--strict", action="store_true", help="exit with status 1 when a mesh failed")
    p.add_argument(
        "--progress",
        choices=("auto", "bar", "log", "none"),
        default="auto",
        help="progress bar on a terminal, log lines otherwise (default: %(default)s)",
    )
    return p


def run(args: argparse.Namespace) -> int:

    styles = tuple(s.strip() for s in args.styles.split(",") if s.strip())
    cfg = BatchConfig(
        styles=styles,
        size=args.size,
        views=args.views,
        seed=args.seed,
        cameras=tuple(load_camera_file(args.cameras)) if args.cameras else None,
        gbuffers=args.gbuffers,
        sigma=args.sigma,
        scale=args.scale,
        arms=parse_arms(args.arm, styles),
        background=args.background,
        samples=args.samples,
        projection=args.projection,
        num_scales=args.scales,
        outline=args.outline,
        cache_dir=args.cache_dir,
        threads=args.threads,
    )
    summary = run_batch(
        args.inputs,
        args.output,
        cfg,
        workers=args.workers,
        ray=args.ray is not None,
        ray_address=args.ray or None,
        overwrite=args.overwrite,
        extend=args.extend,
        retry_failed=args.retry_failed,
        progress=args.progress,
    )
    for f in summary.failed:
        print(f"batch: failed: {f['mesh']['path']}: {f['error']['type']}: {f['error']['message']}")
    print(summary.line())
    return 1 if (args.strict and summary.failed) else 0
