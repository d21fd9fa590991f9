"""torch_arelief.image, method="quadric": the osculating-quadric fit of the depth buffer's positions.

Truth comes from ray-cast analytic surfaces (tests/_analytic_surfaces.py). The fit over a
ball of radius R is exact for a quadric height field over the tangent plane and biased by
O((R k)^2) for other surfaces (the quartic term of a sphere's height), so the tolerances
are for R = 0.1 of the object's size, and the bias is tested to shrink as R^2.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _analytic_surfaces import _params, raycast  # noqa: E402

from torch_arelief.errors import DTypeError, ParameterError  # noqa: E402
from torch_arelief.image import (  # noqa: E402
    ImageConvexity,
    ImageCurvatures,
    Intrinsics,
    curvature_validity,
    image_convexity,
    image_curvatures,
    ring_radius,
)
from torch_arelief.image._quadric_fast import NUMBA_AVAILABLE  # noqa: E402

SIZE = 128


def _case(name: str, fov: float | None, size: int = SIZE, dtype: torch.dtype = torch.float32):
    n, d, m, k = raycast(name, size, fov)
    t = lambda a: torch.from_numpy(a)[None].to(dtype)  # noqa: E731
    s, _ = _params(name, size, fov)
    cam = Intrinsics.orthographic() if fov is None else Intrinsics.perspective(fov)
    return t(n), t(d), t(m), k, s, cam


def _fit(name: str, fov: float | None, rel: float = 0.1, **kw):
    N, D, M, k, s, cam = _case(name, fov)
    kk = image_curvatures(N, M, depth=D, camera=cam, method="quadric", radius=rel * s, **kw)[0].double().numpy()
    ok = curvature_validity(N, M, depth=D, camera=cam, method="quadric", radius=rel * s, **kw)[0, 0].numpy()
    return kk, k, ok


def _rel_err(kk, k, ok):
    return np.abs(kk[:, ok] - k[:, ok]) / np.abs(k[:, ok]).max()


@pytest.mark.parametrize("fov", [None, 40.0], ids=["ortho", "persp40"])
@pytest.mark.parametrize("name", ["sphere", "ellipsoid", "cylinder", "saddle"])
def test_quadric_matches_analytic_curvatures(name, fov):
    kk, k, ok = _fit(name, fov)
    assert ok.sum() > 0.2 * ok.size  # most of the object gets a curvature
    err = _rel_err(kk, k, ok)
    assert np.median(err) <= 5e-3 and np.percentile(err, 95) <= 2e-2
    big = np.abs(k[:, ok]) > 0.05 * np.abs(k[:, ok]).max()
    assert (np.sign(kk[:, ok]) == np.sign(k[:, ok]))[big].all()


def test_quadric_bias_shrinks_as_radius_squared():
    # a sphere's height over its tangent plane is r^2 / 2R + r^4 / 8R^3: the fit's bias is O((radius / R)^2)
    e1 = np.median(_rel_err(*_fit("sphere", 40.0, 0.1)))
    e2 = np.median(_rel_err(*_fit("sphere", 40.0, 0.05)))
    assert 2.5 < e1 / e2 < 6.0


def test_quadric_cylinder_k2_vanishes():
    kk, k, ok = _fit("cylinder", 40.0)
    assert np.abs(kk[1][ok]).max() <= 5e-3 * np.abs(kk[0][ok]).max()


def test_quadric_eggcrate_signs():
    kk, k, ok = _fit("eggcrate", 40.0)
    for i in range(2):
        big = np.abs(k[i][ok]) > 0.05 * np.abs(k[i][ok]).max()
        assert (np.sign(kk[i][ok]) == np.sign(k[i][ok]))[big].mean() >= 0.995


def test_quadric_convexity_and_units():
    N, D, M, k, s, cam = _case("sphere", 40.0)
    d = image_convexity(N, M, depth=D, camera=cam, method="quadric", radius=0.1 * s)
    ok = curvature_validity(N, M, depth=D, camera=cam, method="quadric", radius=0.1 * s)
    # a convex sphere: D = (1, 1) / sqrt 2 (up to the fit's O((R k)^2) anisotropy) where it has a curvature, 0 elsewhere
    assert torch.allclose(d[:, :, ok[0, 0]], torch.full_like(d[:, :, ok[0, 0]], 2**-0.5), atol=5e-3)
    assert (d[:, :, ~ok[0, 0]] == 0).all()
    # D does not change with the mesh-units threshold read off the same curvatures at 1/3 of 1/R
    dm = image_convexity(
        N, M, depth=D, camera=cam, method="quadric", radius=0.1 * s, planar_threshold=0.3 / s, threshold_units="mesh"
    )
    assert torch.allclose(dm, d, atol=1e-4)
    # the module twin gives the same
    mod = ImageConvexity(cam, method="quadric", radius=0.1 * s)
    assert torch.equal(mod(N, M, depth=D), d)
    assert "quadric" in repr(mod)
    kc = ImageCurvatures(cam, method="quadric", radius=0.1 * s)(N, M, D)
    assert torch.equal(kc, image_curvatures(N, M, depth=D, camera=cam, method="quadric", radius=0.1 * s))


def test_quadric_occluding_planes_give_no_relief():
    # two fronto-parallel planes, the near one over the left half, 2 units in front: D = 0 everywhere
    H = W = 64
    cam = Intrinsics.perspective(40.0)
    N = torch.zeros(1, 3, H, W)
    N[:, 2] = 1.0
    D = torch.full((1, 1, H, W), 10.0)
    D[..., : W // 2] = 8.0
    M = torch.ones(1, 1, H, W)
    d = image_convexity(N, M, depth=D, camera=cam, method="quadric", radius=0.5, planar_threshold=0.0)
    ok = curvature_validity(N, M, depth=D, camera=cam, method="quadric", radius=0.5)
    assert ok.float().mean() > 0.9  # the boundary is not dropped: the 3-D ball keeps the surfaces apart
    assert d.abs().max() == 0.0
    k = image_curvatures(N, M, depth=D, camera=cam, method="quadric", radius=0.5)
    assert k.abs().max() < 1e-4


@pytest.mark.skipif(not NUMBA_AVAILABLE, reason="numba (the fast extra) is not installed")
def test_quadric_fast_equals_torch():
    N, D, M, k, s, cam = _case("ellipsoid", 40.0, 64, torch.float64)
    for c in (cam, Intrinsics.orthographic(0.05)):
        kw = dict(depth=D, camera=c, method="quadric", radius=0.15 * s)
        ref = image_curvatures(N, M, backend="reference", **kw)
        fast = image_curvatures(N, M, backend="fast", **kw)
        assert torch.equal(
            curvature_validity(N, M, backend="reference", **kw), curvature_validity(N, M, backend="fast", **kw)
        )
        assert torch.allclose(ref, fast, rtol=1e-9, atol=1e-9 * float(ref.abs().max()))


def test_quadric_gradient():
    # a saddle (k1 != k2 everywhere: at an umbilic sqrt(H^2 - K) has no derivative)
    N, D, M, k, s, cam = _case("saddle", 40.0, 64, torch.float64)
    # an 8 x 8 crop inside the patch (every pixel foreground: gradcheck's steps keep the depth positive),
    # with the principal point moved so the crop keeps the full view's rays; gradcheck perturbs every
    # input one by one, so the crop's area is the test's time (10 x 10 took 97 s of the suite)
    c = slice(28, 36)
    N, D, M = N[..., c, c].contiguous(), D[..., c, c].contiguous(), M[..., c, c].contiguous()
    cam = Intrinsics.pinhole(*[cam.resolve(64, 64)[q] for q in ("fx", "fy")], 32.0 - 28, 32.0 - 28)
    m = M[0, 0] > 0.5
    assert m.all()
    N.requires_grad_(True)
    D.requires_grad_(True)

    def f(n, d):
        return image_curvatures(
            n, M, depth=d, camera=cam, method="quadric", radius=0.4 * s, normalize=True, max_samples=7
        )  # a stride of 2 px

    assert torch.autograd.gradcheck(f, (N, D), eps=1e-6, atol=1e-5, rtol=1e-3)
    g = torch.autograd.grad(f(N, D)[:, :, m].sum(), D)[0]
    assert torch.isfinite(g).all() and g.abs().max() > 0


@pytest.mark.meshes
def test_ring_radius(shared_meshes: Path) -> None:
    from torch_arelief.geometry.mesh import load_mesh
    from torch_arelief.image import mean_edge_length

    mesh = load_mesh(str(shared_meshes / "spot.obj"))
    assert ring_radius(mesh) == pytest.approx(5 * mean_edge_length(mesh))
    assert ring_radius(mesh, 2) == pytest.approx(2 * mean_edge_length(mesh))
    with pytest.raises(ParameterError):
        ring_radius(mesh, 0)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # torch.jit.trace's own deprecation notice
def test_quadric_bad_input():
    N, D, M, k, s, cam = _case("sphere", 40.0, 16)
    kw = dict(depth=D, camera=cam, method="quadric", radius=1.0)
    with pytest.raises(ParameterError, match="method"):
        image_curvatures(N, M, depth=D, camera=cam, method="fit")
    with pytest.raises(ParameterError, match="radius"):
        image_curvatures(N, M, depth=D, camera=cam, method="quadric")
    with pytest.raises(ParameterError, match="radius"):
        image_convexity(N, M, depth=D, camera=cam, method="quadric", radius=-1.0)
    with pytest.raises(ParameterError, match="depth"):
        image_curvatures(N, M, camera=cam, method="quadric", radius=1.0)
    with pytest.raises(ParameterError, match="sigma"):
        image_curvatures(N, M, sigma=1.0, **kw)
    with pytest.raises(ParameterError, match="max_samples"):
        image_curvatures(N, M, max_samples=0, **kw)
    with pytest.raises(DTypeError, match="max_samples"):
        image_curvatures(N, M, max_samples=2.5, **kw)
    with pytest.raises(ParameterError, match="unit-length"):
        image_curvatures(N * 2, M, **kw)
    bad = D.clone()
    bad[0, 0, 8, 8] = float("nan")
    with pytest.raises(ParameterError, match="depth"):
        image_curvatures(N, M, depth=bad, camera=cam, method="quadric", radius=1.0)
    with pytest.raises(ParameterError, match="backend"):
        image_curvatures(N, M, backend="gpu", **kw)
    with pytest.raises(ParameterError, match="radius"):
        ImageConvexity(cam, method="quadric")
    with pytest.raises(ParameterError, match="method"):
        ImageCurvatures(cam, method="fit")
    # not exportable: tracing says so instead of unrolling the window
    mod = ImageCurvatures(cam, method="quadric", radius=1.0)
    with pytest.raises(ParameterError, match="traced or exported"):
        torch.jit.trace(lambda n, m, d: mod(n, m, d), (N, M, D))


@pytest.mark.gl
@pytest.mark.meshes
def test_quadric_meets_the_real_mesh_criterion_on_the_bunny(shared_meshes: Path) -> None:
    """The issue's real-mesh criterion (sign >= 95 % per component, cos > 0.9 on >= 90 %) against the
    rasterizer's 5-ring D, with the ball of libigl's own sphere-search equivalent (5 mean edges)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.bench_image import agreement
    from torch_arelief import pipeline
    from torch_arelief.geometry.mesh import load_mesh

    mesh = load_mesh(str(shared_meshes / "bunny.obj"))
    gb = pipeline.rasterize(mesh, (256, 256))
    a = agreement(gb, sigma=None, method="quadric", radius=ring_radius(mesh))
    assert a["filtered_pixels"] > 10000
    assert a["filtered_sign_k1"] >= 0.95 and a["filtered_sign_k2"] >= 0.95 and a["filtered_cos_gt_0.9"] >= 0.9


def test_quadric_feeds_a_style_and_refuses_export(tmp_path: Path) -> None:
    from torch_arelief import CelShading
    from torch_arelief.onnx import export_onnx

    N, D, M, k, s, cam = _case("sphere", 40.0, 48)
    conv = ImageConvexity(cam, method="quadric", radius=0.1 * s)
    shader = CelShading(convexity=conv)
    out = shader(N, M, depth=D)
    assert out.shape[-2:] == (48, 48) and torch.isfinite(out).all()
    # the style saw the quadric D: the same image as with that D given directly
    d = image_convexity(N, M, depth=D, camera=cam, method="quadric", radius=0.1 * s)
    assert torch.equal(out, CelShading(convexity="mesh")(N, d, M))
    with pytest.raises(ParameterError, match="cannot be exported"):
        export_onnx(shader, tmp_path / "q.onnx", convexity="image", depth_input=True)
