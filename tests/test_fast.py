"""The numba curvedness path (torch_arelief._fast) against the reference, and the dispatch."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from torch_arelief import _fast
from torch_arelief.errors import MissingDependencyError, ParameterError, ShapeError
from torch_arelief.relief import Curvedness, curvedness, curvedness_reference

pytestmark = pytest.mark.skipif(
    not _fast.NUMBA_AVAILABLE, reason="numba is not installed (pip install 'torch_arelief[fast]')"
)

SIGMAS = [0.8, 1.0, 2.5, 8.0]
#: Bounds on ``_rel_err`` (max |fast - reference| / span(reference)), derived from the format.
#: Both backends evaluate the same separable Gaussian(-derivative) filters, of K <= 2 FIR_MAX_RADIUS + 1
#: = 25 taps (longer kernels run at half resolution with as many), in other summation orders: numba's
#: reassociated SIMD lanes follow the host's vector width (fastmath), ATen/oneDNN their CPU capability.
#: A sum of K terms of size <= 1 rounds by sqrt(K) u typically (K u worst case); the normalised
#: convolution (two sums divided), the central differences and |J| (6 terms) multiply it by at most
#: 2 * sqrt(6) * 2 ~ 10, so |dL| ~ 10 sqrt(25) u = 50 u. float32 (u = 2**-24): 3.0e-6, under 1e-4 of
#: the smallest span of these pictures (0.045; a curved shape's L is asserted > 0.01 besides), i.e.
#: 1e-4 leaves 1.5x over the typical growth and holds while the rounding stays random, as measured:
#: <= 7.3e-6 of the span under ATEN_CPU_CAPABILITY=default and avx2. float64 (u = 2**-53): 5.6e-15,
#: 1e-10 is the same argument with four decades of room for float64 reductions' blocking.
TOL = {torch.float32: 1e-4, torch.float64: 1e-10}
#: The fused cel kernel against the composed torch ops (max abs, output in [0, 1]): the lookup reads the
#: ARM at S = D tanh(L / L0), so a relative rounding rho of L moves the output by at most
#: (size - 1) / 2 (texel slope <= 1 per texel, 64-texel ARMs) * max x tanh'(x) (= 0.45) * rho; with
#: rho <= 2 sqrt(25) u (the two paths' L, each ~sqrt(K) u): 31.5 * 0.45 * 10 u = 142 u <= 1e-5 (168 u).
#: Measured <= 8 u (4.8e-7) on default and avx2.
FUSED_TOL = 1e-5
assert 31.5 * 0.45 * 2 * 25**0.5 * 2.0**-24 <= FUSED_TOL


def _tol(sigma: float, dtype: torch.dtype, size: tuple[int, int], truncate: float = 3.0) -> float:
    """Exact FIR kernels match to rounding; the two-level path to its documented bound."""
    if _fast.uses_two_level(math.ceil(truncate * sigma), *size):
        return _fast.TWO_LEVEL_ERROR_BOUND
    return TOL[dtype]


def _grid(h: int, w: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    ys, xs = torch.meshgrid(
        torch.linspace(-1, 1, h, dtype=torch.float64), torch.linspace(-1, 1, w, dtype=torch.float64), indexing="ij"
    )
    return xs, ys


def _heightfield(zx: torch.Tensor, zy: torch.Tensor) -> torch.Tensor:
    n = torch.stack([-zx, -zy, torch.ones_like(zx)])
    return n / n.norm(dim=0, keepdim=True)


def sphere(h: int, w: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    xs, ys = _grid(h, w, dtype)
    rr = (xs / 0.8) ** 2 + (ys / 0.8) ** 2
    m = (rr < 1).to(torch.float64)
    n = torch.stack([xs / 0.8, -ys / 0.8, torch.sqrt((1 - rr).clamp_min(0))]) * m
    return n[None].to(dtype), m[None, None].to(dtype)


def cylinder(h: int, w: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    xs, _ = _grid(h, w, dtype)
    m = (xs.abs() < 0.7).to(torch.float64)
    u = (xs / 0.7).clamp(-1, 1)
    n = torch.stack([u, torch.zeros_like(u), torch.sqrt((1 - u * u).clamp_min(0))]) * m
    return n[None].to(dtype), m[None, None].to(dtype)


def saddle(h: int, w: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    xs, ys = _grid(h, w, dtype)
    m = ((xs**2 + ys**2) < 0.8).to(torch.float64)
    n = _heightfield(xs, -ys) * m  # z = (x^2 - y^2) / 2
    return n[None].to(dtype), m[None, None].to(dtype)


def plane(h: int, w: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    xs, ys = _grid(h, w, dtype)
    m = ((xs + 0.3) ** 2 + ys**2 < 0.5).to(torch.float64)
    n = torch.tensor([0.3, -0.2, 0.9], dtype=torch.float64)
    n = (n / n.norm()).view(3, 1, 1) * m
    return n[None].to(dtype), m[None, None].to(dtype)


def random_smooth(b: int, h: int, w: int, dtype: torch.dtype, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    n = F.avg_pool2d(torch.randn(b, 3, h, w, generator=gen, dtype=torch.float64), 5, 1, 2)
    n[:, 2] = n[:, 2].abs() + 0.2
    n = n / n.norm(dim=1, keepdim=True)
    m = (torch.rand(b, 1, h, w, generator=gen, dtype=torch.float64) > 0.25).to(torch.float64)
    m = (F.avg_pool2d(m, 3, 1, 1) > 0.6).to(torch.float64)  # irregular blobs and holes
    m[:, :, : h // 5, :] = 0.0
    return (n * m).to(dtype), m.to(dtype)


def _rel_err(a: torch.Tensor, ref: torch.Tensor) -> float:
    span = float(ref.max() - ref.min())
    return float((a - ref).abs().max()) / max(span, 1e-30)


@pytest.mark.numerics
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape_fn", [sphere, cylinder, saddle], ids=["sphere", "cylinder", "saddle"])
@pytest.mark.parametrize("sigma", SIGMAS)
def test_analytic_equals_reference(shape_fn, sigma: float, dtype: torch.dtype) -> None:
    n, m = shape_fn(41, 57, dtype)
    fast = curvedness(n, m, sigma, backend="fast")
    ref = curvedness_reference(n, m, sigma)
    assert fast.dtype == dtype and fast.shape == (1, 1, 41, 57)
    assert _rel_err(fast, ref) < _tol(sigma, dtype, (41, 57))
    assert torch.all(fast[m == 0] == 0)
    assert float(fast.max()) > 0.01  # a curved shape has a clearly non-zero L


@pytest.mark.numerics
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("sigma", SIGMAS)
def test_plane_is_flat_up_to_silhouette(sigma: float, dtype: torch.dtype) -> None:
    n, m = plane(33, 45, dtype)
    fast = curvedness(n, m, sigma, backend="fast")
    # L = 0 exactly; rounding alone gives |dL| <= 50 u (TOL's derivation): 3e-6 (float32), 6e-15 (float64)
    assert float(fast.abs().max()) < (1e-5 if dtype == torch.float32 else 1e-12)


def test_sphere_shrinks_raises_curvedness() -> None:
    big = curvedness(*sphere(80, 80, torch.float32), 2.0, backend="fast")
    small = curvedness(*sphere(40, 40, torch.float32), 2.0, backend="fast")
    assert float(small.median()) >= 0 and float(small[small > 0].median()) > 1.5 * float(big[big > 0].median())


@pytest.mark.numerics
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("size", [(31, 47), (64, 23), (13, 17)])
@pytest.mark.parametrize("sigma", SIGMAS)
def test_random_masks_batches_sizes(size, sigma: float, dtype: torch.dtype) -> None:
    n, m = random_smooth(3, *size, dtype=dtype, seed=size[0])
    fast = curvedness(n, m, sigma, backend="fast")
    ref = curvedness_reference(n, m, sigma)
    assert _rel_err(fast, ref) < _tol(sigma, dtype, size)


def test_soft_mask_and_truncate() -> None:
    n, m = random_smooth(2, 29, 35, torch.float64, seed=3)
    m = m * torch.linspace(0.2, 1.0, 35, dtype=torch.float64)
    for truncate in (1.5, 4.0):
        fast = curvedness(n, m, 1.7, truncate=truncate, backend="fast")
        ref = curvedness_reference(n, m, 1.7, truncate)
        assert _rel_err(fast, ref) < 1e-10


@pytest.mark.numerics
def test_nonfinite_normals_are_background() -> None:
    n, m = random_smooth(2, 30, 30, torch.float32, seed=5)
    n[0, 1, 10, 12] = float("nan")
    n[1, 0, 20, 3] = float("inf")
    fast = curvedness(n, m, 2.0, backend="fast")
    ref = curvedness_reference(n, m, 2.0)
    assert torch.isfinite(fast).all()
    assert fast[0, 0, 10, 12] == 0 and fast[1, 0, 20, 3] == 0
    assert _rel_err(fast, ref) < TOL[torch.float32]


@pytest.mark.numerics
def test_noncontiguous_and_int_mask() -> None:
    n, m = random_smooth(1, 26, 40, torch.float32, seed=7)
    n_t = n.transpose(2, 3).contiguous().transpose(2, 3)  # same values, other strides
    m_u8 = m.to(torch.uint8)
    fast = curvedness(n_t, m_u8, 1.5, backend="fast")
    assert _rel_err(fast, curvedness_reference(n, m, 1.5)) < TOL[torch.float32]


def test_gradcheck_float64() -> None:
    n, m = random_smooth(2, 9, 11, torch.float64, seed=11)
    soft = (m * 0.6 + 0.3).requires_grad_()  # the mask > 0 gate is not differentiable: stay off 0
    soft_n = random_smooth(2, 9, 11, torch.float64, seed=12)[0]
    soft_n = soft_n + torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).view(1, 3, 1, 1) * (
        soft_n.norm(dim=1, keepdim=True) == 0
    )
    soft_n.requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: curvedness(a, b, 1.2, backend="fast"), (soft_n, soft))
    hard = n.clone().requires_grad_()  # binary mask: gradient to the normals only
    assert torch.autograd.gradcheck(lambda a: curvedness(a, m, 0.8, backend="fast"), (hard,))


@pytest.mark.parametrize("shape_fn", [sphere, cylinder, saddle, plane], ids=["sphere", "cylinder", "saddle", "plane"])
@pytest.mark.parametrize("sigma", [5.0, 8.0, 17.0])
def test_two_level_within_documented_bound(shape_fn, sigma: float) -> None:
    """Long kernels on large images run at half resolution (three levels down, for sigma 17): within the bound."""
    h, w = (200, 256) if sigma < 10 else (480, 512)
    n, m = shape_fn(h, w, torch.float32)
    assert _fast.uses_two_level(math.ceil(3 * sigma), h, w)
    fast = curvedness(n, m, sigma, backend="fast")
    ref = curvedness_reference(n, m, sigma)
    if shape_fn is plane:  # constant normals: flat at every level, right up to the silhouette
        assert float(fast.abs().max()) < 1e-5
    else:
        assert _rel_err(fast, ref) < _fast.TWO_LEVEL_ERROR_BOUND
    assert torch.all(fast[m == 0] == 0)


def test_two_level_halves_with_the_image() -> None:
    """Shrinking the object raises its curvedness on the two-level path too (level of detail)."""
    big = curvedness(*sphere(400, 400, torch.float32), 8.0, backend="fast")
    small = curvedness(*sphere(200, 200, torch.float32), 8.0, backend="fast")
    assert _fast.uses_two_level(24, 200, 200)
    assert float(small[small > 0].median()) > 1.5 * float(big[big > 0].median())


def test_two_level_gradcheck() -> None:
    """The two-level path differentiates through torch ops and the half-resolution kernels."""
    sigma = 4.5
    n, m = random_smooth(1, 61, 58, torch.float64, seed=21)
    assert _fast.uses_two_level(math.ceil(3 * sigma), 61, 58)
    n = n[:, :, 20:40, 18:36].contiguous()  # gradcheck on a window: the rest of the image is fixed
    n_full = random_smooth(1, 61, 58, torch.float64, seed=21)[0]

    def f(window: torch.Tensor) -> torch.Tensor:
        full = torch.cat(
            [
                n_full[:, :, :20],
                torch.cat([n_full[:, :, 20:40, :18], window, n_full[:, :, 20:40, 36:]], 3),
                n_full[:, :, 40:],
            ],
            2,
        )
        return curvedness(full, m, sigma, backend="fast")[:, :, 15:45, 13:41]

    n = n.requires_grad_()
    assert torch.autograd.gradcheck(f, (n,), eps=1e-6, atol=1e-6)


@pytest.mark.numerics
@pytest.mark.parametrize("size", [(200, 256), (201, 255)])
def test_two_level_kernels_equal_torch_ops(size) -> None:
    """Inference and training (numba kernels) compute the two-level L of the torch-ops version."""
    n, m = random_smooth(2, *size, torch.float32, seed=3)
    n[0, 1, 10, 12] = float("nan")
    m = m * 0.8
    with torch.no_grad():
        kernels = curvedness(n, m, 8.0, backend="fast")
        ops = _fast._two_level_torch(n, m, 8.0, 3.0)
    training = curvedness(n.clone().requires_grad_(), m, 8.0, backend="fast").detach()
    assert torch.isfinite(kernels).all() and kernels[0, 0, 10, 12] == 0
    # Same formulas, other orders: a rounding of ~D = 68 steps (two FIR passes of <= 25 taps, the 2x2
    # pooling, the bilinear upsampling, the normalisation, differences and |J|), each relative to the
    # filtered values, which scale with L: worst case D u max L = 4.1e-6 max L (measured 8 u = 4.8e-7
    # on default and avx2; 1e-6 left a factor 2 to the summation order of another SIMD width).
    assert float((kernels - ops).abs().max()) <= 68 * 2.0**-24 * float(ops.abs().max())
    assert torch.equal(kernels, training)


@pytest.mark.parametrize("size", [(90, 104), (91, 103)])
def test_two_level_backward_equals_torch_ops(size) -> None:
    """The two-level backward kernels give the gradients autograd takes through the torch ops."""
    sigma = 4.5
    assert _fast.uses_two_level(math.ceil(3 * sigma), *size)
    n, m = random_smooth(1, *size, torch.float64, seed=8)
    m = m * torch.linspace(0.5, 1.0, size[1], dtype=torch.float64)  # soft coverage: mask gradients
    n[0, 2, 40, 50] = float("nan")
    w = torch.randn(1, 1, *size, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    grads = []
    for fn in (
        lambda a, b: curvedness(a, b, sigma, backend="fast"),
        lambda a, b: _fast._two_level_torch(a, b, sigma, 3.0),
    ):
        a, b = n.clone().requires_grad_(), m.clone().requires_grad_()
        (fn(a, b) * w).sum().backward()
        grads.append((a.grad, b.grad))
    (gn, gm), (rn, rm) = grads
    assert torch.isfinite(gn).all() and torch.isfinite(gm).all()
    assert float(gn.abs().max()) > 1e-3
    assert torch.allclose(gn, rn, rtol=1e-9, atol=1e-12)
    assert torch.allclose(gm, rm, rtol=1e-9, atol=1e-12)


@pytest.mark.numerics
@pytest.mark.parametrize("sigma", [1.0, 2.0, 8.0])
@pytest.mark.parametrize(
    "preset,background", [("convexity", 1.0), ("colorcode", (0.2, 0.3, 0.4)), ("features", (1.0, 0.5, 0.0))]
)
def test_fused_cel_equals_composed_ops(sigma: float, preset: str, background) -> None:
    from torch_arelief.arm import ARM
    from torch_arelief.styles.cel import CelShading

    n, m = random_smooth(2, 33, 47, torch.float32, seed=5)
    d = F.normalize(torch.randn(2, 2, 33, 47, generator=torch.Generator().manual_seed(6)), dim=1) * m
    d[0, :, 3, 4] = float("nan")  # contained: treated as planar
    shader = CelShading(ARM.preset(preset, size=64), sigma=sigma, scale=0.05, background=background)
    with torch.no_grad():
        fused = shader(n, d, m * 0.9)
    assert shader._fused(n, d, m * 0.9, shader.arm) is not None
    composed = shader(n.clone().requires_grad_(), d, m * 0.9).detach()  # grad -> the composed ops
    assert fused.shape == composed.shape
    assert float((fused - composed).abs().max()) < FUSED_TOL


@pytest.mark.numerics
@pytest.mark.parametrize("sigma", [0.8, 2.5])
def test_backward_matches_reference(sigma: float) -> None:
    n, m = random_smooth(2, 37, 29, torch.float32, seed=13)
    w = torch.randn(2, 1, 37, 29, generator=torch.Generator().manual_seed(1))
    grads = []
    for backend in ("fast", "reference"):
        a, b = n.clone().requires_grad_(), m.clone().requires_grad_()
        (curvedness(a, b, sigma, backend=backend) * w).sum().backward()
        grads.append((a.grad, b.grad))
    for g_fast, g_ref in zip(*grads):
        # the adjoint filters: the same sums as the forward, so TOL's derivation (measured 2.3e-6)
        assert float((g_fast - g_ref).abs().max()) <= TOL[torch.float32] * float(g_ref.abs().max())


def test_auto_uses_fast_on_cpu(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real = _fast.curvedness_fast

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(_fast, "curvedness_fast", spy)
    n, m = sphere(16, 16, torch.float32)
    curvedness(n, m)
    assert calls == [1]
    curvedness(n, m, backend="reference")
    assert calls == [1]


@pytest.mark.numerics
def test_without_numba_falls_back(monkeypatch: pytest.MonkeyPatch) -> None:
    n, m = random_smooth(1, 20, 24, torch.float32, seed=17)
    with_numba = curvedness(n, m, 2.0)
    monkeypatch.setattr(_fast, "NUMBA_AVAILABLE", False)
    assert not _fast.fast_applicable(n, m)
    fallback = curvedness(n, m, 2.0)
    assert torch.equal(fallback, curvedness_reference(n, m, 2.0))
    assert _rel_err(with_numba, fallback) < TOL[torch.float32]
    with pytest.raises(MissingDependencyError, match="fast"):
        curvedness(n, m, 2.0, backend="fast")


@pytest.mark.numerics
def test_tracing_uses_reference() -> None:
    n, m = sphere(16, 20, torch.float32)
    traced = torch.jit.trace(Curvedness(sigma=1.5), (n, m), check_trace=False)
    graph = str(traced.graph)
    assert "conv" in graph  # the kornia filters were recorded, not an opaque numba call
    n2, m2 = sphere(21, 13, torch.float32)
    assert _rel_err(traced(n2, m2), curvedness(n2, m2, 1.5)) < TOL[torch.float32]


@pytest.mark.numerics
def test_onnx_export_uses_reference(tmp_path) -> None:
    pytest.importorskip("onnxruntime")
    import numpy as np
    import onnxruntime as ort

    n, m = sphere(24, 20, torch.float32)
    path = tmp_path / "curvedness.onnx"
    torch.onnx.export(
        Curvedness(sigma=1.5),
        (n, m),
        str(path),
        input_names=["normal", "mask"],
        output_names=["L"],
        dynamo=False,
        opset_version=18,
        dynamic_axes={"normal": {2: "H", 3: "W"}, "mask": {2: "H", 3: "W"}, "L": {2: "H", 3: "W"}},
    )
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    n2, m2 = sphere(19, 27, torch.float32)
    (out,) = sess.run(None, {"normal": n2.numpy(), "mask": m2.numpy()})
    expected = curvedness(n2, m2, 1.5)  # the fast path outside export
    assert out.shape == (1, 1, 19, 27)
    assert _rel_err(torch.from_numpy(np.asarray(out)), expected) < TOL[torch.float32]


def test_fast_backend_errors() -> None:
    n, m = sphere(8, 8, torch.float32)
    with pytest.raises(ParameterError, match="'auto', 'fast' or 'reference'"):
        curvedness(n, m, backend="numba")
    # The precision policy (issue 24) computes bfloat16 inputs in float32, so the fast kernels
    # take them too: the result is the float32 one, in the inputs' dtype.
    low = curvedness(n.to(torch.bfloat16), m.to(torch.bfloat16), backend="fast")
    assert low.dtype == torch.bfloat16
    torch.testing.assert_close(low, curvedness(n.to(torch.bfloat16).float(), m, backend="fast").to(torch.bfloat16))
    with pytest.raises(ShapeError, match=r"\(B, 3, H, W\)"):
        curvedness(n[:, :2], m, backend="fast")
    with pytest.raises(ShapeError, match="mask"):
        curvedness(n, m[..., :4], backend="fast")
    with pytest.raises(ParameterError, match="sigma"):
        curvedness(n, m, -1.0, backend="fast")
    with pytest.raises(ParameterError, match="truncate"):
        curvedness(n, m, 1.0, truncate=math.inf, backend="fast")


def test_bfloat16_auto_uses_reference() -> None:
    n, m = sphere(12, 12, torch.float32)
    out = curvedness(n.to(torch.bfloat16), m.to(torch.bfloat16), 1.0)
    assert out.dtype == torch.bfloat16
    assert not _fast.fast_applicable(n.to(torch.bfloat16), m)


def _composed_cel(shader, n: torch.Tensor, d: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """The cel layer through the composed torch ops (a gradient is wanted: no fused kernel)."""
    return shader(n.clone().requires_grad_(), d, m).detach()


@pytest.mark.numerics
def test_fused_cel_strips_rows_and_background_extents() -> None:
    """Several strips with a partial last one; empty rows, rows with one pixel, soft edges and a NaN mask."""
    from torch_arelief._kernels import STRIP
    from torch_arelief.arm import ARM
    from torch_arelief.styles.cel import CelShading

    h, w = 2 * STRIP + 7, 53
    n, m = random_smooth(1, h, w, torch.float32, seed=17)
    m[:, :, 5:9] = 0.0  # empty rows inside the image
    m[:, :, 12] = 0.0
    m[:, :, 12, 40] = 1.0  # a row with one pixel
    m[:, :, 20, :3] = 0.4  # soft coverage at the left border
    m = m * torch.linspace(0.5, 1.0, w)
    m[:, :, 30, 7] = float("nan")  # background by the non-finite policy (issue 18), in the kernel as in the ops
    d = F.normalize(torch.randn(1, 2, h, w, generator=torch.Generator().manual_seed(2)), dim=1)
    shader = CelShading(ARM.preset("colorcode", size=32), sigma=1.5, background=(0.1, 0.2, 0.3))
    with torch.no_grad():
        fused = shader(n, d, m)
    assert shader._fused(n, d, m, shader.arm) is not None
    composed = _composed_cel(shader, n, d, m)
    bg = torch.tensor([0.1, 0.2, 0.3]).view(3, 1)
    assert torch.equal(fused[0, :, 30, 7], bg[:, 0]) and torch.equal(composed[0, :, 30, 7], bg[:, 0])
    assert torch.isfinite(fused).all() and torch.isfinite(composed).all()
    assert float((fused - composed).abs().max()) < FUSED_TOL
    assert torch.equal(fused[0, :, 6], bg.expand(3, w))  # empty row: exactly the background


@pytest.mark.numerics
def test_fused_cel_two_level_equals_composed_ops() -> None:
    """Above FIR_MAX_RADIUS the fused layer takes L from the half-resolution level, as curvedness_fast."""
    from torch_arelief.arm import ARM
    from torch_arelief.styles.cel import CelShading

    n, m = sphere(150, 170, torch.float32)
    assert _fast.uses_two_level(math.ceil(3 * 8.0), 150, 170)
    d = F.normalize(torch.randn(1, 2, 150, 170, generator=torch.Generator().manual_seed(3)), dim=1) * m
    shader = CelShading(ARM.preset("convexity", size=64), sigma=8.0, scale=0.02)
    with torch.no_grad():
        fused = shader(n, d, m)
    assert float((fused - _composed_cel(shader, n, d, m)).abs().max()) < FUSED_TOL
    assert float(fused.std()) > 0.01  # not a flat image


@pytest.mark.numerics
def test_thread_count_changes_are_picked_up() -> None:
    """The per-thread strip buffers follow numba's thread count."""
    import numba

    n, m = random_smooth(2, 75, 41, torch.float32, seed=19)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = curvedness(n, m, 2.0, backend="fast")
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = curvedness(n, m, 2.0, backend="fast")
    finally:
        numba.set_num_threads(before)
    assert torch.equal(one, many)
    assert _rel_err(many, curvedness_reference(n, m, 2.0)) < TOL[torch.float32]


