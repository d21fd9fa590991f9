"""Tests for the ``arelief`` command line, run in-process through ``torch_arelief.cli.main``."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from torch_arelief.arm import PRESETS
from torch_arelief.cli import STYLES, main
from torch_arelief.imageio import load_image

W, H = 64, 48
SIZE = f"{W}x{H}"


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def check_png(path: Path, width: int = W, height: int = H) -> torch.Tensor:
    assert path.is_file(), f"{path} was not written"
    img = load_image(path)
    assert img.shape[1:] == (height, width)
    return img


def analytic_npz(path: Path) -> Path:
    """A G-buffer .npz from formulas (a spherical cap on a plane), written with the CLI's own writer."""
    from torch_arelief import GBuffer

    ys = (torch.arange(H) + 0.5) / H * 2 - 1
    xs = (torch.arange(W) + 0.5) / W * 2 - 1
    y, x = torch.meshgrid(-ys, xs * W / H, indexing="ij")
    r2 = x**2 + y**2
    fg = ((x.abs() < 1.2) & (y.abs() < 0.85)).float()
    cap = (r2 < 0.6**2).float() * fg
    n = torch.stack([x * cap, y * cap, torch.sqrt((1 - r2).clamp_min(0)) * cap + (1 - cap)]) * fg
    conv = torch.full((2, H, W), 1 / math.sqrt(2)) * cap
    return GBuffer.save(GBuffer.from_tensors(n, convexity=conv, mask=fg[None]), path)


# -------------------------------------------------------------------- help
def test_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("render", "arm", "gbuffer", "export", "info"):
        assert cmd in out
    assert "Apparent Relief" in out


