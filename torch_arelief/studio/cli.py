"""``arelief studio``: the painting interface in a browser (see :mod:`torch_arelief.studio`)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .. import defaults
from ..checks import require
from ..cli_types import image_size
from ..styles.registry import STYLES
from . import server as studio_server
from .export import export_studio
from .server import StudioState, is_loopback

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:

    p = subparsers.add_parser(
        "studio",
        help="paint the ARM in a browser with direct feedback (a local web server)",
        description="Start a local web server with the painting interface and print its URL on one line. "
        "It binds to 127.0.0.1 unless --host says otherwise, and opens no browser unless --browser is given. "
        "Stop it with Ctrl-C.",
    )
    p.add_argument("mesh", nargs="?", help="mesh file to open (default: the built-in scene)")
    p.add_argument("--port", type=int, default=8765, help="TCP port; 0 picks a free one (default: %(default)s)")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default: %(default)s, this machine only); another one exposes "
        "the studio to the network and prints a warning",
    )
    p.add_argument("--arm", default=None, metavar="PRESET|FILE.png", help="starting ARM (default: the style's)")
    p.add_argument(
        "--style",
        default=defaults.STYLE,
        choices=[n for n, s in STYLES.items() if s.glsl is not None],
        help="starting style (default: %(default)s)",
    )
    p.add_argument(
        "--size",
        type=image_size,
        default=defaults.SIZE,
        metavar="WxH",
        help=f"view size (default: {defaults.SIZE[1]}x{defaults.SIZE[0]})",
    )
    p.add_argument(
        "--meshes",
        default=None,
        metavar="DIR",
        help="offer the mesh files under DIR in the page (nothing outside DIR is ever read)",
    )
    p.add_argument(
        "--blend",
        nargs="+",
        default=None,
        metavar="MESH",
        help="keyframe meshes of a blend-shape sequence with identical connectivity (A.obj B.obj C.obj plays "
        "A -> B -> C: 'arelief animate A B C --blend 0,0:1,0:0,1'); the page opens it first and plays it "
        "with per-frame curvature",
    )
    p.add_argument(
        "--blend-steps",
        type=int,
        default=None,
        metavar="N",
        help="sampled frames per keyframe segment of --blend, each with the per-frame curvature operator's "
        "curvature (default: 8; the page interpolates between samples)",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--browser", action="store_true", help="open the page in the default web browser")
    g.add_argument("--no-browser", action="store_true", help="open nothing (the default)")
    p.add_argument(
        "--export",
        default=None,
        metavar="DIR",
        help="write a self-contained studio (page, MESH with its curvature baked in, ARMs) into DIR "
        "for any static file server (python -m http.server -d DIR) and exit; no server is started",
    )
    p.add_argument("--log-level", default="warning", choices=("critical", "error", "warning", "info", "debug"))
    return p


def run(args: argparse.Namespace) -> int:
    if args.export is not None:
        out = export_studio(
            args.export,
            args.mesh,
            arm=args.arm,
            style=args.style,
            size=args.size,
            blend=args.blend,
            blend_steps=args.blend_steps,
        )
        print(out, flush=True)
        return 0
    require("starlette", "studio", "arelief studio")
    require("uvicorn", "studio", "arelief studio")

    if not 0 <= args.port <= 65535:
        print(f"arelief studio: error: --port: expected 0..65535, got {args.port}", file=sys.stderr)
        return 2
    if not is_loopback(args.host):
        print(
            f"arelief studio: warning: binding to {args.host} makes the studio reachable from other machines; "
            "anyone who has the printed URL (its token) can use it, over plain HTTP. "
            "Use the default 127.0.0.1 unless you mean it.",
            file=sys.stderr,
        )
    import logging

    log = logging.getLogger("torch_arelief.studio")
    if not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(levelname)s:     %(message)s"))
        log.addHandler(handler)
    log.setLevel(args.log_level.upper())
    if args.blend_steps is not None and args.blend is None:
        print("arelief studio: error: --blend-steps: needs --blend", file=sys.stderr)
        return 2
    state = StudioState(args.mesh, args.meshes, args.arm, args.style, args.size, args.blend, args.blend_steps)

    def started(url: str) -> None:
        print(url, flush=True)
        if args.browser:
            import webbrowser

            webbrowser.open(url)

    server = studio_server.StudioServer(state, args.host, args.port, log_level=args.log_level, on_started=started)
    server.run()
    return 0
