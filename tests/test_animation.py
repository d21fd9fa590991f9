"""Animated meshes, per-frame rendering, video output, temporal coherence, ``arelief animate``."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
import trimesh

from torch_arelief.animation import MeshSequence, keyframe_weights
from torch_arelief.animation import coherence as co
from torch_arelief.animation.video import VideoWriter, check_output
from torch_arelief.cli import main
from torch_arelief.errors import DTypeError, MeshError, ParameterError, ShapeError, VideoError


def bumpy_sphere(amp: float = 0.08, subdivisions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = s.vertices * (1.0 + amp * np.sin(4 * s.vertices[:, 0]) * np.sin(3 * s.vertices[:, 1]))[:, None]
    return v, s.faces


# ------------------------------------------------------------------ sequences
def test_sequence_from_arrays_blend_and_files(tmp_path) -> None:
    v, f = bumpy_sphere(subdivisions=2)
    seq = MeshSequence(np.stack([v, 1.5 * v]), f)
    assert len(seq) == 2 and seq.num_vertices == len(v) and not seq.is_static
    assert MeshSequence(v[None], f).is_static
    w = keyframe_weights([[0.0], [1.0]], 5)
    np.testing.assert_allclose(w[:, 0], [0, 0.25, 0.5, 0.75, 1.0])
    blend = MeshSequence.from_blend(v, [2 * v], w, f)
    np.testing.assert_allclose(blend.frames[2], 1.5 * v)
    paths = []
    for i, scale in enumerate((1.0, 1.2)):
        p = tmp_path / f"f{i}.obj"
        trimesh.Trimesh(v * scale, f, process=False).export(p)
        paths.append(p)
    files = MeshSequence.from_files(paths)
    np.testing.assert_allclose(files.frames[1], 1.2 * v, atol=1e-6)
    np.testing.assert_array_equal(files.faces, f)


def test_sequence_bad_input(tmp_path) -> None:
    v, f = bumpy_sphere(subdivisions=2)
    frames = np.stack([v, v, v])
    frames[2, 17, 0] = np.nan
    with pytest.raises(ParameterError, match="frame 2, vertex 17"):
        MeshSequence(frames, f)
    with pytest.raises(ShapeError, match=r"weights: expected \(T, 2\)"):
        MeshSequence.from_blend(v, [v, v], np.zeros((4, 3)), f)
    with pytest.raises(ShapeError, match=r"targets\[0\]: expected shape"):
        MeshSequence.from_blend(v, [v[:-1]], np.zeros((4, 1)), f)
    a, b, c = tmp_path / "a.obj", tmp_path / "b.obj", tmp_path / "c.obj"
    trimesh.Trimesh(v, f, process=False).export(a)
    s = trimesh.creation.icosphere(subdivisions=1)
    trimesh.Trimesh(s.vertices, s.faces, process=False).export(b)
    trimesh.Trimesh(v, f[:, [0, 2, 1]], process=False).export(c)
    with pytest.raises(MeshError, match="b.obj: 42 vertices, but .*a.obj has 162"):
        MeshSequence.from_files([a, b])
    with pytest.raises(MeshError, match="c.obj: faces differ from .*a.obj"):
        MeshSequence.from_files([a, c])


# ---------------------------------------------------------------------- video
def test_video_output_checks(tmp_path) -> None:
    with pytest.raises(VideoError, match=r"unknown video format '.avi'"):
        check_output(tmp_path / "out.avi")
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(VideoError, match="cannot create the output folder"):
        check_output(blocker / "sub" / "out.mp4")
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(VideoError, match="not writable"):
            check_output(ro / "out.gif")
    assert check_output(tmp_path / "frames/")[1] == "frames"


@pytest.mark.parametrize("name", ["a.gif", "a.mp4", "frames/"])
def test_video_writer_round_trip(tmp_path, name) -> None:
    import imageio.v2 as iio

    target = tmp_path / name
    with VideoWriter(str(target) + ("/" if name.endswith("/") else ""), fps=8) as w:
        for i in range(4):
            img = torch.zeros(3, 16, 18)
            img[0] = i / 3
            w.append(img)
    if name.endswith("/"):
        files = sorted(p.name for p in target.iterdir())
        assert files == [f"frame_{i:05d}.png" for i in range(4)]
        assert iio.imread(target / "frame_00003.png")[0, 0, 0] == 255
    else:
        frames = iio.mimread(target)
        assert len(frames) == 4 and frames[0].shape[:2] == (16, 18)
        assert not list(tmp_path.glob("*.partial.*"))


# ------------------------------------------------------------------ coherence
def test_coherence_metrics_on_synthetic_frames() -> None:
    x = torch.linspace(0, 1, 64)

    def ramp(t: float) -> torch.Tensor:  # a soft edge moving with t: change proportional to the step
        return torch.sigmoid((x - 0.3 - t) * 20).expand(1, 8, 64)

    steps = [0.01, 0.02, 0.04]
    slope = co.measure_continuity(lambda ts: torch.stack([ramp(t) for t in ts]), [0.0, 0.1], steps)
    assert slope == pytest.approx(1.0, abs=0.05)

    def popping(t: float) -> torch.Tensor:  # switches at t = 0.005: the same jump for every step
        return ramp(t) + (0.3 if t > 0.005 else 0.0)

    assert co.measure_continuity(lambda ts: torch.stack([popping(t) for t in ts]), [0.0], steps) < 0.3
    even = torch.stack([ramp(0.01 * i) for i in range(10)])
    assert co.pops_ratio(even) < 1.2
    jumpy = even.clone()
    jumpy[5:] += 0.2
    assert co.pops_ratio(jumpy) > 3
    assert co.relative_flicker(2 * even, even) == pytest.approx(2.0)
    with pytest.raises(ShapeError, match=r"expected float frames \(T, C, H, W\) with T >= 2"):
        co.frame_differences(even[:1])
    with pytest.raises(ShapeError, match="measure before quantising"):
        co.frame_differences((even * 255).to(torch.uint8))


def test_continuity_statistics_pool_origins_and_measure_their_spread() -> None:
    steps = [0.01, 0.02, 0.04]
    h = np.asarray(steps)
    # origins that differ in how fast they change but not in the exponent: every resample has slope p
    scales = np.array([0.5, 1.0, 3.0, 7.0])[:, None]
    c = co.continuity_statistics(steps, scales * h**0.8)
    assert c.slope == pytest.approx(0.8, abs=1e-9)
    assert c.stderr == pytest.approx(0.0, abs=1e-9)
    assert c.per_origin == pytest.approx((0.8,) * 4, abs=1e-9)
    # the pooled slope is the slope of the mean over origins, not the mean of the slopes
    mixed = np.stack([h, np.full(3, 0.05)])  # one continuous origin, one that pops
    c = co.continuity_statistics(steps, mixed)
    assert c.slope == pytest.approx(co.continuity_slope(steps, mixed.mean(0)))
    assert c.per_origin == pytest.approx((1.0, 0.0), abs=1e-9)
    assert c.stderr > 0.1
    # noisy origins: the error shrinks like 1 / sqrt(origins), and the seed makes it reproducible
    rng = np.random.default_rng(3)

    def noisy(n: int) -> np.ndarray:
        return h * np.exp(rng.normal(0.0, 0.4, size=(n, 3)))

    few, many = co.continuity_statistics(steps, noisy(4)), co.continuity_statistics(steps, noisy(64))
    assert many.stderr < few.stderr / 2
    assert abs(many.slope - 1.0) < 3 * many.stderr + 0.05
    d = noisy(8)
    assert co.continuity_statistics(steps, d, seed=5).stderr == co.continuity_statistics(steps, d, seed=5).stderr
    assert np.isnan(co.continuity_statistics(steps, h[None]).stderr)
    assert str(co.continuity_statistics(steps, scales * h)) == "1.00 +- 0.00"
    # through a renderer: the same slope as measure_continuity
    x = torch.linspace(0, 1, 64)

    def render(ts):
        return torch.stack([torch.sigmoid((x - 0.3 - t) * 20).expand(1, 8, 64) for t in ts])

    st = co.measure_continuity_statistics(render, [0.0, 0.1, 0.2], steps)
    assert st.slope == pytest.approx(co.measure_continuity(render, [0.0, 0.1, 0.2], steps))
    assert st.differences.shape == (3, 3)
    assert co.continuity_parameters([0.0, 1.0], [0.5, 2.0]) == [0.0, 0.5, 2.0, 1.0, 1.5, 3.0]
    frames = torch.rand(2 * 4, 1, 5, 6)
    want = [[float(co.mean_abs_difference(frames[o * 4 + 1 + j], frames[o * 4])) for j in range(3)] for o in range(2)]
    assert co.step_differences(frames, 2, 3) == pytest.approx(np.array(want), rel=1e-12)
    with pytest.raises(ShapeError, match=r"expected \(origins, steps\) = \(O >= 1, 3\), got shape \(3,\)"):
        co.continuity_statistics(steps, h)
    with pytest.raises(ParameterError, match="non-negative"):
        co.continuity_statistics(steps, -scales * h)
    with pytest.raises(ParameterError, match="resamples: expected an int >= 1"):
        co.continuity_statistics(steps, scales * h, resamples=0)
    with pytest.raises(ShapeError, match=r"render: expected \(8, C, H, W\) frames"):
        co.measure_continuity_statistics(lambda ts: torch.zeros(2, 1, 4, 4), [0.0, 0.1], steps)


# ------------------------------------------------------------------ rendering
@pytest.fixture(scope="module")
def animator():
    from torch_arelief.animation.render import Animator

    with Animator("cel", (96, 96), scale=0.2) as a:
        yield a


@pytest.mark.gl
def test_render_frames_equals_per_frame_meshes_and_restores_the_mesh(animator) -> None:
    from torch_arelief.geometry.mesh import Mesh

    v, f = bumpy_sphere()
    seq = MeshSequence(np.stack([v, v * [1.3, 1.0, 1.0]]), f)
    rast = animator.rasterizer
    cam = animator.default_camera(seq)
    k = seq.curvatures()
    g = rast.render_frames(seq.base, seq.frames, cam, curvature=k)
    assert g.normal.shape == (2, 3, 96, 96)
    for t in range(2):
        one = rast(Mesh(seq.frames[t], f), cam, curvature=k[t])
        # 2x2 supersampling (the default) renormalises averaged normals: float32 rounding up to ~1e-5
        torch.testing.assert_close(g.normal[t], one.normal[0], atol=3e-5, rtol=0)
        torch.testing.assert_close(g.convexity[t], one.convexity[0], atol=3e-5, rtol=0)
    # the carrier mesh renders as itself again (its vertex buffer is restored)
    again = rast(seq.base, cam, curvature=k[0])
    ref = rast(Mesh(seq.frames[0], f), cam, curvature=k[0])
    torch.testing.assert_close(again.normal, ref.normal, atol=1e-6, rtol=0)
    with pytest.raises(ParameterError, match="frame 1, vertex 3"):
        bad = seq.frames.copy()
        bad[1, 3] = np.inf
        rast.render_frames(seq.base, bad, cam)
    with pytest.raises(ShapeError, match="one per frame"):
        rast.render_frames(seq.base, seq.frames, [cam] * 3)


def _blend_render(animator, v0, v1, f, sigma_switch=None):
    from torch_arelief.animation.render import Animator

    cam = animator.default_camera(MeshSequence(np.stack([v0, v1]), f))
    other = Animator("cel", animator.size, scale=animator.scale, sigma=3.5) if sigma_switch is not None else None

    def render(ts):
        seq = MeshSequence.from_blend(v0, [v1], np.asarray(ts)[:, None], f)
        img = animator.render(seq, cam)
        if other is not None:
            late = np.asarray(ts) > sigma_switch
            if late.any():
                img[late] = other.render(MeshSequence(seq.frames[late], f), cam)
        return img

    return render, other


@pytest.mark.gl
def test_coherence_catches_an_induced_pop(animator) -> None:
    v0, f = bumpy_sphere(0.05)
    v1, _ = bumpy_sphere(0.12)
    # steps of at least a pixel's worth of motion at this size: the slope of sub-pixel steps is noise
    steps = [0.02, 0.04, 0.08]
    smooth, _ = _blend_render(animator, v0, v1, f)
    popping, other = _blend_render(animator, v0, v1, f, sigma_switch=0.405)
    try:
        assert co.measure_continuity(smooth, [0.4], steps) >= 0.85
        assert co.measure_continuity(popping, [0.4], steps) < 0.5
        ts = list(np.linspace(0.3, 0.5, 11))
        assert co.pops_ratio(smooth(ts)) <= 3.0
        assert co.pops_ratio(popping(ts)) > 3.0
    finally:
        other.release()


# ------------------------------------------------------------------------ CLI
def test_cli_rejects_bad_input_before_rendering(tmp_path, capsys) -> None:
    v, f = bumpy_sphere(subdivisions=2)
    a, b = tmp_path / "a.obj", tmp_path / "b.obj"
    trimesh.Trimesh(v, f, process=False).export(a)
    s = trimesh.creation.icosphere(subdivisions=1)
    trimesh.Trimesh(s.vertices, s.faces, process=False).export(b)
    assert main(["animate", str(a), "--turntable", "90", "--frames", "4", "-o", str(tmp_path / "x.avi")]) == 2
    assert "unknown video format '.avi'" in capsys.readouterr().err
    assert main(["animate", str(a), str(b), "--blend", "0:1", "--frames", "4", "-o", str(tmp_path / "x.gif")]) == 2
    assert "vertices, but" in capsys.readouterr().err
    assert main(["animate", str(a), str(a), "--blend", "0,0:1,1", "--frames", "4", "-o", str(tmp_path / "x.gif")]) == 2
    assert "each keyframe needs 1 weight(s)" in capsys.readouterr().err
    assert main(["animate", str(a), "--blend", "0:1", "--frames", "4", "-o", str(tmp_path / "x.gif")]) == 2
    assert "needs a base mesh and at least one blend shape" in capsys.readouterr().err
    assert not list(tmp_path.glob("x.*"))
    with pytest.raises(SystemExit):
        main(["animate", "--help"])
    assert "fitted once on the first frame and kept" in " ".join(capsys.readouterr().out.split())


@pytest.mark.gl
def test_cli_animate_writes_a_gif(tmp_path, capsys) -> None:
    import imageio.v2 as iio

    v, f = bumpy_sphere(subdivisions=2)
    a, b = tmp_path / "a.obj", tmp_path / "b.obj"
    trimesh.Trimesh(v, f, process=False).export(a)
    trimesh.Trimesh(v * [1.2, 1, 1], f, process=False).export(b)
    out = tmp_path / "blend.gif"
    assert (
        main(
            [
                "animate",
                str(a),
                str(b),
                "--blend",
                "0:1:0",
                "--frames",
                "5",
                "--size",
                "48",
                "--style",
                "xtoon",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    frames = iio.mimread(out)
    assert len(frames) == 5 and frames[0].shape[:2] == (48, 48)
    assert np.abs(frames[2].astype(float) - frames[0]).mean() > 0.5  # it moves
    assert "fitted on the first frame" in capsys.readouterr().err
    # a frames folder resumes: existing frames are kept, missing ones rendered
    folder = tmp_path / "fr"
    assert main(["animate", str(a), "--turntable", "90", "--frames", "3", "--size", "32", "-o", str(folder) + "/"]) == 0
    (folder / "frame_00001.png").unlink()
    keep = (folder / "frame_00002.png").stat().st_mtime_ns
    assert main(["animate", str(a), "--turntable", "90", "--frames", "3", "--size", "32", "-o", str(folder) + "/"]) == 0
    assert (folder / "frame_00001.png").exists() and (folder / "frame_00002.png").stat().st_mtime_ns == keep


@pytest.mark.gl
def test_a_rigid_shot_of_a_low_poly_mesh_is_drawn_refined_as_render_draws_it() -> None:
    """A turntable of an 80-face icosphere is drawn as ``arelief render`` draws it: refined for display
    (geometry.refine.display_mesh) at one level for every frame; ``refine=False`` draws its triangles."""
    import trimesh

    from torch_arelief import pipeline
    from torch_arelief.animation.render import Animator
    from torch_arelief.geometry.mesh import Mesh

    ico = trimesh.creation.icosphere(subdivisions=1)
    v, f = np.asarray(ico.vertices), np.asarray(ico.faces)
    seq = MeshSequence(v[None], f)
    with Animator("lambert", (96, 96), samples=1) as a, Animator("lambert", (96, 96), samples=1, refine=False) as b:
        cam = a.default_camera(seq)
        cams = [cam, cam.orbit(yaw=30.0)]
        got, raw = a.render(seq, cams), b.render(seq, cams)
    for i, c in enumerate(cams):
        ref = pipeline.rasterize(Mesh(v, f), (96, 96), c, samples=1, refine=True)
        unref = pipeline.rasterize(Mesh(v, f), (96, 96), c, samples=1, refine=False)
        with torch.no_grad():
            want = pipeline.build_shader("lambert")(ref)
            old = pipeline.build_shader("lambert")(unref)
        torch.testing.assert_close(got[i], want[0], atol=2e-4, rtol=0)
        torch.testing.assert_close(raw[i], old[0], atol=2e-4, rtol=0)
        assert float((got[i] - raw[i]).abs().max()) > 0.1  # the refined outline is not the polygon's
    with pytest.raises(DTypeError, match="refine"):
        Animator("lambert", (32, 32), refine="yes")


@pytest.mark.gl
def test_a_deforming_low_poly_mesh_is_drawn_on_each_frames_subdivision_surface() -> None:
    """Each frame of a deforming 80-face icosphere is drawn on the subdivision surface of its own
    vertices (the footprint pipeline.rasterize gives that frame, refined), not as its 80 faces."""
    import trimesh

    from torch_arelief import pipeline
    from torch_arelief.animation.render import Animator
    from torch_arelief.geometry.mesh import Mesh
    from torch_arelief.geometry.refine import display_levels

    ico = trimesh.creation.icosphere(subdivisions=1)
    v, f = np.asarray(ico.vertices), np.asarray(ico.faces)
    seq = MeshSequence(np.stack([v, v * [1.4, 1.0, 1.0]]), f)
    kw = {"samples": 1, "outline": 0.0}  # no outline: the ink is the footprint
    with Animator("lambert", (96, 96), **kw) as a, Animator("lambert", (96, 96), refine=False, **kw) as b:
        cam = a.default_camera(seq)
        got, raw = a.render(seq, cam), b.render(seq, cam)
    levels = display_levels(Mesh(v, f), cam, (96, 96))
    assert levels >= 1
    for t in range(2):
        ref = pipeline.rasterize(Mesh(seq.frames[t], f), (96, 96), cam, samples=1, refine=levels)
        flat = pipeline.rasterize(Mesh(seq.frames[t], f), (96, 96), cam, samples=1, refine=False)
        ink = (got[t] < 0.999).any(0).float().sum()
        assert abs(float(ink) - float(ref.mask.sum())) < 0.02 * float(ref.mask.sum())
        assert abs(float((raw[t] < 0.999).any(0).float().sum()) - float(flat.mask.sum())) < 0.02 * float(
            flat.mask.sum()
        )
        assert float(ref.mask.sum()) < 0.95 * float(flat.mask.sum())  # the surface, not the polygon
