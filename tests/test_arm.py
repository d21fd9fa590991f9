"""ARM: axis convention, presets, PNG round trip, painting tools, gradients, errors, ONNX."""

from __future__ import annotations

import math

import pytest
import torch
from PIL import Image

from torch_arelief import ARM, ARMLookup, arm_lookup
from torch_arelief.arm import COLORCODE_ANCHORS, relief_value
from torch_arelief.errors import ARMError, DeviceError, DTypeError, ParameterError, ShapeError

SQ2 = math.sqrt(2.0)


def descriptor_grid(n: int = 41, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``(1, 2, n, n)``: s1 increasing along columns, s2 along rows, avoiding texel-boundary ties."""
    t = (torch.arange(n, dtype=torch.float64) + 0.37) / n * 2 - 1
    s1 = t.view(1, n).expand(n, n)
    s2 = t.view(n, 1).expand(n, n)
    return torch.stack([s1, s2])[None].to(dtype)


def one_hot(row: int, col: int, size: int = 9) -> torch.Tensor:
    tex = torch.zeros(1, size, size)
    tex[0, row, col] = 1.0
    return tex


def lit_matches(tex: torch.Tensor, k1: float, k2: float, size: int = 9) -> bool:
    """Nearest lookup lights exactly the pixels whose S is nearest the texel at (k1, k2)."""
    s = descriptor_grid()
    r = arm_lookup(s, tex, mode="nearest")[0, 0]
    half = 1.0 / (size - 1)  # half the texel spacing 2/(size-1)
    expected = ((s[0, 0] - k1).abs() < half) & ((s[0, 1] - k2).abs() < half)
    return bool(expected.any()) and torch.equal(r > 0.5, expected)


# texel (row, col) -> descriptor; spacing 0.25 on a 9x9 map: col = (k1 + 1)*4, row = (1 - k2)*4
@pytest.mark.parametrize("k1,k2", [(0.5, -0.5), (0.75, -0.25), (-0.25, 0.75)])
def test_one_hot_texel_lights_its_descriptor(k1: float, k2: float) -> None:
    col, row = round((k1 + 1) * 4), round((1 - k2) * 4)
    tex = one_hot(row, col)
    assert lit_matches(tex, k1, k2)
    # The test is sensitive to each axis: a map read with a flipped axis fails it.
    assert not lit_matches(tex.flip(-1), k1, k2), "a flipped k1 axis must not pass"
    assert not lit_matches(tex.flip(-2), k1, k2), "a flipped k2 axis must not pass"
    assert not lit_matches(tex.transpose(-1, -2), k1, k2) or k1 == -k2, "swapped axes must not pass"


def test_one_hot_bilinear_footprint() -> None:
    # With bilinear, a single texel's footprint is the open square of side 2 spacings around it.
    tex = one_hot(6, 7)  # k1 = 0.75, k2 = -0.5
    s = descriptor_grid()
    r = arm_lookup(s, tex)[0, 0]
    inside = ((s[0, 0] - 0.75).abs() < 0.25) & ((s[0, 1] + 0.5).abs() < 0.25)
    assert torch.equal(r > 1e-6, inside)
    tent = (1 - (s[0, 0] - 0.75).abs() / 0.25).clamp(min=0) * (1 - (s[0, 1] + 0.5).abs() / 0.25).clamp(min=0)
    torch.testing.assert_close(r, tent, atol=1e-5, rtol=0)


def test_coords_share_the_lookup_mapping() -> None:
    arm = ARM.preset("colorcode", size=17)
    c = arm.coords()
    assert c[:, 0, 0].tolist() == [-1.0, 1.0]  # top-left: k1 = -1, k2 = +1
    assert c[:, -1, -1].tolist() == [1.0, -1.0]  # bottom-right
    # Looking up every texel's own coordinates returns the texture itself.
    out = arm(c[None])[0]
    torch.testing.assert_close(out, arm.texture, atol=1e-5, rtol=0)


def test_lookup_batched_textures_and_broadcast(device: torch.device) -> None:
    s = descriptor_grid(7).to(device).expand(2, -1, -1, -1)
    texs = torch.stack([torch.full((1, 5, 5), 0.2), torch.full((1, 5, 5), 0.9)]).to(device)
    out = arm_lookup(s, texs)
    assert out.shape == (2, 1, 7, 7)
    assert torch.allclose(out[0], torch.tensor(0.2, device=device)) and torch.allclose(
        out[1], torch.tensor(0.9, device=device)
    )
    out1 = arm_lookup(s, texs[:1])  # one texture broadcasts over the batch
    assert torch.allclose(out1, torch.tensor(0.2, device=device))


def test_outside_disk_reads_border() -> None:
    tex = ARM.preset("relief", size=33)
    far = torch.tensor([5.0, -0.0]).view(1, 2, 1, 1)
    edge = torch.tensor([1.0, -0.0]).view(1, 2, 1, 1)
    torch.testing.assert_close(tex(far), tex(edge))


# ------------------------------------------------------------------ presets
def lookup_dir(arm: ARM, angle_deg: float, radius: float) -> torch.Tensor:
    a = math.radians(angle_deg)
    s = torch.tensor([radius * math.cos(a), radius * math.sin(a)], dtype=arm.texture.dtype).view(1, 2, 1, 1)
    return arm(s)[0, :, 0, 0]


def test_colorcode_anchors() -> None:
    arm = ARM.preset("colorcode", size=257)
    assert arm.channels == 3
    torch.testing.assert_close(lookup_dir(arm, 0, 0.0), torch.ones(3))  # planes white
    for angle, rgb in COLORCODE_ANCHORS:
        got = lookup_dir(arm, angle, 1.0)
        torch.testing.assert_close(got, torch.tensor(rgb), atol=0.02, rtol=0)
    # the named colours: yellow, green, blue, red, pink
    cap, cyl, saddle, concave, cup = (lookup_dir(arm, a, 1.0) for a, _ in COLORCODE_ANCHORS)
    assert cap[0] > 0.9 and cap[1] > 0.9 and cap[2] < 0.1
    assert cyl[1] > 0.7 and cyl[0] < 0.1 and cyl[2] < 0.1
    assert saddle[2] > 0.9 and saddle[0] < 0.1
    assert concave[0] > 0.9 and concave[1] < 0.1 and concave[2] < 0.1
    assert cup[0] > 0.9 and 0.2 < cup[1] < 0.6 and 0.5 < cup[2] < 0.9
    # saturation grows with |S|: distance from white increases along a ray
    d = [float((1 - lookup_dir(arm, -45, r)).abs().sum()) for r in (0.1, 0.4, 0.7, 1.0)]
    assert d == sorted(d) and d[0] < d[-1]
    # the unreachable half mirrors the reachable one across the diagonal
    torch.testing.assert_close(lookup_dir(arm, 90 - (-60), 0.8), lookup_dir(arm, -60, 0.8), atol=1e-4, rtol=0)


def test_features_preset() -> None:
    arm = ARM.preset("features", size=129)
    assert arm.channels == 1
    assert float(lookup_dir(arm, 20, 0.05)) == pytest.approx(1.0, abs=1e-4)  # planar filtered out
    for angle in (45, 0, -45, -90, -135):  # convex and concave features both dark
        assert float(lookup_dir(arm, angle, 0.95)) < 0.01


def test_convexity_preset() -> None:
    arm = ARM.preset("convexity", size=129)
    assert float(lookup_dir(arm, 45, 0.9)) < 0.01  # cap: black
    assert float(lookup_dir(arm, 0, 0.9)) < 0.01  # convex cylinder: black
    assert float(lookup_dir(arm, -135, 0.9)) > 0.99  # cup: white
    assert float(lookup_dir(arm, -90, 0.9)) > 0.99  # concave cylinder: white
    assert float(lookup_dir(arm, -45, 0.9)) == pytest.approx(0.5, abs=0.01)  # saddle: grey
    assert float(lookup_dir(arm, 10, 0.03)) == pytest.approx(0.5, abs=0.02)  # planar: grey


def test_relief_preset() -> None:
    arm = ARM.preset("relief", size=129)
    assert float(lookup_dir(arm, 45, 0.9)) > 0.99
    assert float(lookup_dir(arm, 0, 0.9)) > 0.99
    for angle in (-45, -90, -135):
        assert float(lookup_dir(arm, angle, 0.9)) < 0.01
    assert float(lookup_dir(arm, 0, 0.0)) < 0.01
    # smooth in |S|: monotone along the convex ray
    v = [float(lookup_dir(arm, 45, r)) for r in (0.0, 0.1, 0.2, 0.3, 0.5)]
    assert v == sorted(v) and 0 < v[2] < 1


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_preset_device_dtype(device: torch.device, dtype: torch.dtype) -> None:
    arm = ARM.preset("convexity", size=16, device=device, dtype=dtype)
    assert arm.texture.device.type == device.type and arm.texture.dtype == dtype
    assert isinstance(arm.texture, torch.Tensor) and not arm.learnable
    assert "texture" in dict(arm.named_buffers())


# ---------------------------------------------------------------- PNG io
@pytest.mark.parametrize("channels,mode", [(1, "L"), (3, "RGB"), (4, "RGBA")])
def test_png_round_trip_orientation(tmp_path, channels: int, mode: str) -> None:
    tex = torch.zeros(channels, 9, 11)
    tex[:, 0, 8] = 1.0  # top row (k2 = +1), column 8 (k1 = 0.6)
    tex[:, 5, 2] = 0.4
    if channels == 4:
        tex[3] = 1.0
    arm = ARM(tex)
    p = arm.save(tmp_path / "arm.png")
    with Image.open(p) as im:
        assert im.mode == mode and im.size == (11, 9)
        px = im.getpixel((8, 0))
        assert (px if channels == 1 else px[0]) == 255  # PNG row 0 is k2 = +1
    back = ARM.load(p)
    assert back.channels == channels
    torch.testing.assert_close(back.texture, tex, atol=1 / 255, rtol=0)
    s = torch.tensor([0.6, 1.0]).view(1, 2, 1, 1)
    assert float(back(s)[0, 0]) == pytest.approx(1.0)


def test_load_errors(tmp_path) -> None:
    with pytest.raises(ARMError, match="no such"):
        ARM.load(tmp_path / "missing.png")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png at all")
    with pytest.raises(ARMError, match="not a readable image"):
        ARM.load(bad)
    with pytest.raises(ARMError, match="does not exist"):
        ARM.constant(0.5, size=4).save(tmp_path / "nope" / "x.png")


# ------------------------------------------------------------- painting
def at(arm: ARM, s1: float, s2: float) -> torch.Tensor:
    return arm(torch.tensor([s1, s2], dtype=arm.texture.dtype).view(1, 2, 1, 1))[0, :, 0, 0]


def test_paint_brush_falloff() -> None:
    arm = ARM.constant(0.0, size=101)
    out = arm.paint((0.3, -0.2), radius=0.2, value=1.0, opacity=1.0, hardness=0.5)
    assert out is arm
    assert float(at(arm, 0.3, -0.2)) == pytest.approx(1.0, abs=1e-5)  # full inside hardness * radius
    assert float(at(arm, 0.3 + 0.09, -0.2)) == pytest.approx(1.0, abs=1e-5)
    assert float(at(arm, 0.3 + 0.25, -0.2)) == 0.0  # nothing beyond the radius
    assert float(at(arm, -0.3, 0.2)) == 0.0
    ring = [float(at(arm, 0.3, -0.2 - d)) for d in (0.1, 0.13, 0.16, 0.19)]
    assert ring == sorted(ring, reverse=True) and 0 < ring[1] < 1  # smooth falloff
    # opacity blends; colour on RGB
    arm.paint((0.3, -0.2), 0.05, 0.0, opacity=0.25)
    assert float(at(arm, 0.3, -0.2)) == pytest.approx(0.75, abs=1e-5)
    rgb = ARM.constant((1.0, 1.0, 1.0), size=33, channels=3).paint((0.0, 0.0), 0.1, (1.0, 0.0, 0.0), hardness=1.0)
    torch.testing.assert_close(at(rgb, 0, 0), torch.tensor([1.0, 0.0, 0.0]))


def test_erase_and_fill() -> None:
    arm = ARM.preset("convexity", size=65)
    orig = arm.texture.clone()
    arm.paint((0.5, -0.5), 0.3, 0.8).paint((-0.5, -0.6), 0.2, 0.1)
    assert not torch.equal(arm.texture, orig)
    arm.erase((0.5, -0.5), 0.35, hardness=1.0).erase((-0.5, -0.6), 0.25, hardness=1.0)
    torch.testing.assert_close(arm.texture, orig)
    arm.erase((0.0, 0.0), 0.2, background=0.0, hardness=1.0)
    assert float(at(arm, 0.0, 0.0)) == 0.0
    arm.fill(0.3)
    assert torch.allclose(arm.texture, torch.tensor(0.3))
    arm.erase((0, 0), 3.0, hardness=1.0)  # radius covering the whole map restores everything
    torch.testing.assert_close(arm.texture, orig)
    loaded = ARM(torch.full((1, 8, 8), 0.6)).fill(0.0).erase((0, 0), 5.0, hardness=1.0)
    assert torch.allclose(loaded.texture, torch.tensor(0.6))


def test_pick_writes_at_the_pixel_descriptor() -> None:
    g = torch.Generator().manual_seed(0)
    s = torch.rand(2, 2, 12, 16, generator=g) * 1.6 - 0.8
    arm = ARM.constant(0.0, size=129)
    arm.pick(s, pixel=(3, 5), value=1.0, radius=0.05, batch=1)
    r = arm(s)
    assert float(r[1, 0, 3, 5]) == pytest.approx(1.0, abs=1e-4)
    assert arm.last_pick == pytest.approx(tuple(s[1, :, 3, 5].tolist()))
    far = (s - s[1:2, :, 3:4, 5:6]).norm(dim=1, keepdim=True) > 0.08
    assert float(r[far].abs().max()) == 0.0


def test_painting_errors() -> None:
    arm = ARM.constant(0.0, size=16)
    for kw, err in [
        (dict(radius=0.0), ParameterError),
        (dict(radius=-1.0), ParameterError),
        (dict(opacity=1.5), ParameterError),
        (dict(opacity=-0.1), ParameterError),
        (dict(value=2.0), ParameterError),
        (dict(value=(0.1, 0.2)), ParameterError),
        (dict(value="red"), DTypeError),
        (dict(center=(0.0,)), ParameterError),
        (dict(center=(3.0, 0.0)), ParameterError),
        (dict(hardness=2.0), ParameterError),
    ]:
        args = dict(center=(0.0, 0.0), radius=0.1, value=0.5)
        args.update(kw)
        with pytest.raises(err):
            arm.paint(**args)
    s = torch.zeros(1, 2, 4, 6)
    with pytest.raises(ParameterError, match="row in"):
        arm.pick(s, pixel=(4, 0), value=1.0)
    with pytest.raises(ParameterError, match="col in"):
        arm.pick(s, pixel=(0, -1), value=1.0)
    with pytest.raises(ParameterError, match="batch"):
        arm.pick(s, pixel=(0, 0), value=1.0, batch=1)
    with pytest.raises(ParameterError, match="pixel"):
        arm.pick(s, pixel=(0.5, 1), value=1.0)  # type: ignore[arg-type]
    with pytest.raises(ShapeError):
        arm.pick(torch.zeros(1, 3, 4, 4), pixel=(0, 0), value=1.0)
    with pytest.raises(ARMError, match="shape"):
        arm.erase((0, 0), 0.1, background=torch.zeros(1, 3, 3))
    with pytest.raises(ParameterError):
        arm.fill(-0.5)


# ------------------------------------------------------------ gradients
def test_learnable_arm_gets_gradients() -> None:
    arm = ARM.preset("relief", size=17, learnable=True)
    assert arm.learnable and isinstance(arm.texture, torch.nn.Parameter)
    assert [n for n, _ in arm.named_parameters()] == ["texture"]
    s = torch.tensor([0.5, -0.5]).view(1, 2, 1, 1)
    arm(s).sum().backward()
    g = arm.texture.grad
    assert g is not None and float(g.sum()) == pytest.approx(1.0)
    assert float(g[0, 12, 12]) == pytest.approx(1.0)  # S lands exactly on texel (k1=.5, k2=-.5)
    p = torch.nn.Parameter(torch.full((1, 4, 4), 0.5))
    assert ARM(p).texture is p  # a given Parameter is used as is


def test_gradcheck_lookup_wrt_s_and_texture() -> None:
    g = torch.Generator().manual_seed(1)
    tex = torch.rand(3, 6, 6, generator=g, dtype=torch.float64).requires_grad_()
    # texel spacing 0.4: keep S strictly inside cells, away from the kinks of bilinear interpolation
    cell = torch.randint(0, 5, (1, 2, 3, 4), generator=g).double()
    frac = 0.2 + 0.6 * torch.rand(1, 2, 3, 4, generator=g, dtype=torch.float64)
    s = (-1 + 0.4 * (cell + frac)).requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: arm_lookup(a, b), (s, tex), eps=1e-6, atol=1e-6)


def test_function_equals_modules() -> None:
    arm = ARM.preset("colorcode", size=33)
    s = descriptor_grid(9)
    ref = arm_lookup(s, arm.texture)
    torch.testing.assert_close(arm(s), ref)
    torch.testing.assert_close(ARMLookup(arm)(s), ref)
    torch.testing.assert_close(ARMLookup()(s, arm), ref)
    torch.testing.assert_close(ARMLookup(arm.texture)(s), ref)
    torch.testing.assert_close(ARM(arm.texture, mode="nearest")(s), arm_lookup(s, arm, mode="nearest"))


def test_relief_value_on_plane_reads_the_centre() -> None:
    n = torch.zeros(1, 3, 10, 10)
    n[:, 2] = 1
    d = torch.zeros(1, 2, 10, 10)
    d[:, 0] = 1.0
    tex = ARM.preset("convexity", size=33)
    r = relief_value(n, d, torch.ones(1, 1, 10, 10), tex)
    assert torch.allclose(r, torch.tensor(0.5), atol=1e-4)  # a plane has S = 0 whatever D is


# ------------------------------------------------------------------ errors
def test_lookup_errors() -> None:
    tex = torch.rand(1, 8, 8)
    s = torch.zeros(2, 2, 4, 4)
    with pytest.raises(ShapeError, match="4-D"):
        arm_lookup(torch.zeros(2, 4, 4), tex)
    with pytest.raises(ShapeError, match="2 channels"):
        arm_lookup(torch.zeros(2, 3, 4, 4), tex)
    with pytest.raises(ShapeError, match=r"\(C, h, w\)"):
        arm_lookup(s, torch.rand(8, 8))
    with pytest.raises(ShapeError, match="C = 1, 3 or 4"):
        arm_lookup(s, torch.rand(2, 8, 8))
    with pytest.raises(ShapeError, match="batch"):
        arm_lookup(s, torch.rand(3, 1, 8, 8))
    with pytest.raises(DTypeError, match="floating"):
        arm_lookup(s.long(), tex)
    with pytest.raises(DTypeError, match="floating"):
        arm_lookup(s, (tex * 255).to(torch.uint8))
    # Mixed dtypes are the precision policy's to resolve, not an error (issue 24): a float64
    # texture beside a float32 S is looked up in float64 and returned in S's dtype.
    mixed = arm_lookup(s, tex.double())
    assert mixed.dtype == torch.float32
    torch.testing.assert_close(mixed, arm_lookup(s.double(), tex.double()).float())
    with pytest.raises(DeviceError, match="meta"):
        arm_lookup(s, tex.to("meta"))
    with pytest.raises(DTypeError, match="Tensor"):
        arm_lookup(s, [[0.0]])  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="mode"):
        arm_lookup(s, tex, mode="cubic")
    with pytest.raises(ARMError, match="no ARM"):
        ARMLookup()(s)


def test_arm_construction_errors() -> None:
    with pytest.raises(ARMError, match=r"\(C, h, w\)"):
        ARM(torch.rand(8, 8))
    with pytest.raises(ARMError, match="C = 1, 3 or 4"):
        ARM(torch.rand(2, 8, 8))
    with pytest.raises(ARMError, match="h, w >= 2"):
        ARM(torch.rand(1, 1, 8))
    with pytest.raises(ARMError, match=r"\[0, 1\]"):
        ARM(torch.full((1, 4, 4), 1.5))
    with pytest.raises(ARMError, match=r"\[0, 1\]"):
        ARM(torch.full((1, 4, 4), float("nan")))
    with pytest.raises(DTypeError):
        ARM(torch.zeros(1, 4, 4, dtype=torch.uint8))
    with pytest.raises(ParameterError, match="preset"):
        ARM.preset("sketchy")
    with pytest.raises(ParameterError, match="size"):
        ARM.preset("relief", size=1)
    with pytest.raises(DTypeError, match="size"):
        ARM.preset("relief", size=16.0)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="channels"):
        ARM.constant(0.5, size=4, channels=2)
    with pytest.raises(ParameterError, match="mode"):
        ARM(torch.rand(1, 4, 4), mode="area")


# -------------------------------------------------------------------- ONNX
@pytest.mark.numerics
def test_onnx_export_dynamic_hw(tmp_path) -> None:
    """onnxruntime's GridSample against torch's grid_sample (scalar or vectorised by CPU capability).

    Bound, float32 (u = 2**-24): S (|S| <= 1.1) maps to texel coordinates ``(S + 1) / 2 (size - 1)``,
    so a rounding of S moves the sample by <= 15.5 * 1.1 u texels, i.e. the output by <= 17 u times
    the ARM's largest texel step (0.103 for colorcode at 32): 1.8 u; the bilinear arithmetic on
    values <= 1 (two weights, four products, three sums) adds <= 10 u. Two runtimes: <= 2 * 12 u =
    24 u = 1.4e-6, inside atol = 1e-5 (measured 3 u: 1.8e-7 default, 1.2e-7 avx2).
    """
    ort = pytest.importorskip("onnxruntime")
    arm = ARM.preset("colorcode", size=32).eval()
    g = torch.Generator().manual_seed(2)
    s = torch.rand(1, 2, 16, 20, generator=g) * 2 - 1
    path = tmp_path / "arm.onnx"
    h, w = torch.export.Dim("H", min=2), torch.export.Dim("W", min=2)
    torch.onnx.export(
        arm,
        (s,),
        str(path),
        input_names=["S"],
        output_names=["rgb"],
        opset_version=18,
        dynamic_shapes={"s": {2: h, 3: w}},
        dynamo=True,
        external_data=False,
    )
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for shape in [(1, 2, 16, 20), (1, 2, 13, 7)]:  # a second, odd size catches specialisation
        x = torch.rand(*shape, generator=g) * 2.2 - 1.1
        (got,) = sess.run(None, {sess.get_inputs()[0].name: x.numpy()})
        torch.testing.assert_close(torch.from_numpy(got), arm(x), atol=1e-5, rtol=0)