def test_texture_quads_follow_in_place_edits() -> None:
    """The packed ARM corners are cached per texture version: painting in place invalidates them."""
    from torch_arelief.arm import ARM
    from torch_arelief.styles.cel import CelShading

    n, m = sphere(40, 40, torch.float32)
    d = torch.zeros(1, 2, 40, 40)
    d[:, 0] = 1.0
    arm = ARM.preset("convexity", size=32)
    shader = CelShading(arm, sigma=1.0)
    with torch.no_grad():
        first = shader(n, d, m)
        arm.texture.mul_(0.5)  # in place: same storage, new version
        second = shader(n, d, m)
    fg = m[0, 0] > 0
    assert torch.allclose(second[0, 0][fg], 0.5 * first[0, 0][fg], atol=1e-6)


@pytest.mark.numerics
@pytest.mark.parametrize("sigma", [1.0, 3.0])
def test_tall_images_cross_strip_blocks(sigma: float) -> None:
    """Images taller than a block of strips: the strips' windows roll over a ring of rows."""
    from torch_arelief._kernels import BLOCK, STRIP
    from torch_arelief.arm import ARM
    from torch_arelief.styles.cel import CelShading

    h = 2 * BLOCK * STRIP + 3 * STRIP + 5  # several blocks per thread, a partial last strip
    n, m = random_smooth(1, h, 37, torch.float32, seed=23)
    m[:, :, 100:140] = 0.0  # empty rows across a strip boundary
    fast = curvedness(n, m, sigma, backend="fast")
    assert _rel_err(fast, curvedness_reference(n, m, sigma)) < TOL[torch.float32]
    d = F.normalize(torch.randn(1, 2, h, 37, generator=torch.Generator().manual_seed(4)), dim=1)
    shader = CelShading(ARM.preset("colorcode", size=32), sigma=sigma, background=(0.1, 0.2, 0.3))
    with torch.no_grad():
        fused = shader(n, d, m)
    assert float((fused - _composed_cel(shader, n, d, m)).abs().max()) < FUSED_TOL


@pytest.mark.numerics
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("sigma", [1.0, 2.0, 4.0])
def test_runs_of_ones_shortcut(sigma: float, dtype: torch.dtype) -> None:
    """Where the whole kernel window is mask 1 the kernels skip the mass M; defects break the runs."""
    n, _ = random_smooth(1, 96, 120, torch.float64, seed=31)
    n = n / n.norm(dim=1, keepdim=True).clamp_min(1e-12)
    m = torch.zeros(1, 1, 96, 120, dtype=torch.float64)
    m[..., 6:90, 4:116] = 1.0
    m[..., 40, 60] = 0.0  # a hole in the middle of a row: its run through the middle is cut
    m[..., 50:53, 30:33] = 0.5  # a soft patch
    m[..., 70, 20:100:7] = 0.0  # a row of holes
    m[..., 20, 5:115] = 0.25  # a row with no run of ones at all
    n = (n * m).to(dtype)
    m = m.to(dtype)
    n[..., 60, 90] = float("nan")  # a broken normal inside the mask (contained: its X is 0)
    fast = curvedness(n, m, sigma, backend="fast")
    ref = curvedness_reference(n, m, sigma)
    assert _rel_err(fast, ref) < TOL[dtype]
    assert float(fast.max()) > 0.01
