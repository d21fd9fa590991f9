"""The outline (torch_arelief.styles.outline): band widths against analytic edges, depth edges,
antialiasing, compositing, the styles' final step, errors and gradients."""

from __future__ import annotations

import math

import pytest
import torch

from torch_arelief import GBuffer
from torch_arelief.errors import DTypeError, ParameterError, ShapeError
from torch_arelief.pipeline import build_shader
from torch_arelief.styles import STYLES
from torch_arelief.styles.outline import (
    MAX_OUTLINE_WIDTH,
    check_outline_width,
    disc_offsets,
    outline,
    outline_ink,
)


def _half_plane(h: int = 24, w: int = 40, edge: float = 20.0) -> torch.Tensor:
    """Coverage of the half plane x >= edge (pixel centres at x + 1/2): exact area per pixel."""
    x = torch.arange(w, dtype=torch.float64)
    m = (x + 1.0 - edge).clamp(0.0, 1.0)
    return m.view(1, 1, 1, w).expand(1, 1, h, w).contiguous()


@pytest.mark.parametrize("width", [1.0, 2.0, 3.0, 4.5, 7.0])
@pytest.mark.parametrize("edge", [20.0, 20.3, 20.5])
def test_band_width_across_a_straight_edge(width: float, edge: float) -> None:
    ink = outline_ink(_half_plane(edge=edge), None, width)
    row = ink[0, 0, 12]
    # the band is `width` pixels wide (its area per row), centred on the edge
    assert float(row.sum()) == pytest.approx(width, abs=0.35)
    centre = float((row * (torch.arange(40, dtype=torch.float64) + 0.5)).sum() / row.sum())
    assert centre == pytest.approx(edge, abs=0.35)
    # nothing far inside or far outside
    far = int(math.ceil(width / 2 + 2))
    assert float(row[: int(edge) - far].abs().max()) == 0.0
    assert float(row[int(edge) + far :].abs().max()) == 0.0


def test_fractional_coverage_gives_fractional_ink() -> None:
    ink = outline_ink(_half_plane(edge=20.3), None, 2.0)[0, 0, 12]
    frac = ink[(ink > 0.02) & (ink < 0.98)]
    assert frac.numel() >= 1  # antialiased ends, not a stair step


def test_full_coverage_and_empty_image_have_no_outline() -> None:
    ones, zeros = torch.ones(1, 1, 16, 16), torch.zeros(1, 1, 16, 16)
    assert float(outline_ink(ones, None, 3.0).max()) == 0.0  # an object filling the frame: no line on the frame
    assert float(outline_ink(zeros, None, 3.0).max()) == 0.0


def test_disc_offsets_are_a_disc() -> None:
    for w in (1.0, 2.0, 5.0, MAX_OUTLINE_WIDTH):
        offs = disc_offsets(w)
        rho = w / 2
        assert all(math.hypot(dy, dx) < rho + 1 for dy, dx, _ in offs)
        assert all(0 < k <= 1 for *_, k in offs)
        assert (0, 0, 1.0) in offs
        assert {(dy, dx) for dy, dx, _ in offs} == {(-dy, -dx) for dy, dx, _ in offs}  # symmetric


def _two_depths(h: int = 24, w: int = 40, near: float = 2.0, far: float = 3.0) -> tuple[torch.Tensor, torch.Tensor]:
    m = torch.ones(1, 1, h, w, dtype=torch.float64)
    z = torch.full((1, 1, h, w), far, dtype=torch.float64)
    z[..., :, :20] = near  # an ear in front of a head: both covered, the depth jumps
    return m, z


def test_depth_jump_draws_an_interior_line() -> None:
    m, z = _two_depths()
    ink = outline_ink(m, z, 2.0)[0, 0, 12]
    assert float(ink.sum()) == pytest.approx(2.0, abs=0.35)
    assert float(ink[19]) == 1.0 and float(ink[20]) == 1.0
    assert float(outline_ink(m, None, 2.0).max()) == 0.0  # without depth: the silhouette alone


def test_continuous_depth_draws_nothing() -> None:
    # a plane seen at a slant: the depth grows 0.5 % per pixel, below tau = 2 %
    w = 40
    z = (3.0 * 1.005 ** torch.arange(w, dtype=torch.float64)).view(1, 1, 1, w).expand(1, 1, 24, w)
    assert float(outline_ink(torch.ones(1, 1, 24, w, dtype=torch.float64), z, 3.0).max()) == 0.0


