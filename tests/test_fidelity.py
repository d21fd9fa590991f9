"""Issue 17: exaggerated shading that selects, counter-shading without speckle, the fused
descriptor layer, front views of real meshes (``Camera.fit(up=...)``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from test_fast import random_smooth
from test_fast import sphere as fast_sphere
from test_styles import bumps, lit, sphere

from torch_arelief import _fast
from torch_arelief.errors import DTypeError, ParameterError
from torch_arelief.geometry.smoothing import image_space_smoothed_normals
from torch_arelief.relief import ApparentRelief, apparent_relief, curvedness, normalize_curvedness
from torch_arelief.render.camera import UP_AXES, Camera, up_rotation
from torch_arelief.styles.counter import CounterShading, counter_intensity, counter_shading
from torch_arelief.styles.exaggerated import ExaggeratedShading, exaggerated_shading, scale_weights

LIGHT = (0.5, 0.4, 0.75)


def _detailed_scales(b: int = 3, dtype: torch.dtype = torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    """Multi-scale normals of a bumpy height field, every scale different (detail present)."""
    n, _, m, _ = bumps(32, 32, dtype=dtype)
    return image_space_smoothed_normals(n, m, b, 1.0), m


def _rusinkiewicz(sn: torch.Tensor, light, a: float, lam: float) -> torch.Tensor:
    """Rusinkiewicz et al. 2006 written out independently: 1/2 + 1/2 (k_b n_b.l + sum k_i c_i)."""
    b = sn.shape[1] // 3 - 1
    sig = [math.sqrt(2.0) ** i for i in range(b + 1)]
    k = [s**lam for s in sig]
    k = [x / sum(k) for x in k]
    l = torch.as_tensor(light, dtype=sn.dtype).view(1, 3, 1, 1)
    l = l / l.norm()
    ns = [F.normalize(sn[:, 3 * i : 3 * i + 3], dim=1, eps=1e-12) for i in range(b + 1)]
    total = k[b] * (ns[b] * l).sum(1, keepdim=True)
    for i in range(b):
        c = ns[i + 1]
        lp = F.normalize(l - c * (c * l).sum(1, keepdim=True), dim=1, eps=1e-12)
        total = total + k[i] * (a * (ns[i] * lp).sum(1, keepdim=True)).clamp(-1, 1)
    return 0.5 + 0.5 * total


# ------------------------------------------------------------ exaggerated shading
class TestExaggeratedSelects:
    def test_r0_is_the_base_coat_at_full_contrast(self):
        sn, m = _detailed_scales()
        out = exaggerated_shading(sn, m, torch.zeros_like(m), LIGHT, background=0.0)
        base = F.normalize(sn[:, 9:12], dim=1)
        torch.testing.assert_close(out, (0.5 + 0.5 * lit(base, LIGHT)) * m, atol=1e-12, rtol=0)
        # full contrast: the base coat of a sphere spans the half-Lambert's whole range
        n, ms = sphere(64, 64, dtype=torch.float64)
        flat = exaggerated_shading(n.repeat(1, 4, 1, 1), ms, torch.zeros_like(ms), (1, 0, 0), background=0.0)
        fg = flat[ms > 0]
        assert float(fg.max() - fg.min()) > 0.9  # 1/2 + 1/2 x over the disk x^2 + y^2 < 0.9 (not k_b of it)

    @pytest.mark.parametrize("a,lam", [(20.0, -0.5), (3.0, 0.5)])
    def test_r1_adds_rusinkiewicz_detail_to_the_base_coat(self, a, lam):
        sn, m = _detailed_scales()
        k = scale_weights(3, lam, dtype=torch.float64)
        base = lit(F.normalize(sn[:, 9:12], dim=1), LIGHT)
        # Rusinkiewicz's sum minus his base coat is his detail sum; added to the full base coat
        detail = 2 * _rusinkiewicz(sn, LIGHT, a, lam) - 1 - float(k[3]) * base
        expect = (0.5 + 0.5 * (base + detail).clamp(-1, 1)) * m
        for r in (torch.ones_like(m), None):
            out = exaggerated_shading(sn, m, r, LIGHT, contrast=a, lam=lam, background=0.0)
            torch.testing.assert_close(out, expect, atol=1e-12, rtol=0)

    def test_between_adds_r_times_the_detail_and_is_lipschitz(self):
        sn, m = _detailed_scales()
        k = scale_weights(3, -0.5, dtype=torch.float64)
        e0 = exaggerated_shading(sn, m, torch.zeros_like(m), LIGHT, background=0.0)
        base = 2 * e0 - 1
        detail = 2 * _rusinkiewicz(sn, LIGHT, 20.0, -0.5) - 1 - float(k[3]) * base
        for rv in (0.25, 0.5, 2.0):
            out = exaggerated_shading(sn, m, torch.full_like(m, rv), LIGHT, contrast=20.0, background=0.0)
            expect = 0.5 + 0.5 * (base + rv * detail).clamp(-1, 1)
            torch.testing.assert_close(out, expect * m, atol=1e-12, rtol=0)
        # continuous in r with |dE/dr| <= sum_{i<b} k_i / 2 < 1/2: no step of r becomes a larger step
        kd = float(k[:3].sum())
        steps = []
        for h in (1e-1, 1e-2, 1e-3):
            lo = exaggerated_shading(sn, m, torch.full_like(m, 0.5), LIGHT, background=0.0)
            hi = exaggerated_shading(sn, m, torch.full_like(m, 0.5 + h), LIGHT, background=0.0)
            steps.append(float((hi - lo).abs().max()))
            assert steps[-1] <= h * kd / 2 + 1e-12
        assert steps[0] > steps[1] > steps[2] > 0

    def test_negative_r_is_clamped_and_output_in_range(self):
        sn, m = _detailed_scales()
        r = torch.linspace(-2, 5, 32 * 32, dtype=torch.float64).view(1, 1, 32, 32)
        out = exaggerated_shading(sn, m, r, LIGHT, ambient=0.2, background=0.0)
        zero = exaggerated_shading(sn, m, torch.zeros_like(m), LIGHT, ambient=0.2, background=0.0)
        neg = (r < 0) & (m > 0)
        torch.testing.assert_close(out[neg], zero[neg])
        fg = out[m > 0]
        assert bool((fg >= 0.2 - 1e-12).all() and (fg <= 1 + 1e-12).all())

    @pytest.mark.gl
    @pytest.mark.meshes
    @pytest.mark.slow
    def test_defaults_keep_the_contrast_on_a_real_mesh(self, shared_meshes):
        """The issue's targets on the armadillo (front view, 256²): exaggerated everywhere spreads
        >= 0.75 of the range, and with the relief ARM at least as much as the half-Lambert."""
        from torch_arelief import pipeline
        from torch_arelief.relief import auto_scale
        from torch_arelief.styles.lambert import DEFAULT_LIGHT

        g = pipeline.rasterize(shared_meshes / "armadillo.obj", (256, 256), yaw=180.0, num_scales=4)
        m = g.mask

        def spread(x: torch.Tensor) -> float:
            q = torch.quantile(x[:, :1][m > 0.5].double(), torch.tensor([0.05, 0.95], dtype=torch.float64))
            return float(q[1] - q[0])

        sigma = 1.0  # 2 px at 512²
        scale = auto_scale(g.normal, m, sigma)
        with torch.no_grad():
            everywhere = spread(ExaggeratedShading(None, sigma=sigma, scale=scale)(g))
            relief = spread(ExaggeratedShading(sigma=sigma, scale=scale)(g))
            old = spread(ExaggeratedShading(None, contrast=10.0, sigma=sigma, scale=scale)(g))
        half = spread(0.5 + 0.5 * lit(g.normal, DEFAULT_LIGHT))
        assert everywhere >= 0.75, everywhere
        assert relief >= half, (relief, half)
        assert everywhere > old  # the old contrast left the detail terms unsaturated


# ------------------------------------------------------------ counter-shading
def _regions(img: torch.Tensor, m: torch.Tensor, small: int = 20) -> tuple[int, int, float]:
    from scipy import ndimage

    fg = (m[0, 0] > 0.5).numpy()
    white = (img[0, 0] > 0.5).numpy()
    tiny = total = 0
    for sel in (fg & ~white, fg & white):
        lab, k = ndimage.label(sel)
        total += k
        tiny += int((np.bincount(lab.ravel())[1:] < small).sum())
    return tiny, total, float((fg & ~white).sum() / fg.sum())


class TestCounterWithoutSpeckle:
    def _noisy(self):
        """A lit sphere whose relief value is a large painted region plus per-pixel noise
        (what a scan's per-vertex convexity does to r)."""
        n, m = sphere(96, 96, dtype=torch.float64)
        gen = torch.Generator().manual_seed(7)
        yy, xx = torch.meshgrid(
            torch.linspace(1, -1, 96, dtype=torch.float64),
            torch.linspace(-1, 1, 96, dtype=torch.float64),
            indexing="ij",
        )
        r = ((xx + 0.3 * yy) > 0.1).to(torch.float64)[None, None]
        flip = torch.rand(1, 1, 96, 96, generator=gen, dtype=torch.float64) < 0.08
        r = torch.where(flip, 1 - r, r)
        noise = 0.04 * torch.randn(1, 3, 96, 96, generator=gen, dtype=torch.float64)
        n = F.normalize(n + noise, dim=1) * m
        return n, m, r

    def test_speckle_goes_and_the_look_stays(self):
        n, m, r = self._noisy()
        light = (-0.4, 0.6, 0.7)
        raw = counter_shading(n, m, r, light)
        smooth = counter_shading(n, m, r, light, smoothing=3.0)
        t0, n0, b0 = _regions(raw, m)
        t1, n1, b1 = _regions(smooth, m)
        assert t0 > 50, t0  # the test is not vacuous: the per-pixel formula speckles
        assert t1 <= 3 and n1 <= 6, (t1, n1)
        assert abs(b1 / b0 - 1) < 0.1, (b0, b1)

    def test_zero_is_the_per_pixel_formula_and_constants_are_kept(self):
        n, m, r = self._noisy()
        torch.testing.assert_close(counter_shading(n, m, r, LIGHT, smoothing=0.0), counter_shading(n, m, r, LIGHT))
        # a plane with a constant r: every mask-normalised average is the value itself
        plane = torch.zeros(1, 3, 20, 24, dtype=torch.float64)
        plane[:, 0], plane[:, 2] = 0.6, 0.8
        mp = torch.zeros(1, 1, 20, 24, dtype=torch.float64)
        mp[..., 3:17, 2:20] = 1.0
        plane = plane * mp
        rc = torch.full_like(mp, 0.3)
        for t in (None, 0.05):
            torch.testing.assert_close(
                counter_shading(plane, mp, rc, LIGHT, temperature=t, smoothing=2.5),
                counter_shading(plane, mp, rc, LIGHT, temperature=t),
                atol=1e-9,
                rtol=0,
            )
        d = lit(plane, LIGHT).clamp(0, 1)
        assert float((counter_intensity(d, rc) - 0.5)[mp > 0].abs().min()) > 0.01  # away from the threshold

    def test_soft_threshold_stays_trainable(self):
        gen = torch.Generator().manual_seed(4)
        n = F.normalize(torch.rand(1, 3, 5, 5, generator=gen, dtype=torch.float64) + 0.2, dim=1)
        r = torch.rand(1, 1, 5, 5, generator=gen, dtype=torch.float64) * 0.8 + 0.1
        m = torch.ones(1, 1, 5, 5, dtype=torch.float64)
        m[..., 0, :2] = 0.0
        f = lambda a, b: counter_shading(a, m, b, LIGHT, temperature=0.2, smoothing=1.2)  # noqa: E731
        assert torch.autograd.gradcheck(f, (n.requires_grad_(), r.requires_grad_()))

    def test_module_default_is_one_and_a_half_sigma(self):
        from torch_arelief.styles.counter import DEFAULT_SMOOTHING_FACTOR

        assert CounterShading(sigma=2.0).smoothing == DEFAULT_SMOOTHING_FACTOR * 2.0 == 3.0
        assert CounterShading(sigma=2.0, smoothing=0).smoothing == 0.0
        n, m, r = self._noisy()
        for bad, err in (
            (-1.0, ParameterError),
            (float("nan"), ParameterError),
            (float("inf"), ParameterError),
            ("x", DTypeError),
        ):
            with pytest.raises(err, match="smoothing"):
                CounterShading(smoothing=bad)
            with pytest.raises(err, match="smoothing"):
                counter_shading(n, m, r, smoothing=bad)


# ------------------------------------------------------------ fused descriptor layer
needs_numba = pytest.mark.skipif(
    not _fast.NUMBA_AVAILABLE, reason="numba is not installed (pip install 'torch_arelief[fast]')"
)


@needs_numba
class TestFusedDescriptor:
    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    @pytest.mark.parametrize("sigma", [0.8, 2.0, 4.0])
    def test_equals_reference(self, sigma, dtype):
        n, m = random_smooth(2, 70, 47, dtype, seed=5)
        d = F.normalize(torch.randn(2, 2, 70, 47, generator=torch.Generator().manual_seed(6), dtype=dtype), dim=1) * m
        d[0, :, 30, 20] = float("nan")  # non-finite D counts as planar (S = 0), as in the reference
        d[1, :, 40, 10] = float("inf")
        with torch.no_grad():
            fused = apparent_relief(n, d, m * 0.9, sigma, 0.05)
            direct = _fast.relief_fused(n, d, m * 0.9, sigma, 0.05, 3.0)
        ref = apparent_relief(n, d, m * 0.9, sigma, 0.05, backend="reference")
        torch.testing.assert_close(fused, direct, atol=0, rtol=0)
        tol = 2e-6 if dtype == torch.float32 else 1e-7  # the kernels' rational tanh: < 4e-7 / 3e-8
        assert fused.dtype == dtype and fused.shape == (2, 2, 70, 47)
        assert float((fused - ref).abs().max()) < tol
        assert float(fused.abs().max()) > 0.3  # not vacuous
        assert torch.equal(fused[0, :, 30, 20], torch.zeros(2, dtype=dtype))
        assert torch.equal(fused[m.expand_as(fused) == 0], torch.zeros_like(fused[m.expand_as(fused) == 0]))

    def test_two_level_and_module(self):
        n, m = fast_sphere(150, 170, torch.float32)
        assert _fast.uses_two_level(math.ceil(3 * 8.0), 150, 170)
        d = F.normalize(torch.randn(1, 2, 150, 170, generator=torch.Generator().manual_seed(3)), dim=1) * m
        layer = ApparentRelief(sigma=8.0, scale=0.02)
        with torch.no_grad():
            fused = layer(n, d, m)
        composed = d * normalize_curvedness(curvedness(n, m, 8.0), 0.02)
        assert float((fused - composed).abs().max()) < 1e-5
        assert float(fused.std()) > 0.01

    def test_dispatch(self, monkeypatch: pytest.MonkeyPatch):
        calls = []
        real = _fast.relief_fused
        monkeypatch.setattr(_fast, "relief_fused", lambda *a: calls.append(1) or real(*a))
        n, m = random_smooth(1, 20, 24, torch.float32, seed=17)
        d = F.normalize(torch.randn(1, 2, 20, 24, generator=torch.Generator().manual_seed(1)), dim=1) * m
        with torch.no_grad():
            apparent_relief(n, d, m)
            apparent_relief(n, d, m, backend="fast")
        assert calls == [1, 1]
        apparent_relief(n, d, m, backend="reference")
        a = n.clone().requires_grad_()
        s = apparent_relief(a, d, m)  # a gradient is wanted: the differentiable path
        s.sum().backward()
        assert calls == [1, 1] and a.grad is not None and float(a.grad.abs().sum()) > 0
        monkeypatch.setattr(_fast, "NUMBA_AVAILABLE", False)
        with torch.no_grad():
            fallback = apparent_relief(n, d, m)
        assert calls == [1, 1]
        torch.testing.assert_close(fallback, apparent_relief(n, d, m, backend="reference"))


# ------------------------------------------------------------ views of real meshes
AXES = {"x": (1, 0, 0), "-x": (-1, 0, 0), "y": (0, 1, 0), "-y": (0, -1, 0), "z": (0, 0, 1), "-z": (0, 0, -1)}


class TestUpAxis:
    PTS = np.random.default_rng(0).normal(size=(200, 3)) * np.array([0.5, 1.0, 2.0]) + np.array([1.0, -2.0, 0.5])

    @pytest.mark.parametrize("axis", list(AXES))
    def test_up_axis_is_the_image_top(self, axis):
        assert axis in UP_AXES
        u = np.array(AXES[axis], dtype=float)
        cam = Camera.fit(self.PTS, up=axis)
        np.testing.assert_allclose(cam.up, u, atol=1e-12)
        assert abs(float(cam.forward @ u)) < 1e-12  # pitch 0: a level view
        low = Camera.fit(self.PTS, up=axis, pitch=10.0)
        assert math.isclose(float(-low.forward @ u), math.sin(math.radians(10.0)), abs_tol=1e-12)  # looks down
        turned = Camera.fit(self.PTS, up=axis, yaw=70.0)
        assert abs(float((turned.eye - turned.target) @ u)) < 1e-9  # yaw turns about the up axis
        R = up_rotation(axis)
        np.testing.assert_allclose(R @ u, [0.0, 1.0, 0.0], atol=0)
        assert math.isclose(float(np.linalg.det(R)), 1.0)

    def test_y_is_the_default_and_z_looks_from_minus_y(self):
        a, b = Camera.fit(self.PTS, yaw=20, pitch=15), Camera.fit(self.PTS, yaw=20, pitch=15, up="y")
        np.testing.assert_allclose(a.view_matrix(), b.view_matrix(), atol=0)
        z = Camera.fit(self.PTS, up="z")
        assert z.eye[1] < z.target[1] and abs(z.eye[0] - z.target[0]) < 1e-9  # Blender's front view
        np.testing.assert_allclose(z.right, [1.0, 0.0, 0.0], atol=1e-12)
        # a Z-up copy of the points seen with up="z" gives the Y-up view of the original
        zup = self.PTS @ up_rotation("z")  # rows: R^T applied, world -> Z-up world
        pix_y = Camera.fit(self.PTS).project(self.PTS, (64, 64))
        pix_z = Camera.fit(zup, up="z").project(zup, (64, 64))
        np.testing.assert_allclose(pix_y, pix_z, atol=1e-9)

    def test_bad_up(self):
        for bad in ("w", "", "+zz", None, 3):
            with pytest.raises(ParameterError, match="up"):
                Camera.fit(self.PTS, up=bad)  # type: ignore[arg-type]

    def test_cli_parses_up(self, capsys):
        from torch_arelief.cli import build_parser

        p = build_parser()
        assert p.parse_args(["render", "m.obj", "--up", "z"]).up == "z"
        assert p.parse_args(["render", "m.obj", "--up=-z"]).up == "-z"
        assert p.parse_args(["render", "m.obj", "--up", "Y"]).up == "y"
        assert p.parse_args(["render", "m.obj"]).up == "y"
        assert p.parse_args(["gbuffer", "m.obj", "-o", "g.npz", "--up", "x"]).up == "x"
        with pytest.raises(SystemExit):
            p.parse_args(["render", "m.obj", "--up", "w"])
        assert "--up=-z" in capsys.readouterr().err

    def test_mesh_files_default_to_a_low_front_view(self):
        from torch_arelief import pipeline

        mesh_cam = pipeline.view_camera(self.PTS, (32, 32))
        scene_cam = pipeline.view_camera(self.PTS, (32, 32), builtin=True)
        pitch = lambda c: math.degrees(math.asin(float(-c.forward[1])))  # noqa: E731
        assert math.isclose(pitch(mesh_cam), pipeline.MESH_PITCH, abs_tol=1e-9) and pipeline.MESH_PITCH <= 15
        assert math.isclose(pitch(scene_cam), pipeline.DEFAULT_PITCH, abs_tol=1e-9)
        zcam = pipeline.view_camera(self.PTS, (32, 32), up="z")
        assert math.isclose(math.degrees(math.asin(float(-zcam.forward[2]))), pipeline.MESH_PITCH, abs_tol=1e-9)


@needs_numba
def test_fused_cel_with_textures_made_one_after_another():
    """A texture freed and a new one made at the same address (same version 0) must not reuse the
    first one's packed patches (the fused cel path's cache)."""
    from torch_arelief.arm import ARM
    from torch_arelief.styles.cel import CelShading

    n, m = random_smooth(1, 40, 44, torch.float32, seed=3)
    d = F.normalize(torch.randn(1, 2, 40, 44, generator=torch.Generator().manual_seed(4)), dim=1) * m
    outs = {}
    for preset in ("features", "convexity", "features", "convexity"):
        shader = CelShading(ARM.preset(preset, size=64))
        with torch.no_grad():
            fused = shader(n, d, m)
        composed = shader(n.clone().requires_grad_(), d, m).detach()
        assert float((fused - composed).abs().max()) < 1e-5, preset
        outs[preset] = fused
        del shader
    assert float((outs["features"] - outs["convexity"]).abs().max()) > 0.1


# ------------------------------------------------------------ the docs' figures (docs/guides/figures.md)
def _gallery():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "gallery.py"
    spec = importlib.util.spec_from_file_location("arelief_gallery", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def _png_size(path) -> tuple[int, int]:
    """(H, W) from the PNG header."""
    import struct

    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n", path
    w, h = struct.unpack(">II", head[16:24])
    return h, w


def test_readme_figures_are_what_the_gallery_writes():
    import json
    import re

    gallery = _gallery()
    root = gallery.ROOT
    plan = json.loads((root / "docs" / "images" / "figures.json").read_text())
    expected = gallery.figure_plan()
    assert [e["file"] for e in plan] == [e["file"] for e in expected]
    for got, want in zip(plan, expected):
        for key in ("module", "params", "mesh", "yaw", "pitch", "size", "figure"):
            assert got[key] == want[key], (got["file"], key)
    page = gallery.FIGURES_PAGE.read_text()  # docs/guides/figures.md (the README before #27)
    section = page[page.index(gallery.BEGIN) : page.index(gallery.END) + len(gallery.END)]
    assert section == gallery.figures_markdown(
        plan, images=gallery.PAGE_IMAGES
    )  # the parameters printed are those used
    pictures = re.findall(r"!\[\]\((\.\./images/[^)]+)\)", section)
    assert sorted(p.split("/")[-1] for p in pictures) == sorted(e["file"] for e in plan)
    for e in plan:
        assert _png_size(root / "docs" / "images" / e["file"]) == tuple(e["size"]), e["file"]
    # the style table: every style on the scene and the armadillo, at the gallery's size
    styles = re.findall(r"!\[\]\(\.\./images/((?:scene|armadillo)_[a-z]+\.png)\)", page)
    from torch_arelief import pipeline

    assert len(styles) == 2 * len(pipeline.SHADING_STYLES)  # the scene and the armadillo, every style
    for name in styles:
        assert _png_size(root / "docs" / "images" / name) == (gallery.STYLE_SIZE, gallery.STYLE_SIZE), name


@pytest.mark.gl
@pytest.mark.meshes
@pytest.mark.slow
def test_gallery_writes_the_planned_figures(shared_meshes, tmp_path):
    gallery = _gallery()
    plan = gallery.render_figures(tmp_path, size=24, meshes=shared_meshes, only=("armadillo",))  # one: 20 s each
    planned = [e["file"] for e in gallery.figure_plan(24) if e["mesh"] == "armadillo"]
    assert len(planned) == len(gallery.PANELS)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(planned)
    for e in plan:
        assert _png_size(tmp_path / e["file"]) == (24, 24)
        assert e["L0"] > 0 and e["sigma"] == pytest.approx(24 / 256)


@pytest.mark.gl
@pytest.mark.meshes
def test_fidelity_script_measures(shared_meshes):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "fidelity.py"
    spec = importlib.util.spec_from_file_location("arelief_fidelity", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    r = mod.measure(shared_meshes / "spot.obj", 0.0, size=96)
    for key in ("lambert", "half_lambert", "exaggerated_everywhere", "exaggerated_relief"):
        assert 0.0 < r[key] <= 1.0, key
    for key in ("counter", "counter_per_pixel"):
        assert r[key]["regions"] >= r[key]["small_regions"] >= 0 and 0 < r[key]["black_fraction"] < 1
    # spread and regions on known pictures
    m = torch.ones(1, 1, 8, 8)
    ramp = torch.linspace(0, 1, 64).view(1, 1, 8, 8)
    assert mod.spread(ramp, m) == pytest.approx(0.9, abs=0.02)
    checker = ((torch.arange(8).view(8, 1) // 4 + torch.arange(8).view(1, 8) // 4) % 2).float().view(1, 1, 8, 8)
    assert mod.regions(checker, m) == {"regions": 4, "small_regions": 4, "black_fraction": 0.5}


@needs_numba
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_fused_counter_intensity_equals_torch_ops(dtype, monkeypatch: pytest.MonkeyPatch):
    from torch_arelief.styles.counter import counter_intensity_at_scale

    n, m = random_smooth(2, 45, 38, dtype, seed=9)
    m = m * 0.8
    r = torch.linspace(-0.3, 1.3, 38, dtype=dtype).view(1, 1, 1, 38).expand(2, 1, 45, 38).contiguous()  # clamped
    light = F.normalize(torch.tensor([[-0.4, 0.6, 0.7], [0.5, -0.2, 0.8]], dtype=dtype), dim=1).view(2, 3, 1, 1)
    calls = []
    real = _fast.counter_intensity_fused
    monkeypatch.setattr(_fast, "counter_intensity_fused", lambda *a: calls.append(1) or real(*a))
    with torch.no_grad():
        fused = counter_intensity_at_scale(n, m, r, light, 2.5)
    assert calls == [1]
    ref = counter_intensity_at_scale(n.clone().requires_grad_(), m, r, light, 2.5).detach()  # torch ops
    assert calls == [1]
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert fused.shape == ref.shape == (2, 1, 45, 38) and fused.dtype == dtype
    assert float((fused - ref)[m.expand_as(ref) > 0].abs().max()) < tol
    assert float(ref[m > 0].std()) > 0.05
