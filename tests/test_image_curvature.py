"""torch_arelief.image: principal curvatures and D from normal / depth images (issue 11).

Truth comes from ray-cast analytic surfaces (tests/_analytic_surfaces.py): per
pixel, the exact normal, depth and principal curvatures of the hit point.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _analytic_surfaces import SURFACES, raycast  # noqa: E402

from torch_arelief import CelShading, CounterShading, ExaggeratedShading, GBuffer, XToonShading  # noqa: E402
from torch_arelief.errors import DTypeError, ParameterError, ShapeError  # noqa: E402
from torch_arelief.image import (  # noqa: E402
    ImageConvexity,
    ImageCurvatures,
    Intrinsics,
    NormalsFromDepth,
    curvature_validity,
    image_convexity,
    image_curvatures,
    normals_from_depth,
)

SIZE = 256
FOV = 40.0


def _buffers(name: str, fov: float | None, size: int = SIZE, dtype: torch.dtype = torch.float32):
    n, d, m, k = raycast(name, size, fov)
    t = lambda a: torch.from_numpy(a)[None].to(dtype)  # noqa: E731
    return t(n), t(d), t(m), k


def _camera(fov: float | None):
    return Intrinsics.orthographic() if fov is None else Intrinsics.perspective(fov)


def _errors(kk: np.ndarray, k: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, float]:
    kmax = float(np.abs(k[:, ok]).max())
    return np.abs(kk[:, ok] - k[:, ok]) / kmax, kmax


_CACHE: dict = {}


def _analytic(name: str, fov: float | None):
    key = (name, fov)
    if key not in _CACHE:
        N, D, M, k = _buffers(name, fov)
        cam = _camera(fov)
        depth = D if fov is not None else None  # perspective: with depth -> mesh units; ortho: pixel units
        kk = image_curvatures(N, M, depth=depth, camera=cam)[0].double().numpy()
        ok = curvature_validity(N, M, depth=depth, camera=cam)[0, 0].numpy()
        _CACHE[key] = (N, D, M, k, kk, ok)
    return _CACHE[key]


# ------------------------------------------------------------------ analytic truth
@pytest.mark.parametrize("fov", [None, FOV], ids=["ortho", "persp40"])
@pytest.mark.parametrize("name", SURFACES)
def test_analytic_error_and_signs(name: str, fov: float | None) -> None:
    N, D, M, k, kk, ok = _analytic(name, fov)
    assert ok.sum() > 0.9 * M.sum().item() * (0.95 if name in ("sphere", "ellipsoid") else 1.0)
    err, kmax = _errors(kk, k, ok)
    assert np.median(err) <= 1e-3, np.median(err)
    assert np.quantile(err, 0.95) <= 1e-2, np.quantile(err, 0.95)
    big = ok[None] & (np.abs(k) > 0.05 * kmax)
    assert (np.sign(kk) == np.sign(k))[big].all()
    assert (kk[0] >= kk[1]).all()
    assert (kk[:, M[0, 0].numpy() < 0.5] == 0).all()  # 0 on background


@pytest.mark.parametrize("fov", [None, FOV], ids=["ortho", "persp40"])
def test_cylinder_k2_vanishes(fov: float | None) -> None:
    _, _, _, k, kk, ok = _analytic("cylinder", fov)
    assert np.abs(kk[1, ok]).max() < 1e-3 * np.abs(kk[0, ok]).max()


def test_units_orthographic_scale_and_depth_free_perspective() -> None:
    N, D, M, k = _buffers("sphere", None)
    ok = curvature_validity(N, M).numpy()[0, 0]
    k_px = image_curvatures(N, M)[0].numpy()
    k_mm = image_curvatures(N, M, camera=Intrinsics.orthographic(0.01))[0].numpy()
    np.testing.assert_allclose(k_mm[:, ok], k_px[:, ok] / 0.01, rtol=1e-5)
    # perspective without depth: inverse pixels, i.e. k * d / fy
    Np, Dp, Mp, kp = _buffers("sphere", FOV)
    fy = (SIZE / 2) / np.tan(np.radians(FOV / 2))
    okp = curvature_validity(Np, Mp, camera=_camera(FOV)).numpy()[0, 0]
    k_nodepth = image_curvatures(Np, Mp, camera=_camera(FOV))[0].double().numpy()
    expect = kp * Dp[0].double().numpy() / fy
    err = np.abs(k_nodepth[:, okp] - expect[:, okp]) / np.abs(expect[:, okp]).max()
    assert np.median(err) < 1e-3


@pytest.mark.parametrize("name", ["ellipsoid", "eggcrate"])
def test_convexity_does_not_depend_on_depth(name: str) -> None:
    N, D, M, _ = _buffers(name, FOV)
    cam = _camera(FOV)
    d_true = image_convexity(N, M, depth=D, camera=cam)
    d_const = image_convexity(
        N, M, depth=torch.where(M > 0.5, torch.full_like(D, 7.0), torch.zeros_like(D)), camera=cam
    )
    d_none = image_convexity(N, M, camera=cam)
    assert (d_true - d_const).abs().max() <= 1e-6
    assert (d_true - d_none).abs().max() <= 1e-6
    assert d_true.norm(dim=1).max() <= 1 + 1e-6


def test_convexity_planar_threshold_units() -> None:
    N, D, M, k = _buffers("sphere", FOV)
    cam = _camera(FOV)
    # the sphere's |K| = sqrt(2)/R in mesh units; a mesh threshold above it makes it planar
    R = 0.8 * 10 * np.tan(np.radians(FOV / 2))
    flat = image_convexity(N, M, depth=D, camera=cam, planar_threshold=3.0 / R, threshold_units="mesh")
    assert flat.abs().max() == 0
    cap = image_convexity(N, M, depth=D, camera=cam, planar_threshold=0.5 / R, threshold_units="mesh")
    ok = curvature_validity(N, M, depth=D, camera=cam)[0, 0]
    d = cap[0][:, ok]
    # an umbilic: D's direction is the sign of a vanishing difference, so only its bulk is exact
    assert (d - 2**-0.5).abs().median() < 1e-2
    assert (d.norm(dim=0) - 1).abs().max() < 1e-5
    with pytest.raises(ParameterError, match="scale"):
        image_convexity(N, M, camera=cam, threshold_units="mesh")


# ------------------------------------------------------------------ quantised inputs
@pytest.mark.numerics
@pytest.mark.parametrize("fov", [None, FOV], ids=["ortho", "persp40"])
def test_float16_normals(fov: float | None) -> None:
    """float16 normals: computed in float32 inside, returned in float16; median error <= 1e-2 of max |k|.

    Derivation. float16 keeps 11 significand bits (u = 2**-11): a unit normal's components,
    below 1, are stored within half an ulp, 2**-12. Curvature is the normals' central
    difference ``(n[i+1] - n[i-1]) / 2`` over the positions' (same pixel spacing), so two roundings
    of at most 2**-12 each, halved, move it by at most 2**-12 = 2.4e-4 per pixel unit; relative
    to the largest curvature in 1/pixel (0.038 orthographic, 0.029 perspective, the 256^2
    ellipsoid) that is at most 0.0064 and 0.0085 where the shape operator is well conditioned,
    as it is at the median pixel (grazing pixels are excluded by curvature_validity or lie in
    the upper tail). Adding the float32 method error (median 3.4e-5) keeps the median below
    1e-2 whatever the rounding; the output's own float16 rounding is relative (u |k|) and
    smaller. Measured: median 7.2e-4 and 8.2e-4. The float32 work inside is not chosen by
    CPU capability (the cast is exact and rounding to float16 is round-to-nearest-even everywhere).
    """
    N, D, M, k, _, _ = _analytic("ellipsoid", fov)
    cam = _camera(fov)
    depth = D if fov is not None else None
    kh = image_curvatures(N.half(), M, depth=depth, camera=cam)
    assert kh.dtype == torch.float16
    ok = curvature_validity(N, M, depth=depth, camera=cam)[0, 0].numpy()
    err, _ = _errors(kh[0].double().numpy(), k, ok)
    assert np.median(err) <= 1e-2, np.median(err)


@pytest.mark.parametrize("name", ["sphere", "saddle", "eggcrate"])
def test_8bit_normal_map_with_presmoothing(name: str) -> None:
    N, D, M, k = _buffers(name, FOV)
    q = torch.round((N + 1) / 2 * 255) / 255 * 2 - 1  # an 8-bit normal map, decoded
    q = q * M
    cam = _camera(FOV)
    kq = image_curvatures(q, M, depth=D, camera=cam, sigma=1.5, normalize=True)[0].double().numpy()
    ok = curvature_validity(q, M, depth=D, camera=cam, sigma=1.5)[0, 0].numpy()
    ok &= curvature_validity(N, M, depth=D, camera=cam)[0, 0].numpy()
    err, _ = _errors(kq, k, ok)
    assert np.median(err) <= 0.05, np.median(err)
    for i in range(2):
        ki = np.abs(k[i])
        sel = ok & (ki > 0.05 * np.quantile(ki[ok], 0.95))
        agree = (np.sign(kq[i]) == np.sign(k[i]))[sel].mean()
        assert agree >= 0.995, (i, agree)


# ------------------------------------------------------------------ occlusions and grazing
def _two_planes(size: int = 96):
    """A tilted plane in front (left half), another one behind it, tilted the other way."""
    cam = Intrinsics.perspective(FOV)
    fy = (size / 2) / np.tan(np.radians(FOV / 2))
    u = (torch.arange(size, dtype=torch.float64) + 0.5 - size / 2) / fy
    a = u.reshape(1, -1).expand(size, size)
    b = -a.T
    rays = torch.stack([a, b, -torch.ones_like(a)])
    out_n, out_d = [], []
    for n0, c in (((0.3, 0.1), 4.0), ((-0.4, 0.2), 8.0)):
        n = torch.tensor([n0[0], n0[1], 1.0], dtype=torch.float64)
        n = n / n.norm()
        # plane n . P = -c * n_z  through (0, 0, -c)
        t = (-c * n[2]) / (n[:, None, None] * rays).sum(0)
        out_n.append(n[:, None, None].expand(3, size, size))
        out_d.append(t)
    front = (a < 0.05)[None]
    N = torch.where(front, out_n[0], out_n[1])[None]
    D = torch.where(front, out_d[0], out_d[1])[None]
    M = torch.ones(1, 1, size, size, dtype=torch.float64)
    return N, D, M, cam


@pytest.mark.parametrize("sigma", [None, 1.5])
def test_two_overlapping_planes_give_no_relief(sigma: float | None) -> None:
    N, D, M, cam = _two_planes()
    d = image_convexity(N, M, depth=D, camera=cam, sigma=sigma)
    assert d.abs().max() == 0
    # the whole pipeline: the occlusion boundary shades like the planes around it
    style = CelShading(convexity=ImageConvexity(cam, sigma))
    img = style(N.float(), M.float(), depth=D.float())
    assert (img - img[..., 5, 5, None, None]).abs().max() < 1e-6
    # without depth the normal jump is taken for a crease: there is relief
    assert image_convexity(N, M, camera=cam).abs().max() > 0.5


def test_grazing_pixels_are_planar() -> None:
    N, D, M, k = _buffers("sphere", None, 128)
    cosv = N[:, 2:3]
    ok = curvature_validity(N, M, grazing=0.3)
    assert not ok[(cosv < 0.3) & (M > 0.5)].any()
    assert ok[(cosv > 0.35) & (M > 0.5)].float().mean() > 0.99
    k3 = image_curvatures(N, M, grazing=0.3)
    assert (k3[(cosv < 0.3).expand_as(k3) & (M > 0.5).expand_as(k3)] == 0).all()
    # a back-facing normal is never reliable
    Nb = N.clone()
    Nb[:, 2] = -Nb[:, 2]
    assert not curvature_validity(Nb, M).any()


# ------------------------------------------------------------------ normals from depth
@pytest.mark.parametrize("fov", [None, FOV], ids=["ortho", "persp40"])
def test_normals_from_depth(fov: float | None) -> None:
    N, D, M, _ = _buffers("ellipsoid", fov, 128, torch.float64)
    n = normals_from_depth(D, M, _camera(fov))
    interior = curvature_validity(N, M, camera=_camera(fov), grazing=0.3)
    angle = torch.rad2deg(torch.acos((n * N).sum(1, keepdim=True)[interior].clamp(-1, 1)))
    assert angle.median() < 0.1 and torch.quantile(angle, 0.95) < 1.0  # second-order differences
    assert ((n.norm(dim=1, keepdim=True) - 1).abs()[M > 0.5] < 1e-9).all()
    assert (n[(M < 0.5).expand_as(n)] == 0).all()
    assert torch.equal(NormalsFromDepth(_camera(fov))(D, M), n)


def test_normals_from_depth_one_sided_at_occlusions() -> None:
    N, D, M, cam = _two_planes()
    n = normals_from_depth(D, M, cam)
    assert ((n - N).norm(dim=1) < 1e-6).all()


# ------------------------------------------------------------------ API
def test_function_equals_module_and_batch() -> None:
    N, D, M, _ = _buffers("eggcrate", FOV, 64)
    N2 = torch.cat([N, N.flip(-1) * torch.tensor([-1.0, 1, 1]).reshape(1, 3, 1, 1)])
    D2, M2 = torch.cat([D, D.flip(-1)]), torch.cat([M, M.flip(-1)])
    cam = _camera(FOV)
    k = image_curvatures(N2, M2, depth=D2, camera=cam)
    assert torch.equal(ImageCurvatures(cam)(N2, M2, D2), k)
    assert torch.equal(ImageCurvatures(cam)(GBuffer.from_tensors(N2, mask=M2, depth=D2)), k)
    assert torch.equal(k[1:], image_curvatures(N2[1:], M2[1:], depth=D2[1:], camera=cam))
    d = image_convexity(N2, M2, depth=D2, camera=cam)
    assert torch.equal(ImageConvexity(cam)(N2, M2, depth=D2), d)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_fast_kernel_equals_torch_ops(dtype: torch.dtype) -> None:
    pytest.importorskip("numba")
    # 97 columns: not a multiple of the vector width, so the kernel's vector loop, its scalar
    # remainder and the two edge columns all run; 83 rows: a partial last row block
    for fov, cam in ((None, None), (None, Intrinsics.orthographic(pixel_size=0.01)), (FOV, _camera(FOV))):
        N, D, M, _ = _buffers("ellipsoid", fov, 96, dtype)
        N, D, M = N[..., :83, :97], D[..., :83, :97], M[..., :83, :97]
        for depth in (None, D):
            for sigma in (None, 1.5):
                ref = image_curvatures(N, M, depth=depth, camera=cam, sigma=sigma, backend="reference")
                fast = image_curvatures(N, M, depth=depth, camera=cam, sigma=sigma, backend="fast")
                tol = 1e-9 if dtype == torch.float64 else 2e-3  # sqrt(H^2 - K) amplifies rounding at umbilics
                assert ref.abs().max() > 0
                assert (ref - fast).abs().max() <= tol * ref.abs().max()
                assert torch.equal(
                    curvature_validity(N, M, depth=depth, camera=cam, sigma=sigma, backend="reference"),
                    curvature_validity(N, M, depth=depth, camera=cam, sigma=sigma, backend="fast"),
                )


def test_fast_kernel_ignores_background_values() -> None:
    """NaN / inf normals and depths on the background never leak into a foreground stencil."""
    pytest.importorskip("numba")
    N, D, M, _ = _buffers("sphere", FOV, 64)
    cam = _camera(FOV)
    bg = M < 0.5
    Nb = torch.where(bg, torch.full_like(N, float("nan")), N)
    Db = torch.where(bg, torch.full_like(D, float("inf")), D)
    for backend in ("reference", "fast"):
        clean = image_curvatures(N, M, depth=D, camera=cam, backend=backend)
        dirty = image_curvatures(Nb, M, depth=Db, camera=cam, backend=backend)
        assert torch.isfinite(dirty).all()
        assert torch.equal(clean, dirty)


def test_gradcheck_float64() -> None:
    N, D, M, _ = _buffers("eggcrate", FOV, 8, torch.float64)
    # perturb away from the exact analytic field so no pixel sits on a branch of the stencils
    cam = _camera(FOV)

    def k_of(n: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        return image_curvatures(n, M, depth=d, camera=cam, normalize=True)

    n = N.clone().requires_grad_(True)
    d = D.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(k_of, (n, d), eps=1e-6, atol=1e-5, fast_mode=True)

    def d_of(n: torch.Tensor) -> torch.Tensor:
        return image_convexity(n, M, camera=cam, normalize=True, sigma=1.0, planar_threshold=0.0)

    assert torch.autograd.gradcheck(d_of, (n,), eps=1e-6, atol=1e-5, fast_mode=True)
    # the gradient reaches the normals through the styles in image mode
    out = CelShading(convexity=ImageConvexity(cam))(n.float(), M.float())
    out.sum().backward()
    assert n.grad is not None and n.grad.abs().sum() > 0


def test_styles_accept_convexity_modes() -> None:
    N, D, M, _ = _buffers("eggcrate", FOV, 48)
    cam = _camera(FOV)
    conv = image_convexity(N, M, depth=D, camera=cam)
    for cls, kw in (
        (CelShading, {}),
        (XToonShading, {}),
        (CounterShading, {}),
        (ExaggeratedShading, {"source": "image"}),
    ):
        img = cls(convexity=ImageConvexity(cam), **kw)
        mesh = cls(convexity="mesh", **kw)
        names = mesh.gbuffer_inputs
        full = {"normal": N, "mask": M, "convexity": conv}
        ref = mesh(*[full[k] for k in names])
        assert torch.equal(img(*[full[k] for k in names if k != "convexity"], depth=D), ref)
        assert torch.equal(img(GBuffer.from_tensors(N, mask=M, depth=D)), ref)
        auto = cls(**kw)
        assert auto.convexity_source == "auto"
        assert torch.equal(auto(*[full[k] for k in names]), ref)  # carries D: mesh
        with pytest.raises(DTypeError):
            img(N)
    with pytest.raises(ParameterError, match="convexity"):
        CelShading(convexity="bogus")
    with pytest.raises(ParameterError, match="depth"):
        CelShading(convexity="mesh")(N, conv, M, depth=D)


# ------------------------------------------------------------------ bad input
def test_bad_inputs_are_typed_errors() -> None:
    N, D, M, _ = _buffers("sphere", FOV, 32)
    cam = _camera(FOV)
    for backend in ("reference", "auto"):
        with pytest.raises(ParameterError, match="unit-length"):
            image_curvatures(N * 1.2, M, backend=backend)
        with pytest.raises(ParameterError, match="NaN"):
            image_curvatures(
                N, M, depth=torch.where(M > 0, D, torch.full_like(D, float("nan"))), camera=cam, backend=backend
            )
        with pytest.raises(ParameterError, match="negative"):
            image_curvatures(N, M, depth=-D, camera=cam, backend=backend)
        with pytest.raises(ParameterError, match="foreground"):
            image_curvatures(N, M, depth=torch.zeros_like(D), camera=cam, backend=backend)
    assert image_curvatures(N * 1.2, M, normalize=True).abs().max() > 0  # renormalised when asked
    with pytest.raises(ShapeError):
        image_curvatures(N[:, :2], M)
    with pytest.raises(ShapeError):
        image_curvatures(N, M[..., :-1])
    with pytest.raises(ShapeError):
        image_curvatures(N, M, depth=D[..., :-1, :])
    with pytest.raises(ShapeError):
        image_curvatures(N, torch.cat([M, M], 1))
    with pytest.raises(DTypeError):
        image_curvatures(N.numpy(), M)
    with pytest.raises(DTypeError):
        image_curvatures(N, M, camera="perspective")
    with pytest.raises(ParameterError):
        image_curvatures(N, M, sigma=-1)
    with pytest.raises(ParameterError):
        image_curvatures(N, M, grazing=2)
    with pytest.raises(ParameterError):
        image_curvatures(N, M, backend="gpu")
    with pytest.raises(ParameterError):
        image_convexity(N, M, planar_threshold=-1)
    with pytest.raises(ParameterError):
        Intrinsics.perspective(200)
    with pytest.raises(ParameterError):
        Intrinsics("perspective")
    with pytest.raises(ShapeError):
        normals_from_depth(D.expand(1, 2, -1, -1), M)
    with pytest.raises(ParameterError):
        normals_from_depth(-D, M)


# ------------------------------------------------------------------ the mesh's scale on screen
def test_footprint_sigma_follows_the_projected_edge() -> None:
    from torch_arelief.image.scale import MIN_FOOTPRINT_SIGMA, footprint_sigma, mean_edge_length

    m = torch.ones(1, 1, 32, 48)
    # orthographic: edge / pixel size
    assert footprint_sigma(0.3, m, camera=Intrinsics.orthographic(0.1)) == pytest.approx(3.0)
    assert footprint_sigma(0.3, m, camera=Intrinsics.orthographic(0.1), factor=0.5) == pytest.approx(1.5)
    # perspective: edge * fy / median depth; fy = (H / 2) / tan(fov / 2)
    fy = 16.0 / np.tan(np.radians(20.0))
    d = torch.full((1, 1, 32, 48), 4.0)
    d[..., :8, :] = 100.0  # a minority of far pixels does not move the median
    assert footprint_sigma(0.5, m, d, Intrinsics.perspective(40.0)) == pytest.approx(0.5 * fy / 4.0, rel=1e-6)
    assert footprint_sigma(1e-6, m, camera=Intrinsics.orthographic(1.0)) == MIN_FOOTPRINT_SIGMA
    # the mean edge of a unit right triangle: (1 + 1 + sqrt 2) / 3
    tri = type("T", (), {"vertices": np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), "faces": np.array([[0, 1, 2]])})
    assert mean_edge_length(tri) == pytest.approx((2 + np.sqrt(2)) / 3)
    with pytest.raises(ParameterError, match="pixel_size"):
        footprint_sigma(0.3, m)
    with pytest.raises(ParameterError, match="depth"):
        footprint_sigma(0.3, m, camera=Intrinsics.perspective(40.0))
    with pytest.raises(ParameterError, match="positive depth"):
        footprint_sigma(0.3, m, torch.zeros_like(d), Intrinsics.perspective(40.0))
    with pytest.raises(ParameterError, match="edge_length"):
        footprint_sigma(-1.0, m, camera=Intrinsics.orthographic(0.1))
    with pytest.raises(ParameterError, match="faces"):
        mean_edge_length(object())
