"""Shading styles: Lambert, X-Toon, counter-shading, ARM-controlled exaggerated shading.

Every check is against analytic buffers (a sphere, a plane, a bumpy height
field with its analytic curvatures) or an invariant of the formulas.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torch_arelief import GBuffer, Light
from torch_arelief.arm import ARM, relief_value
from torch_arelief.errors import DTypeError, ParameterError, ShapeError
from torch_arelief.geometry.smoothing import image_space_smoothed_normals
from torch_arelief.styles.counter import CounterShading, counter_shading
from torch_arelief.styles.exaggerated import ExaggeratedShading, exaggerated_shading, scale_weights
from torch_arelief.styles.lambert import LambertShading, lambert_shading
from torch_arelief.styles.relief_filter import smooth_relief
from torch_arelief.styles.xtoon import XToonShading, load_toon, toon_texture, xtoon_shading


# ----------------------------------------------------------------- analytic buffers
def sphere(h: int = 24, w: int = 24, batch: int = 1, dtype: torch.dtype = torch.float32, device: str = "cpu"):
    """Orthographic unit sphere: n = (x, y, sqrt(1 - x^2 - y^2)), +y up (row 0 on top)."""
    y, x = torch.meshgrid(
        torch.linspace(1, -1, h, dtype=torch.float64), torch.linspace(-1, 1, w, dtype=torch.float64), indexing="ij"
    )
    r2 = x * x + y * y
    m = (r2 < 0.9).to(torch.float64)
    n = torch.stack([x, y, torch.sqrt((1 - r2).clamp_min(0))]) * m
    return (n[None].repeat(batch, 1, 1, 1).to(device, dtype), m[None, None].repeat(batch, 1, 1, 1).to(device, dtype))


def bumps(h: int = 48, w: int = 48, period: float = 16.0, slope: float = 0.6, dtype: torch.dtype = torch.float32):
    """Height field z = A cos(fx) cos(fy) (pixel units, +y up), its normals and analytic convexity D.

    For small slopes the shape operator is -Hessian(z): peaks convex (k > 0), pits concave.
    Returns normal (1,3,H,W), convexity (1,2,H,W), mask, mean curvature (1,1,H,W).
    """
    f = 2 * math.pi / period
    amp = slope / f
    yy, xx = torch.meshgrid(-torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    cx, sx, cy, sy = torch.cos(f * xx), torch.sin(f * xx), torch.cos(f * yy), torch.sin(f * yy)
    hx, hy = -amp * f * sx * cy, -amp * f * cx * sy
    n = torch.stack([-hx, -hy, torch.ones_like(hx)])
    n = n / n.norm(dim=0, keepdim=True)
    hxx = hyy = -amp * f * f * cx * cy
    hxy = amp * f * f * sx * sy
    mean = -(hxx + hyy) / 2
    dev = torch.sqrt(((hxx - hyy) / 2) ** 2 + hxy**2)
    k1, k2 = mean + dev, mean - dev
    kn = torch.sqrt(k1 * k1 + k2 * k2)
    d = torch.stack([k1, k2]) / kn.clamp_min(1e-12) * (kn > 1e-6)
    m = torch.ones(1, 1, h, w, dtype=torch.float64)
    return n[None].to(dtype), d[None].to(dtype), m.to(dtype), mean[None, None].to(dtype)


def lit(normal: torch.Tensor, light) -> torch.Tensor:
    lt = torch.as_tensor(light, dtype=normal.dtype)
    lt = lt / lt.norm()
    return (normal * lt.view(1, 3, 1, 1)).sum(1, keepdim=True)


# ------------------------------------------------------------------------ Lambert
class TestLambert:
    def test_sphere_headlight(self, device):
        n, m = sphere(device=device)
        out = lambert_shading(n, m, (0, 0, 1), ambient=0.2, background=0.0)
        expect = (0.2 + 0.8 * n[:, 2:3]) * m
        torch.testing.assert_close(out, expect)

    def test_facing_away_gets_ambient_and_background(self):
        n, m = sphere()
        out = lambert_shading(n, m, (0, 0, -1), ambient=0.3, background=0.7)
        assert torch.allclose(out[m > 0], torch.tensor(0.3))
        assert torch.allclose(out[m == 0], torch.tensor(0.7))

    def test_light_forms_agree(self):
        n, m = sphere(batch=2)
        ref = lambert_shading(n, m, (1, 2, 3))
        for light in (Light((1, 2, 3)), torch.tensor([2.0, 4.0, 6.0]), torch.tensor([[1.0, 2, 3], [1, 2, 3]])):
            torch.testing.assert_close(lambert_shading(n, m, light), ref)

    def test_per_image_lights(self):
        n, m = sphere(batch=2)
        out = lambert_shading(n, m, torch.tensor([[0.0, 0, 1], [1, 0, 0]]), ambient=0.0, background=0.0)
        torch.testing.assert_close(out[1:], (n[1:, :1].clamp_min(0)) * m[1:])
        torch.testing.assert_close(out[:1], n[:1, 2:3] * m[:1])

    def test_colour_albedo_and_rgba(self):
        n, m = sphere()
        out = lambert_shading(n, m, (0, 0, 1), ambient=1.0, albedo=(1.0, 0.5, 0.25), background=None)
        assert out.shape == (1, 4, 24, 24)
        assert torch.allclose(out[0, 1][m[0, 0] > 0], torch.tensor(0.5))
        torch.testing.assert_close(out[:, 3:], m)

    @pytest.mark.parametrize(
        "light, err",
        [
            ((0, 0, 0), ParameterError),
            ((1, 2), ShapeError),
            ("up", DTypeError),
            (torch.ones(2, 4), ShapeError),
            ((float("nan"), 0, 1), ParameterError),
        ],
    )
    def test_bad_light(self, light, err):
        n, m = sphere()
        with pytest.raises(err, match="light"):
            lambert_shading(n, m, light)

    def test_bad_inputs(self):
        n, m = sphere()
        with pytest.raises(ParameterError, match="ambient"):
            lambert_shading(n, m, ambient=1.5)
        with pytest.raises(ShapeError, match="normal"):
            lambert_shading(n[:, :2], m)
        with pytest.raises(ShapeError, match="mask"):
            lambert_shading(n, m[:, :, :5])
        with pytest.raises(DTypeError, match="normal"):
            lambert_shading(n.long(), m)
        with pytest.raises(ShapeError, match="albedo"):
            lambert_shading(n, m, albedo=(1.0, 0.5))

    def test_gradcheck(self):
        n, m = sphere(6, 6, dtype=torch.float64)
        n = (n + 0.01 * torch.randn_like(n)).requires_grad_()
        light = torch.tensor([0.3, 0.4, 0.8], dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(lambda a, b: lambert_shading(a, m, b), (n, light))

    def test_module_equals_function(self):
        n, m = sphere(batch=2)
        mod = LambertShading(light=(1, 1, 2), ambient=0.2, background=0.5)
        torch.testing.assert_close(mod(n, m), lambert_shading(n, m, (1, 1, 2), 0.2, 1.0, 0.5))
        torch.testing.assert_close(mod(GBuffer.from_tensors(n, mask=m)), mod(n, m))
        torch.testing.assert_close(mod(n, m, light=(0, 0, 1)), lambert_shading(n, m, (0, 0, 1), 0.2, 1.0, 0.5))


# ------------------------------------------------------------------------- X-Toon
def tone_lookup(row: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The 1-D toon lookup: linear interpolation of one texture row at tone t in [0, 1]."""
    return np.interp(t, np.linspace(0, 1, len(row)), row)


