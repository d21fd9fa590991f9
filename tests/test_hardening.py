"""The 44 reproductions of issue 18 (bad inputs that misbehaved), one test each, plus the limits.

Every bad input must give a typed error from ``torch_arelief.errors`` whose message
names what was expected and what came, or a correct result. The property-based
fuzz suite that keeps it so is ``tests/test_fuzz.py``.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import torch_arelief as ar
from torch_arelief import checks
from torch_arelief.cli import main
from torch_arelief.errors import (
    ARMError,
    DeviceError,
    DTypeError,
    MeshError,
    ParameterError,
    ShapeError,
)

H, W = 12, 16


def sphere(h: int = H, w: int = W) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Normals, convexity and mask of a sphere filling most of an h x w image."""
    y, x = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    r2 = x**2 + y**2
    m = (r2 < 0.8).float()
    n = torch.stack([x, -y, torch.sqrt((1 - r2).clamp_min(0.05))])
    n = (n / n.norm(dim=0, keepdim=True) * m)[None]
    d = torch.stack([torch.full_like(x, 0.7071), torch.full_like(x, 0.7071)])[None] * m
    return n, d, m[None, None]


def cli_error(capsys: pytest.CaptureFixture[str], *argv: str, budget_s: float = 10.0) -> str:
    """Run ``arelief`` in-process; assert exit 2, one line on stderr, no traceback, within the budget."""
    t0 = time.perf_counter()
    try:
        code = main(list(argv))
    except SystemExit as e:  # argparse's usage errors
        code = e.code
    took = time.perf_counter() - t0
    out, err = capsys.readouterr()
    assert code == 2, (code, out, err)
    assert "Traceback" not in err and "Traceback" not in out
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert took < budget_s, f"took {took:.1f} s before the error"
    return lines[0]


