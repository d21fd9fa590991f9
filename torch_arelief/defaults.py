"""Every default of the library and of the ``arelief`` command, defined once.

The modules, the command line (``render``, ``gbuffer``, ``animate``, ``batch``,
``studio``, ``fit-arm``), the pipeline and the studio page read these names; each
``--help`` prints them from here. Each style's own defaults (its ARM, its
parameters) live in its registry entry, :data:`torch_arelief.styles.STYLES`.

This module imports nothing but the standard library, so the command line can
build its parsers without importing torch.
"""

from __future__ import annotations

import math

__all__ = [
    "LIGHT",
    "LIGHT_ANGLES",
    "PITCH_BUILTIN",
    "PITCH_MESH",
    "default_pitch",
    "SAMPLES",
    "STUDIO_SAMPLES",
    "BACKGROUND",
    "SIZE",
    "SIGMA",
    "SCALE",
    "FLAT_CURVEDNESS",
    "TRUNCATE",
    "STYLE",
    "ZOOM",
    "FOV",
    "FAR_DEPTH",
    "COVERAGE_TOLERANCE",
    "OUTLINE_WIDTH",
    "OUTLINE_COLOUR",
    "OUTLINE_DEPTH_JUMP",
    "SIDE_VIEW_RATIO",
    "PROGRESS_AFTER",
    "LINE_LEVELS",
    "DISPLAY_EDGE_PIXELS",
    "MAX_DISPLAY_LEVELS",
    "CREASE_ANGLE",
    "LINE_WIDTH",
]

#: The light, camera space, from the surface towards the light: from the upper left, slightly in
#: front (the painters' convention). Styles normalise it.
LIGHT: tuple[float, float, float] = (-0.4, 0.6, 0.7)


def _angles(v: tuple[float, float, float]) -> tuple[float, float]:
    """``(azimuth, elevation)`` in degrees of a direction, as ``Light.from_angles`` reads them."""
    x, y, z = v
    n = math.sqrt(x * x + y * y + z * z)
    return math.degrees(math.atan2(x, z)), math.degrees(math.asin(y / n))


#: :data:`LIGHT` as ``(azimuth, elevation)`` in degrees (``--light AZ,EL``): about ``(-29.7, 36.6)``.
LIGHT_ANGLES: tuple[float, float] = _angles(LIGHT)

#: Camera pitch in degrees for the procedural built-in scene: looking down on its relief.
PITCH_BUILTIN = 35.0
#: Camera pitch in degrees for a mesh file: a front view (scanned busts and statues seen from
#: 35 degrees up showed mostly the tops of their heads and shoulders).
PITCH_MESH = 10.0


def default_pitch(builtin: bool) -> float:
    """The pitch every entry point uses when none is given: :data:`PITCH_BUILTIN` or :data:`PITCH_MESH`."""
    return PITCH_BUILTIN if builtin else PITCH_MESH


#: Sub-samples per pixel of the rasteriser: a square 4, 9, ..., 64 supersamples (4: 2x2, antialiased
#: silhouettes and fractional coverage for the outline); 1 is no supersampling (``--samples 1``, faster).
SAMPLES = 4
#: Sub-samples per pixel of the studio's views: each orbit or zoom step rasterises a new view on the
#: server, where 2x2 supersampling costs 4-7x the pass (benchmarks/look_cost_results.json); the page is
#: interactive, ``arelief render`` the antialiased picture.
STUDIO_SAMPLES = 1
#: Background grey level (white).
BACKGROUND = 1.0
#: Image size ``(H, W)`` of a render.
SIZE: tuple[int, int] = (512, 512)
#: Curvedness filter scale in pixels.
SIGMA = 2.0
#: Curvedness normalisation ``L0`` of ``L_n = tanh(L / L0)`` (normal change per pixel).
SCALE = 0.05
#: Curvedness ``L`` under this (normal change per pixel) is flat on screen, and ``auto_scale`` fits
#: ``L0`` to the other pixels. A sphere inside the largest image (``limits.MAX_IMAGE_PIXELS``, a
#: radius of at most 2,048 px) has ``L >= 1 / 2048 ~ 4.9e-4`` everywhere; a flat face has ``L`` at
#: float rounding (1e-7 to 1e-6), which a median over a box or a CAD part's planes would otherwise fit.
FLAT_CURVEDNESS = 1e-4
#: Gaussian kernels are truncated at ``ceil(TRUNCATE * sigma)`` pixels.
TRUNCATE = 3.0
#: The style of ``arelief render`` and of the studio's first view.
STYLE = "cel"
#: Camera zoom (1 = the fitted distance; 2 = twice as close).
ZOOM = 1.0
#: Vertical field of view of the library's perspective camera, in degrees.
FOV = 40.0

#: ``GBuffer.from_images``: a depth at or beyond this (or not finite) is background (Blender writes 1e10).
FAR_DEPTH = 1e9
#: ``GBuffer.from_images``: with an antialiased coverage (a mask or alpha with fractional values), a
#: normal may be as short as ``(1 - COVERAGE_TOLERANCE) * coverage`` (a filtered, coverage-weighted pass, as Cycles writes it at
#: antialiased edges and where normals vary within a pixel) and is renormalised; shorter ones are refused.
COVERAGE_TOLERANCE = 0.5

#: The outline's width in pixels where a style draws one (each style's registry entry says whether
#: it does: ``outline`` there; ``--outline WIDTH|none``).
OUTLINE_WIDTH = 2.0
#: The outline's colour (a grey level, black).
OUTLINE_COLOUR = 0.0
#: The relative depth jump ``|dz| / z`` where an interior outline starts (full at twice it).
OUTLINE_DEPTH_JUMP = 0.02

#: The default view turns to look across a mesh (yaw 90) when its depth (the view frame's Z extent)
#: exceeds this many times its width (X): an elongated mesh is seen from its side.
SIDE_VIEW_RATIO = 1.2
#: A command-line step (loading, curvature, rasterising, shading) that runs longer than this many
#: seconds prints a progress line on a terminal's stderr.
PROGRESS_AFTER = 1.0

#: Display refinement of a low-poly mesh (``pipeline.rasterize(refine=True)``): triangles longer on
#: screen than this many pixels (median edge) are subdivided for display, the vertex data carried by
#: Loop's rules (:func:`torch_arelief.geometry.refine.display_mesh`), until they are under it.
DISPLAY_EDGE_PIXELS = 6.0
#: At most this many levels of display refinement (64 triangles per original one).
MAX_DISPLAY_LEVELS = 3
#: Display refinement keeps as creases the edges whose two faces meet at more than this many degrees
#: (a box's, a CAD part's), as well as boundary and non-manifold edges.
CREASE_ANGLE = 50.0

#: The ``lines`` style's iso-levels of the relief value ``r``: with its ``cylinders`` ARM (ridges 0,
#: valleys 1, caps, saddles, cups and flat 1/2), the borders of ridges (1/4) and of valleys (3/4).
LINE_LEVELS: tuple[float, ...] = (0.25, 0.75)
#: The ``lines`` style's interior line width in pixels.
LINE_WIDTH = 1.5