class TestXToon:
    def test_constant_along_detail_is_plain_toon(self, device):
        n, m = sphere(device=device)
        gen = torch.Generator().manual_seed(0)
        row = torch.rand(17, generator=gen)
        tex = row.view(1, 1, -1).expand(1, 9, -1).contiguous().to(device)
        r = torch.rand(1, 1, 24, 24, generator=gen).to(device)
        light = (0.3, 0.5, 0.8)
        out = xtoon_shading(n, m, r, light, tex, background=0.0)
        t = lit(n, light).clamp(0, 1).cpu().numpy()
        expect = torch.from_numpy(tone_lookup(row.numpy().astype(np.float64), t)).float().to(device) * m
        torch.testing.assert_close(out, expect, atol=1e-5, rtol=0)

    def test_extreme_detail_selects_extreme_rows(self):
        n, m = sphere()
        tex = torch.rand(1, 5, 11, generator=torch.Generator().manual_seed(1))
        t = lit(n, (0, 0, 1)).clamp(0, 1).numpy()
        for r, row in ((1.0, 0), (0.0, 4)):
            out = xtoon_shading(n, m, torch.full_like(m, r), (0, 0, 1), tex, background=0.0)
            expect = torch.from_numpy(tone_lookup(tex[0, row].double().numpy(), t)).float() * m
            torch.testing.assert_close(out, expect, atol=1e-5, rtol=0)

    @pytest.mark.parametrize(
        "texel, nl, detail",
        [
            ((0, 6), 1.0, 1.0),  # top right: fully lit, full detail
            ((0, 0), 0.0, 1.0),  # top left: unlit, full detail
            ((3, 6), 1.0, 0.0),  # bottom right: lit, no detail
            ((3, 0), 0.0, 0.0),
        ],  # bottom left
    )
    def test_one_hot_pins_orientation(self, texel, nl, detail):
        tex = torch.zeros(1, 4, 7)
        tex[0, texel[0], texel[1]] = 1.0
        # A 2x2 image of the four corners of the (tone, detail) square.
        nls = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
        rs = torch.tensor([[1.0, 1.0], [0.0, 0.0]])
        normal = torch.stack([torch.sqrt(1 - nls**2), torch.zeros_like(nls), nls])[None]
        out = xtoon_shading(normal, torch.ones(1, 1, 2, 2), rs[None, None], (0, 0, 1), tex)[0, 0]
        hit = (nls == nl) & (rs == detail)
        assert torch.allclose(out[hit], torch.tensor(1.0)) and torch.allclose(out[~hit], torch.tensor(0.0))

    def test_signed_tone_uses_whole_width(self):
        tex = torch.linspace(0, 1, 9).view(1, 1, 9).expand(1, 2, 9).contiguous()
        nl = torch.tensor([[-1.0, 0.0, 1.0]])
        normal = torch.stack([torch.sqrt(1 - nl**2), torch.zeros_like(nl), nl])[None]
        out = xtoon_shading(normal, torch.ones(1, 1, 1, 3), None, (0, 0, 1), tex, tone="signed")
        torch.testing.assert_close(out[0, 0, 0], torch.tensor([0.0, 0.5, 1.0]))
        out = xtoon_shading(normal, torch.ones(1, 1, 1, 3), None, (0, 0, 1), tex, tone="unit")
        torch.testing.assert_close(out[0, 0, 0], torch.tensor([0.0, 0.0, 1.0]))

    def test_presets(self):
        two = toon_texture("two-tone", (4, 64))
        assert two.shape == (1, 4, 64) and torch.allclose(two.unique(), torch.tensor([0.35, 1.0]))
        det = toon_texture("detail", (5, 64))
        torch.testing.assert_close(det[0, 0], two[0, 0])  # full detail: sharp two-tone
        assert float(det[0, -1].std()) < 1e-6  # no detail: flat
        assert toon_texture("warm-cool", 8).shape == (3, 8, 8)
        # "smooth" is the identity ramp: X-Toon with it is Lambert without ambient.
        n, m = sphere()
        torch.testing.assert_close(
            xtoon_shading(n, m, None, (1, 1, 2), "smooth"),
            lambert_shading(n, m, (1, 1, 2), ambient=0.0),
            atol=1e-6,
            rtol=0,
        )

    def test_load_toon(self, tmp_path):
        from PIL import Image

        arr = np.zeros((3, 5), np.uint8)
        arr[0, 4] = 255
        Image.fromarray(arr).save(tmp_path / "toon.png")
        tex = load_toon(tmp_path / "toon.png")
        assert tex.shape == (1, 3, 5) and float(tex[0, 0, 4]) == 1.0 and float(tex.sum()) == 1.0
        with pytest.raises(ParameterError, match="toon"):
            load_toon(tmp_path / "missing.png")

    def test_bad_inputs(self):
        n, m = sphere()
        with pytest.raises(ShapeError, match="toon"):
            xtoon_shading(n, m, None, toon=torch.rand(4, 4))
        with pytest.raises(ShapeError, match="toon"):
            xtoon_shading(n, m, None, toon=torch.rand(2, 4, 4))
        with pytest.raises(DTypeError, match="toon"):
            xtoon_shading(n, m, None, toon=torch.ones(1, 4, 4, dtype=torch.long))
        with pytest.raises(ParameterError, match="toon texture"):
            xtoon_shading(n, m, None, toon="sepia")
        with pytest.raises(ParameterError, match="tone"):
            xtoon_shading(n, m, None, tone="cosine")
        with pytest.raises(ShapeError, match="relief"):
            xtoon_shading(n, m, torch.rand(1, 2, 24, 24))
        with pytest.raises(DTypeError, match="size"):
            toon_texture("smooth", (4.0, 8))
        with pytest.raises(ParameterError, match="size"):
            toon_texture("smooth", (1, 8))

    def test_gradcheck(self):
        gen = torch.Generator().manual_seed(2)
        n = torch.nn.functional.normalize(torch.rand(1, 3, 4, 4, generator=gen, dtype=torch.float64) + 0.2, dim=1)
        n.requires_grad_()
        m = torch.ones(1, 1, 4, 4, dtype=torch.float64)
        r = (0.1 + 0.8 * torch.rand(1, 1, 4, 4, generator=gen, dtype=torch.float64)).requires_grad_()
        tex = torch.rand(3, 5, 6, generator=gen, dtype=torch.float64).requires_grad_()
        assert torch.autograd.gradcheck(lambda a, b, c: xtoon_shading(a, m, b, (0.2, 0.3, 0.9), c), (n, r, tex))

    def test_module_equals_function(self):
        n, conv, m, _ = bumps(24, 24)
        n, conv, m = n.repeat(2, 1, 1, 1), conv.repeat(2, 1, 1, 1), m.repeat(2, 1, 1, 1)
        arm = ARM.preset("relief", 32)
        kw = dict(toon="detail", sigma=1.5, scale=0.1, light=(1, 0, 1), background=0.2)
        r = relief_value(n, conv, m, arm, 1.5, 0.1)
        # the module reads r at the screen scale (styles.relief_filter); smooth_relief=False: r as it is
        raw = xtoon_shading(n, m, r, (1, 0, 1), toon_texture("detail"), 0.2)
        expect = xtoon_shading(n, m, smooth_relief(r.clamp(0, 1), m), (1, 0, 1), toon_texture("detail"), 0.2)
        assert (raw - expect).abs().max() > 1e-2  # the smoothing is not a no-op on these bumps
        mod = XToonShading(arm=arm, **kw)
        torch.testing.assert_close(mod(GBuffer.from_tensors(n, conv, m)), expect)
        torch.testing.assert_close(mod(n, conv, m), expect)
        # smooth_relief=False is the picture from before the option, bit for bit
        assert torch.equal(XToonShading(arm=arm, smooth_relief=False, **kw)(GBuffer.from_tensors(n, conv, m)), raw)

    # ---- the relief value at the screen scale (smooth_relief=True, the default)
    @staticmethod
    def _flat(h: int = 17, w: int = 17) -> dict[str, torch.Tensor]:
        """The fields of a plane facing the camera and the light: tone 1 everywhere."""
        n = torch.zeros(1, 3, h, w, dtype=torch.float64)
        n[:, 2] = 1.0
        return {"normal": n, "mask": torch.ones(1, 1, h, w, dtype=torch.float64)}

    def test_one_switched_pixel_is_read_at_the_screen_scale(self):
        # tone 1 and the "detail" preset: value = 0.675 + 0.325 detail (linear in the detail rows)
        f = self._flat()
        r = torch.zeros(1, 1, 17, 17, dtype=torch.float64)
        r[..., 8, 8] = 1.0  # D turned within this pixel: r switched on its own
        w1 = [math.exp(-(o * o) / (2 * 1.5**2)) for o in range(-4, 5)]
        total = sum(w1) ** 2  # every window that sees the pixel lies inside the image
        mod = XToonShading(toon=toon_texture("detail", dtype=torch.float64), light=(0, 0, 1), outline=0)
        out = mod.shade_relief(f, r, (0, 0, 1))[0, 0]
        assert abs(1.0 / total - 0.0710) < 1e-4
        assert abs(float(out[8, 8]) - (0.675 + 0.325 / total)) < 1e-12  # the lookup at r_s = 0.071, not at 1
        assert abs(float(out[8, 10]) - (0.675 + 0.325 * w1[6] * w1[4] / total)) < 1e-12
        assert float(out[8, 13]) == 0.675  # beyond the truncation radius: detail 0
        raw = XToonShading(toon=mod.toon, light=(0, 0, 1), outline=0, smooth_relief=False)
        raw_out = raw.shade_relief(f, r, (0, 0, 1))[0, 0]
        assert float(raw_out[8, 8]) == 1.0 and float(raw_out[8, 10]) == 0.675  # the speck, as before

    def test_a_constant_relief_is_unchanged_up_to_holes_and_silhouettes(self):
        n, m = sphere(dtype=torch.float64)
        m = m.clone()
        m[..., 10:13, 4:9] = 0.0  # a hole: its pixels take no part
        n = n * m
        r = torch.full_like(m, 0.37)
        mod = XToonShading(toon=toon_texture("detail", dtype=torch.float64), outline=0)
        got = mod.shade_relief({"normal": n, "mask": m}, r, (0.3, 0.5, 0.8))
        expect = xtoon_shading(n, m, r, (0.3, 0.5, 0.8), toon_texture("detail", dtype=torch.float64))
        torch.testing.assert_close(got, expect, atol=1e-12, rtol=0)

    def test_the_gradient_reaches_the_arm_through_the_smoothing(self):
        n, conv, m, _ = bumps(20, 20, dtype=torch.float64)
        arm = ARM(ARM.preset("relief", 16).texture.double(), learnable=True)
        mod = XToonShading(arm, toon="detail", sigma=1.0, scale=0.05, outline=0).double()
        mod(GBuffer.from_tensors(n, conv, m)).sum().backward()
        assert arm.texture.grad is not None and float(arm.texture.grad.abs().sum()) > 0
        # and exactly: gradcheck of the style's step from r, smoothing included
        gen = torch.Generator().manual_seed(3)
        normal = torch.nn.functional.normalize(torch.rand(1, 3, 6, 6, generator=gen, dtype=torch.float64) + 0.3, dim=1)
        fields = {"normal": normal, "mask": torch.ones(1, 1, 6, 6, dtype=torch.float64)}
        r = (0.1 + 0.8 * torch.rand(1, 1, 6, 6, generator=gen, dtype=torch.float64)).requires_grad_()
        assert torch.autograd.gradcheck(lambda x: mod.shade_relief(fields, x, (0.2, 0.3, 0.9)), (r,))

    def test_smooth_relief_is_a_typed_option(self):
        with pytest.raises(DTypeError, match="smooth_relief: expected True or False, got int"):
            XToonShading(smooth_relief=1)
        assert "smooth_relief=True" in repr(XToonShading())
        assert "smooth_relief=False" in repr(XToonShading(smooth_relief=False))

    def test_learnable_toon(self):
        n, m = sphere()
        tex = torch.nn.Parameter(toon_texture("smooth", (4, 8)))
        mod = XToonShading(toon=tex)
        mod(GBuffer.from_tensors(n, mask=m)).sum().backward()
        assert tex.grad is not None and float(tex.grad.abs().sum()) > 0


