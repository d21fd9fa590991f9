"""Issue #25 items 3 and 4: exaggerated shading without seams, speckle under control, no low-poly stars.

The figures (:mod:`torch_arelief.diagnostics`) are tested on pictures whose answer is known by
construction; the fixes (:mod:`torch_arelief.geometry.denoise`, the exaggerated blend) on
procedural meshes from :mod:`benchmarks.look_meshes` with fixed seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torch_arelief import Mesh
from torch_arelief.diagnostics import (
    CEL_TONE_EDGES,
    hard_steps,
    interior,
    speckle,
    speckle_map,
)
from torch_arelief.errors import DTypeError, MeshError, ParameterError, ShapeError
from torch_arelief.geometry.curvature import planar_threshold, principal_curvatures
from torch_arelief.geometry.denoise import (
    NOISY_CORRELATION,
    curvature_noise,
    denoised_curvatures,
    denoised_mesh,
    denoised_normals,
    denoised_positions,
)
from torch_arelief.geometry.refine import display_mesh

look_meshes = pytest.importorskip("benchmarks.look_meshes")

XTOON_EDGES = (0.5125, 0.8375)  # benchmarks.bench_look.XTOON_TONE_EDGES


def _full(h: int = 32, w: int = 32) -> torch.Tensor:
    return torch.ones(1, 1, h, w)


# ------------------------------------------------------------------ the figures
class TestHardSteps:
    def test_one_step_per_row(self):
        img = torch.zeros(1, 1, 16, 16)
        img[..., 8:] = 1.0
        # 16 rows x 1 step among 16 x 15 horizontal + 15 x 16 vertical pairs
        assert float(hard_steps(img, _full(16, 16), margin=0)) == pytest.approx(16 / 480)

    def test_a_ramp_below_the_threshold_has_none_and_the_threshold_counts(self):
        ramp = torch.linspace(0, 1, 32).view(1, 1, 1, 32).expand(1, 1, 32, 32).contiguous()  # 0.032 per pixel
        assert float(hard_steps(ramp, _full())) == 0.0
        assert float(hard_steps(ramp, _full(), threshold=0.03, margin=0)) == pytest.approx(0.5, abs=0.01)

    def test_the_silhouette_is_not_a_step(self):
        img = torch.zeros(1, 1, 32, 32)
        mask = torch.zeros(1, 1, 32, 32)
        mask[..., 8:24, 8:24] = 1.0
        img[..., 8:24, 8:24] = 0.5  # a grey square on black: only its outline differs
        assert float(hard_steps(img, mask)) == 0.0

    def test_batch_and_colour(self):
        img = torch.zeros(2, 3, 16, 16)
        img[1, :, :, 8:] = 1.0
        out = hard_steps(img, torch.ones(2, 1, 16, 16), margin=0)
        assert out.shape == (2,) and out[0] == 0 and out[1] > 0

    def test_errors(self):
        with pytest.raises(ShapeError):
            hard_steps(torch.zeros(16, 16), _full(16, 16))
        with pytest.raises(ShapeError):
            hard_steps(torch.zeros(1, 1, 16, 16), _full(8, 8))
        with pytest.raises(DTypeError):
            hard_steps(torch.zeros(1, 1, 16, 16, dtype=torch.int64), _full(16, 16))
        with pytest.raises(ParameterError):
            hard_steps(torch.zeros(1, 1, 16, 16), _full(16, 16), threshold=0.0)
        with pytest.raises(ParameterError):
            hard_steps(torch.zeros(1, 1, 16, 16), _full(16, 16), margin=-1)


class TestSpeckle:
    def test_islands_under_the_area_count(self):
        img = torch.ones(1, 1, 64, 64)
        img[..., 10, 10] = 0.0  # 1 px black on white
        img[..., 30:34, 30:34] = 0.5  # 16 px grey
        img[..., 40:45, 40:45] = 0.0  # 25 px: not speckle
        assert int(speckle(img, _full(64, 64))) == 2
        assert int(speckle(img, _full(64, 64), max_area=30)) == 3
        where = speckle_map(img, _full(64, 64))
        assert where.shape == (1, 1, 64, 64) and int(where.sum()) == 17

    def test_a_strip_between_two_tones_is_not_a_speck(self):
        # the one-pixel strip of intermediate values a bilinear step between two tones leaves
        img = torch.zeros(1, 1, 32, 32)
        img[..., 16:] = 1.0
        img[..., 5:9, 15] = 0.5
        assert int(speckle(img, _full())) == 0
        img[..., 20, 25] = 0.5  # the same value inside one tone is
        assert int(speckle(img, _full())) == 1

    def test_rims_on_the_silhouette_are_not_specks(self):
        img = torch.ones(1, 1, 32, 32)
        mask = torch.zeros(1, 1, 32, 32)
        mask[..., 4:28, 4:28] = 1.0
        img[..., 4, 10:14] = 0.0  # a dark rim on the outline
        assert int(speckle(img, mask)) == 0
        assert int(speckle(img, mask, margin=0)) == 1

    def test_tone_edges(self):
        img = torch.full((1, 1, 32, 32), 0.6)
        img[..., 8, 8] = 0.7  # the same tone at (0.25, 0.75), another at 0.65
        assert int(speckle(img, _full(), CEL_TONE_EDGES)) == 0
        assert int(speckle(img, _full(), (0.65,))) == 1

    def test_errors(self):
        img = torch.ones(1, 1, 8, 8)
        for edges in ((), (0.5, 0.5), (0.7, 0.2), "0.5", (float("nan"),)):
            with pytest.raises(ParameterError):
                speckle(img, _full(8, 8), edges)
        with pytest.raises(ParameterError):
            speckle(img, _full(8, 8), max_area=0)
        with pytest.raises(ShapeError):
            speckle(img, torch.ones(1, 2, 8, 8))

    def test_interior(self):
        m = torch.zeros(1, 1, 16, 16)
        m[..., 2:14, 2:14] = 1.0
        m[..., 8, 8] = 0.5  # partial coverage is not interior
        ins = interior(m, 2)
        assert ins.shape == (1, 16, 16)
        assert ins[0, 4:12, 4:12].sum() == 64 - 25 and not ins[0, 3].any()  # 2 px around the hole


# ------------------------------------------------------------------ denoising the mesh
class TestDenoise:
    def test_a_clean_sphere_is_left_alone(self):
        import trimesh

        s = trimesh.creation.icosphere(4, radius=2.0)
        mesh = Mesh(s.vertices, s.faces)
        noise = curvature_noise(mesh)
        assert not noise.noisy and noise.passes == 0
        pc = principal_curvatures(mesh)
        dn, thr = denoised_curvatures(mesh)
        np.testing.assert_array_equal(dn.k1, pc.k1)
        assert planar_threshold(mesh) <= thr < 0.5 * float(np.abs(pc.k2).min())  # D stays on: a cap everywhere
        out, _, _ = denoised_mesh(mesh)
        assert out is mesh

    def test_positions_lose_the_noise_and_keep_the_surface(self):
        import trimesh

        clean = look_meshes.bumpy_sphere(5)
        noisy = look_meshes.noisy_scan(5, noise=0.3, seed=3)
        q = curvature_noise(noisy)
        pc, _ = denoised_curvatures(noisy)
        moved = denoised_positions(noisy, q.passes, pc)

        def err(v):  # the same vertices, in the same order, as the surface the noise was added to
            return float(np.median(np.linalg.norm(v - clean.vertices, axis=1)))

        assert err(moved) < 0.7 * err(noisy.vertices)
        # a smooth sphere does not shrink: the mean curvature's share of the Gaussian is given back
        s = trimesh.creation.icosphere(4, radius=2.0)
        sphere = Mesh(s.vertices, s.faces)
        for passes in (1, 3):
            ps, _ = denoised_curvatures(sphere, passes=passes)
            r = np.linalg.norm(denoised_positions(sphere, passes, ps), axis=1)
            assert float(np.abs(r - 2.0).max()) < 0.05 * sphere.mean_edge_length, passes
        np.testing.assert_array_equal(denoised_positions(sphere, 0, ps), sphere.vertices)
        # the mesh to rasterise carries them (the depth buffer, so the outline's depth edges)
        out, _, _ = denoised_mesh(noisy)
        np.testing.assert_allclose(out.vertices, moved)

    def test_noise_is_measured_and_removed(self):
        clean = look_meshes.bumpy_sphere(5)
        noisy = look_meshes.noisy_scan(5, noise=0.3, seed=3)
        qc, qn = curvature_noise(clean), curvature_noise(noisy)
        # noise does not correlate between neighbours, the bumps do
        assert qn.correlation < 0 < NOISY_CORRELATION < qc.correlation
        assert qn.noisy and qn.passes >= 2 and not qc.noisy and qc.passes == 0
        raw = principal_curvatures(noisy)
        dn, thr = denoised_curvatures(noisy)
        ref = principal_curvatures(clean)  # the surface the noise was added to (same vertices, order)

        def err(k):
            return float(np.median(np.abs(k - ref.k1)))

        assert err(dn.k1) < 0.5 * err(raw.k1)
        assert bool((dn.k1 >= dn.k2).all())
        assert thr >= planar_threshold(noisy)
        # the shading normals too: closer to the clean surface's than the noisy ones
        nn = denoised_normals(noisy, qn.passes)

        def ang(n):
            return float(np.median(np.arccos(np.clip((n * clean.vertex_normals).sum(1), -1, 1))))

        assert ang(nn) < 0.6 * ang(noisy.vertex_normals)
        np.testing.assert_allclose(np.linalg.norm(nn, axis=1), 1.0, atol=1e-9)
        # the cached results travel with the mesh (batch workers pickle meshes)
        import pickle

        out, pc, _ = denoised_mesh(noisy)
        back = pickle.loads(pickle.dumps(noisy))
        np.testing.assert_array_equal(denoised_mesh(back)[1].k1, pc.k1)

    def test_fine_detail_is_not_noise(self):
        """Bumps a few edges wide (wavelength about 6 mean edge lengths) are as fine as scan noise
        but coherent between neighbours: left alone, like the torus knot and the displaced plane."""
        import trimesh

        s = trimesh.creation.icosphere(5)
        v = np.asarray(s.vertices)
        bumps = 1.0 + 0.01 * np.sin(25 * v[:, 0]) * np.sin(25 * v[:, 1]) * np.sin(25 * v[:, 2])
        fine = Mesh(v * bumps[:, None], s.faces, name="fine_bumps")
        for mesh in (fine, look_meshes.torus_knot(), look_meshes.displaced_plane()):
            noise = curvature_noise(mesh)
            assert not noise.noisy and noise.passes == 0, (mesh.name, noise)
            assert denoised_mesh(mesh)[0] is mesh
        forced, pc, _ = denoised_mesh(fine, 2)  # a forced number of passes smooths anyway
        assert forced is not fine and not np.allclose(forced.vertex_normals, fine.vertex_normals)

    def test_bad_vertices_keep_their_flag_and_take_no_part(self):
        mesh = look_meshes.bumpy_sphere(3)
        pc = principal_curvatures(mesh)
        bad = np.zeros(mesh.num_vertices, bool)
        bad[::7] = True
        k1 = np.where(bad, 1e6, pc.k1)
        from torch_arelief.geometry.curvature import PrincipalCurvatures

        dn, _ = denoised_curvatures(mesh, PrincipalCurvatures(k1, np.where(bad, -1e6, pc.k2), bad), passes=2)
        assert bool(dn.bad[bad].all()) and (dn.k1[bad] == 0).all()
        assert float(np.abs(dn.k1).max()) < 10 * float(np.abs(pc.k1).max())  # the 1e6 did not leak

    def test_errors(self):
        mesh = look_meshes.low_poly_sphere(1)
        with pytest.raises(DTypeError):
            curvature_noise("mesh.obj")
        with pytest.raises(DTypeError):
            denoised_curvatures(mesh, curvature=np.zeros((mesh.num_vertices, 2)))
        pc = principal_curvatures(mesh)
        from torch_arelief.geometry.curvature import PrincipalCurvatures

        with pytest.raises(MeshError):
            denoised_curvatures(mesh, PrincipalCurvatures(pc.k1[:-1], pc.k2[:-1], pc.bad[:-1]))
        with pytest.raises(ParameterError):
            denoised_curvatures(mesh, passes=-1)
        with pytest.raises(DTypeError):
            denoised_normals(object(), 1)
        with pytest.raises(ParameterError):
            curvature_noise(mesh, sigma_rel=0.0)
        with pytest.raises(ParameterError):
            denoised_mesh(mesh, -1)
        with pytest.raises(DTypeError):
            denoised_mesh(mesh, 1.5)


def test_pipeline_denoise_errors():
    from torch_arelief import pipeline

    with pytest.raises(ParameterError):
        pipeline.rasterize(look_meshes.low_poly_sphere(1), 32, denoise=-1)
    with pytest.raises(DTypeError):
        pipeline.rasterize(look_meshes.low_poly_sphere(1), 32, denoise="yes")


# ------------------------------------------------------------------ the pictures (GL)
def _render(mesh, size, denoise=True):
    from torch_arelief import pipeline
    from torch_arelief.relief import auto_scale

    gb = pipeline.rasterize(mesh, size, num_scales=4, denoise=denoise)
    return gb, auto_scale(gb.normal, gb.mask)


def _shade(style, gb, scale):
    """The style's shading at its defaults without the outline's ink: speckle and hard steps measure
    the tones (noise, seams), and the outline (styles.outline, on by default for several styles) is a
    drawn line whose band would count as steps and, on a noisy rim, as specks of its own."""
    from torch_arelief import pipeline

    with torch.no_grad():
        return pipeline.build_shader(style, scale=scale, outline=0)(gb)


@pytest.mark.gl
@pytest.mark.slow
def test_speckle_under_20_on_a_synthetic_scan_at_512():
    """The synthetic scan (bumpy sphere, noise 0.3 mean edge lengths along the normals, seed 0):
    cel and X-Toon at their defaults have fewer than 20 specks at 512²; without the denoising
    they have many more (the fix is what passes this test)."""
    mesh = look_meshes.noisy_scan()
    after, sa = _render(mesh, 512)
    cel, xt = _shade("cel", after, sa), _shade("xtoon", after, sa)
    n_cel, n_xt = int(speckle(cel, after.mask)), int(speckle(xt, after.mask, XTOON_EDGES))
    assert n_cel < 20 and n_xt < 20, (n_cel, n_xt)
    before, sb = _render(mesh, 512, denoise=False)
    assert int(speckle(_shade("cel", before, sb), before.mask)) > 5 * max(n_cel, 4)


@pytest.mark.gl
def test_exaggerated_has_at_most_2_5x_lamberts_hard_steps_on_a_bumpy_mesh():
    """Procedural meshes nothing was tuned on (256²): exaggerated shading with the relief ARM at its
    defaults has at most 2.5x Lambert's hard steps (Lambert's share floored at 1e-4)."""
    for mesh in (look_meshes.bumpy_sphere(4), look_meshes.noisy_capsule()):
        gb, scale = _render(mesh, 256)
        lam = float(hard_steps(_shade("lambert", gb, scale), gb.mask))
        ex = float(hard_steps(_shade("exaggerated", gb, scale), gb.mask))
        assert ex <= 2.5 * max(lam, 1e-4), (mesh.name, ex, lam)


@pytest.mark.gl
def test_no_star_on_a_low_poly_sphere():
    """Invariant: an icosphere is a sphere at every vertex, so however big its triangles (80 and 320
    faces) its D stays near the cap everywhere (libigl's fit differs between the valence-5 and
    valence-6 vertices by up to 0.07 in D on 42 vertices) and cel shading is one tone inside the
    silhouette: no star from the triangles (5-95 % spread under 0.05, no speck)."""
    for sub in (1, 2):
        gb, scale = _render(look_meshes.low_poly_sphere(sub), 256)
        ins = torch.from_numpy(interior(gb.mask, 2))[:, None]
        d = gb.convexity.permute(1, 0, 2, 3)[:, ins[:, 0]]
        cap = torch.tensor([1.0, 1.0]) / 2**0.5
        # libigl's fit on 42 or 162 vertices is slightly anisotropic (k1 up to ~1.1 k2)
        assert float((d - cap[:, None]).abs().max()) < 0.1
        cel = _shade("cel", gb, scale)[:, :1][ins]
        q = torch.quantile(cel.double(), torch.tensor([0.05, 0.95], dtype=torch.float64))
        assert float(q[1] - q[0]) < 0.05
        assert int(speckle(_shade("cel", gb, scale), gb.mask)) == 0


def test_a_mesh_with_cached_smoothed_normals_pickles():
    """Mesh.__getstate__ filters its cache by key prefix: every cache key must be a string."""
    import pickle

    from torch_arelief.geometry.smoothing import smoothed_normals

    mesh = look_meshes.low_poly_sphere(2)
    sn = smoothed_normals(mesh, 2)
    denoised_mesh(mesh)
    back = pickle.loads(pickle.dumps(mesh))
    np.testing.assert_array_equal(smoothed_normals(back, 2), sn)


def test_the_studio_packs_a_noisy_scan_denoised_as_arelief_render_does():
    """The page rasterises what the server packs: for a noisy mesh its curvature and normals must be
    the denoised ones (geometry.denoise.denoised_mesh), for a clean mesh the mesh's own."""
    from torch_arelief.studio.views import pack_mesh, unframe

    def unpack(blob):
        header, payload = unframe(blob)
        return header, np.frombuffer(payload, np.float32, offset=12 * header["vertices"], count=5 * header["vertices"])

    for mesh in (look_meshes.noisy_capsule(), look_meshes.low_poly_sphere(3)):
        shaded, k, threshold = denoised_mesh(mesh)
        header, data = unpack(pack_mesh(mesh, "m", num_scales=0))
        # the page draws the mesh refined for display where its triangles are large on screen
        # (geometry.refine.display_mesh): the denoised data, carried by Loop's rules
        levels = round(math.log(header["faces"] / mesh.num_faces, 4))
        shaded, k, _, _ = display_mesh(shaded, k, levels)
        v = header["vertices"]
        normals = data[: 3 * v].reshape(v, 3)
        curv = data[3 * v :].reshape(v, 2)
        assert header["planar_threshold"] == pytest.approx(threshold, rel=1e-6)
        np.testing.assert_allclose(curv[:, 0], np.asarray(k.k1, np.float32), rtol=1e-6)
        np.testing.assert_allclose(normals, np.asarray(shaded.vertex_normals, np.float32), rtol=1e-6, atol=1e-7)
    assert curvature_noise(look_meshes.noisy_capsule()).passes > 0  # the first case is the denoised one


