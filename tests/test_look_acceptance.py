"""Issue #25's "What it must show", on meshes outside ../shared, at 256² as the issue measured:
the six procedural meshes of ``examples/look.py`` and nine shapes drawn at random by a seed
(:func:`look.random_shape`: blobs, noisy "scanned" blobs, a cylinder, a cone and a box of random
proportions in random orientations), so no default can have been tuned on them.

Each style is rendered as ``arelief render`` renders it (``look.render_style``: the default view,
``L0`` fitted to the view, the registry's defaults, 2x2 supersampling), and:

- every style keeps at least 95 % of its silhouette visible on the white background;
- the silhouette band has fractional coverage (antialiased by default);
- exaggerated shading has at most 2.5x Lambert's hard steps (both without the outline, whose band
  would count in both: the stricter reading);
- ``lines`` draws the outline and interior lines on 2-40 % of the interior (the foreground), and a
  shape of more than one shape type gets interior lines;

and, at 512², scan noise on the scanned blobs makes no speckle in cel and X-Toon (under 20).
"""

from __future__ import annotations

import pytest
import torch
from conftest import look_example

from torch_arelief.styles import STYLES

pytestmark = [pytest.mark.gl, pytest.mark.slow]

SIZE = 256
RANDOM_SEEDS = range(9)
#: Lambert's share of hard steps is floored here (a smooth shape has none: 0 steps allowed 0).
STEP_FLOOR = 1e-4


look = look_example()
NAMES = [*look.MESHES, *(f"random:{s}" for s in RANDOM_SEEDS)]


@pytest.fixture(scope="module", params=NAMES)
def rendered(request):
    """``(mesh, {style: (image, gbuffer)})`` at each style's defaults."""
    mesh = next(iter(look.procedural_meshes([request.param]).values()))
    return mesh, look.render_styles(mesh, list(STYLES), SIZE)


def test_every_style_keeps_its_silhouette_antialiased(rendered) -> None:
    mesh, out = rendered
    for style, (image, gb) in out.items():
        res = look.measure(image, gb)
        assert res["silhouette"] >= 0.95, (mesh.name, style, res)
        assert res["fractional"] >= 0.2, (mesh.name, style, res)


def test_exaggerated_has_at_most_2_5x_lamberts_hard_steps(rendered) -> None:
    from torch_arelief.diagnostics import hard_steps

    mesh, _ = rendered
    out = look.render_styles(mesh, ("lambert", "exaggerated"), SIZE, outline=0)
    steps = {style: float(hard_steps(image, gb.mask)) for style, (image, gb) in out.items()}
    assert steps["exaggerated"] <= 2.5 * max(steps["lambert"], STEP_FLOOR), (mesh.name, steps)


def test_lines_draw_the_outline_and_interior_lines_on_2_to_40_percent(rendered) -> None:
    mesh, out = rendered
    image, gb = out["lines"]
    res = look.measure(image, gb)
    assert 0.02 <= res["ink"] <= 0.40, (mesh.name, res)
    if mesh.name not in ("noisy_sphere",):  # a sphere is one shape type: its outline alone
        assert res["interior_dark"] > 0.002, (mesh.name, res)


def test_a_view_flat_on_screen_is_drawn_flat() -> None:
    """Invariant on a box (flat faces, sharp edges): a pixel flat on screen (``L`` under
    ``defaults.FLAT_CURVEDNESS``) is drawn as flat, cel's grey (the convexity ARM's centre), with
    ``L0`` fitted to the view. With ``L0`` fitted over every pixel (float rounding, on a view that
    is mostly faces), each pixel within the reach of an edge's filter was drawn black: a band of
    the filter's width with a ragged inner border."""
    from torch_arelief import defaults
    from torch_arelief.relief import curvedness

    box = look.random_shape(8)
    assert box.name == "box_8"
    image, gb = look.render_style(box, "cel", SIZE, outline=0)
    lval = curvedness(gb.normal, gb.mask, defaults.SIGMA)
    fg = gb.mask >= 1.0
    flat = (lval < defaults.FLAT_CURVEDNESS) & fg
    assert float(flat.sum() / fg.sum()) > 0.5  # the faces
    grey = image[:, :1][flat]
    assert float((grey - 0.5).abs().max()) < 0.05, float((grey - 0.5).abs().max())
    edge = (lval >= 100 * defaults.FLAT_CURVEDNESS) & fg
    assert float((image[:, :1][edge] < 0.25).double().mean()) > 0.75  # the edges still read as ridges
    assert torch.isfinite(image).all()


@pytest.mark.parametrize("seed", [1, 4, 7])
def test_scan_noise_is_no_speckle_on_scanned_blobs_at_512(seed: int) -> None:
    """Item 4 on noisy scans nothing was tuned on: cel and X-Toon at their defaults (no outline)
    have fewer than 20 specks at 512², where without the denoising the scan noise makes hundreds."""
    from benchmarks.bench_look import XTOON_TONE_EDGES
    from torch_arelief import pipeline
    from torch_arelief.diagnostics import CEL_TONE_EDGES, speckle
    from torch_arelief.relief import auto_scale

    edges = {"cel": CEL_TONE_EDGES, "xtoon": XTOON_TONE_EDGES}
    mesh = look.random_shape(seed)
    assert mesh.name.startswith("scanned_blob")
    counts = {}
    for denoise in (True, False):
        gb = pipeline.rasterize(mesh, 512, denoise=denoise)
        scale = auto_scale(gb.normal, gb.mask)
        for style, e in edges.items():
            with torch.no_grad():
                image = pipeline.build_shader(style, scale=scale, outline=0)(gb)
            counts[style, denoise] = int(speckle(image, gb.mask, e))
    assert counts["cel", True] < 20 and counts["xtoon", True] < 20, counts
    assert counts["cel", False] > 5 * max(counts["cel", True], 20), counts