# ---------------------------------------------------------------- counter-shading
class TestCounter:
    LIGHT = (0.2, 0.3, 0.9)

    def test_zero_relief_is_thresholded_diffuse(self, device):
        n, m = sphere(device=device)
        out = counter_shading(n, m, torch.zeros_like(m), self.LIGHT, background=0.5)
        d = lit(n.cpu(), self.LIGHT).clamp(0, 1).to(device)
        torch.testing.assert_close(out, (d > 0.5).float() * m + 0.5 * (1 - m))

    def test_full_relief_is_inverse(self):
        n, m = sphere()
        d = lit(n, self.LIGHT).clamp(0, 1)
        fg = (m > 0) & ((d - 0.5).abs() > 1e-6)
        zero = counter_shading(n, m, torch.zeros_like(m), self.LIGHT)
        one = counter_shading(n, m, torch.ones_like(m), self.LIGHT)
        torch.testing.assert_close(one[fg], 1 - zero[fg])
        assert 0 < float(zero[fg].mean()) < 1  # both tones present: the test is not vacuous

    def test_soft_tends_to_hard_with_finite_gradients(self):
        n, m = sphere()
        r = torch.rand(1, 1, 24, 24, generator=torch.Generator().manual_seed(3))
        intensity = (1 - r) * lit(n, self.LIGHT).clamp(0, 1) + r * (1 - lit(n, self.LIGHT).clamp(0, 1))
        away = (m > 0) & ((intensity - 0.5).abs() > 0.01)
        hard = counter_shading(n, m, r, self.LIGHT)
        errs = []
        for t in (0.1, 0.01, 1e-3, 1e-4):
            nn_, rr = n.clone().requires_grad_(), r.clone().requires_grad_()
            soft = counter_shading(nn_, m, rr, self.LIGHT, temperature=t)
            soft.sum().backward()
            assert torch.isfinite(nn_.grad).all() and torch.isfinite(rr.grad).all()
            errs.append(float((soft - hard).detach()[away].abs().max()))
        assert all(a > b for a, b in zip(errs, errs[1:])) and errs[-1] < 1e-6

    def test_colours(self):
        n, m = sphere()
        out = counter_shading(n, m, torch.zeros_like(m), self.LIGHT, colors=((0.1, 0.2, 0.3), (0.9, 0.8, 0.7)))
        d = lit(n, self.LIGHT).clamp(0, 1)
        px = out[0, :, (m[0, 0] > 0) & (d[0, 0] > 0.5)]
        torch.testing.assert_close(px, torch.tensor([0.9, 0.8, 0.7]).view(3, 1).expand_as(px))

    def test_bad_inputs(self):
        n, m = sphere()
        r = torch.zeros_like(m)
        for t in (0.0, -1.0):
            with pytest.raises(ParameterError, match="temperature"):
                counter_shading(n, m, r, temperature=t)
        with pytest.raises(ShapeError, match="colors"):
            counter_shading(n, m, r, colors=(0.0,))
        with pytest.raises(ShapeError, match="colors"):
            counter_shading(n, m, r, colors=((0, 0, 0), (1, 1, 1, 1)))
        with pytest.raises(ShapeError, match="relief"):
            counter_shading(n, m, None)
        with pytest.raises(ShapeError, match="relief"):
            counter_shading(n, m, r[:, :, :3])
        with pytest.raises(ParameterError, match="temperature"):
            CounterShading(temperature=0)

    def test_gradcheck_soft(self):
        gen = torch.Generator().manual_seed(4)
        n = torch.nn.functional.normalize(torch.rand(1, 3, 4, 4, generator=gen, dtype=torch.float64) + 0.2, dim=1)
        r = torch.rand(1, 1, 4, 4, generator=gen, dtype=torch.float64) * 0.8 + 0.1
        m = torch.ones(1, 1, 4, 4, dtype=torch.float64)
        f = lambda a, b: counter_shading(a, m, b, self.LIGHT, temperature=0.2)  # noqa: E731
        assert torch.autograd.gradcheck(f, (n.requires_grad_(), r.requires_grad_()))

    def test_module_equals_function(self):
        n, m = sphere(batch=2)
        conv = (torch.tensor([0.7071, 0.7071]).view(1, 2, 1, 1) * m).contiguous()
        arm = ARM.preset("relief", 32)
        mod = CounterShading(arm, sigma=1.0, scale=0.2, light=self.LIGHT, temperature=0.05, background=None)
        r = relief_value(n, conv, m, arm, 1.0, 0.2)
        # the module evaluates the formula at 1.5 sigma by default (the speckle-free picture)
        expect = counter_shading(n, m, r, self.LIGHT, temperature=0.05, background=None, smoothing=1.5)
        torch.testing.assert_close(mod(GBuffer.from_tensors(n, conv, m)), expect)
        assert expect.shape == (2, 2, 24, 24)
        raw = CounterShading(
            arm, sigma=1.0, scale=0.2, light=self.LIGHT, temperature=0.05, background=None, smoothing=0.0
        )
        per_pixel = counter_shading(n, m, r, self.LIGHT, temperature=0.05, background=None)
        torch.testing.assert_close(raw(GBuffer.from_tensors(n, conv, m)), per_pixel)