def test_curvedness_steps_where_interpolated_normals_kink():
    """Why low-poly meshes show their triangles (the "stars"): the rasteriser interpolates vertex
    normals linearly across each triangle, so the normal image has a constant derivative per
    triangle that jumps at its edges, and ``L`` (a Gaussian derivative of that image) steps with
    it. A kinked normal field ``n ~ (g(x), 0, 1)`` with ``g' = a`` left of the edge and ``b``
    right of it has ``L = a`` and ``L = b`` (to ``(1 + g^2)^{-3/2}``) beyond the filter's reach
    (``3 sigma``): the facets are in ``L``, whatever ``D`` is (``benchmarks/bench_speckle.py``
    and docs/notes/2026-12-22-look-quality.md measure that filtering ``D`` leaves them)."""
    from torch_arelief.relief import curvedness

    a, b, c, w = 0.004, 0.012, 32, 64
    x = torch.arange(w, dtype=torch.float64) - c
    g = torch.where(x < 0, a * x, b * x)
    n = torch.stack([g, torch.zeros_like(g), torch.ones_like(g)])
    n = (n / n.norm(dim=0, keepdim=True))[None, :, None, :].expand(1, 3, w, w).contiguous()
    lval = curvedness(n, torch.ones(1, 1, w, w, dtype=torch.float64), 2.0)[0, 0, c]
    for col, slope in ((c - 8, a), (c + 8, b)):
        gx = float(g[col])
        assert float(lval[col]) == pytest.approx(slope / (1 + gx * gx) ** 1.5, rel=0.02), (col, float(lval[col]))
    assert float(lval[c + 8]) > 2.5 * float(lval[c - 8])


def test_facet_ratio_tells_a_faceted_picture_from_a_smooth_one():
    """``bench_speckle.facet_ratio`` on pictures with known answers: a ramp that ignores the
    triangles gives 1; a picture whose slope changes at the triangle edges (one value per
    triangle's slope, as ``L`` of interpolated normals) gives more."""
    bench = pytest.importorskip("benchmarks.bench_speckle")
    h = w = 48
    faces = np.zeros((h, w), dtype=np.int64)
    for k in range(6):  # six vertical "triangles", 8 px wide
        faces[:, 8 * k : 8 * k + 8] = k + 1
    mask = torch.ones(1, 1, h, w)
    ramp = torch.linspace(0, 1, w).expand(1, 1, h, w).contiguous()
    assert bench.facet_ratio(ramp, faces, mask) == pytest.approx(1.0, abs=1e-3)
    # a constant value per triangle: all the change is at the edges
    steps = torch.from_numpy((faces % 2).astype(np.float32))[None, None] * 0.5 + ramp * 0.1
    assert bench.facet_ratio(steps, faces, mask) > 10
