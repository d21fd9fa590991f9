"""GLRasterizer: G-buffer channels against analytic spheres and planes, layout, errors."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import torch
import trimesh

from torch_arelief import Camera, GBuffer, GLRasterizer, Mesh, principal_curvatures
from torch_arelief.errors import (
    DTypeError,
    GLContextError,
    MeshError,
    MissingDependencyError,
    ParameterError,
    ShaderError,
    ShapeError,
)

pytestmark = pytest.mark.gl


def sphere(radius: float = 1.0, center=(0.0, 0.0, 0.0), subdivisions: int = 4) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return Mesh(s.vertices + np.asarray(center), s.faces, name="sphere")


def grid_plane(n: int = 12, size: float = 2.0) -> Mesh:
    """A flat square in z = 0, facing +Z, with interior vertices (curvature fits need rings)."""
    x, y = np.meshgrid(np.linspace(-size / 2, size / 2, n), np.linspace(-size / 2, size / 2, n))
    v = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return Mesh(v, f, name="plane")


@pytest.fixture(scope="module")
def rast():
    # one sample per pixel: these tests pin exact per-pixel values (binary coverage, exact normals);
    # the supersampled default (defaults.SAMPLES) has its own tests below
    r = GLRasterizer((64, 64), samples=1)
    yield r
    r.release()


@pytest.fixture(scope="module")
def unit_sphere() -> Mesh:
    return sphere()


def ortho_cam(height: float = 2.5, eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0)) -> Camera:
    return Camera.look_at(eye, target, projection="orthographic", ortho_height=height, near=1.0, far=20.0)


def fg_of(g: GBuffer, b: int = 0) -> torch.Tensor:
    return g.mask[b, 0] > 0


def centroid(mask: torch.Tensor) -> tuple[float, float]:
    rows, cols = torch.nonzero(mask, as_tuple=True)
    return float(rows.float().mean()), float(cols.float().mean())


# ------------------------------------------------------------------ normals
@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_sphere_normals_unit_facing_and_zero_background(rast, unit_sphere, projection):
    cam = Camera.fit(unit_sphere, 25, 10, projection=projection)
    g = rast(unit_sphere, cam, curvature=principal_curvatures(unit_sphere))
    assert isinstance(g, GBuffer) and g.normal.shape == (1, 3, 64, 64) and g.dtype == torch.float32
    fg = fg_of(g)
    assert 0.3 * fg.numel() < fg.sum() < fg.numel()
    n = g.normal[0]
    torch.testing.assert_close(n[:, fg].norm(dim=0), torch.ones(int(fg.sum())), atol=1e-5, rtol=0)
    assert (n[2][fg] > 0).all()
    for t in (g.normal, g.position, g.depth, g.convexity, g.extras["curvature"]):
        assert (t[0][:, ~fg] == 0).all()
    assert set(g.mask.unique().tolist()) == {0.0, 1.0}
    # The normal of a sphere is (p - c) / R: compare in camera space.
    c_cam = cam.view_matrix()[:3, :3] @ (unit_sphere.center - cam.eye)
    expected = g.position[0] - torch.tensor(c_cam, dtype=torch.float32).view(3, 1, 1)
    err = (n - expected / expected.norm(dim=0, keepdim=True))[:, fg].norm(dim=0)
    assert err.median() < 2e-3 and err.max() < 0.05


def test_mask_matches_analytic_disk():
    h, w = 96, 96
    mesh = sphere(1.0, subdivisions=5)
    cam = ortho_cam(height=2.6)
    with GLRasterizer((h, w)) as r:
        g = r(mesh, cam)
    mask = fg_of(g)
    rows, cols = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    radius_px = 1.0 / (2.6 / h)
    dist = ((rows - h / 2) ** 2 + (cols - w / 2) ** 2).sqrt()
    disk = dist < radius_px
    iou = (mask & disk).sum() / (mask | disk).sum()
    assert iou > 0.98
    # Every pixel that disagrees with the disk lies within 1 px of the circle.
    wrong = mask ^ disk
    assert ((dist[wrong] - radius_px).abs() <= 1.0).all()
    # Boundary pixels of the rendered mask sit on the circle.
    pad = torch.nn.functional.pad(mask, (1, 1, 1, 1))
    interior = pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]  # 4-neighbours set
    boundary = mask & ~interior
    assert boundary.sum() > 4 * radius_px
    assert ((dist[boundary] - radius_px).abs() <= 1.0).all()


def test_supersampling_gives_fractional_coverage_and_exact_area():
    h = w = 48
    mesh = sphere(1.0, subdivisions=5)
    cam = ortho_cam(height=2.6)
    with GLRasterizer((h, w), samples=16) as r:
        g = r(mesh, cam)
    m = g.mask[0, 0]
    assert ((m > 0) & (m < 1)).any()
    assert float(m.min()) >= 0 and float(m.max()) <= 1
    area = math.pi * (1.0 / (2.6 / h)) ** 2
    assert float(m.sum()) == pytest.approx(area, rel=0.01)
    fg = m > 0
    torch.testing.assert_close(g.normal[0][:, fg].norm(dim=0), torch.ones(int(fg.sum())), atol=1e-5, rtol=0)
    # Depth is averaged over covered samples only: rim pixels stay near the sphere, not pulled to 0.
    assert float(g.depth[0, 0][fg].min()) > 5.0 - 1.0 - 0.05


# -------------------------------------------------------------------- depth
def test_depth_increases_away_from_camera(rast, unit_sphere):
    cam = ortho_cam()
    g = rast(unit_sphere, cam)
    fg = fg_of(g)
    d = g.depth[0, 0]
    centre = float(d[31:33, 31:33].mean())
    assert centre == pytest.approx(4.0, abs=0.01)  # eye at 5, sphere surface at z = 1
    assert float(d[fg].max()) > centre + 0.5  # the rim is further than the centre
    torch.testing.assert_close(d[fg], -g.position[0, 2][fg])
    assert (d[fg] > 0).all()
    # A second sphere further away along the view axis has larger depth.
    far = sphere(1.0, center=(0.0, 0.0, -3.0))
    g2 = rast(far, cam)
    assert float(g2.depth[0, 0, 32, 32]) == pytest.approx(centre + 3.0, abs=0.01)


def test_depth_perspective_is_distance_along_axis(rast, unit_sphere):
    cam = Camera.look_at((0, 0, 4), (0, 0, 0), fov_y=45.0, near=0.5, far=10.0)
    g = rast(unit_sphere, cam)
    fg = fg_of(g)
    p = g.position[0][:, fg]
    # Every foreground position lies on the sphere: |p - c| = 1 with c = (0, 0, -4).
    r = (p - torch.tensor([0.0, 0.0, -4.0]).view(3, 1)).norm(dim=0)
    torch.testing.assert_close(r, torch.ones_like(r), atol=2e-3, rtol=0)
    # The unit normal faces the eye: n . (-p) > 0.
    assert ((g.normal[0][:, fg] * -p).sum(0) > 0).all()


# ------------------------------------------------------------------- layout
def test_row_zero_is_top_and_columns_not_mirrored(rast):
    cam = ortho_cam(height=4.0)
    base = rast(sphere(0.5), cam)
    up = rast(sphere(0.5, center=(0.0, 1.0, 0.0)), cam)
    right = rast(sphere(0.5, center=(1.0, 0.0, 0.0)), cam)
    r0, c0 = centroid(fg_of(base))
    ru, cu = centroid(fg_of(up))
    rr, cr = centroid(fg_of(right))
    assert ru == pytest.approx(r0 - 16, abs=0.5) and cu == pytest.approx(c0, abs=0.5)
    assert cr == pytest.approx(c0 + 16, abs=0.5) and rr == pytest.approx(r0, abs=0.5)
    # Camera-space normals agree with the image: the top of a sphere has n_y > 0, its right n_x > 0.
    n = base.normal[0]
    assert n[1, 25, 32] > 0.5 and n[0, 32, 39] > 0.5


@pytest.mark.parametrize("size", [(64, 128), (128, 64), (37, 53), (1, 1)])
def test_any_size_keeps_aspect(size):
    h, w = size
    mesh = sphere(1.0)
    view_h = 2.5 * max(1.0, h / w)  # tall images: grow the view so the sphere still fits across
    cam = ortho_cam(height=view_h)
    with GLRasterizer(size) as r:
        g = r(mesh, cam)
    assert g.normal.shape == (1, 3, h, w) and g.mask.shape == (1, 1, h, w)
    if h == 1:
        assert g.mask[0, 0, 0, 0] == 1  # the one pixel centre sees the sphere centre
        return
    mask = fg_of(g)
    rows, cols = torch.nonzero(mask, as_tuple=True)
    height_px = int(rows.max() - rows.min() + 1)
    width_px = int(cols.max() - cols.min() + 1)
    expected = 2.0 / view_h * h  # the sphere's diameter in pixels (vertical extent fixed)
    assert height_px == pytest.approx(expected, abs=1.5)
    assert width_px == pytest.approx(expected, abs=1.5)  # round, not stretched
    rc, cc = centroid(mask)
    assert rc == pytest.approx(h / 2 - 0.5, abs=0.5) and cc == pytest.approx(w / 2 - 0.5, abs=0.5)


def test_batch_of_cameras_equals_one_by_one(rast, unit_sphere):
    cams = [Camera.fit(unit_sphere, yaw, pitch) for yaw, pitch in [(0, 0), (60, 20), (200, -40)]]
    cams.append(Camera.fit(unit_sphere, 10, 5, projection="orthographic"))
    attrs = {"pos": unit_sphere.vertices}
    batch = rast(unit_sphere, cams, attributes=attrs)
    assert batch.batch_size == 4
    singles = GBuffer.cat([rast(unit_sphere, c, attributes=attrs) for c in cams])
    for name in ("normal", "convexity", "depth", "position", "mask"):
        torch.testing.assert_close(getattr(batch, name), getattr(singles, name), atol=0, rtol=0)
    for k in batch.extras:
        torch.testing.assert_close(batch.extras[k], singles.extras[k], atol=0, rtol=0)


def test_device_and_dtype(unit_sphere, device):
    with GLRasterizer((16, 16), device=device, dtype=torch.float64) as r:
        g = r(unit_sphere, ortho_cam())
    assert g.device.type == device.type and g.dtype == torch.float64
    assert all(t.is_contiguous() for t in (g.normal, g.depth, g.mask, g.extras["curvature"]))


# ---------------------------------------------------------------- curvature
def test_convexity_is_cap_on_sphere(rast, unit_sphere):
    g = rast(unit_sphere, Camera.fit(unit_sphere, 30, 15), curvature=principal_curvatures(unit_sphere))
    fg = fg_of(g)
    d = g.convexity[0][:, fg]
    target = torch.full_like(d, 1 / math.sqrt(2))
    assert (d - target).abs().max() < 0.05
    torch.testing.assert_close(d.norm(dim=0), torch.ones(d.shape[1]), atol=1e-5, rtol=0)
    k = g.extras["curvature"][0][:, fg]
    assert (k - 1.0).abs().median() < 0.05  # k1 = k2 = 1/R


def test_convexity_zero_on_flat_plane(rast):
    plane = grid_plane()
    g = rast(plane, ortho_cam(height=1.5), curvature=principal_curvatures(plane))
    fg = fg_of(g)
    assert fg.all()  # the 2x2 plane fills a 1.5-high view
    assert (g.convexity[0][:, fg] == 0).all()
    torch.testing.assert_close(g.normal[0][:, fg], torch.tensor([0.0, 0.0, 1.0]).view(3, 1).expand(3, int(fg.sum())))


@pytest.mark.parametrize(
    "k,d",
    [
        ((1.0, 0.0), (1.0, 0.0)),  # convex cylinder
        ((1.0, -1.0), (1 / math.sqrt(2), -1 / math.sqrt(2))),  # symmetric saddle
        ((0.0, -2.0), (0.0, -1.0)),  # concave cylinder
        ((0.01, 0.0), (0.0, 0.0)),  # below the planar threshold
    ],
)
def test_convexity_from_given_curvature(rast, k, d):
    plane = grid_plane()
    kk = np.tile(np.asarray(k), (plane.num_vertices, 1))
    g = rast(plane, ortho_cam(height=1.5), curvature=kk, planar_threshold=0.05)
    torch.testing.assert_close(g.convexity[0, :, 32, 32], torch.tensor(d), atol=1e-6, rtol=0)
    torch.testing.assert_close(g.extras["curvature"][0, :, 32, 32], torch.tensor(k), atol=1e-6, rtol=0)


def test_curvature_interpolates_and_normalises_per_pixel(rast):
    # K varies linearly across the plane, from (1, 1) on the left to (1, -1) on the right:
    # D is computed per pixel from the interpolated K (not interpolated D).
    plane = grid_plane()
    x = plane.vertices[:, 0]
    kk = np.stack([np.ones_like(x), -x], axis=1)  # x in [-1, 1]
    g = rast(plane, ortho_cam(height=2.0), curvature=kk, planar_threshold=1e-6)
    cols = torch.arange(64) + 0.5
    xs = (cols / 64) * 2 - 1
    k2 = g.extras["curvature"][0, 1, 32]
    torch.testing.assert_close(k2, -xs, atol=1e-4, rtol=0)
    kvec = torch.stack([torch.ones_like(xs), -xs])
    torch.testing.assert_close(g.convexity[0, :, 32], kvec / kvec.norm(dim=0), atol=1e-4, rtol=0)


# ----------------------------------------------------------------- extras
def test_extra_attributes_come_through(rast, unit_sphere):
    cam = Camera.fit(unit_sphere, 40, 25)  # perspective: checks perspective-correct interpolation
    v = unit_sphere.vertices
    attrs = {
        "world": v,  # 3 channels
        "height": v[:, 1],  # 1-D -> 1 channel
        "five": np.hstack([v, v[:, :2] * 2.0]),  # straddles two attachments
    }
    g = rast(unit_sphere, cam, attributes=attrs)
    assert g.extras["world"].shape == (1, 3, 64, 64)
    assert g.extras["height"].shape == (1, 1, 64, 64)
    assert g.extras["five"].shape == (1, 5, 64, 64)
    fg = fg_of(g)
    view = torch.tensor(cam.view_matrix(), dtype=torch.float32)
    p_cam = g.position[0][:, fg]
    p_world = view[:3, :3].T @ (p_cam - view[:3, 3:4])
    torch.testing.assert_close(g.extras["world"][0][:, fg], p_world, atol=1e-4, rtol=0)
    torch.testing.assert_close(g.extras["height"][0, 0][fg], p_world[1], atol=1e-4, rtol=0)
    torch.testing.assert_close(g.extras["five"][0, 3:][:, fg], 2 * p_world[:2], atol=1e-4, rtol=0)
    for t in g.extras.values():
        assert (t[0][:, ~fg] == 0).all()


def test_many_extra_channels_use_several_passes(rast, unit_sphere):
    v = unit_sphere.vertices
    big = np.hstack([v * (i + 1) for i in range(9)])  # 27 channels > 5 attachments x 4
    g = rast(unit_sphere, ortho_cam(), attributes={"big": big, "tail": v[:, 2]})
    fg = fg_of(g)
    assert g.extras["big"].shape[1] == 27
    for i in range(9):
        torch.testing.assert_close(
            g.extras["big"][0, 3 * i : 3 * i + 3][:, fg], (i + 1) * g.extras["big"][0, 0:3][:, fg], atol=1e-4, rtol=1e-5
        )
    # World z equals camera z + 5 for this camera.
    torch.testing.assert_close(g.extras["tail"][0, 0][fg], g.position[0, 2][fg] + 5.0, atol=1e-4, rtol=0)


def test_normal_attributes_rotate_to_camera_space(rast, unit_sphere):
    cam = Camera.fit(unit_sphere, 70, -30)
    vn = unit_sphere.vertex_normals
    sn = np.hstack([vn, -vn, vn * 3.0])  # 3 groups; scale and sign must survive renormalisation
    g = rast(unit_sphere, cam, attributes={"smoothed_normals": sn, "raw": vn}, normal_attributes=["smoothed_normals"])
    fg = fg_of(g) & (g.normal[0, 2] > 0.05)  # away from silhouette bending
    s = g.extras["smoothed_normals"][0]
    torch.testing.assert_close(s[0:3][:, fg], g.normal[0][:, fg], atol=1e-5, rtol=0)
    torch.testing.assert_close(s[3:6][:, fg], -g.normal[0][:, fg], atol=1e-5, rtol=0)
    torch.testing.assert_close(s[6:9][:, fg], g.normal[0][:, fg], atol=1e-5, rtol=0)
    # Not listed as a normal attribute: stays in object space, not renormalised.
    rot = torch.tensor(cam.view_matrix()[:3, :3], dtype=torch.float32)
    torch.testing.assert_close(
        rot @ (g.extras["raw"][0][:, fg] / g.extras["raw"][0][:, fg].norm(dim=0)), g.normal[0][:, fg], atol=1e-5, rtol=0
    )


def test_two_sided_back_faces_face_the_camera(rast):
    # An open hemisphere (the half with z < 0) seen from +Z: only its inside faces the eye.
    s = trimesh.creation.icosphere(subdivisions=3)
    keep = s.triangles_center[:, 2] < 0
    bowl = Mesh(s.vertices, s.faces[keep], name="bowl")
    cam = ortho_cam()
    culled = rast(bowl, cam)
    assert not fg_of(culled).any()
    with GLRasterizer((64, 64), cull_backfaces=False, context=rast.ctx) as r2:
        g = r2(bowl, cam, attributes={"n": bowl.vertex_normals}, normal_attributes=["n"])
    fg = fg_of(g)
    assert fg.sum() > 1000
    assert (g.normal[0, 2][fg] > 0).all()
    # The inside of a bowl at its bottom faces the viewer: n = (0, 0, 1).
    torch.testing.assert_close(g.normal[0, :, 32, 32], torch.tensor([0.0, 0.0, 1.0]), atol=0.05, rtol=0)
    # Normal attributes are flipped on back faces too.
    torch.testing.assert_close(g.extras["n"][0, :, 32, 32], g.normal[0, :, 32, 32], atol=1e-4, rtol=0)


def test_mesh_buffers_are_cached_and_released(unit_sphere):
    mesh = sphere(1.0, subdivisions=2)
    r = GLRasterizer((8, 8))
    r(mesh, ortho_cam())
    keys = [k for k in mesh.cache if k.startswith("gl_buffers:")]
    assert len(keys) == 1
    entry = mesh.cache[keys[0]]
    r(mesh, [ortho_cam(), ortho_cam(eye=(5, 0, 0))])
    assert mesh.cache[keys[0]] is entry  # no re-upload
    r.release()
    assert not any(k.startswith("gl_buffers:") for k in mesh.cache)
    with pytest.raises(GLContextError, match="released"):
        r(mesh, ortho_cam())
    r.release()  # idempotent


# ------------------------------------------------------------------ errors
def test_missing_context_is_typed(monkeypatch):
    import moderngl

    def boom(*args, **kwargs):
        raise Exception("eglGetDisplay failed")  # what glcontext raises without EGL

    monkeypatch.setattr(moderngl, "create_standalone_context", boom)
    with pytest.raises(GLContextError, match="libegl1 libegl-mesa0 libgl1-mesa-dri") as info:
        GLRasterizer((8, 8))
    assert "eglGetDisplay failed" in str(info.value) and "NVIDIA" in str(info.value)


def test_missing_moderngl_is_typed(monkeypatch):
    monkeypatch.setitem(sys.modules, "moderngl", None)  # makes `import moderngl` fail
    with pytest.raises(MissingDependencyError, match=r"torch_arelief\[gl\]"):
        GLRasterizer((8, 8))


def test_shader_compile_error_names_file_and_line(rast):
    from torch_arelief.render.context import build_program, load_shader

    good = load_shader("gbuffer.frag")
    lines = good.split("\n")
    bad_line = next(i for i, t in enumerate(lines) if "o_normal = vec4(n, v_curvature.x);" in t)
    lines[bad_line] = "    o_normal = vec4(n, v_curvature.x) +;"
    with pytest.raises(ShaderError, match=rf"gbuffer\.frag:{bad_line + 1}:") as info:
        build_program(
            rast.ctx, "gbuffer.vert", "gbuffer.frag", {"N_EXTRA": 0}, sources={"gbuffer.frag": "\n".join(lines)}
        )
    assert "+;" in str(info.value)
    with pytest.raises(ShaderError, match="not found"):
        load_shader("nope.glsl")


@pytest.mark.parametrize(
    "size,err",
    [
        (0, ParameterError),
        ((64, 0), ParameterError),
        ((64,), ParameterError),
        ((64, 64, 3), ParameterError),
        ((64.0, 64), DTypeError),
        ("64", ParameterError),
        (True, DTypeError),
        ((1 << 20, 4), ParameterError),
    ],
)
def test_bad_sizes(size, err):
    with pytest.raises(err):
        GLRasterizer(size)


@pytest.mark.parametrize(
    "samples,err",
    [
        (-1, ParameterError),
        (0, ParameterError),
        (2, ParameterError),
        (3, ParameterError),
        (81, ParameterError),
        (4.0, DTypeError),
    ],
)
def test_bad_samples(samples, err):
    with pytest.raises(err, match="samples"):
        GLRasterizer((8, 8), samples=samples)


def test_samples_zero_is_an_error_not_off():
    from torch_arelief import defaults

    with pytest.raises(ParameterError, match=r"expected 1 \(no supersampling\).*got 0 \(0 does not mean off"):
        GLRasterizer((8, 8), samples=0)
    assert defaults.SAMPLES == 4  # 2x2 supersampling by default; 1 is off


@pytest.mark.gl
def test_the_default_rasterizer_gives_fractional_coverage_on_the_silhouette(unit_sphere):
    with GLRasterizer((64, 64)) as r:  # defaults.SAMPLES
        g = r(unit_sphere, Camera.fit(unit_sphere), curvature=principal_curvatures(unit_sphere))
    m = g.mask[0, 0]
    fg, bg = m >= 0.5, m < 0.5
    edge = fg & torch.nn.functional.max_pool2d(bg[None, None].float(), 3, 1, 1)[0, 0].bool()
    frac = (m > 0) & (m < 1)
    assert int(frac.sum()) > 0.25 * int(edge.sum()) > 20  # the band is antialiased, not a stair step
    assert set((m[frac] * 4).round().tolist()) <= {1.0, 2.0, 3.0}  # quarters of 2x2 samples


def test_without_curvature_d_is_zero_and_the_rasterizer_never_computes_it(rast, unit_sphere, monkeypatch):
    import torch_arelief.geometry.curvature as C

    def refuse(*a, **k):
        raise AssertionError("the rasterizer computed curvature")

    monkeypatch.setattr(C, "principal_curvatures", refuse)
    g = rast(unit_sphere, ortho_cam())
    assert fg_of(g).sum() > 100
    assert (g.convexity == 0).all() and (g.extras["curvature"] == 0).all()
    for old in (True, False):  # the old switches are refused, with the way to get curvature
        with pytest.raises(DTypeError, match="curvature: expected None.*principal_curvatures"):
            rast(unit_sphere, ortho_cam(), curvature=old)


def test_bad_constructor_args():
    with pytest.raises(DTypeError, match="dtype"):
        GLRasterizer((8, 8), dtype=torch.int32)
    with pytest.raises(DTypeError, match="cull_backfaces"):
        GLRasterizer((8, 8), cull_backfaces="yes")  # type: ignore[arg-type]


def test_bad_call_args(rast, unit_sphere):
    cam = ortho_cam()
    n = unit_sphere.num_vertices
    with pytest.raises(DTypeError, match="Mesh"):
        rast(trimesh.creation.icosphere(), cam)
    with pytest.raises(DTypeError, match="Camera"):
        rast(unit_sphere, "front")
    with pytest.raises(DTypeError, match="Camera"):
        rast(unit_sphere, [])
    with pytest.raises(ShapeError, match=rf"\({n}, C\)"):
        rast(unit_sphere, cam, attributes={"a": np.zeros((n + 1, 2))})
    with pytest.raises(ParameterError, match="finite"):
        rast(unit_sphere, cam, attributes={"a": np.full((n, 2), np.nan)})
    with pytest.raises(DTypeError, match="numeric"):
        rast(unit_sphere, cam, attributes={"a": [["x"]] * n})
    with pytest.raises(ParameterError, match="not in attributes"):
        rast(unit_sphere, cam, attributes={"a": np.zeros((n, 3))}, normal_attributes=["b"])
    with pytest.raises(ShapeError, match="groups of 3"):
        rast(unit_sphere, cam, attributes={"a": np.zeros((n, 4))}, normal_attributes=["a"])
    with pytest.raises(ParameterError, match="reserved"):
        rast(unit_sphere, cam, attributes={"curvature": np.zeros((n, 2))})
    with pytest.raises(ShapeError, match=rf"\({n}, 2\)"):
        rast(unit_sphere, cam, curvature=np.zeros((n, 3)))
    with pytest.raises(ParameterError, match="planar_threshold"):
        rast(unit_sphere, cam, planar_threshold=-1.0)


# ------------------------------------------------------------- real meshes
def test_every_shared_mesh_rasterises(shared_meshes):
    from torch_arelief.geometry.mesh import load_mesh

    paths = sorted(p for p in shared_meshes.rglob("*") if p.suffix.lower() in {".obj", ".stl", ".ply", ".off"})
    assert paths, f"no meshes found in {shared_meshes}"
    loaded = 0
    with GLRasterizer((64, 64)) as r:
        for path in paths:
            try:
                mesh = load_mesh(path)
            except MeshError:
                continue  # a file load_mesh rejects with a typed error is not this test's business
            loaded += 1
            cams = [Camera.fit(mesh), Camera.fit(mesh, 90, 30, projection="orthographic")]
            g = r(mesh, cams)
            for b in range(2):
                fg = fg_of(g, b)
                assert fg.sum() > 50, f"{path.name}: view {b} rendered an almost empty mask"
                nrm = g.normal[b][:, fg].norm(dim=0)
                assert (nrm - 1).abs().max() < 1e-4, path.name
    assert loaded >= len(paths) - 1  # busted.stl may be refused; every other mesh loads


def test_real_mesh_convexity(shared_meshes):
    from torch_arelief.geometry.mesh import load_mesh

    mesh = load_mesh(shared_meshes / "spot.obj")
    with GLRasterizer((64, 64)) as r:
        g = r(mesh, Camera.fit(mesh, 30, 10), curvature=principal_curvatures(mesh))
    fg = fg_of(g)
    d = g.convexity[0][:, fg]
    nd = d.norm(dim=0)
    assert ((nd - 1).abs() < 1e-4).logical_or(nd == 0).all()  # unit or planar
    assert (d[0] >= d[1] - 1e-5).all()  # k1 >= k2 survives interpolation
    assert (d.sum(0) > 0).float().mean() > 0.5  # a cow is mostly convex


@pytest.mark.gl
def test_fused_readback_equals_torch_readback(monkeypatch: pytest.MonkeyPatch) -> None:
    """The numba read-back kernel and the torch composition give the same G-buffer."""
    import torch_arelief.render.rasterizer as R

    mesh = sphere(0.8, (0.1, -0.2, 0.0))
    cam = Camera.look_at((0.3, 0.2, 3.0), (0.0, 0.0, 0.0), fov_y=35.0)
    with GLRasterizer((45, 67)) as r:
        pc = principal_curvatures(mesh)
        fused = r(mesh, [cam, cam.orbit(yaw=30)], curvature=pc)
        monkeypatch.setattr(R, "_fused_split_available", lambda: False)
        plain = r(mesh, [cam, cam.orbit(yaw=30)], curvature=pc)
    for name in ("normal", "convexity", "depth", "position", "mask"):
        a, b = getattr(fused, name), getattr(plain, name)
        assert a.shape == b.shape and a.is_contiguous()
        assert torch.allclose(a, b, atol=1e-6), name
    assert torch.equal(fused.extras["curvature"], plain.extras["curvature"])
    assert fused.mask.sum() > 100 and (fused.depth[fused.mask > 0] > 0).all()


@pytest.mark.gl
@pytest.mark.parametrize("magnitude,length", [(0.02, 0.0), (0.05, 0.5), (0.0625, 0.84375), (0.1, 1.0)])
def test_convexity_follows_the_smooth_planar_ramp(rast, magnitude, length):
    # The rasterizer's D has the length smoothstep(0.5 t, 1.5 t, |K|) (t = 0.05 here).
    plane = grid_plane()
    kk = np.tile(np.asarray([magnitude, 0.0]), (plane.num_vertices, 1))
    g = rast(plane, ortho_cam(height=1.5), curvature=kk, planar_threshold=0.05)
    torch.testing.assert_close(g.convexity[0, :, 32, 32], torch.tensor([length, 0.0]), atol=1e-5, rtol=0)