# ------------------------------------------------------------ exaggerated shading
def repeat_scales(n: torch.Tensor, b: int) -> torch.Tensor:
    return n.repeat(1, b + 1, 1, 1)


class TestExaggerated:
    LIGHT = (0.5, 0.4, 0.75)

    def test_base_coat_only_is_half_lambert(self, device):
        n, m = sphere(device=device)
        half = 0.5 + 0.5 * lit(n.cpu(), self.LIGHT).to(device)
        for a in (1.0, 7.0):
            out = exaggerated_shading(n, m, torch.rand_like(m), self.LIGHT, contrast=a, ambient=0.0, background=0.0)
            torch.testing.assert_close(out, half * m)
        out = exaggerated_shading(n, m, None, self.LIGHT, ambient=0.25, background=0.0)
        torch.testing.assert_close(out, (0.25 + 0.75 * half) * m)

    def test_no_detail_on_sphere(self):
        n, m = sphere(dtype=torch.float64)
        sn = repeat_scales(n, 3)
        # every c_i = 0: r has no detail to add, the picture is the half-Lambert whatever its value
        for rv in (0.0, 0.3, 1.0, 4.0, None):
            r = None if rv is None else torch.full_like(m, rv)
            expect = (0.5 + 0.5 * lit(n, self.LIGHT)) * m
            out = exaggerated_shading(sn, m, r, self.LIGHT, contrast=20.0, lam=-0.5, background=0.0)
            torch.testing.assert_close(out, expect, atol=1e-9, rtol=0)
        torch.testing.assert_close(  # the same image with or without a detail-free relief map
            exaggerated_shading(sn, m, torch.ones_like(m), self.LIGHT, background=0.0),
            exaggerated_shading(sn, m, None, self.LIGHT, background=0.0),
            atol=1e-9,
            rtol=0,
        )

    def test_detail_contrast_grows_with_a(self):
        n, _, m, _ = bumps()
        sn = image_space_smoothed_normals(n, m, 3, 1.0)
        grazing = (1.0, 0.2, 0.15)
        stds = [float(exaggerated_shading(sn, m, None, grazing, contrast=a).std()) for a in (0.5, 2.0, 8.0)]
        assert stds[0] < stds[1] < stds[2], stds

    def test_convex_arm_changes_only_convex_pixels(self):
        n, conv, m, mean = bumps()
        r = relief_value(n, conv, m, ARM.preset("relief", 128), sigma=1.0, scale=0.05)
        sn = image_space_smoothed_normals(n, m, 3, 1.0)
        zero = exaggerated_shading(sn, m, torch.zeros_like(m), self.LIGHT)
        armed = exaggerated_shading(sn, m, r, self.LIGHT)
        full = exaggerated_shading(sn, m, torch.ones_like(m), self.LIGHT)
        changed = (armed - zero).abs() > 1e-6
        convex = mean > 0
        assert not bool((changed & ~convex).any())  # nothing outside convex regions moves
        assert float(changed[convex].float().mean()) > 0.3  # most convex pixels are exaggerated
        assert float(((full - zero).abs() > 1e-6)[~convex].float().mean()) > 0.3  # r = 1 would move the rest

    def test_weights(self):
        torch.testing.assert_close(scale_weights(3, 0.0), torch.full((4,), 0.25))
        k = scale_weights(2, 1.0, [1.0, 2.0, 5.0], dtype=torch.float64)
        torch.testing.assert_close(k, torch.tensor([1.0, 2.0, 5.0], dtype=torch.float64) / 8)
        with pytest.raises(ShapeError, match="sigmas"):
            scale_weights(2, 0.0, [1.0, 2.0])
        with pytest.raises(ParameterError, match="sigmas"):
            scale_weights(1, 0.0, [1.0, -2.0])

    def test_bad_inputs(self):
        n, m = sphere()
        sn = repeat_scales(n, 2)
        for c in (4, 5, 8):
            with pytest.raises(ShapeError, match="multiple of 3"):
                exaggerated_shading(sn[:, :c], m)
        for a in (0.0, -2.0):
            with pytest.raises(ParameterError, match="contrast"):
                exaggerated_shading(sn, m, contrast=a)
        with pytest.raises(ParameterError, match="ambient"):
            exaggerated_shading(sn, m, ambient=-0.1)
        with pytest.raises(ShapeError, match="sigmas"):
            exaggerated_shading(sn, m, sigmas=[1.0, 2.0])
        with pytest.raises(ParameterError, match="num_scales"):
            ExaggeratedShading(num_scales=-1)
        with pytest.raises(ParameterError, match="source"):
            ExaggeratedShading(source="mesh")
        with pytest.raises(ParameterError, match="contrast"):
            ExaggeratedShading(contrast=0)
        mod = ExaggeratedShading(arm=None, num_scales=2)
        with pytest.raises(ParameterError, match="smoothed_normals"):
            mod(GBuffer.from_tensors(n, mask=m))
        with pytest.raises(ShapeError, match="9 channels"):
            mod(GBuffer.from_tensors(n, mask=m, smoothed_normals=repeat_scales(n, 3)))

    def test_gradcheck(self):
        gen = torch.Generator().manual_seed(5)
        sn = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).repeat(3).view(1, 9, 1, 1).expand(1, 9, 3, 3)
        sn = (sn + 0.3 * torch.randn(1, 9, 3, 3, generator=gen, dtype=torch.float64)).requires_grad_()
        r = torch.rand(1, 1, 3, 3, generator=gen, dtype=torch.float64).requires_grad_()
        m = torch.ones(1, 1, 3, 3, dtype=torch.float64)
        f = lambda a, b: exaggerated_shading(a, m, b, self.LIGHT, contrast=0.8, lam=0.3, ambient=0.1)  # noqa: E731
        assert torch.autograd.gradcheck(f, (sn, r))

    def test_module_equals_function(self):
        n, conv, m, _ = bumps(24, 24)
        sn = image_space_smoothed_normals(n, m, 2, 1.0)
        arm = ARM.preset("relief", 32)
        g = GBuffer.from_tensors(n, conv, m, smoothed_normals=sn)
        r = relief_value(n, conv, m, arm, 1.0, 0.05)
        # the module reads r at the screen scale (styles.relief_filter); smooth_relief=False: r as it is
        raw = exaggerated_shading(sn, m, r, self.LIGHT, contrast=5.0, lam=0.0, ambient=0.1)
        expect = exaggerated_shading(sn, m, smooth_relief(r, m), self.LIGHT, contrast=5.0, lam=0.0, ambient=0.1)
        kw = dict(num_scales=2, contrast=5.0, lam=0.0, ambient=0.1, sigma=1.0, scale=0.05, light=self.LIGHT)
        torch.testing.assert_close(ExaggeratedShading(arm, smooth_relief=False, **kw)(g), raw)
        assert (raw - expect).abs().max() > 1e-3  # the smoothing is not a no-op on these bumps
        torch.testing.assert_close(ExaggeratedShading(arm, **kw)(g), expect)
        torch.testing.assert_close(ExaggeratedShading(arm, **kw)(n, conv, m, sn), expect)
        torch.testing.assert_close(ExaggeratedShading(arm, source="image", sigma0=1.0, **kw)(g), expect)
        plain = exaggerated_shading(sn, m, None, self.LIGHT, contrast=5.0, lam=0.0, ambient=0.1)
        torch.testing.assert_close(ExaggeratedShading(None, **kw)(g), plain)