def test_small_jumps_fade_in() -> None:
    m = torch.ones(1, 1, 8, 8)
    inks = []
    for jump in (0.01, 0.02, 0.03, 0.04, 0.08):
        z = torch.full((1, 1, 8, 8), 1.0)
        z[..., 4:] = 1.0 + jump
        inks.append(float(outline_ink(m, z, 2.0).max()))
    assert (
        inks[0] == 0.0 and inks[1] == 0.0 and 0.0 < inks[2] < 1.0 and inks[3] == pytest.approx(1.0) and inks[4] == 1.0
    )
    assert inks == sorted(inks)


def test_composite_and_colour() -> None:
    m = _half_plane().float()
    img = torch.full((1, 1, 24, 40), 0.7)
    out = outline(img, m, width=2.0, colour=(1.0, 0.0, 0.0))
    assert out.shape == (1, 3, 24, 40)
    ink = outline_ink(m, None, 2.0)
    torch.testing.assert_close(out[:, 0:1], 0.7 * (1 - ink) + ink)
    torch.testing.assert_close(out[:, 1:2], 0.7 * (1 - ink))
    assert outline(img, m, width=0) is img


def test_rgba_alpha_grows_over_a_transparent_background() -> None:
    m = _half_plane().float()
    rgba = torch.cat([torch.full((1, 1, 24, 40), 0.5) * (m > 0), m], dim=1)
    out = outline(rgba, m, width=3.0, rgba=True)
    ink = outline_ink(m, None, 3.0)
    torch.testing.assert_close(out[:, 1:], ink + m * (1 - ink))
    assert float(out[:, 1, 12, 19]) > 0.99 and float(out[:, 0, 12, 19]) == 0.0  # black line outside the shape
    assert float(out[:, 1, 12, 0]) == 0.0  # far away: still transparent


def test_styles_apply_it_as_their_last_step() -> None:
    h = w = 32
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    r2 = xx**2 + yy**2
    m = (r2 < 0.6).float()[None, None]
    n = torch.stack([xx, -yy, torch.sqrt((1 - r2).clamp_min(0.05))])[None]
    n = n / n.norm(dim=1, keepdim=True) * m
    depth = (3.0 - n[:, 2:3]) * m
    gb = GBuffer.from_tensors(n, mask=m, depth=depth)
    for name in ("lambert", "xtoon", "counter"):
        with_line = build_shader(name)
        assert with_line.outline == STYLES[name].outline > 0
        plain = build_shader(name, outline=0)
        expect = outline(plain(gb), m, depth, width=with_line.outline)
        torch.testing.assert_close(with_line(gb), expect)
        # the keyword and the per-call depth agree with the G-buffer's own depth
        torch.testing.assert_close(with_line(n, m, depth=depth), expect)


def test_registry_defaults_and_override() -> None:
    assert build_shader("xtoon", outline=5).outline == 5.0
    assert build_shader("cel", outline=2.5).outline == 2.5
    assert build_shader("xtoon", outline=0).outline == 0.0
    assert all(s.outline >= 0 for s in STYLES.values())


@pytest.mark.parametrize(
    "bad,err",
    [
        (-1.0, ParameterError),
        (MAX_OUTLINE_WIDTH + 1, ParameterError),
        (float("nan"), ParameterError),
        (float("inf"), ParameterError),
        ("wide", DTypeError),
        ([2.0], DTypeError),
    ],
)
def test_bad_widths(bad: object, err: type) -> None:
    with pytest.raises(err, match="outline"):
        check_outline_width(bad)
    with pytest.raises(err):
        build_shader("xtoon", outline=bad)


def test_none_widths() -> None:
    assert check_outline_width(None) == 0.0 and check_outline_width("none") == 0.0 and check_outline_width(0) == 0.0


@pytest.mark.parametrize(
    "bad,err",
    [
        ((0.1, 0.2), ShapeError),
        (1.5, ParameterError),
        ("black", DTypeError),
        ((0.0, float("nan"), 0.0), ParameterError),
    ],
)
def test_bad_colours(bad: object, err: type) -> None:
    with pytest.raises(err, match="colour"):
        outline(torch.ones(1, 1, 8, 8), torch.ones(1, 1, 8, 8), colour=bad)
    with pytest.raises(err, match="outline_colour"):
        build_shader("lambert", outline_colour=bad)