def no_charset_normalizer(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``import charset_normalizer`` fail, as on an install without it."""
    monkeypatch.setitem(sys.modules, "charset_normalizer", None)


# --------------------------------------------------------------- 1. mesh text decoding
LATIN1_OBJ = b"# caf\xe9\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


@pytest.mark.parametrize("blocked", [False, True])
def test_r01_latin1_comment_obj_loads(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, blocked: bool) -> None:
    if blocked:
        no_charset_normalizer(monkeypatch)
    p = tmp_path / "latin1.obj"
    p.write_bytes(LATIN1_OBJ)
    mesh = ar.load_mesh(p)
    assert mesh.num_faces == 1 and mesh.num_vertices == 3
    np.testing.assert_array_equal(
        np.sort(mesh.vertices, axis=0), np.sort(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), axis=0)
    )


@pytest.mark.parametrize("ext", ["obj", "stl", "off"])
def test_r02_r04_garbage_mesh_reports_the_real_cause(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, ext: str) -> None:
    no_charset_normalizer(monkeypatch)
    p = tmp_path / f"garbage.{ext}"
    p.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 300, dtype=np.uint8)))
    with pytest.raises(MeshError) as e:
        ar.load_mesh(p)
    msg = str(e.value)
    assert str(p) in msg
    assert "charset" not in msg and "ModuleNotFoundError" not in msg


def test_charset_normalizer_is_a_declared_dependency() -> None:
    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    deps = text.split("dependencies = [", 1)[1].split("]", 1)[0]
    assert "charset-normalizer" in deps or "charset_normalizer" in deps


# ------------------------------------------------------------------ 2-3. resource bounds
def test_r05_render_scales_100_is_rejected_at_once(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    line = cli_error(
        capsys, "render", "--style", "exaggerated", "--scales", "100", "-o", str(tmp_path / "x.png"), budget_s=5
    )
    assert "--scales" in line and "100" in line and "8" in line


def test_r06_curvedness_huge_sigma_is_rejected_before_work() -> None:
    from torch_arelief import _fast  # noqa: F401 - its import (numba) is not the work being bounded

    n, _, m = sphere(32, 32)
    t0 = time.perf_counter()
    for backend in ("auto", "reference", "fast"):
        with pytest.raises(ParameterError, match="sigma") as e:
            ar.curvedness(n, m, sigma=1e6, backend=backend)
        assert "32x32" in str(e.value) or "256" in str(e.value)
    with pytest.raises(ParameterError, match="sigma"):
        ar.apparent_relief(n, torch.zeros(1, 2, 32, 32), m, sigma=1e6)
    with pytest.raises(ParameterError, match="kernel radius"):
        from torch_arelief.relief import gaussian_kernels1d

        gaussian_kernels1d(1e6)
    assert time.perf_counter() - t0 < 2.0


def test_sigma_within_the_bound_still_works() -> None:
    n, _, m = sphere(8, 8)
    # 1x1 and tiny images keep the default sigma (the bound has a floor of SIGMA_FLOOR pixels).
    assert ar.curvedness(n[..., :1, :1], m[..., :1, :1]).shape == (1, 1, 1, 1)
    out = ar.curvedness(n, m, sigma=checks.SIGMA_FLOOR)
    assert torch.isfinite(out).all()


def test_r07_arm_preset_huge_size() -> None:
    t0 = time.perf_counter()
    with pytest.raises(ParameterError, match=r"size: expected an int in \[2, 2048\], got 1000000000"):
        ar.ARM.preset("convexity", size=10**9)
    with pytest.raises(ParameterError, match="size"):
        ar.ARM.constant(0.5, size=10**9)
    from torch_arelief.styles.xtoon import toon_texture

    with pytest.raises(ParameterError, match="size"):
        toon_texture("detail", (10**9, 4))
    assert time.perf_counter() - t0 < 1.0


def test_r08_cli_arm_huge_size(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    line = cli_error(capsys, "arm", "convexity", "--size", "1000000000", "-o", str(tmp_path / "a.png"), budget_s=5)
    assert "size" in line and "1000000000" in line


def test_num_scales_bound_everywhere() -> None:
    import trimesh

    from torch_arelief.geometry.smoothing import image_space_smoothed_normals, smoothed_normals

    s = trimesh.creation.icosphere(subdivisions=1)
    mesh = ar.Mesh(s.vertices, s.faces)
    t0 = time.perf_counter()
    with pytest.raises(ParameterError, match="num_scales"):
        smoothed_normals(mesh, num_scales=100)
    n, _, m = sphere()
    with pytest.raises(ParameterError, match="num_scales"):
        image_space_smoothed_normals(n, m, num_scales=100)
    with pytest.raises(ParameterError, match="num_scales"):
        ar.ExaggeratedShading(num_scales=100)
    with pytest.raises(ParameterError, match="num_scales"):
        from torch_arelief.pipeline import rasterize

        rasterize(None, (8, 8), num_scales=100)
    assert time.perf_counter() - t0 < 2.0


def test_image_size_and_supersampling_bounds(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="pixels"):
        checks.check_image_pixels(4096, 4096, supersampling=2)
    checks.check_image_pixels(4096, 4096)  # the largest allowed
    line = cli_error(capsys, "render", "--size", "16000x16000", "-o", str(tmp_path / "x.png"))
    assert "16000x16000" in line
    line = cli_error(capsys, "render", "--size", "4096x4096", "--samples", "4", "-o", str(tmp_path / "x.png"))
    assert "supersampling" in line
    pytest.importorskip("moderngl")
    from torch_arelief.render.rasterizer import GLRasterizer

    with pytest.raises(ParameterError, match="pixels"):
        GLRasterizer((4096, 4096), samples=64)  # before any GL context is made


# ----------------------------------------------------------------------- 4. output paths
def test_r09_render_output_is_a_folder(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    line = cli_error(capsys, "render", "-o", str(tmp_path))
    assert "folder" in line and ".png" in line


def test_r10_render_output_without_extension(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    line = cli_error(capsys, "render", "-o", str(tmp_path / "name"))
    assert ".png" in line and "no extension" in line
    assert not (tmp_path / "name").exists()


def test_r11_arm_save_to_a_folder(tmp_path: Path) -> None:
    with pytest.raises(ARMError, match="folder"):
        ar.ARM.constant(0.5, size=4).save(tmp_path)


def test_r12_arm_save_wrong_extension(tmp_path: Path) -> None:
    with pytest.raises(ARMError, match=r"\.png.*'a\.jpg'"):
        ar.ARM.constant(0.5, size=4).save(tmp_path / "a.jpg")
    assert not (tmp_path / "a.jpg").exists()
    # The right name still works, upper-case suffix included.
    assert ar.ARM.constant(0.5, size=4).save(tmp_path / "a.PNG").is_file()


@pytest.mark.parametrize("name", ["outdir", "g.png"])
def test_r13_r14_gbuffer_output_name(capsys: pytest.CaptureFixture[str], tmp_path: Path, name: str) -> None:
    line = cli_error(capsys, "gbuffer", "-o", str(tmp_path / name))
    assert ".npz" in line and name in line
    assert not list(tmp_path.iterdir())


def test_save_image_checks_the_name(tmp_path: Path) -> None:
    from torch_arelief.imageio import save_image

    with pytest.raises(ParameterError, match="folder"):
        save_image(torch.zeros(1, 4, 4), tmp_path)
    with pytest.raises(ParameterError, match="no extension"):
        save_image(torch.zeros(1, 4, 4), tmp_path / "x")
    assert save_image(torch.zeros(1, 4, 4), tmp_path / "x.png").is_file()


# --------------------------------------------------------------- 5. non-finite policy
def npz(path: Path, normal: torch.Tensor, mask: torch.Tensor) -> Path:
    from torch_arelief.gbuffer import GBuffer

    return GBuffer.save(ar.GBuffer.from_tensors(normal, mask=mask), path)


def test_r15_render_all_nan_gbuffer(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    p = npz(tmp_path / "nan.npz", torch.full((1, 3, H, W), math.nan), torch.ones(1, 1, H, W))
    line = cli_error(capsys, "render", "--gbuffer", str(p), "-o", str(tmp_path / "x.png"))
    assert "no foreground pixel" in line and "NaN" in line
    assert not (tmp_path / "x.png").exists()


def test_r16_arm_lookup_nan_texture() -> None:
    s = torch.zeros(1, 2, 4, 4)
    with pytest.raises(ARMError, match="NaN|finite"):
        ar.arm_lookup(s, torch.full((1, 8, 8), math.nan))
    with pytest.raises(ARMError, match=r"\[0, 1\]"):
        ar.arm_lookup(s, torch.full((1, 8, 8), 5.0))


def test_r17_xtoon_nan_toon() -> None:
    n, _, m = sphere()
    with pytest.raises(ParameterError, match="toon"):
        ar.xtoon_shading(n, m, None, toon=torch.full((1, 4, 4), math.nan))
    with pytest.raises(ParameterError, match="toon"):
        ar.XToonShading(toon=torch.full((1, 4, 4), math.nan))


def one_nan(t: torch.Tensor, value: float = math.nan) -> torch.Tensor:
    t = t.clone()
    t[0, 0, H // 2, W // 2] = value
    return t


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_r18_r19_r20_nan_in_the_mask_is_background(value: float) -> None:
    n, d, m = sphere()
    bad = one_nan(m, value)
    r = torch.rand(1, 1, H, W)
    for out in (ar.cel_shading(r, bad), ar.composite(r, bad), ar.CelShading()(n, d, bad)):
        assert torch.isfinite(out).all()
        assert out[0, 0, H // 2, W // 2] == 1.0  # the background (white)
    # The other pixels are what a clean mask gives.
    clean = m.clone()
    clean[0, 0, H // 2, W // 2] = 0
    torch.testing.assert_close(ar.cel_shading(r, bad), ar.cel_shading(r, clean))


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_r21_r22_r23_nan_normal_is_background(value: float) -> None:
    n, d, m = sphere()
    bad = one_nan(n, value)
    fg = (H // 2, W // 2)
    assert m[0, 0, fg[0], fg[1]] == 1
    outs = {
        "lambert": ar.lambert_shading(bad, m),
        "exaggerated": ar.exaggerated_shading(bad.repeat(1, 3, 1, 1), m),
        "CelShading": ar.CelShading()(bad, d, m),
        "Lambert module": ar.LambertShading()(bad, m),
        "Exaggerated image": ar.ExaggeratedShading(num_scales=2, source="image")(ar.GBuffer.from_tensors(bad, mask=m)),
        "XToon": ar.XToonShading()(bad, d, m),
        "Counter": ar.CounterShading()(bad, d, m),
    }
    for name, out in outs.items():
        assert torch.isfinite(out).all(), name
        assert out[0, 0, fg[0], fg[1]] == 1.0, name  # the background
    # cel_shading's own per-pixel input: a NaN relief is background too.
    r = one_nan(torch.rand(1, 1, H, W), value)
    out = ar.cel_shading(r, m)
    assert torch.isfinite(out).all() and out[0, 0, fg[0], fg[1]] == 1.0


def test_nan_descriptor_reads_the_arm_centre() -> None:
    arm = ar.ARM.preset("colorcode", size=16)
    s = torch.full((1, 2, 2, 2), math.nan)
    torch.testing.assert_close(ar.arm_lookup(s, arm), ar.arm_lookup(torch.zeros(1, 2, 2, 2), arm))


# --------------------------------------------------------------- 6. out-of-range values
def test_r24_mask_out_of_range_is_clamped() -> None:
    r = torch.rand(1, 1, H, W)
    m = torch.ones(1, 1, H, W)
    torch.testing.assert_close(ar.cel_shading(r, 2 * m), r)
    out = ar.cel_shading(r, 2 * m, background=0.0)
    assert out.min() >= 0 and out.max() <= 1


def test_r25_relief_out_of_range_is_clamped() -> None:
    m = torch.ones(1, 1, H, W)
    assert ar.cel_shading(torch.full((1, 1, H, W), 5.0), m).max() == 1.0
    assert ar.cel_shading(torch.full((1, 3, H, W), -2.0), m).min() == 0.0


@pytest.mark.parametrize("bg", [5, -1, (1.0, 2.0, 0.0)])
def test_r26_background_out_of_range(bg: object) -> None:
    r, m = torch.rand(1, 1, H, W), torch.ones(1, 1, H, W)
    with pytest.raises(ParameterError, match=r"background: expected finite values in \[0, 1\]"):
        ar.cel_shading(r, m, background=bg)
    with pytest.raises(ParameterError, match="background"):
        ar.composite(r, m, bg)


def test_r27_counter_colours_out_of_range() -> None:
    with pytest.raises(ParameterError, match=r"colors\[0\].*\[0, 1\].*5"):
        ar.CounterShading(colors=((5, 5, 5), (-1, 0, 0)))
    n, _, m = sphere()
    with pytest.raises(ParameterError, match=r"colors\[1\]"):
        ar.counter_shading(n, m, torch.zeros(1, 1, H, W), colors=(0.0, -1.0))


def test_r28_lambert_albedo_out_of_range() -> None:
    n, _, m = sphere()
    with pytest.raises(ParameterError, match=r"albedo.*\[0, 1\].*-3"):
        ar.lambert_shading(n, m, albedo=-3)
    with pytest.raises(ParameterError, match="albedo"):
        ar.LambertShading(albedo=-3)
    with pytest.raises(ParameterError, match="albedo"):
        ar.lambert_shading(n, m, albedo=torch.tensor([2.0, 0.0, 0.0]))


def test_r29_lambert_renormalises_normals() -> None:
    n, _, m = sphere()
    ref = ar.lambert_shading(n, m)
    torch.testing.assert_close(ar.lambert_shading(100 * n, m), ref)
    assert ref.max() <= 1.0


def test_r30_negative_mask_is_background() -> None:
    img = torch.rand(1, 1, H, W)
    m = torch.ones(1, 1, H, W)
    out = ar.composite(img, -m)
    torch.testing.assert_close(out, torch.ones_like(out))  # all background (white)


def test_exaggerated_output_in_range_for_any_relief() -> None:
    g = torch.Generator().manual_seed(0)
    sn = torch.nn.functional.normalize(torch.randn(1, 9, H, W, generator=g), dim=1)
    m = torch.ones(1, 1, H, W)
    for r in (5.0, -5.0):
        out = ar.exaggerated_shading(sn, m, torch.full((1, 1, H, W), r), contrast=50)
        assert out.min() >= 0 and out.max() <= 1


def test_scale_weights_survive_extreme_lambda() -> None:
    from torch_arelief.styles.exaggerated import scale_weights

    for lam in (-1e4, 1e4):
        k = scale_weights(4, lam)
        assert torch.isfinite(k).all() and abs(float(k.sum()) - 1) < 1e-6
    s = 2.0 ** (torch.arange(4.0) / 2)  # sqrt(2)^i
    torch.testing.assert_close(scale_weights(3, -0.5), s**-0.5 / (s**-0.5).sum())


# ------------------------------------------------------------- 7. wrong or untyped errors
def test_r31_huge_coordinates_report_overflow() -> None:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1e30]])
    f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    with pytest.raises(MeshError, match="overflow") as e:
        ar.Mesh(v, f)
    assert "1e+30" in str(e.value) and "1e+18" in str(e.value)
    import trimesh

    with pytest.raises(MeshError, match="overflow"):
        ar.load_mesh(trimesh.Trimesh(v, f, process=False))
    # Not overflowing but spanning more than the merge tolerance resolves: the message says what happened.
    v[3, 2] = 1e17
    with pytest.raises(MeshError, match="after merging"):
        ar.load_mesh(trimesh.Trimesh(v, f, process=False))


@pytest.mark.parametrize("args", [2, 0, 4])
def test_r32_r33_module_missing_arguments_are_library_errors(args: int) -> None:
    n, d, m = sphere()
    inputs = (n, d, m, m)[:args]
    with pytest.raises(DTypeError, match="expected a GBuffer or 3 tensors"):
        ar.ApparentRelief(convexity="mesh")(*inputs)
    # ApparentRelief and the styles take 3 tensors, or 2 (normal, mask) for D from the image
    # (convexity="auto"): two tensors that are not (normal, mask) are a shape error naming the mask.
    for module in (ar.ApparentRelief(), ar.CelShading(), ar.XToonShading(), ar.CounterShading()):
        if args == 2:
            with pytest.raises(ShapeError, match="mask"):
                module(*inputs)
        else:
            with pytest.raises(DTypeError, match="expected a GBuffer or 2 tensors"):
                module(*inputs)
    with pytest.raises(DTypeError, match="expected a GBuffer or 2 tensors"):
        ar.Curvedness()(*inputs[:1])


def test_r34_r35_r36_meta_tensors_are_device_errors() -> None:
    n, _, m = sphere()
    r = torch.rand(1, 1, H, W)
    meta = lambda t: t.to("meta")  # noqa: E731
    for call in (
        lambda: ar.cel_shading(meta(r), meta(m)),
        lambda: ar.composite(meta(r), meta(m)),
        lambda: ar.lambert_shading(meta(n), meta(m)),
        lambda: ar.lambert_shading(n, m, albedo=torch.ones(1, device="meta")),
        lambda: ar.curvedness(meta(n), meta(m)),
        lambda: ar.arm_lookup(torch.zeros(1, 2, 2, 2, device="meta"), torch.rand(1, 4, 4, device="meta")),
        lambda: ar.exaggerated_shading(meta(n), meta(m)),
        lambda: ar.CelShading()(meta(n), meta(torch.zeros(1, 2, H, W)), meta(m)),
        lambda: ar.ExaggeratedShading(sigma=torch.ones((), device="meta")),
    ):
        with pytest.raises(DeviceError, match="meta"):
            call()


def test_r37_onnx_shader_meta_input(tmp_path: Path) -> None:
    pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from torch_arelief.onnx import OnnxShader, export_onnx

    shader = OnnxShader(export_onnx(ar.LambertShading(), tmp_path / "lambert.onnx"))
    n, _, m = sphere()
    assert shader(normal=n, mask=m).shape == (1, 1, H, W)
    with pytest.raises(DeviceError, match="meta"):
        shader(normal=torch.ones(1, 3, H, W, device="meta"), mask=m)


def test_r38_paint_wrong_value_count_message() -> None:
    with pytest.raises(ParameterError) as e:
        ar.ARM.constant(0.5, size=4).paint((0, 0), 0.5, value=[1, 0, 0])
    msg = str(e.value)
    assert "1 or 1" not in msg and "expected 1 value for a 1-channel ARM, got 3 values" in msg
    with pytest.raises(ParameterError, match=r"1 value \(a grey level\) or 3 \(RGB\).*got 2"):
        ar.ARM.constant(0.5, size=4, channels=3).paint((0, 0), 0.5, value=[1, 0])


def test_r39_background_wrong_count_message() -> None:
    with pytest.raises(ShapeError) as e:
        ar.composite(torch.rand(1, 1, 2, 2), torch.ones(1, 1, 2, 2), (1, 0))
    msg = str(e.value)
    assert "1 or 1" not in msg and "3 or 4" in msg and "got 2" in msg


@pytest.mark.skipif(os.name != "posix", reason="symbolic links")
def test_r40_symlink_loop_is_named(tmp_path: Path) -> None:
    from torch_arelief.gbuffer import GBuffer
    from torch_arelief.imageio import load_image

    for name, load, err in (
        ("loop.obj", ar.load_mesh, MeshError),
        ("loop.png", load_image, ARMError),
        ("loop.npz", GBuffer.load, ParameterError),
    ):
        p = tmp_path / name
        p.symlink_to(p)
        with pytest.raises(err, match="symbolic link loop"):
            load(p)
    broken = tmp_path / "broken.obj"
    broken.symlink_to(tmp_path / "gone.obj")
    with pytest.raises(MeshError, match="broken symbolic link"):
        ar.load_mesh(broken)


# ----------------------------------------------------------------------- 8. the CLI
def test_r41_export_opset_99(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    pytest.importorskip("onnx")
    line = cli_error(capsys, "export", "-o", str(tmp_path / "m"), "--opset", "99", budget_s=5)
    assert "opset" in line and "99" in line and "[16," in line
    assert not (tmp_path / "m").exists()


def test_r42_render_negative_samples(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    line = cli_error(capsys, "render", "--samples", "-1", "-o", str(tmp_path / "x.png"))
    assert "--samples" in line and "-1" in line
    line = cli_error(capsys, "render", "--samples", "5", "-o", str(tmp_path / "x.png"))
    assert "square" in line
    line = cli_error(capsys, "gbuffer", "--samples", "-1", "-o", str(tmp_path / "x.npz"))
    assert "--samples" in line


def test_r43_onnx_export_prints_nothing(tmp_path: Path) -> None:
    """A fresh process (so import-time warnings count too) exports and runs a graph in onnxruntime,
    as ``--runtime onnxruntime`` does, and prints nothing on stderr."""
    pytest.importorskip("onnxscript")
    pytest.importorskip("onnxruntime")
    import subprocess

    code = (
        "import torch, torch_arelief as ar\n"
        "from torch_arelief.onnx import OnnxShader, export_onnx\n"
        f"p = export_onnx(ar.Curvedness(sigma=1.0), {str(tmp_path / 'c.onnx')!r})\n"
        "n = torch.zeros(1, 3, 9, 9); n[:, 2] = 1\n"
        "print(OnnxShader(p)(normal=n, mask=torch.ones(1, 1, 9, 9)).shape)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "torch.Size([1, 1, 9, 9])" in done.stdout
    assert done.stderr == "", done.stderr


def test_argparse_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    line = cli_error(capsys, "render", "--style", "nope")
    assert "invalid choice" in line and "--help" in line
    cli_error(capsys, "render", "--sigma", "abc")
    cli_error(capsys, "nope")


def test_cli_bad_parameters_fail_before_rendering(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = str(tmp_path / "x.png")
    for argv in (
        ["--sigma", "1e9"],
        ["--sigma", "-1"],
        ["--scale", "0"],
        ["--yaw", "nan"],
        ["--light", "nan,1"],
        ["--background", "5"],
        ["--style", "counter", "--temperature", "-1"],
        ["--arm", "nope"],
        ["--style", "exaggerated", "--contrast", "inf"],
        ["--style", "xtoon", "--toon", "nope"],
    ):
        cli_error(capsys, "render", *argv, "-o", out, budget_s=5)
    assert not (tmp_path / "x.png").exists()


def test_reliability_guide_states_the_limits() -> None:
    text = (Path(__file__).resolve().parents[1] / "docs" / "reliability.md").read_text()
    section = text.split("## Errors and limits", 1)[1].split("\n## ", 1)[0]
    from torch_arelief.onnx import max_opset

    for value in (
        f"{int(math.isqrt(checks.MAX_IMAGE_PIXELS))}²",
        f"{checks.MAX_SIGMA:g} px",
        f"{checks.SIGMA_FLOOR:g} px",
        f"0 … {checks.MAX_NUM_SCALES}",
        f"2 … {checks.MAX_ARM_SIZE}",
        f"16 … {max_opset()}",
        "ARELIEF_FUZZ_PROFILE=long",
    ):
        assert value in section, value


# ------------------------------------------------------- what the fuzz suite found (pinned)
def test_fuzz_findings_are_fixed() -> None:
    n, d, m = sphere()
    # A tiny curvedness scale made 0 / scale = NaN on flat pixels.
    with pytest.raises(ParameterError, match="scale"):
        ar.apparent_relief(n, d, m, 1.0, 6e-131)
    with pytest.raises(ParameterError, match="scale"):
        ar.ApparentRelief(scale=1e-9)
    # Finite normals far from unit length overflowed the curvedness to inf.
    big = n.clone()
    big[0, 0, H // 2, W // 2] = 1e32
    for backend in ("auto", "reference"):
        assert torch.isfinite(ar.curvedness(big, m, backend=backend)).all()
    # Empty textures and images reached grid_sample / reshape.
    with pytest.raises(ShapeError, match="2x2"):
        ar.arm_lookup(torch.zeros(1, 2, 2, 2), torch.zeros(1, 0, 0))
    with pytest.raises(ShapeError, match="non-empty"):
        ar.xtoon_shading(n, m, None, toon=torch.zeros(1, 0, 0))
    from torch_arelief.geometry.smoothing import image_space_smoothed_normals

    assert image_space_smoothed_normals(torch.zeros(0, 3, 0, 0), torch.zeros(0, 1, 0, 0), 1).shape == (0, 6, 0, 0)
    # Half precision: a float32 D overflowing to inf, and 0 * inf in the image-space smoothing.
    d_big = d.clone()
    d_big[0, 0] = 1e30
    assert torch.isfinite(ar.apparent_relief(n.half(), d_big, m.half(), 1.0, 1.0)).all()
    holes = m.clone()
    holes[0, 0, H // 2, W // 2] = 0
    out = image_space_smoothed_normals((100 * n).half(), holes, 0, 0.125)
    assert torch.isfinite(out).all()
    # Two lights for one image reached grid_sample with mismatched batches.
    two = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    for call in (
        lambda: ar.xtoon_shading(n, m, None, light=two),
        lambda: ar.lambert_shading(n, m, two),
        lambda: ar.counter_shading(n, m, m, two),
        lambda: ar.exaggerated_shading(n, m, light=two),
    ):
        with pytest.raises(ShapeError, match=r"light: expected 1 direction for a batch of 1, got 2"):
            call()