# ------------------------------------------------------------------ ONNX export
# Exporting takes ~10 s each on two shared cores: the two styles with the riskiest ops
# (grid_sample with a baked texture; multi-scale reshapes and the tangent-plane light).
@pytest.mark.parametrize("name", ["xtoon", "exaggerated"])
def test_onnx_matches_torch_at_a_second_shape(name, tmp_path):
    pytest.importorskip("onnxruntime")
    from torch_arelief.onnx import OnnxShader, export_onnx

    mod = {
        "lambert": lambda: LambertShading(light=(0.3, 0.4, 0.8)),
        "xtoon": lambda: XToonShading(ARM.preset("relief", 32), toon="warm-cool"),
        "counter": lambda: CounterShading(ARM.preset("relief", 32), temperature=0.1),
        "exaggerated": lambda: ExaggeratedShading(ARM.preset("relief", 32), num_scales=2),
    }[name]().eval()
    path = export_onnx(mod, tmp_path / f"{name}.onnx", example_size=(32, 40))
    n, conv, m, _ = bumps(37, 29)
    sn = image_space_smoothed_normals(n, m, 2, 1.0)
    g = GBuffer.from_tensors(n, conv, m, smoothed_normals=sn)
    with torch.no_grad():
        expect = mod(g)
    got = OnnxShader(path, threads=1)(g)
    torch.testing.assert_close(got, expect, atol=1e-4, rtol=1e-4)
