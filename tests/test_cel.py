"""Cel shading: r over the background, RGBA, module == function, Fig. 1d grey levels on analytic buffers."""

from __future__ import annotations

import pytest
import torch
from test_relief import cup, cylinder, interior, plane, saddle, sphere

from torch_arelief import ARM, CelShading, GBuffer, apparent_relief, arm_lookup, cel_shading
from torch_arelief.errors import DeviceError, DTypeError, ShapeError


def _disk_mask(size: int = 12) -> torch.Tensor:
    yy, xx = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    m = (((yy - size / 2) ** 2 + (xx - size / 2) ** 2) < (size / 3) ** 2).float()
    return m[None, None]


def test_cel_is_r_over_background(device: torch.device) -> None:
    g = torch.Generator().manual_seed(0)
    r = torch.rand(2, 1, 12, 12, generator=g).to(device)
    m = _disk_mask().expand(2, -1, -1, -1).clone().to(device)
    m[1, 0, 6, 6] = 0.25  # fractional coverage blends
    out = cel_shading(r, m, background=0.7)
    torch.testing.assert_close(out, r * m + 0.7 * (1 - m))
    fg, bg = m > 0.99, m == 0
    assert torch.equal(out[fg], r[fg]) and torch.allclose(out[bg], torch.tensor(0.7, device=device))
    rgb = cel_shading(r, m, background=(1.0, 0.0, 0.0))
    assert rgb.shape == (2, 3, 12, 12)
    assert torch.allclose(rgb[:, 0][bg[:, 0]], torch.tensor(1.0, device=device))


def test_cel_rgba_output() -> None:
    r = torch.rand(1, 3, 10, 10)
    m = _disk_mask(10)
    out = cel_shading(r, m, background=None)
    assert out.shape == (1, 4, 10, 10)
    torch.testing.assert_close(out[:, 3:], m)
    torch.testing.assert_close(out[:, :3], r * (m > 0))
    # an RGBA ARM's alpha multiplies the coverage
    r4 = torch.cat([r, torch.full((1, 1, 10, 10), 0.5)], dim=1)
    out4 = cel_shading(r4, m, background=0.0)
    torch.testing.assert_close(out4, r * m * 0.5)


def test_module_equals_function() -> None:
    n, d, m = sphere(10, size=32)
    arm = ARM.preset("features", size=65)
    ref = cel_shading(arm_lookup(apparent_relief(n, d, m, 1.5, 0.08), arm), m, 0.25)
    mod = CelShading(arm, sigma=1.5, scale=0.08, background=0.25)
    torch.testing.assert_close(mod(n, d, m), ref)
    torch.testing.assert_close(mod(GBuffer.from_tensors(n, d, m)), ref)
    torch.testing.assert_close(CelShading(arm.texture, 1.5, 0.08, 0.25)(n, d, m), ref)
    assert isinstance(CelShading().arm, ARM) and CelShading().arm.channels == 1


@pytest.mark.parametrize(
    "make,expected",
    [
        (lambda: sphere(16, size=48), 0.0),  # convex: black
        (lambda: cylinder(12, size=48), 0.0),  # convex cylinder: black
        (lambda: cup(16, size=48), 1.0),  # concave: white
        (lambda: saddle(size=48), 0.5),  # saddle: grey
        (lambda: plane(size=48), 0.5),  # planar: grey
    ],
    ids=["sphere", "cylinder", "cup", "saddle", "plane"],
)
def test_convexity_preset_on_analytic_buffers(make, expected: float) -> None:
    n, d, m = make()
    out = CelShading(background=0.9)(n, d, m)  # default ARM: the "convexity" preset
    fg = interior(m, 3)
    vals = out[0, 0][fg]
    assert int(fg.sum()) > 50
    assert float((vals - expected).abs().max()) < 0.06, (float(vals.min()), float(vals.max()))
    assert torch.allclose(out[0, 0][m[0, 0] == 0], torch.tensor(0.9))


def test_cel_errors() -> None:
    r, m = torch.rand(1, 1, 8, 8), torch.ones(1, 1, 8, 8)
    with pytest.raises(ShapeError):
        cel_shading(r[0], m)
    with pytest.raises(ShapeError, match="C = 1, 3 or 4"):
        cel_shading(torch.rand(1, 2, 8, 8), m)
    with pytest.raises(ShapeError, match="mask"):
        cel_shading(r, torch.ones(1, 1, 8, 7))
    with pytest.raises(DTypeError, match="floating"):
        cel_shading(r.to(torch.int64), m)
    with pytest.raises(DeviceError):
        cel_shading(r, m.to("meta"))
    with pytest.raises(TypeError, match="GBuffer"):
        CelShading()(r)
