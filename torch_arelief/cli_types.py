"""The argument types and shared help texts of every ``arelief`` subcommand.

Nothing here imports torch: ``arelief --help`` and every parser build without it. The
defaults printed come from :mod:`torch_arelief.defaults` and the bounds from
:mod:`torch_arelief.limits`, so ``--help`` says what the library does.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from . import defaults
from .limits import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, MAX_OUTLINE_WIDTH
from .styles.registry import STYLES  # the registry imports no torch

__all__ = [
    "image_size",
    "floats",
    "background_type",
    "up_axis",
    "outline_type",
    "zoom_type",
    "LIGHT_HELP",
    "SAMPLES_HELP",
    "PITCH_HELP",
    "OUTLINE_HELP",
    "ZOOM_HELP",
    "YAW_HELP",
    "UP_AXES",
    "REFINE_HELP",
    "refine_type",
]

#: ``--light``'s default as the flag writes it.
LIGHT_HELP = f"{defaults.LIGHT_ANGLES[0]:.1f},{defaults.LIGHT_ANGLES[1]:.1f}: upper left, in front"
#: ``--samples``' help, shared by every command that rasterises.
SAMPLES_HELP = (
    f"anti-aliasing sub-samples per pixel: 1 (off) or a square 4, 9, ..., 64 (supersampling) "
    f"(default: {defaults.SAMPLES})"
)


def _outline_help() -> str:
    on = [n for n, s in STYLES.items() if s.outline > 0]
    off = [n for n, s in STYLES.items() if s.outline <= 0]
    widths = sorted({f"{s.outline:g}" for s in STYLES.values() if s.outline > 0})
    return (
        f"outline width in pixels over the silhouette and depth edges, or 'none' (default: each style's: "
        f"{'/'.join(widths)} px for {', '.join(on)}; none for {', '.join(off)})"
    )


#: ``--outline``'s help: each style's default from the registry.
OUTLINE_HELP = _outline_help()
#: ``--yaw``'s help (render, gbuffer).
YAW_HELP = (
    f"camera yaw around the up axis in degrees (default: 0, a front view; 90 for a mesh "
    f"{defaults.SIDE_VIEW_RATIO:g} times deeper than wide, so an elongated mesh is seen from its side)"
)
#: ``--zoom``'s help.
ZOOM_HELP = (
    f"magnification of the fitted view: 2 is twice as close, 0.25 four times as far (about a "
    f"sixteenth of the pixels) (default: {defaults.ZOOM:g})"
)

#: ``--refine``'s help (render, gbuffer).
REFINE_HELP = (
    f"display refinement of a low-poly mesh: 'auto' draws a mesh whose triangles are longer than "
    f"{defaults.DISPLAY_EDGE_PIXELS:g} px on screen as its smooth (Loop) subdivision surface, up to "
    f"{defaults.MAX_DISPLAY_LEVELS} levels; 0-{defaults.MAX_DISPLAY_LEVELS} forces that many levels; "
    f"'none' draws the mesh's own triangles (default: auto)"
)


def refine_type(text: str) -> bool | int:
    """``--refine``: ``auto`` (True), ``none`` (False) or a level count."""
    t = text.strip().lower()
    if t == "auto":
        return True
    if t == "none":
        return False
    if t.isdigit() and int(t) <= defaults.MAX_DISPLAY_LEVELS:
        return int(t)
    raise argparse.ArgumentTypeError(
        f"expected 'auto', 'none' or a level count 0-{defaults.MAX_DISPLAY_LEVELS}, got {text!r}"
    )


#: ``--pitch``'s help, shared by every command that frames a mesh.
PITCH_HELP = (
    f"camera pitch in degrees (default: {defaults.PITCH_MESH:g} for a mesh file, a front view; "
    f"{defaults.PITCH_BUILTIN:g} for the built-in scene)"
)


def image_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` (or a single number for a square) -> ``(H, W)``."""
    try:
        if "x" in text.lower():
            w, h = (int(v) for v in text.lower().split("x"))
        else:
            w = h = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 640x480, got {text!r}") from None
    if w < 1 or h < 1 or w > MAX_IMAGE_SIDE or h > MAX_IMAGE_SIDE or w * h > MAX_IMAGE_PIXELS:
        raise argparse.ArgumentTypeError(
            f"expected sides between 1 and {MAX_IMAGE_SIDE} and at most {MAX_IMAGE_PIXELS} pixels, got {text!r}"
        )
    return h, w


def floats(n: int) -> Callable[[str], tuple[float, ...]]:
    def parse(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}") from None
        if len(vals) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return vals

    return parse


#: The up axes ``--up`` accepts (as ``torch_arelief.render.camera.UP_AXES``; spelt here so that
#: parsing the command line imports nothing heavy).
UP_AXES = ("y", "-y", "z", "-z", "x", "-x")


def up_axis(text: str) -> str:
    key = text.strip().lower().lstrip("+")
    if key not in UP_AXES:
        raise argparse.ArgumentTypeError(
            f"expected an axis x, y, z, -x, -y or -z (write a negative one as --up=-z), got {text!r}"
        )
    return key


def background_type(text: str) -> float | tuple[float, ...] | None:
    if text.lower() in ("none", "transparent", "rgba"):
        return None
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a grey level, R,G,B, or 'none' for RGBA, got {text!r}") from None
    if len(vals) not in (1, 3):
        raise argparse.ArgumentTypeError(f"expected 1 or 3 values, got {text!r}")
    return vals[0] if len(vals) == 1 else vals


def outline_type(text: str) -> float:
    """``--outline``: a width in pixels, or ``none`` / ``0`` for no outline (0.0)."""
    if text.strip().lower() in ("none", "off"):
        return 0.0
    try:
        w = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a width in pixels or 'none', got {text!r}") from None
    if not 0.0 <= w <= MAX_OUTLINE_WIDTH:
        raise argparse.ArgumentTypeError(
            f"expected a width in [0, {MAX_OUTLINE_WIDTH:g}] pixels or 'none', got {text!r}"
        )
    return w


def zoom_type(text: str) -> float:
    """``--zoom``: a positive, finite magnification."""
    try:
        z = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive magnification such as 0.5 or 2, got {text!r}") from None
    if not (z > 0 and z < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive, finite magnification, got {text!r}")
    return z
