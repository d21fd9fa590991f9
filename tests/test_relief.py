"""Curvedness L and the descriptor S on G-buffers built from formulas (not from the rasterizer)."""

from __future__ import annotations

import math

import pytest
import torch

from torch_arelief import ApparentRelief, Curvedness, GBuffer, apparent_relief, curvedness
from torch_arelief.errors import DeviceError, DTypeError, ParameterError, ShapeError

SQ2 = math.sqrt(2.0)
CAP = (1 / SQ2, 1 / SQ2)
CYL = (1.0, 0.0)
SADDLE = (1 / SQ2, -1 / SQ2)
CUP = (-1 / SQ2, -1 / SQ2)


# ----------------------------------------------------------- analytic G-buffers
def pixel_xy(h: int, w: int, dtype=torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera-plane coordinates of pixel centres, origin at the image centre, +x right, +y up."""
    col = torch.arange(w, dtype=dtype) - (w - 1) / 2
    row = torch.arange(h, dtype=dtype) - (h - 1) / 2
    x = col.view(1, w).expand(h, w)
    y = -row.view(h, 1).expand(h, w)  # row index grows downwards, camera +Y is up
    return x, y


def _pack(n: torch.Tensor, mask: torch.Tensor, d: tuple[float, float] | torch.Tensor, dtype) -> tuple:
    mask = mask.to(dtype)
    n = (n * mask).to(dtype)
    if isinstance(d, tuple):
        conv = torch.stack([torch.full_like(mask, d[0]), torch.full_like(mask, d[1])])
    else:
        conv = d
    conv = conv.to(dtype) * mask
    return n[None], conv[None], mask[None, None]


def sphere(radius: float, size: int = 64, dtype=torch.float32) -> tuple:
    """Orthographic sphere of pixel radius ``radius``: n = (x/R, y/R, sqrt(1 - r^2)), a cap."""
    x, y = pixel_xy(size, size)
    r2 = (x * x + y * y) / radius**2
    mask = r2 < 1
    nz = torch.sqrt((1 - r2).clamp(min=0))
    return _pack(torch.stack([x / radius, y / radius, nz]), mask, CAP, dtype)


def cup(radius: float, size: int = 64, dtype=torch.float32) -> tuple:
    """A spherical dimple (the inside of a sphere seen from outside): normals tilt towards the centre."""
    x, y = pixel_xy(size, size)
    r2 = (x * x + y * y) / radius**2
    mask = r2 < 1
    nz = torch.sqrt((1 - r2).clamp(min=0))
    return _pack(torch.stack([-x / radius, -y / radius, nz]), mask, CUP, dtype)


def cylinder(radius: float, size: int = 64, dtype=torch.float32) -> tuple:
    """A vertical convex cylinder (axis along image y): n = (x/R, 0, sqrt(1 - x^2/R^2))."""
    x, _ = pixel_xy(size, size)
    mask = (x / radius).abs() < 1
    nz = torch.sqrt((1 - (x / radius) ** 2).clamp(min=0))
    return _pack(torch.stack([x / radius, torch.zeros_like(x), nz]), mask, CYL, dtype)


def height_field_normals(fx: torch.Tensor, fy: torch.Tensor) -> torch.Tensor:
    n = torch.stack([-fx, -fy, torch.ones_like(fx)])
    return n / n.norm(dim=0, keepdim=True)


def saddle(a: float = 30.0, size: int = 48, dtype=torch.float32) -> tuple:
    """Height field z = (x^2 - y^2) / (2a) over the whole image: a symmetric saddle."""
    x, y = pixel_xy(size, size)
    n = height_field_normals(x / a, -y / a)
    return _pack(n, torch.ones_like(x, dtype=torch.bool), SADDLE, dtype)


def plane(size: int = 40, dtype=torch.float32) -> tuple:
    """A tilted plane on a disk (so it has a silhouette inside the image)."""
    x, y = pixel_xy(size, size)
    mask = x * x + y * y < (0.4 * size) ** 2
    n0 = torch.tensor([0.3, -0.2, 1.0], dtype=torch.float64)
    n = (n0 / n0.norm()).view(3, 1, 1).expand(3, size, size)
    return _pack(n, mask, CYL, dtype)


def bumps(period: float, size: int = 48, amp: float = 1.0, dtype=torch.float32) -> tuple:
    """An egg-crate height field z = A sin(wx) sin(wy) with a fine period (pixels)."""
    x, y = pixel_xy(size, size)
    w = 2 * math.pi / period
    fx = amp * w * torch.cos(w * x) * torch.sin(w * y)
    fy = amp * w * torch.sin(w * x) * torch.cos(w * y)
    return _pack(height_field_normals(fx, fy), torch.ones_like(x, dtype=torch.bool), CAP, dtype)


def interior(mask: torch.Tensor, margin: int) -> torch.Tensor:
    """Foreground pixels at least ``margin`` pixels from the background / border."""
    m = mask[:, :1]
    eroded = -torch.nn.functional.max_pool2d(-m, 2 * margin + 1, stride=1, padding=margin)
    eroded[..., :margin, :] = 0
    eroded[..., -margin:, :] = 0
    eroded[..., :, :margin] = 0
    eroded[..., :, -margin:] = 0
    return eroded[0, 0] > 0.5


def direction_ok(s: torch.Tensor, fg: torch.Tensor, d: tuple[float, float], tol: float = 1e-5) -> None:
    """S is a positive multiple of d on every pixel of fg."""
    s1, s2 = s[0, 0][fg], s[0, 1][fg]
    mag = torch.sqrt(s1 * s1 + s2 * s2)
    assert float(mag.min()) > 0, "L must be > 0 there"
    torch.testing.assert_close(s1 / mag, torch.full_like(s1, d[0]), atol=tol, rtol=0)
    torch.testing.assert_close(s2 / mag, torch.full_like(s2, d[1]), atol=tol, rtol=0)


# ------------------------------------------------------------ shape classes
def test_sphere_is_a_cap_everywhere(device: torch.device) -> None:
    n, d, m = (t.to(device) for t in sphere(20))
    s = apparent_relief(n, d, m)
    fg = m[0, 0] > 0
    direction_ok(s.cpu(), fg.cpu(), CAP)
    assert float(curvedness(n, m)[0, 0][fg].min()) > 0
    assert float(s[0][:, ~fg].abs().max()) == 0.0  # background is 0
    assert float(s.norm(dim=1).max()) < 1.0  # inside the unit disk


@pytest.mark.parametrize(
    "make,d",
    [(lambda: cylinder(14), CYL), (lambda: saddle(), SADDLE), (lambda: cup(20), CUP)],
    ids=["cylinder", "saddle", "cup"],
)
def test_shape_classes(make, d) -> None:
    n, conv, m = make()
    s = apparent_relief(n, conv, m)
    direction_ok(s, m[0, 0] > 0, d)


def test_plane_has_no_relief_up_to_the_silhouette() -> None:
    n, d, m = plane()
    fg = m[0, 0] > 0
    lval = curvedness(n, m)
    assert float(lval[0, 0][fg].max()) < 1e-5
    ring = fg & ~interior(m, 1)  # the foreground pixels touching the background
    assert int(ring.sum()) > 20 and float(lval[0, 0][ring].max()) < 1e-5
    assert float(apparent_relief(n, d, m).abs().max()) < 1e-5


def test_level_of_detail_half_radius_doubles_l() -> None:
    sigma = 1.5
    big, small = sphere(28, size=64), sphere(14, size=40)
    lb = curvedness(big[0], big[2], sigma)[0, 0]
    ls = curvedness(small[0], small[2], sigma)[0, 0]
    cb, cs = (64 - 1) / 2, (40 - 1) / 2
    ratios = []
    for rho, ang in [(0.0, 0.0), (0.2, 0.0), (0.25, 1.0), (0.3, 2.5), (0.35, 4.0)]:
        pts = []
        for c, rad, lv in ((cb, 28, lb), (cs, 14, ls)):
            # bilinear read at the corresponding point (same relative position on the sphere)
            col, row = c + rho * rad * math.cos(ang), c - rho * rad * math.sin(ang)
            grid = torch.tensor([[[[col / (lv.shape[1] - 1) * 2 - 1, row / (lv.shape[0] - 1) * 2 - 1]]]])
            pts.append(float(torch.nn.functional.grid_sample(lv[None, None], grid, align_corners=True)))
        ratios.append(pts[1] / pts[0])
    assert all(1.7 <= r <= 2.3 for r in ratios), ratios


def test_l_grows_as_sigma_shrinks_on_fine_bumps() -> None:
    n, _, m = bumps(period=6.0, amp=0.4)
    fg = interior(m, 12)
    means = [float(curvedness(n, m, sigma)[0, 0][fg].mean()) for sigma in (0.7, 1.0, 2.0, 3.0)]
    assert means == sorted(means, reverse=True) and means[0] > 3 * means[-1], means


@pytest.mark.parametrize("radius", [16.0, 30.0])
def test_l_at_sphere_centre(radius: float) -> None:
    n, _, m = sphere(radius, size=int(2 * radius + 8))
    lval = curvedness(n, m, 2.0)
    h = lval.shape[-1]
    # the centre lies between pixels for an even size: average the four central pixels
    c = lval[0, 0, h // 2 - 1 : h // 2 + 1, h // 2 - 1 : h // 2 + 1].mean()
    assert float(c) == pytest.approx(SQ2 / radius, rel=0.05)


# ---------------------------------------------------------------- rotated view
def egg_crate_view(alpha_deg: float, size: int = 64, amp: float = 2.0, period: float = 24.0) -> tuple:
    """The egg crate z = A cos(wx) cos(wy) tilted by alpha about the camera X axis, orthographic.

    Returns the G-buffer and the object-space surface coordinates ``(x, y)`` seen at every pixel.
    D comes from the exact height-field curvature (convex positive for the viewer-facing normal).
    """
    a = math.radians(alpha_deg)
    w = 2 * math.pi / period
    f = lambda x, y: amp * torch.cos(w * x) * torch.cos(w * y)  # noqa: E731
    X, Y = pixel_xy(size, size)
    x = X
    y = Y / math.cos(a)
    for _ in range(60):  # solve Y = y cos a - f(x, y) sin a (a contraction: |f_y| tan a < 1)
        y = (Y + f(x, y) * math.sin(a)) / math.cos(a)
    fx = -amp * w * torch.sin(w * x) * torch.cos(w * y)
    fy = -amp * w * torch.cos(w * x) * torch.sin(w * y)
    fxx = -amp * w * w * torch.cos(w * x) * torch.cos(w * y)
    fyy = fxx
    fxy = amp * w * w * torch.sin(w * x) * torch.sin(w * y)
    n0 = height_field_normals(fx, fy)
    ca, sa = math.cos(a), math.sin(a)
    n = torch.stack([n0[0], ca * n0[1] + sa * n0[2], -sa * n0[1] + ca * n0[2]])
    # shape operator I^-1 II of a graph; convex (a bump towards the viewer) is positive
    g = 1 + fx * fx + fy * fy
    i_ = torch.stack([torch.stack([1 + fx * fx, fx * fy], -1), torch.stack([fx * fy, 1 + fy * fy], -1)], -2)
    ii = -torch.stack([torch.stack([fxx, fxy], -1), torch.stack([fxy, fyy], -1)], -2) / torch.sqrt(g)[..., None, None]
    k = torch.linalg.eigvals(torch.linalg.solve(i_, ii)).real.sort(dim=-1, descending=True).values
    kn = k / k.norm(dim=-1, keepdim=True)
    d = kn.permute(2, 0, 1)
    return _pack(n, torch.ones_like(X, dtype=torch.bool), d, torch.float64), x, y


def test_rotated_view_changes_l_not_the_sign_pattern() -> None:
    (n0, d0, m0), x0, y0 = egg_crate_view(0.0)
    (n1, d1, m1), x1, y1 = egg_crate_view(45.0)
    s0, s1 = apparent_relief(n0, d0, m0, 1.5), apparent_relief(n1, d1, m1, 1.5)
    l0, l1 = curvedness(n0, m0, 1.5)[0, 0], curvedness(n1, m1, 1.5)[0, 0]
    inner = interior(m0, 8)
    size = n0.shape[-1]
    c = (size - 1) / 2
    # the same surface points: pixel of view 1 -> its surface (x, y) -> the pixel of view 0 showing it
    col0 = (x1 + c).round().long()
    row0 = (c - y1).round().long()
    ok = inner & (col0 >= 8) & (col0 < size - 8) & (row0 >= 8) & (row0 < size - 8)
    # skip points where a component of D is near 0 in either view (the sign is undefined on
    # the nodal lines, and the nearest pixel of view 0 may sit half a pixel across one)
    ok &= (d1[0].abs() > 0.3).all(0)
    ok &= (d0[0][:, row0.clamp(0, size - 1), col0.clamp(0, size - 1)].abs() > 0.3).all(0)
    assert int(ok.sum()) > 200
    sg0 = torch.sign(s0[0][:, row0[ok], col0[ok]])
    sg1 = torch.sign(s1[0][:, ok])
    assert torch.equal(sg0, sg1)
    assert bool(((sg1 > 0).all(0)).any()) and bool(((sg1[0] > 0) & (sg1[1] < 0)).any()) and bool((sg1 < 0).all(0).any())
    # foreshortening compresses image y: the normal changes faster per pixel
    assert float(l1[inner].mean()) > 1.08 * float(l0[inner].mean())


# ------------------------------------------------------- API invariants
def test_function_equals_module() -> None:
    n, d, m = sphere(12, size=32)
    g = GBuffer.from_tensors(n, d, m)
    torch.testing.assert_close(Curvedness(1.5)(n, m), curvedness(n, m, 1.5))
    torch.testing.assert_close(Curvedness(1.5)(g), curvedness(n, m, 1.5))
    ref = apparent_relief(n, d, m, 1.5, 0.1)
    torch.testing.assert_close(ApparentRelief(1.5, 0.1)(n, d, m), ref)
    torch.testing.assert_close(ApparentRelief(1.5, 0.1)(g), ref)


def test_batch_equals_items() -> None:
    items = [sphere(12, size=32), cup(10, size=32), cylinder(8, size=32)]
    n, d, m = (torch.cat([it[k] for it in items]) for k in range(3))
    s = apparent_relief(n, d, m)
    for i, (ni, di, mi) in enumerate(items):
        torch.testing.assert_close(s[i : i + 1], apparent_relief(ni, di, mi), atol=1e-6, rtol=1e-5)


def smooth_random_normals(shape=(1, 3, 8, 8), seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    low = torch.rand(shape[0], 3, 3, 3, generator=g, dtype=torch.float64) - 0.5
    n = torch.nn.functional.interpolate(low, size=shape[2:], mode="bicubic", align_corners=True)
    n[:, 2] += 1.5
    return n / n.norm(dim=1, keepdim=True)


def test_gradcheck_curvedness() -> None:
    n = smooth_random_normals().requires_grad_()
    m = torch.ones(1, 1, 8, 8, dtype=torch.float64)
    m[..., :2, :3] = 0  # a bit of background
    assert torch.autograd.gradcheck(lambda x: curvedness(x, m, 1.0), (n,), eps=1e-6, atol=1e-5)


def test_gradcheck_apparent_relief() -> None:
    n = smooth_random_normals(seed=1).requires_grad_()
    g = torch.Generator().manual_seed(3)
    d = torch.nn.functional.normalize(torch.randn(1, 2, 8, 8, generator=g, dtype=torch.float64), dim=1)
    d.requires_grad_()
    m = torch.ones(1, 1, 8, 8, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda a, b: apparent_relief(a, b, m, 1.0, 0.1), (n, d), eps=1e-6, atol=1e-5)


def test_gradients_finite_on_plane_and_background() -> None:
    from torch_arelief import ARM, arm_lookup

    n, d, m = plane(size=24, dtype=torch.float64)
    n.requires_grad_()
    s = apparent_relief(n, d, m)
    r = arm_lookup(s, ARM.preset("relief", size=17, dtype=torch.float64))
    (curvedness(n, m).sum() + r.sum()).backward()
    assert n.grad is not None and bool(torch.isfinite(n.grad).all())


def test_cpu_determinism() -> None:
    n, d, m = bumps(period=7.0, size=40)
    a = apparent_relief(n, d, m)
    b = apparent_relief(n.clone(), d.clone(), m.clone())
    assert torch.equal(a, b)


def test_nan_normals_are_contained() -> None:
    n, d, m = sphere(14, size=40, dtype=torch.float64)
    bad = torch.zeros(40, 40, dtype=torch.bool)
    bad[18:20, 22:25] = True
    bad[10, 20] = True
    n_nan = n.clone()
    n_nan[0][:, bad] = float("nan")
    # reference: those pixels are background
    n_ref, m_ref = n.clone(), m.clone()
    n_ref[0][:, bad] = 0
    m_ref[0, 0][bad] = 0
    l_nan, l_ref = curvedness(n_nan, m), curvedness(n_ref, m_ref)
    assert bool(torch.isfinite(l_nan).all())
    torch.testing.assert_close(l_nan, l_ref)
    assert float(l_nan[0, 0][bad].abs().max()) == 0.0
    s_nan = apparent_relief(n_nan, d, m)
    assert bool(torch.isfinite(s_nan).all())
    torch.testing.assert_close(s_nan, apparent_relief(n_ref, d, m_ref) * (~bad).to(s_nan.dtype))


# ------------------------------------------------------------------ errors
def test_bad_inputs() -> None:
    n, d, m = sphere(6, size=16)
    with pytest.raises(ShapeError, match="4-D"):
        curvedness(n[0], m)
    with pytest.raises(ShapeError, match="normal"):
        curvedness(n[:, :2], m)
    with pytest.raises(ShapeError, match="mask"):
        curvedness(n, m[:, :, :8])
    with pytest.raises(ShapeError, match="convexity"):
        apparent_relief(n, d[:, :1], m)
    with pytest.raises(DTypeError, match="floating"):
        curvedness(n.to(torch.int32), m)
    with pytest.raises(DTypeError, match="floating"):
        apparent_relief(n, d.to(torch.int64), m)
    with pytest.raises(DeviceError, match="meta"):
        curvedness(n, m.to("meta"))
    with pytest.raises(DeviceError, match="meta"):
        apparent_relief(n, d.to("meta"), m)
    for sigma in (0.0, -1.0):
        with pytest.raises(ParameterError, match="sigma"):
            curvedness(n, m, sigma)
        with pytest.raises(ParameterError, match="sigma"):
            Curvedness(sigma)
    for scale in (0.0, -0.1):
        with pytest.raises(ParameterError, match="scale"):
            apparent_relief(n, d, m, 2.0, scale)
        with pytest.raises(ParameterError, match="scale"):
            ApparentRelief(2.0, scale)
    with pytest.raises(DTypeError):
        curvedness(n.numpy(), m)  # type: ignore[arg-type]


# ----------------------------------------------------------- auto_scale: L0 fitted to a view
def _sphere_on_plane(radius: float, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A sphere's normal image of ``radius`` px in the middle of a plane facing the camera that covers
    the rest of a ``size``-square view (mask 1 everywhere): the more ``size``, the more flat pixels."""
    x, y = pixel_xy(size, size, torch.float64)
    r2 = (x * x + y * y) / radius**2
    inside = r2 < 1
    nz = torch.sqrt((1 - r2).clamp_min(0))
    n = torch.stack(
        [torch.where(inside, x / radius, 0.0), torch.where(inside, y / radius, 0.0), torch.where(inside, nz, 1.0)]
    )
    return n[None], torch.ones(1, 1, size, size, dtype=torch.float64)


class TestAutoScale:
    def test_twice_the_median_on_a_curved_view(self) -> None:
        """On a view curved everywhere, L0 is 2 x the median of L (the median pixel at tanh(1/2))."""
        from torch_arelief.relief import auto_scale

        n, _, m = sphere(20.0, 64, torch.float64)
        lval = curvedness(n, m, 2.0)[m > 0.5]
        assert auto_scale(n, m) == pytest.approx(2 * float(torch.quantile(lval, 0.5)), rel=1e-6)

    def test_flat_pixels_take_no_part(self) -> None:
        """Invariant: the flat pixels of a view (a box's faces, a CAD part's planes) do not move L0. A
        sphere on a plane gives the same L0 whether the plane covers a third or 95 % of the view; with
        the median over every pixel, the larger plane would put L0 at float rounding."""
        from torch_arelief import defaults
        from torch_arelief.relief import MIN_SCALE, auto_scale

        small, large = _sphere_on_plane(20.0, 60), _sphere_on_plane(20.0, 200)
        flat = curvedness(*large, 2.0) < defaults.FLAT_CURVEDNESS
        assert float(flat.double().mean()) > 0.9  # most of the large view is flat
        l_small, l_large = auto_scale(*small), auto_scale(*large)
        assert l_large == pytest.approx(l_small, rel=1e-6)
        assert l_large > 1e3 * MIN_SCALE
        median_all = 2 * float(torch.quantile(curvedness(*large, 2.0).flatten(), 0.5))
        assert median_all < 1e-3 * l_large  # what the fit over every pixel would have given

    def test_a_flat_view_keeps_the_default(self) -> None:
        from torch_arelief.relief import DEFAULT_SCALE, auto_scale

        n, _, m = plane(40, torch.float64)
        assert auto_scale(n, m) == DEFAULT_SCALE
        assert auto_scale(n, torch.zeros_like(m)) == DEFAULT_SCALE  # nothing covered

    def test_the_flat_bound_is_below_any_sphere_in_the_largest_image(self) -> None:
        """FLAT_CURVEDNESS is below the L of the largest sphere an image can hold (radius 2,048 px)."""
        import math as _m

        from torch_arelief import defaults
        from torch_arelief.limits import MAX_IMAGE_PIXELS

        assert defaults.FLAT_CURVEDNESS < 1.0 / (_m.isqrt(MAX_IMAGE_PIXELS) / 2)

    @pytest.mark.parametrize("n", [1, 2, 7, 1000])
    @pytest.mark.parametrize("q", [0.0, 0.1, 0.5, 0.77, 1.0])
    def test_the_quantile_is_torchs_linear_rule(self, n: int, q: float) -> None:
        from torch_arelief.relief import _quantile

        x = torch.rand(n, generator=torch.Generator().manual_seed(n), dtype=torch.float64)
        assert _quantile(x, q) == pytest.approx(float(torch.quantile(x, q)), rel=1e-12, abs=1e-15)

    def test_more_values_than_torch_quantile_takes(self) -> None:
        """A batch of views reaches torch.quantile's 2**24 bound (64 at 512², covered): the fit's
        quantile takes any length."""
        from torch_arelief.relief import _quantile

        x = torch.arange(2**24 + 1, dtype=torch.float64)  # 0 .. 2**24
        with pytest.raises(RuntimeError):
            torch.quantile(x, 0.5)
        assert _quantile(x, 0.5) == 2**23
        assert _quantile(x, 0.25) == 2**22

    def test_errors(self) -> None:
        from torch_arelief.relief import auto_scale

        n, _, m = sphere(10.0, 32, torch.float64)
        for bad in (-0.1, 1.5, float("nan")):
            with pytest.raises(ParameterError, match="quantile"):
                auto_scale(n, m, quantile=bad)
        for bad in (0.0, -2.0):
            with pytest.raises(ParameterError, match="factor"):
                auto_scale(n, m, factor=bad)
        with pytest.raises(DTypeError, match="quantile"):
            auto_scale(n, m, quantile="half")
        with pytest.raises(ShapeError):
            auto_scale(n[:, :2], m)
