"""The ``lines`` style (torch_arelief.styles.lines): iso-contours of r = ARM(S) against analytic ramps,
the ARM choosing the lines, the registry and CLI, errors, gradients, ONNX parity and, on rendered
meshes outside ../shared, the share of the interior drawn and the temporal coherence on a turntable."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from conftest import look_example

from torch_arelief import ARM, GBuffer
from torch_arelief.errors import DTypeError, ParameterError, ShapeError
from torch_arelief.pipeline import build_shader
from torch_arelief.styles import STYLES, LineShading, line_drawing
from torch_arelief.styles.lines import line_ink


def _ramp(h: int = 12, w: int = 40, slope: float = 0.05, dtype=torch.float64) -> torch.Tensor:
    """r = slope * (x + 1/2): the level l is crossed at x = l / slope - 1/2 (pixel centres at x + 1/2)."""
    x = torch.arange(w, dtype=dtype)
    return (slope * (x + 0.5)).view(1, 1, 1, w).expand(1, 1, h, w).contiguous()


@pytest.mark.parametrize("width", [1.0, 1.5, 3.0])
@pytest.mark.parametrize("level", [0.5, 0.52, 0.775])
def test_a_line_where_the_ramp_crosses_the_level(width: float, level: float) -> None:
    r = _ramp()
    ink = line_ink(r, torch.ones_like(r), (level,), width)[0, 0, 6]
    crossing = level / 0.05  # in image coordinates (pixel j spans [j, j + 1])
    assert float(ink.sum()) == pytest.approx(width, abs=0.3)  # the line is `width` pixels wide
    centre = float((ink * (torch.arange(40, dtype=torch.float64) + 0.5)).sum() / ink.sum())
    assert centre == pytest.approx(crossing, abs=0.3)
    far = int(width) + 2
    assert float(ink[: int(crossing) - far].max()) == 0.0 and float(ink[int(crossing) + far :].max()) == 0.0


def test_antialiased_and_two_levels() -> None:
    r = _ramp()
    ink = line_ink(r, torch.ones_like(r), (0.25, 0.75), 1.5)[0, 0, 6]
    assert ((ink > 0.05) & (ink < 0.95)).any()  # fractional ends, not stair steps
    assert float(ink[:10].sum()) == pytest.approx(1.5, abs=0.3) and float(ink[10:].sum()) == pytest.approx(1.5, abs=0.3)


def test_width_is_in_pixels_whatever_the_gradient() -> None:
    for slope in (0.01, 0.05, 0.2):
        r = _ramp(w=160, slope=slope) if slope < 0.02 else _ramp(slope=slope)
        ink = line_ink(r, torch.ones_like(r), (0.9,), 2.0)[0, 0, 6]  # crossed away from the image border
        assert float(ink.sum()) == pytest.approx(2.0, abs=0.35), slope


def test_no_line_off_the_level_nor_on_background() -> None:
    r = torch.full((1, 1, 8, 8), 0.1, dtype=torch.float64)
    assert float(line_ink(r, torch.ones_like(r), (0.25, 0.75), 1.5).max()) == 0.0
    m = torch.zeros(1, 1, 12, 40, dtype=torch.float64)
    m[..., :, :20] = 1
    ink = line_ink(_ramp(slope=0.02), m, (0.75,), 1.5)  # the level would be crossed on the background half
    assert float(ink.max()) == 0.0
    # the mask's edge is not a crossing: background r (0) does not enter the gradient
    ink = line_ink(_ramp() * 0 + 0.6, m, (0.5,), 1.5)
    assert float(ink.max()) == 0.0


def test_noise_narrower_than_the_smoothing_gets_no_line_a_broad_step_does() -> None:
    """r is smoothed at SMOOTHING px before it is contoured: pixel-scale noise across the levels (a
    scan's noise in the shape type) draws nothing, a step between broad regions one line."""
    torch.manual_seed(0)
    m = torch.ones(1, 1, 40, 40, dtype=torch.float64)
    noise = 0.5 + 0.4 * torch.sign(torch.randn(1, 1, 40, 40, dtype=torch.float64))  # 0.1 or 0.9 per pixel
    inked = line_ink(noise, m, (0.25, 0.75), 1.5)[..., 6:-6, 6:-6]
    assert float((inked > 0.5).float().mean()) < 0.02
    step = torch.full_like(m, 0.1)
    step[..., 20:] = 0.9
    ink = line_ink(step, m, (0.25, 0.75), 1.5)[0, 0, 20]
    assert float(ink[:14].max()) == 0.0 and float(ink[26:].max()) == 0.0
    assert 2.0 <= float(ink.sum()) <= 4.0  # the two levels' lines, one each side of the step


def test_line_drawing_composites_ink_over_paper() -> None:
    r = _ramp(dtype=torch.float32)
    m = torch.ones_like(r)
    out = line_drawing(r, m, (0.5,), 1.0, ink=0.2, paper=0.9)
    e = line_ink(r, m, (0.5,), 1.0)
    torch.testing.assert_close(out, 0.9 + (0.2 - 0.9) * e)
    rgba = line_drawing(r, m * 0.5, (0.5,), 1.0, background=None)
    assert rgba.shape == (1, 2, 12, 40)


def _sphere_gbuffer(h: int = 48, w: int = 56) -> GBuffer:
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    r2 = xx**2 + yy**2
    m = (r2 < 0.7).float()[None, None]
    n = torch.stack([xx, -yy, torch.sqrt((1 - r2).clamp_min(0.05))])[None]
    n = n / n.norm(dim=1, keepdim=True) * m
    # D: a cap in the middle turning to a saddle outwards (a continuous sweep of shape types)
    ang = (0.25 - 0.5 * r2.clamp(max=1.0)) * torch.pi
    conv = torch.stack([torch.cos(ang), torch.sin(ang)])[None] * m
    return GBuffer.from_tensors(n, convexity=conv, mask=m, depth=(3.0 - n[:, 2:3]) * m)


def test_painting_the_arm_chooses_the_lines() -> None:
    gb = _sphere_gbuffer()
    flat = ARM(torch.full((1, 32, 32), 0.5))
    none = LineShading(arm=flat, outline=0)(gb)
    assert float(none.min()) == 1.0  # nothing crosses a level: no interior line
    # paint a step across the cap/saddle boundary: a line where the shape type changes
    tex = torch.full((1, 32, 32), 0.5)
    tex[:, :16, 16:] = 0.0  # k1 > 0, k2 > 0: caps
    painted = LineShading(arm=ARM(tex), levels=(0.25,), outline=0)(gb)
    inked = float((painted < 0.5).float().mean())
    assert 0.005 < inked < 0.5


@pytest.mark.parametrize(
    "k,value",
    [
        ((1.0, 0.0), 0.0),  # a ridge (convex cylinder)
        ((0.0, -1.0), 1.0),  # a valley (concave cylinder)
        ((1.0, 1.0), 0.5),  # a cap
        ((1.0, -1.0), 0.5),  # a symmetric saddle
        ((-1.0, -1.0), 0.5),  # a cup
    ],
)
def test_the_cylinders_arm_is_a_value_per_shape_type(k: tuple[float, float], value: float) -> None:
    arm = ARM.preset("cylinders", size=65)
    d = torch.tensor(k) / torch.tensor(k).norm()
    for rho, want in ((0.9, value), (0.5, value), (0.05, 0.5)):  # flat at the screen scale: 1/2 whatever the type
        s = (d * rho).view(1, 2, 1, 1)
        assert float(arm(s)) == pytest.approx(want, abs=0.02), (k, rho)


def test_default_lines_mark_where_the_shape_type_changes() -> None:
    """A sweep cap -> ridge -> saddle (the capsule's caps meeting its cylinder, a tube's outer side
    turning to its inner one): one line per change of type, none on a sphere (a single type)."""
    h, w = 8, 90
    x = torch.arange(w, dtype=torch.float32) + 0.5
    ang = torch.deg2rad(45.0 - 90.0 * x / w)  # 45 (cap) -> -45 (saddle) degrees, ridge at x = 45
    conv = torch.stack([torch.cos(ang), torch.sin(ang)]).view(1, 2, 1, w).expand(1, 2, h, w)
    n = torch.zeros(1, 3, h, w)
    n[:, 2] = 1
    s = conv * 0.8
    mask = torch.ones(1, 1, h, w)
    r = ARM.preset("cylinders")(s)
    ink = line_ink(r, mask)[0, 0, 4]
    lines = (ink > 0.5).float()
    starts = int(((lines[1:] - lines[:-1]) > 0).sum()) + int(lines[0] > 0)
    assert starts == 2, ink  # the cap/ridge and the ridge/saddle borders
    assert float(ink[40:50].max()) == 0.0  # not on the ridge itself
    cap = ARM.preset("cylinders")(torch.full((1, 2, h, w), 0.55))  # a cap, whatever its curvedness
    assert float(line_ink(cap, mask).max()) == 0.0


def test_registry_entry_and_defaults() -> None:
    spec = STYLES["lines"]
    assert spec.arm == "cylinders" and spec.outline > 0 and not spec.light
    assert LineShading().arm.texture.equal(ARM.preset("cylinders").texture)  # the one default, the registry's
    m = build_shader("lines")
    assert isinstance(m, LineShading) and m.outline == spec.outline
    assert m.levels == tuple(spec.defaults["levels"]) and m.line_width == spec.defaults["line_width"]
    assert build_shader("lines", levels=(0.5,), line_width=3.0).levels == (0.5,)
    assert spec.glsl and "shadeStyle" in spec.glsl_source()


@pytest.mark.parametrize(
    "kw,err,match",
    [
        ({"levels": ()}, ShapeError, "levels"),
        ({"levels": (0.1,) * 5}, ShapeError, "levels"),
        ({"levels": (1.5,)}, ParameterError, "levels"),
        ({"levels": "a"}, DTypeError, "levels"),
        ({"levels": (float("nan"),)}, ParameterError, "levels"),
        ({"line_width": 0.0}, ParameterError, "line_width"),
        ({"line_width": 100.0}, ParameterError, "line_width"),
        ({"ink": 2.0}, ParameterError, "ink"),
        ({"arm": "colorcode"}, ShapeError, "1-channel"),
    ],
)
def test_bad_parameters(kw: dict, err: type, match: str) -> None:
    with pytest.raises(err, match=match):
        LineShading(**kw)


def test_bad_tensors() -> None:
    with pytest.raises(ShapeError, match="relief"):
        line_drawing(torch.ones(1, 3, 8, 8), torch.ones(1, 1, 8, 8))
    with pytest.raises(ShapeError, match="mask"):
        line_drawing(torch.ones(1, 1, 8, 8), torch.ones(1, 1, 8, 7))


def test_gradcheck() -> None:
    torch.manual_seed(0)
    r = (0.3 + 0.4 * torch.rand(1, 1, 5, 6, dtype=torch.float64)).requires_grad_(True)
    m = torch.ones(1, 1, 5, 6, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda x: line_ink(x, m, (0.5,), 3.0), (r,), atol=1e-6)


def test_onnx_parity_with_a_painted_arm(tmp_path: Path) -> None:
    pytest.importorskip("onnxruntime")
    from torch_arelief.onnx import OnnxShader, export_onnx

    gb = _sphere_gbuffer(37, 45)
    module = build_shader("lines", scale=0.08).eval()
    shader = OnnxShader(export_onnx(module, tmp_path / "lines.onnx", arm_input=True))
    assert shader.metadata["torch_arelief.graph"] == "runtime"
    for tex in (module.arm.texture, torch.rand(1, 16, 16)):
        with torch.no_grad():
            ref = module(gb, arm=tex)
        out = torch.as_tensor(shader(gb, arm=tex.numpy()))
        assert float((out - ref).abs().max()) < 1e-4


# ------------------------------------------------------------------ rendered meshes (not in ../shared)
@pytest.mark.gl
def test_lines_draw_the_outline_and_interior_lines_on_a_knot() -> None:
    look = look_example()
    image, gb = look.render_style(look.torus_knot(), "lines", 192)
    res = look.measure(image, gb)
    assert res["silhouette"] >= 0.95
    assert 0.02 <= res["ink"] <= 0.40, res  # the outline and the interior lines, over the foreground
    assert 0.02 <= res["interior_dark"] <= 0.40, res  # the interior lines alone (4 px inside)


@pytest.mark.gl
@pytest.mark.parametrize("name,least", [("capsule", 0.006), ("cad", 0.01)])
def test_default_lines_where_the_shape_type_changes_on_convex_and_cad_meshes(name: str, least: float) -> None:
    """The capsule (caps meeting a cylinder) and the rounded block (planes, fillets, corners) are convex
    everywhere: the convexity ARM left them without interior lines; the default one draws their seams."""
    look = look_example()
    mesh = look.MESHES[name]()
    image, gb = look.render_style(mesh, "lines", 192)
    res = look.measure(image, gb)
    assert res["silhouette"] >= 0.95
    assert least <= res["interior_dark"] <= 0.40, res
    convexity, _ = look.render_style(mesh, "lines", 192, arm="convexity")
    assert look.measure(convexity, gb)["interior_dark"] < res["interior_dark"]


@pytest.mark.gl
def test_lines_do_not_pop_on_a_turntable() -> None:
    look = look_example()
    res = look.turntable_coherence(look.torus_knot(), "lines", size=128, frames=16, degrees=8.0)
    # a pop is one frame changing much more than the others; continuity: the change shrinks with the step
    assert res["pops"] < 2.0, res
    assert res["slope"] > 0.6, res
