"""Tests for torch_arelief.pipeline: build_shader, load_arm, visualize, rasterize."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from torch import nn

from torch_arelief import ARM, GBuffer
from torch_arelief.errors import ARMError, ParameterError
from torch_arelief.pipeline import (
    DEFAULT_ARMS,
    SHADING_STYLES,
    build_shader,
    load_arm,
    rasterize,
    visualize,
)
from torch_arelief.styles import STYLES

S = 40  # image side in pixels
NUM_SCALES = 2


def dome_gbuffer(size: int = S, half: float = 0.85, dome: float = 0.55) -> GBuffer:
    """An orthographic G-buffer from formulas: a spherical cap on a square plane.

    Pixel centres span [-1, 1]; +Y is up, so row 0 is y = +1. Inside
    ``|x|, |y| < half`` is foreground: a plane facing the camera (n = (0, 0, 1),
    D = (0, 0)) with, inside ``r < dome``, a cap of the unit sphere
    (n = (x, y, sqrt(1 - r^2)), D = (1, 1)/sqrt2). The background frames it.
    The multi-scale normals extra is the normal at every scale.
    """
    c = (torch.arange(size) + 0.5) / size * 2 - 1
    y, x = torch.meshgrid(-c, c, indexing="ij")
    r2 = x**2 + y**2
    fg = ((x.abs() < half) & (y.abs() < half)).float()
    cap = (r2 < dome**2).float() * fg
    z = torch.sqrt((1 - r2).clamp_min(0))
    n = torch.stack([x * cap, y * cap, z * cap + (1 - cap)]) * fg
    conv = torch.full((2, size, size), 1 / math.sqrt(2)) * cap
    depth = (3.0 - z * cap) * fg
    pos = torch.stack([x, y, -depth]) * fg
    return GBuffer.from_tensors(
        n,
        convexity=conv,
        mask=fg[None],
        depth=depth[None],
        position=pos,
        smoothed_normals=n.repeat(NUM_SCALES + 1, 1, 1),
    )


@pytest.fixture(scope="module")
def scene() -> GBuffer:
    return dome_gbuffer()


def shade(style: str, gb: GBuffer, **kw: object) -> torch.Tensor:
    if style == "exaggerated":
        kw.setdefault("num_scales", NUM_SCALES)
    with torch.no_grad():
        return build_shader(style, **kw)(gb)  # type: ignore[arg-type]


# -------------------------------------------------------------- build_shader
@pytest.mark.parametrize("style", SHADING_STYLES)
def test_every_style_shades_the_sphere(style: str, scene: GBuffer) -> None:
    module = build_shader(style, num_scales=NUM_SCALES)
    assert isinstance(module, nn.Module)
    with torch.no_grad():
        out = module(scene)
    channels = 3 if style == "descriptor" else 1
    assert out.shape == (1, channels, S, S)
    assert torch.isfinite(out).all()
    fg = scene.mask[0, 0] > 0
    # the outline (the style's registry default) covers half its width beyond the silhouette
    reach = 2 * int(module.outline / 2 + 1) + 1
    near = torch.nn.functional.max_pool2d(fg[None, None].float(), reach, 1, reach // 2)[0, 0] > 0
    bg_pixels = out[0][:, ~near]
    fg_pixels = out[0][:, fg]
    assert torch.all(bg_pixels == 1.0), "background pixels take the (white) background"
    assert fg_pixels.amax() - fg_pixels.amin() > 0.05, f"{style}: the foreground is constant"
    assert (fg_pixels - 1.0).abs().amax(0).gt(0.05).float().mean() > 0.1, f"{style}: all background"
    assert out.min() >= 0.0 and out.max() <= 1.0 + 1e-6


@pytest.mark.parametrize("style", SHADING_STYLES)
def test_every_style_rgba_without_background(style: str, scene: GBuffer) -> None:
    out = shade(style, scene, background=None, outline=0)
    channels = 3 if style == "descriptor" else 1
    assert out.shape == (1, channels + 1, S, S)
    torch.testing.assert_close(out[:, -1:], scene.mask)
    lined = shade(style, scene, background=None, outline=3)  # the outline is drawn over: alpha grows
    assert lined.shape == out.shape and bool((lined[:, -1:] >= scene.mask - 1e-6).all())
    assert float(lined[:, -1:].sum()) > float(scene.mask.sum())


def test_lambert_follows_the_light(scene: GBuffer) -> None:
    from torch_arelief import Light

    left = shade("lambert", scene, light=Light.from_angles(-90.0, 0.0), outline=0)
    right = shade("lambert", scene, light=Light.from_angles(90.0, 0.0), outline=0)
    # Light from one side brightens that half of the sphere: left and right swap under mirroring.
    cols = scene.mask[0, 0].sum(0) > 0
    l_half = left[0, 0, :, : S // 2][:, cols[: S // 2]]
    r_half = left[0, 0, :, S // 2 :][:, cols[S // 2 :]]
    assert l_half.mean().item() > r_half.mean().item() + 0.05  # the light is on the left (-X)
    torch.testing.assert_close(left, right.flip(-1), atol=1e-4, rtol=0)


def test_parameters_reach_the_module(scene: GBuffer) -> None:
    from torch_arelief.styles import CelShading, CounterShading, ExaggeratedShading

    torch.testing.assert_close(shade("cel", scene, sigma=4.0), CelShading(sigma=4.0)(scene))
    # A large L0 keeps the dome's curvedness low: mid grey instead of black.
    assert not torch.equal(shade("cel", scene, scale=2.0), shade("cel", scene))
    torch.testing.assert_close(
        shade("counter", scene, temperature=0.1, scale=0.2),
        CounterShading(temperature=0.1, scale=0.2, outline=STYLES["counter"].outline)(scene),
    )
    torch.testing.assert_close(
        shade("exaggerated", scene, contrast=5.0),
        ExaggeratedShading(num_scales=NUM_SCALES, contrast=5.0, outline=STYLES["exaggerated"].outline)(scene),
    )


def test_descriptor_is_cel_through_the_colour_code(scene: GBuffer) -> None:
    from torch_arelief.styles import CelShading

    assert DEFAULT_ARMS["descriptor"] == "colorcode"
    torch.testing.assert_close(
        shade("descriptor", scene), CelShading(arm=ARM.preset("colorcode"), outline=STYLES["descriptor"].outline)(scene)
    )
    # A cap is yellow in the colour code: red and green above blue wherever the sphere is curved.
    out = shade("descriptor", scene)[0]
    rim = (scene.mask[0, 0] > 0) & ((out[0] - out[2]) > 0.1)
    assert rim.any()
    assert torch.all(out[1][rim] > out[2][rim])


def test_exaggerated_image_source_needs_no_extras() -> None:
    gb = dome_gbuffer()
    plain = GBuffer(gb.normal, gb.convexity, gb.depth, gb.position, gb.mask)
    out = shade("exaggerated", plain, source="image")
    assert out.shape == (1, 1, S, S) and out[0, 0][gb.mask[0, 0] > 0].std() > 0.02


def test_bad_style() -> None:
    with pytest.raises(ParameterError) as e:
        build_shader("watercolour")
    msg = str(e.value)
    assert "watercolour" in msg and all(s in msg for s in SHADING_STYLES)
    with pytest.raises(ParameterError):
        build_shader("normals")  # a G-buffer view, not a shading module


def test_bad_arm_spec() -> None:
    with pytest.raises(ParameterError) as e:
        build_shader("cel", arm="no_such_preset")
    assert "no_such_preset" in str(e.value) and "convexity" in str(e.value)
    with pytest.raises(ParameterError):
        load_arm(42)


def test_missing_arm_png(tmp_path: Path) -> None:
    with pytest.raises(ARMError, match="missing.png"):
        load_arm(tmp_path / "missing.png")


# -------------------------------------------------------------------- load_arm
def test_load_arm_preset_png_and_arm(tmp_path: Path) -> None:
    preset = load_arm("features")
    assert isinstance(preset, ARM)
    torch.testing.assert_close(preset.texture, ARM.preset("features").texture)

    path = ARM.preset("colorcode", size=32).save(tmp_path / "cc.png")
    from_png = load_arm(str(path))
    assert isinstance(from_png, ARM) and from_png.texture.shape == (3, 32, 32)
    torch.testing.assert_close(
        from_png.texture, ARM.preset("colorcode", size=32).texture, atol=0.5 / 255 + 1e-6, rtol=0
    )
    assert load_arm(path).texture.shape == (3, 32, 32)  # a Path works too

    arm = ARM.constant(0.3, size=4)
    assert load_arm(arm) is arm
    assert load_arm(torch.full((1, 4, 4), 0.7)).texture.shape == (1, 4, 4)


def test_load_arm_defaults() -> None:
    assert load_arm(None) is None
    d = load_arm(None, "relief")
    torch.testing.assert_close(d.texture, ARM.preset("relief").texture)
    # An explicit spec wins over the default.
    torch.testing.assert_close(load_arm("features", "relief").texture, ARM.preset("features").texture)


def test_png_arm_used_by_a_shader(tmp_path: Path, scene: GBuffer) -> None:
    path = ARM.constant(0.25, size=8).save(tmp_path / "flat.png")
    out = shade("cel", scene, arm=str(path))
    fg = scene.mask[0, 0] > 0
    torch.testing.assert_close(out[0, 0][fg], torch.full((int(fg.sum()),), 64 / 255))


# ------------------------------------------------------------------ visualize
def test_visualize_normals(scene: GBuffer) -> None:
    img = visualize(scene, "normals")
    assert img.shape == (1, 3, S, S)
    fg = scene.mask[0, 0] > 0
    torch.testing.assert_close(img[0][:, fg], 0.5 * (scene.normal[0][:, fg] + 1))
    assert torch.all(img[0][:, ~fg] == 1.0)
    # +Y is up: the top of the dome is greener than its bottom; +X right: its right is redder.
    top, bottom = 14, S - 15  # y = +0.275 and -0.275
    assert img[0, 1, top, S // 2] > 0.6 > 0.4 > img[0, 1, bottom, S // 2]
    assert img[0, 0, S // 2, bottom] > 0.6 > 0.4 > img[0, 0, S // 2, top]
    torch.testing.assert_close(img[0, :, 6, 6], torch.tensor([0.5, 0.5, 1.0]))  # the plane faces the camera
    assert visualize(scene, "normals", background=None).shape == (1, 4, S, S)


def test_visualize_curvature(scene: GBuffer) -> None:
    img = visualize(scene, "curvature", background=0.0)
    fg = scene.mask[0, 0] > 0
    cap = 0.5 * (1 + 1 / math.sqrt(2))
    dome = scene.convexity[0, 0] > 0
    assert dome.any() and (fg & ~dome).any()
    # Caps are yellow (k1, k2 > 0), planes mid grey, the background the background.
    torch.testing.assert_close(img[0][:, dome], torch.tensor([cap, cap, 0.5])[:, None].expand(3, int(dome.sum())))
    torch.testing.assert_close(img[0][:, fg & ~dome], torch.full((3, int((fg & ~dome).sum())), 0.5))
    assert torch.all(img[0][:, ~fg] == 0.0)


def test_visualize_bad_what(scene: GBuffer) -> None:
    with pytest.raises(ParameterError, match=r"'normals' or 'curvature', got 'depth'"):
        visualize(scene, "depth")


# ------------------------------------------------------------------ rasterize
@pytest.mark.gl
def test_rasterize_builtin_scene() -> None:
    gb = rasterize(size=(48, 64))
    assert isinstance(gb, GBuffer)
    assert gb.normal.shape == (1, 3, 48, 64) and gb.mask.shape == (1, 1, 48, 64)
    cover = gb.mask.mean().item()
    assert 0.05 < cover < 1.0
    fg = gb.mask[0, 0] > 0
    norms = gb.normal[0].norm(dim=0)
    torch.testing.assert_close(norms[fg], torch.ones(int(fg.sum())), atol=1e-3, rtol=0)
    assert torch.all(gb.normal[0][:, ~fg] == 0)
    assert (gb.normal[0, 2][fg] > 0).float().mean() > 0.95  # front-facing: n_z > 0
    assert "smoothed_normals" not in gb.extras


@pytest.mark.gl
def test_rasterize_with_smoothed_normals() -> None:
    gb = rasterize(size=(48, 64), num_scales=2)
    sn = gb.extras["smoothed_normals"]
    assert sn.shape == (1, 9, 48, 64)
    fg = gb.mask[0, 0] > 0.5
    for i in range(3):
        lengths = sn[0, 3 * i : 3 * i + 3].norm(dim=0)[fg]
        torch.testing.assert_close(lengths, torch.ones_like(lengths), atol=1e-3, rtol=0)
    # The scene shades end to end with the object-space normals.
    with torch.no_grad():
        out = build_shader("exaggerated", num_scales=2)(gb)
    assert out.shape == (1, 1, 48, 64) and out[0, 0][fg].std() > 0.02


def test_one_rasterize_the_pipeline_takes_the_renderers_arguments() -> None:
    import inspect

    from torch_arelief import defaults
    from torch_arelief.render import rasterizer as R

    ren = list(inspect.signature(R.rasterize).parameters.values())
    pipe = inspect.signature(rasterize).parameters
    # the renderer's arguments first, in its order, with its names and kinds; then the view's keywords
    assert list(pipe)[: len(ren)] == [p.name for p in ren]
    for p in ren:
        assert pipe[p.name].kind == p.kind, p.name
        if p.default is not inspect.Parameter.empty:
            assert pipe[p.name].default == p.default, p.name
    extra = list(pipe.values())[len(ren) :]
    assert [p.name for p in extra] == [
        "yaw",
        "pitch",
        "projection",
        "up",
        "num_scales",
        "denoise",
        "refine",
        "zoom",
        "progress",
        "name",
    ]
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in extra)
    assert pipe["samples"].default == defaults.SAMPLES == 4
    assert pipe["size"].default == defaults.SIZE
    # the renderer's constructor and call take the same names
    call = set(inspect.signature(R.GLRasterizer.__call__).parameters) - {"self"}
    init = set(inspect.signature(R.GLRasterizer.__init__).parameters) - {"self", "context"}
    assert set(p.name for p in ren) == call | init


def test_rasterize_checks_samples_before_any_work(monkeypatch: pytest.MonkeyPatch) -> None:
    import torch_arelief.pipeline as P

    monkeypatch.setattr(P, "builtin_scene", lambda: pytest.fail("the scene was built"))
    with pytest.raises(ParameterError, match="samples: expected 1 .no supersampling.*got 0"):
        rasterize(size=(8, 8), samples=0)
    with pytest.raises(ParameterError, match="samples"):
        rasterize(size=(8, 8), samples=5)


@pytest.mark.gl
def test_rasterize_computes_the_curvature_and_passes_it(monkeypatch: pytest.MonkeyPatch) -> None:
    import torch_arelief.pipeline as P

    calls = []
    real = P.principal_curvatures
    monkeypatch.setattr(P, "principal_curvatures", lambda m: calls.append(m) or real(m))
    gb = rasterize(size=(48, 64), denoise=False)
    assert len(calls) == 1
    fg = gb.mask[0, 0] > 0.5
    assert (gb.convexity[0][:, fg].norm(dim=0) > 0.5).float().mean() > 0.3  # the scene's D arrived
    zero = rasterize(size=(48, 64), curvature=torch.zeros(calls[0].num_vertices, 2))
    assert len(calls) == 1 and (zero.convexity == 0).all()
    # denoise=True (the default) takes the curvature from geometry.denoise.denoised_mesh instead
    denoised = []
    real_dn = P.denoised_mesh
    monkeypatch.setattr(P, "denoised_mesh", lambda m, p=None: denoised.append(m) or real_dn(m, p))
    gd = rasterize(size=(48, 64))
    assert len(calls) == 1 and len(denoised) == 1
    assert (gd.convexity[0][:, fg].norm(dim=0) > 0.5).float().mean() > 0.3