def test_render_help_mentions_styles_and_size(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["render", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--size" in out and "WxH" in out
    for style in STYLES:
        assert style in out
    assert "--runtime" in out and "--backend" not in out and "onnxruntime" in out


def test_no_command_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys)
    assert code == 0 and "render" in out


def test_info_prints_versions(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "info")
    assert code == 0
    assert f"torch {torch.__version__}" in out
    assert "torch_arelief" in out and "kornia" in out


# ------------------------------------------------------------ arm presets
@pytest.mark.parametrize("preset", PRESETS)
def test_arm_preset(capsys: pytest.CaptureFixture[str], tmp_path: Path, preset: str) -> None:
    out_path = tmp_path / f"{preset}.png"
    code, out, err = run(capsys, "arm", preset, "-o", str(out_path), "--size", "32")
    assert code == 0, err
    assert str(out_path.resolve()) in out
    img = check_png(out_path, 32, 32)
    assert img.shape[0] == (3 if preset == "colorcode" else 1)
    assert img.std() > 0.05  # a preset is not a flat texture


def test_arm_default_size(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = run(capsys, "arm", "features", "-o", str(tmp_path / "f.png"))
    assert code == 0, err
    check_png(tmp_path / "f.png", 256, 256)


def test_unknown_arm_preset(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, err = run(capsys, "arm", "no_such_preset", "-o", str(tmp_path / "x.png"))
    assert code == 2
    assert "no_such_preset" in err and "convexity" in err and "Traceback" not in err
    assert not (tmp_path / "x.png").exists()


# ------------------------------------------------- render a saved G-buffer (no GL)
def test_render_saved_gbuffer_without_gl(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    npz = analytic_npz(tmp_path / "cap.npz")
    out_path = tmp_path / "cel.png"
    code, out, err = run(
        capsys, "render", "--gbuffer", str(npz), "--style", "cel", "--scale", "0.05", "-o", str(out_path)
    )
    assert code == 0, err
    img = check_png(out_path)
    assert img.shape[0] == 1
    # Background white, the flat plane mid grey (S = 0), the curved cap dark (convex).
    assert img[0, 0, 0] == 1.0
    assert abs(img[0, H // 2, 4].item() - 0.5) < 0.01
    assert img[0, H // 2, W // 2] < 0.2
    # RGBA output when asked.
    code, _, err = run(
        capsys,
        "render",
        "--gbuffer",
        str(npz),
        "--style",
        "normals",
        "--background",
        "none",
        "-o",
        str(tmp_path / "n.png"),
    )
    assert code == 0, err
    assert check_png(tmp_path / "n.png").shape[0] == 4


def test_unwritable_output_is_a_clean_error(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    npz = analytic_npz(tmp_path / "cap.npz")
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    code, _, err = run(capsys, "render", "--gbuffer", str(npz), "-o", str(blocker / "x.png"))
    assert code == 2
    assert "a_file" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_missing_gbuffer_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = run(capsys, "render", "--gbuffer", str(tmp_path / "none.npz"), "-o", str(tmp_path / "x.png"))
    assert code == 2 and "none.npz" in err


# -------------------------------------------------------------- argument errors
@pytest.mark.parametrize("size", ["64by48", "64x", "0x48", "x", "-5"])
def test_bad_size(capsys: pytest.CaptureFixture[str], size: str) -> None:
    with pytest.raises(SystemExit) as e:
        main(["render", "--size", size, "-o", "unused.png"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--size" in err and repr(size) in err
    assert "WIDTHxHEIGHT" in err or "between 1 and 16384" in err


def test_unknown_style(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["render", "--style", "watercolour", "-o", "unused.png"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "watercolour" in err and "cel" in err


def test_missing_mesh_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    missing = tmp_path / "no_such_mesh.obj"
    code, _, err = run(capsys, "render", str(missing), "-o", str(tmp_path / "x.png"), "--size", SIZE)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "no_such_mesh.obj" in lines[0] and "Traceback" not in err
    assert not (tmp_path / "x.png").exists()


def test_onnx_runtime_for_a_gbuffer_view(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    npz = analytic_npz(tmp_path / "cap.npz")
    code, _, err = run(
        capsys,
        "render",
        "--gbuffer",
        str(npz),
        "--runtime",
        "onnxruntime",
        "--style",
        "normals",
        "-o",
        str(tmp_path / "x.png"),
    )
    assert code == 2 and "normals" in err and "ONNX" in err
    assert not (tmp_path / "x.png").exists()


# ----------------------------------------------------------- GL: rasterise
@pytest.mark.gl
@pytest.mark.parametrize("style", STYLES)
def test_render_builtin_scene_every_style(capsys: pytest.CaptureFixture[str], tmp_path: Path, style: str) -> None:
    out_path = tmp_path / f"{style}.png"
    code, out, err = run(capsys, "render", "--style", style, "--size", SIZE, "-o", str(out_path))
    assert code == 0, err
    assert str(out_path.resolve()) in out
    img = check_png(out_path)
    assert img.shape[0] == (3 if style in ("descriptor", "normals", "curvature") else 1)
    assert img.amax() - img.amin() > 0.2, f"{style}: the image is (nearly) constant"
    assert (img != 1.0).any(0).float().mean() > 0.05, f"{style}: nothing but background"


@pytest.mark.gl
def test_render_mesh_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    import trimesh

    mesh_path = tmp_path / "ico.ply"
    trimesh.creation.icosphere(subdivisions=2, radius=1.0).export(mesh_path)
    out_path = tmp_path / "ico.png"
    code, _, err = run(
        capsys,
        "render",
        str(mesh_path),
        "--style",
        "lambert",
        "--size",
        SIZE,
        "--projection",
        "orthographic",
        "-o",
        str(out_path),
    )
    assert code == 0, err
    img = check_png(out_path)[0]
    fg = img < 1.0
    # A sphere fitted to the view: a round blob in the middle, background at the corners.
    assert 0.1 < fg.float().mean() < 0.9
    assert not fg[0, 0] and not fg[-1, -1] and fg[H // 2, W // 2]
    code, _, err = run(
        capsys, "render", str(mesh_path), "--style", "curvature", "--size", SIZE, "-o", str(tmp_path / "k.png")
    )
    assert code == 0, err
    k = check_png(tmp_path / "k.png")
    # Every vertex of a sphere is a cap: red and green (k1, k2 > 0) above the 0.5 of the blue channel.
    cap = k[:, fg]
    assert (cap[0] > 0.7).float().mean() > 0.9 and (cap[1] > 0.7).float().mean() > 0.9


@pytest.fixture(scope="module")
def builtin_npz(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("gb") / "scene.npz"
    assert main(["gbuffer", "-o", str(path), "--size", SIZE]) == 0
    return path


@pytest.mark.gl
def test_gbuffer_then_render(capsys: pytest.CaptureFixture[str], tmp_path: Path, builtin_npz: Path) -> None:
    import numpy as np

    with np.load(builtin_npz) as data:
        assert data["normal"].shape == (1, 3, H, W) and data["mask"].shape == (1, 1, H, W)
        assert "extra_curvature" in data.files
    from_npz = tmp_path / "from_npz.png"
    # A saved G-buffer gets L0 fitted to the view unless --scale is given: pin it to compare.
    code, _, err = run(
        capsys, "render", "--gbuffer", str(builtin_npz), "--style", "cel", "--scale", "0.05", "-o", str(from_npz)
    )
    assert code == 0, err
    direct = tmp_path / "direct.png"
    code, _, err = run(capsys, "render", "--style", "cel", "--size", SIZE, "--scale", "0.05", "-o", str(direct))
    assert code == 0, err
    # The saved G-buffer shades to the same picture as rasterising again.
    torch.testing.assert_close(check_png(from_npz), check_png(direct), atol=1.5 / 255, rtol=0)
    code, _, err = run(capsys, "render", "--gbuffer", str(builtin_npz), "--style", "cel", "-o", str(from_npz))
    assert code == 0, err
    auto = check_png(from_npz)
    assert auto.amax() - auto.amin() > 0.2


@pytest.mark.gl
@pytest.mark.parametrize("style", ["cel", "xtoon"])
def test_onnxruntime_runtime_matches_torch(capsys: pytest.CaptureFixture[str], tmp_path: Path, style: str) -> None:
    paths = {}
    for backend in ("torch", "onnxruntime"):
        paths[backend] = tmp_path / f"{backend}.png"
        code, _, err = run(
            capsys, "render", "--style", style, "--size", SIZE, "--runtime", backend, "-o", str(paths[backend])
        )
        assert code == 0, err
    a, b = check_png(paths["torch"]), check_png(paths["onnxruntime"])
    diff = (a - b).abs()
    assert diff.mean() < 1 / 255
    assert (diff > 2 / 255).float().mean() <= 0.005
    assert a.amax() - a.amin() > 0.2  # the comparison is of real pictures


def test_export_styles(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from torch_arelief import GBuffer
    from torch_arelief.onnx import OnnxShader
    from torch_arelief.pipeline import build_shader

    out_dir = tmp_path / "models"
    code, out, err = run(capsys, "export", "-o", str(out_dir), "--styles", "cel,lambert")
    assert code == 0, err
    files = sorted(p.name for p in out_dir.iterdir())
    assert files == ["cel.onnx", "lambert.onnx"]
    assert str((out_dir / "cel.onnx").resolve()) in out
    gb: GBuffer = GBuffer.load(analytic_npz(tmp_path / "cap.npz"))
    for style in ("cel", "lambert"):
        shader = OnnxShader(out_dir / f"{style}.onnx")
        assert shader.style == style
        got = shader(gb)
        with torch.no_grad():
            want = build_shader(style)(gb)
        assert got.shape == want.shape == (1, 1, H, W)
        torch.testing.assert_close(got, want, atol=2e-3, rtol=0)


@pytest.mark.parametrize(
    "extra, word",
    [
        (["--style", "cel", "--sigma", "-1"], "sigma"),
        (["--style", "counter", "--temperature", "0"], "temperature"),
        (["--style", "exaggerated", "--scales", "-1"], "num_scales"),
        (["--style", "xtoon", "--toon", "no_such_toon"], "no_such_toon"),
        (["--style", "cel", "--arm", "no_such_arm"], "no_such_arm"),
    ],
)
def test_bad_style_parameters(capsys: pytest.CaptureFixture[str], tmp_path: Path, extra: list[str], word: str) -> None:
    npz = analytic_npz(tmp_path / "cap.npz")
    code, _, err = run(capsys, "render", "--gbuffer", str(npz), *extra, "-o", str(tmp_path / "x.png"))
    assert code == 2
    assert word in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.png").exists()


# ------------------------------------------------------------------ the look at the defaults (issue #25)
def _capsule_obj(tmp_path: Path, axis: int = 2) -> Path:
    """A capsule of extents 2 x 2 x 3, its long axis along ``axis`` (Z: seen end-on from the front)."""
    import numpy as np
    import trimesh

    m = trimesh.creation.capsule(height=1.0, radius=1.0, count=[24, 24])
    if axis != 2:
        m.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], np.eye(3)[axis]))
    path = tmp_path / f"capsule{axis}.obj"
    m.export(path)
    return path


def _extent(mask: torch.Tensor) -> tuple[int, int]:
    """(width, height) in pixels of the foreground's bounding box."""
    ys, xs = torch.nonzero(mask[0, 0] >= 0.5, as_tuple=True)
    return int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)


@pytest.mark.gl
@pytest.mark.parametrize("axis", [0, 2])
def test_an_elongated_mesh_is_seen_from_its_side(capsys: pytest.CaptureFixture[str], tmp_path: Path, axis: int) -> None:
    from torch_arelief import GBuffer

    out = tmp_path / "c.npz"
    assert run(capsys, "gbuffer", str(_capsule_obj(tmp_path, axis)), "-o", str(out), "--size", "96x96")[0] == 0
    w, h = _extent(GBuffer.load(out).mask)
    # long along X or along Z (the depth of the old front view): its long side across the image
    assert w > 1.3 * h, (w, h)


@pytest.mark.gl
def test_zoom_quarter_shows_a_sixteenth_of_the_pixels(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from torch_arelief import GBuffer

    mesh = _capsule_obj(tmp_path, 0)
    areas = {}
    for zoom in ("1", "0.25"):
        out = tmp_path / f"z{zoom}.npz"
        assert run(capsys, "gbuffer", str(mesh), "-o", str(out), "--size", "128x128", "--zoom", zoom)[0] == 0
        areas[zoom] = float(GBuffer.load(out).mask.sum())
    assert areas["0.25"] / areas["1"] == pytest.approx(1 / 16, rel=0.25)
    png = tmp_path / "z.png"
    assert (
        run(
            capsys,
            "render",
            str(mesh),
            "-o",
            str(png),
            "--size",
            "64x64",
            "--zoom",
            "0.25",
            "--style",
            "lambert",
            "--samples",
            "1",
        )[0]
        == 0
    )
    assert float((check_png(png, 64, 64) < 0.99).float().mean()) < 0.12


@pytest.mark.parametrize("bad", ["0", "-1", "nan", "inf", "x"])
def test_bad_zoom(capsys: pytest.CaptureFixture[str], bad: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["render", "-o", "x.png", f"--zoom={bad}"])
    assert exc.value.code == 2 and "--zoom" in capsys.readouterr().err


@pytest.mark.parametrize("bad", ["-1", "4", "some", "1.5"])
def test_bad_refine(capsys: pytest.CaptureFixture[str], bad: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["render", "-o", "x.png", f"--refine={bad}"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "--refine" in err and "auto" in err


@pytest.mark.gl
def test_refine_draws_a_low_poly_mesh_smooth(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """``--refine auto`` (the default) draws an 80-face icosphere as its smooth subdivision surface: a
    rounder outline, a little inside the flat faces; ``--refine none`` draws the 80 faces."""
    import trimesh

    from torch_arelief import GBuffer

    mesh = tmp_path / "ico.obj"
    trimesh.creation.icosphere(subdivisions=1).export(mesh)
    area = {}
    for mode in ("auto", "none", "2"):
        out = tmp_path / f"{mode}.npz"
        assert run(capsys, "gbuffer", str(mesh), "-o", str(out), "--size", "128x128", "--refine", mode)[0] == 0
        area[mode] = float(GBuffer.load(out).mask.sum())
    assert 0.8 < area["auto"] / area["none"] < 0.99 and 0.8 < area["2"] / area["none"] < 0.99, area


@pytest.mark.parametrize("bad", ["-1", "17", "wide"])
def test_bad_outline(capsys: pytest.CaptureFixture[str], bad: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["render", "-o", "x.png", f"--outline={bad}"])
    assert exc.value.code == 2 and "--outline" in capsys.readouterr().err


def test_help_prints_the_outline_and_sample_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    from torch_arelief import defaults
    from torch_arelief.styles import STYLES as REGISTRY

    for cmd in ("render", "animate", "batch"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "--outline" in text and f"(default: {defaults.SAMPLES})" in text, cmd
        assert all(name in text for name, s in REGISTRY.items() if s.outline > 0), cmd


@pytest.mark.gl
def test_default_render_is_antialiased_with_an_outline(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """The default render's silhouette band has fractional coverage (2x2 supersampling), and a style
    that draws the outline keeps its silhouette on white; --outline none and --samples 1 turn them off."""
    from torch_arelief import GBuffer

    mesh = _capsule_obj(tmp_path, 0)
    npz = tmp_path / "g.npz"
    assert run(capsys, "gbuffer", str(mesh), "-o", str(npz), "--size", "96x96")[0] == 0
    m = GBuffer.load(npz).mask
    band = (m > 0) & (m < 1)
    assert int(band.sum()) > 50 and set(torch.unique(m[band] * 4).round().tolist()) <= {1.0, 2.0, 3.0}
    assert run(capsys, "gbuffer", str(mesh), "-o", str(npz), "--size", "96x96", "--samples", "1")[0] == 0
    m1 = GBuffer.load(npz).mask
    assert int(((m1 > 0) & (m1 < 1)).sum()) == 0
    lined, plain = tmp_path / "a.png", tmp_path / "b.png"
    assert run(capsys, "render", str(mesh), "-o", str(lined), "--size", "96x96", "--style", "counter")[0] == 0
    assert (
        run(
            capsys, "render", str(mesh), "-o", str(plain), "--size", "96x96", "--style", "counter", "--outline", "none"
        )[0]
        == 0
    )
    edge = (m >= 0.5) & (torch.nn.functional.max_pool2d((m < 0.5).float(), 3, 1, 1) > 0)
    a, b = check_png(lined, 96, 96)[..., edge[0, 0]], check_png(plain, 96, 96)[..., edge[0, 0]]
    assert float(((1 - a) >= 0.25).float().mean()) >= 0.95
    assert float(((1 - b) >= 0.25).float().mean()) < float(((1 - a) >= 0.25).float().mean())


class _Terminal:
    def __init__(self, tty: bool) -> None:
        self.text, self.tty = "", tty

    def write(self, s: str) -> None:
        self.text += s

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return self.tty


def test_progress_lines_only_on_a_terminal_and_only_for_slow_steps() -> None:
    import time

    from torch_arelief.progress import Progress

    tty = _Terminal(True)
    p = Progress(tty, after=0.05)
    with p.step("quick"):
        pass
    with p.step("curvature (10 vertices)"):
        time.sleep(0.3)
    assert "quick" not in tty.text
    assert tty.text.startswith("arelief: curvature (10 vertices) ...") and tty.text.endswith(" s\n")
    pipe = _Terminal(False)
    with Progress(pipe, after=0.0).step("curvature"):
        time.sleep(0.05)
    assert pipe.text == ""


@pytest.mark.gl
def test_render_prints_no_progress_into_a_pipe(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, err = run(capsys, "render", "-o", str(tmp_path / "a.png"), "--size", "48x48", "--samples", "1")
    assert code == 0 and "arelief:" not in err  # captured stderr is not a terminal