def test_bad_tensors() -> None:
    img, m = torch.ones(1, 1, 8, 8), torch.ones(1, 1, 8, 8)
    with pytest.raises(ShapeError, match="depth"):
        outline(img, m, torch.ones(1, 2, 8, 8))
    with pytest.raises(ShapeError, match="mask"):
        outline(img, torch.ones(1, 1, 8, 9))
    with pytest.raises(ShapeError, match="alpha"):
        outline(img, m, rgba=True)
    with pytest.raises(ParameterError, match="depth_jump"):
        outline(img, m, depth_jump=0.0)


def test_non_finite_depth_draws_no_line() -> None:
    m = torch.ones(1, 1, 8, 8)
    z = torch.full((1, 1, 8, 8), 2.0)
    z[..., 3, 3] = float("nan")
    out = outline(torch.ones(1, 1, 8, 8), m, z, width=2.0)
    assert torch.isfinite(out).all()


def test_gradcheck() -> None:
    torch.manual_seed(0)
    # coverage strictly inside (0, 1): E_c jumps where a coverage leaves 0 or 1 (a sliver is shape)
    m = (0.1 + 0.8 * torch.rand(1, 1, 4, 6, dtype=torch.float64)).requires_grad_(True)
    z = (2.0 + 0.5 * torch.rand(1, 1, 4, 6, dtype=torch.float64)).requires_grad_(True)
    img = torch.rand(1, 1, 4, 6, dtype=torch.float64, requires_grad=True)
    # generic points: no ties in the max, no pixel on a kink of the clamps or the smoothstep
    assert torch.autograd.gradcheck(lambda i, mm, zz: outline(i, mm, zz, width=2.3), (img, m, z), atol=1e-6)


@pytest.mark.gl
@pytest.mark.parametrize("width", [1.0, 2.0, 3.5])
@pytest.mark.parametrize("use_depth", [False, True])
def test_glsl_outline_equals_torch(width: float, use_depth: bool) -> None:
    """styles/glsl/outline.glsl (the function the studio page calls), compiled as GLSL 3.30 on the
    headless GL context, against the torch formula."""
    import numpy as np

    from torch_arelief.render.context import create_context
    from torch_arelief.styles.registry import GLSL_DIR

    h, w = 37, 45
    yy, xx = np.mgrid[0:h, 0:w]
    m = np.clip(12.5 - np.hypot(yy - 18.3, xx - 21.7), 0, 1).astype(np.float32)  # a disc, antialiased
    z = np.where(m > 0, 3.0 - 0.5 * (xx > 22), 0).astype(np.float32)  # and a depth step inside it
    src = (
        "#version 330\nprecision highp float;\n"
        + (GLSL_DIR / "outline.glsl").read_text(encoding="utf-8")
        + """
uniform sampler2D cov; uniform sampler2D dep; uniform float width; uniform int useDepth;
out vec4 o;
void main() {
    ivec2 px = ivec2(int(gl_FragCoord.x), textureSize(cov, 0).y - 1 - int(gl_FragCoord.y));
    o = vec4(outlineInk(cov, vec4(1, 0, 0, 0), dep, vec4(1, 0, 0, 0), useDepth != 0, px, width, 0.02));
}"""
    )
    ctx = create_context()
    try:
        import moderngl

        prog = ctx.program(
            vertex_shader="#version 330\nin vec2 p; void main() { gl_Position = vec4(p, 0, 1); }", fragment_shader=src
        )
        vao = ctx.vertex_array(prog, [(ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], "f4").tobytes()), "2f", "p")])
        texs = []
        for unit, a in enumerate((m, z)):  # texel row y = array row y = image row y (row 0 = top)
            t = ctx.texture((w, h), 1, a.tobytes(), dtype="f4")
            t.filter = (moderngl.NEAREST, moderngl.NEAREST)
            t.use(unit)
            texs.append(t)
        prog["cov"], prog["dep"], prog["width"], prog["useDepth"] = 0, 1, width, int(use_depth)
        fbo = ctx.framebuffer([ctx.renderbuffer((w, h), 4, dtype="f4")])
        fbo.use()
        vao.render()
        got = np.frombuffer(fbo.read(components=4, dtype="f4"), "f4").reshape(h, w, 4)[::-1, :, 0]
    finally:
        ctx.release()
    ref = outline_ink(torch.from_numpy(m)[None, None], torch.from_numpy(z)[None, None] if use_depth else None, width)[
        0, 0
    ].numpy()
    assert ref.sum() > 10 * width
    np.testing.assert_allclose(got, ref, atol=1e-5)
