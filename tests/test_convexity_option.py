"""``convexity="auto" | "mesh" | "image"`` on every module that uses D (issue 11, item 6).

The image variant of a module must equal the mesh variant fed with
``image_convexity`` computed by hand; ``"auto"`` must pick the G-buffer's D
exactly when it carries one; unknown values and ``"mesh"`` without a D are
typed errors.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _analytic_surfaces import raycast  # noqa: E402

from torch_arelief import (  # noqa: E402
    ApparentRelief,
    CelShading,
    CounterShading,
    ExaggeratedShading,
    GBuffer,
    XToonShading,
    apparent_relief,
)
from torch_arelief.errors import ParameterError  # noqa: E402
from torch_arelief.image import ImageConvexity, Intrinsics, image_convexity  # noqa: E402
from torch_arelief.image.option import carries_convexity  # noqa: E402

FOV = 40.0
CAM = Intrinsics.perspective(FOV)

# Every module that reads D (LambertShading reads none).
MODULES = {
    "ApparentRelief": lambda **kw: ApparentRelief(sigma=1.5, **kw),
    "CelShading": lambda **kw: CelShading(sigma=1.5, **kw),
    "XToonShading": lambda **kw: XToonShading(toon="two-tone", **kw),
    "CounterShading": lambda **kw: CounterShading(**kw),
    "ExaggeratedShading": lambda **kw: ExaggeratedShading(num_scales=2, source="image", **kw),
}


@pytest.fixture(scope="module")
def egg() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    n, d, m, _ = raycast("eggcrate", 40, FOV)
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))[None].float()  # noqa: E731
    return t(n), t(d), t(m)


def _close(a: torch.Tensor, b: torch.Tensor) -> None:
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_image_variant_equals_image_convexity_by_hand(name: str, egg) -> None:
    n, d, m = egg
    make = MODULES[name]
    ic = ImageConvexity(CAM, sigma=1.0)
    d_hand = image_convexity(n, m, depth=d, camera=CAM, sigma=1.0)
    assert float(d_hand.abs().sum()) > 0  # a curved surface: D is not trivially 0
    mesh = make(convexity="mesh")
    want = mesh(n, d_hand, m)
    image = make(convexity=ic)
    assert image.convexity_source == "image"
    _close(image(n, m, depth=d), want)
    _close(image(GBuffer.from_tensors(n, mask=m, depth=d)), want)  # the G-buffer's depth is used
    # "image" ignores a D the G-buffer carries
    _close(image(GBuffer.from_tensors(n, torch.zeros_like(d_hand), m, depth=d)), want)
    # the string form uses the default ImageConvexity (orthographic, no pre-smoothing)
    _close(make(convexity="image")(n, m), mesh(n, image_convexity(n, m), m))


def test_function_equals_module(egg) -> None:
    n, d, m = egg
    dd = image_convexity(n, m, depth=d, camera=CAM)
    _close(ApparentRelief(sigma=1.5, convexity=ImageConvexity(CAM))(n, m, depth=d), apparent_relief(n, dd, m, 1.5))
    _close(ApparentRelief(sigma=1.5, convexity="mesh")(n, dd, m), apparent_relief(n, dd, m, 1.5))
    _close(ApparentRelief(sigma=1.5)(n, dd, m), apparent_relief(n, dd, m, 1.5))  # auto + full tensors: mesh


@pytest.mark.parametrize("name", sorted(MODULES))
def test_auto_follows_what_the_gbuffer_carries(name: str, egg) -> None:
    n, d, m = egg
    make = MODULES[name]
    full = GBuffer.from_images(n, depth=d, mask=m, camera=CAM)  # D and k filled in
    bare = GBuffer.from_images(n, depth=d, mask=m, camera=CAM, curvature=False)
    assert carries_convexity(full) and not carries_convexity(bare)
    assert "curvature" not in bare.extras and float(bare.convexity.abs().max()) == 0
    auto, mesh, image = make(), make(convexity="mesh"), make(convexity=ImageConvexity(CAM))
    _close(auto(full), mesh(full))
    _close(auto(bare), make(convexity="image")(bare))  # auto falls back to the module's own image path
    # the bare buffer's image D is what from_images would have stored (there computed in float64)
    torch.testing.assert_close(image(bare), mesh(full), rtol=1e-4, atol=1e-4)
    with pytest.raises(ParameterError, match="convexity='mesh'"):
        mesh(bare)
    with pytest.raises(ParameterError, match="convexity='mesh'"):
        mesh(GBuffer.from_tensors(n, mask=m))
    # a G-buffer with a user D but no curvature extra carries it
    dd = image_convexity(n, m, depth=d, camera=CAM)
    user = GBuffer.from_tensors(n, 0.5 * dd, m)
    assert carries_convexity(user)
    _close(auto(user), mesh(n, 0.5 * dd, m))


@pytest.mark.parametrize("name", sorted(MODULES))
def test_unknown_convexity_is_a_typed_error(name: str) -> None:
    for bad in ("meshes", "", None, 3):
        with pytest.raises(ParameterError, match="convexity"):
            MODULES[name](convexity=bad)


def test_depth_keyword_only_with_image(egg) -> None:
    n, d, m = egg
    dd = image_convexity(n, m)
    with pytest.raises(ParameterError, match="depth="):
        CelShading(convexity="mesh")(n, dd, m, depth=d)
    with pytest.raises(ParameterError, match="depth="):
        ApparentRelief(convexity="mesh")(n, dd, m, depth=d)


@pytest.mark.parametrize("name", sorted(MODULES))
@pytest.mark.parametrize("shape", [(0, 8, 8), (1, 0, 8)], ids=["no-batch", "no-rows"])
def test_empty_gbuffer_is_not_a_crash(name: str, shape: tuple[int, int, int]) -> None:
    # Found by the fuzz suite: deciding whether a G-buffer brings depth took amax() of an empty tensor.
    b, h, w = shape
    g = GBuffer.from_tensors(torch.zeros(b, 3, h, w), convexity=torch.zeros(b, 2, h, w), mask=torch.zeros(b, 1, h, w))
    from torch_arelief.errors import AReliefError

    try:
        out = MODULES[name]()(g)
    except AReliefError:
        return
    assert out.shape[0] == b and out.numel() == 0


def test_carries_finds_a_single_d_pixel_off_the_coarse_grid() -> None:
    # The test looks at every 8th pixel first; one foreground pixel of D elsewhere still counts,
    # and a D on the background does not.
    n = torch.zeros(1, 3, 32, 32)
    n[:, 2] = 1
    m = torch.ones(1, 1, 32, 32)
    d = torch.zeros(1, 2, 32, 32)
    assert not carries_convexity(GBuffer.from_tensors(n, d, m))
    d[0, 1, 13, 29] = 0.25
    assert carries_convexity(GBuffer.from_tensors(n, d, m))
    m[0, 0, 13, 29] = 0
    assert not carries_convexity(GBuffer.from_tensors(n, d, m))
